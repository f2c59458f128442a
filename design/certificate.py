"""Closed-loop induced-L2 certificate, independent of the synthesis LMIs (cf. LPVTools lpvnorm).

Rate-bounded bounded real lemma on the closed loop T(ρ) = F_l(G(ρ), K(ρ)) over a grid:
  P(ρ) = Σ f_k(ρ) P_k ≻ 0,
  [P A + A'P + ∂P(ρ, ±ν)   P B    C' ]
  [B'P                     −γI    D' ]  < 0   at every grid point and rate vertex,
  [C                        D    −γI ]
minimize γ. Any feasible γ bounds the induced L2 gain of the LPV closed loop for |ρ̇| ≤ ν
(on the grid, as all grid-based methods).
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..errors import SynthesisError
from .genplant import osborne
from .lmi import Basis, VerifiedClarabel

log = logging.getLogger(__name__)

# When Clarabel's last iterate at the minimum does not verify, the certificate is re-solved as a
# feasibility problem at γ 1 % above that minimum; only then is the certified γ above it.
BRL_SLACK = 0.01

SS = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass
class Certificate:
    """Result of the rate-bounded BRL analysis."""

    gamma: float  # certified bound on the induced L2 gain
    nu: float  # rate bound [rad/s]
    grid_points: int
    max_eig_lmi: float  # largest relative LMI eigenvalue at the solution (≤ tol)
    min_eig_P: float
    status: str
    solve_time_s: float


def certify(
    loops: list[SS],
    rho: np.ndarray,
    basis: Basis,
    nu: float,
    bound: float = 1e6,
    margin: float = 1e-9,
    tol: float = 1e-6,
) -> Certificate:
    """Upper bound on the induced L2 gain of the closed loops `loops` (one per grid ρ [rad]).

    The closed loops are balanced with one diagonal state scaling for all grid points first
    (the bound does not depend on it). Raises SynthesisError if the SDP fails or does not verify.
    """
    say = log.debug
    t0 = time.perf_counter()
    t = osborne([cl[:3] for cl in loops])
    loops = [
        (A * t[None, :] / t[:, None], B / t[:, None], C * t[None, :], D) for A, B, C, D in loops
    ]
    vertices = (-nu, nu) if nu > 0 else (0.0,)
    say(f"  certificate SDP: {len(rho)} grid points × {len(vertices)} rate vertices")
    g, Pv = _solve_brl(loops, rho, basis, vertices, None, bound, margin)
    worst, min_p = _check_brl(loops, rho, basis, vertices, Pv, g)
    if worst > tol or min_p <= 0:
        # Clarabel's last iterate at the minimum can be slightly infeasible: certify a γ 1 %
        # above it with a feasibility problem that maximizes the strictness, and verify that.
        g, Pv = _solve_brl(loops, rho, basis, vertices, (1.0 + BRL_SLACK) * g, bound, margin)
        worst, min_p = _check_brl(loops, rho, basis, vertices, Pv, g)
    if worst > tol or min_p <= 0:
        raise SynthesisError(
            f"certificate does not verify (Clarabel {VerifiedClarabel.raw_status}): largest "
            f"relative LMI eigenvalue {worst:.3g}, smallest eigenvalue of P {min_p:.3g}"
        )
    dt = time.perf_counter() - t0
    say(f"  certificate: induced L2 gain ≤ {g:.5g} ({VerifiedClarabel.raw_status}, {dt:.2f} s)")
    return Certificate(g, nu, len(rho), float(worst), float(min_p), VerifiedClarabel.raw_status, dt)


def _brl_matrix(cl: SS, P: cp.Expression, dP: cp.Expression, g: cp.Expression) -> cp.Expression:
    """The bounded-real-lemma matrix of closed loop cl (must be < 0)."""
    A, B, C, D = cl
    nw, nz = B.shape[1], C.shape[0]
    M = cp.bmat(
        [
            [P @ A + A.T @ P + dP, P @ B, C.T],
            [B.T @ P, -g * np.eye(nw), D.T],
            [C, D, -g * np.eye(nz)],
        ]
    )
    return 0.5 * (M + M.T)


def _solve_brl(
    loops: list[SS],
    rho: np.ndarray,
    basis: Basis,
    vertices: tuple[float, ...],
    gamma_fixed: float | None,
    bound: float,
    margin: float,
) -> tuple[float, list[np.ndarray]]:
    """Minimize γ (gamma_fixed None) or, at gamma_fixed, maximize the strictness t ≤ 1."""
    n, nb = loops[0][0].shape[0], len(basis.powers)
    Pk = [cp.Variable((n, n), symmetric=True) for _ in range(nb)]
    gamma = cp.Variable() if gamma_fixed is None else cp.Constant(gamma_fixed)
    t = cp.Variable() if gamma_fixed is not None else cp.Constant(margin)
    cons = [t <= 1.0] if gamma_fixed is not None else []
    for cl, r in zip(loops, rho, strict=True):
        f, df = basis.f(r), basis.df(r)
        P = sum(f[k] * Pk[k] for k in range(nb))
        # P ⪰ 1e-6 I (not just ⪰ 0) so that Clarabel's last iterate stays positive definite
        cons += [0.5 * (P + P.T) >> 1e-6 * np.eye(n), 0.5 * (P + P.T) << bound * np.eye(n)]
        for v in vertices:
            dP = sum(df[k] * v * Pk[k] for k in range(nb))
            L = _brl_matrix(cl, P, dP, gamma)
            cons.append(L << -t * np.eye(L.shape[0]))
    objective = cp.Minimize(gamma) if gamma_fixed is None else cp.Maximize(t)
    prob = cp.Problem(objective, cons)
    try:
        with warnings.catch_warnings():  # inaccurate iterates are verified below
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=VerifiedClarabel())
    except cp.error.SolverError as exc:
        raise SynthesisError(f"certificate SDP failed: {exc}") from exc
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(
            f"certificate SDP status {prob.status!r}: no storage function in the basis proves a "
            "bound; the closed loop may be unstable for some admissible ρ(t)"
        )
    return float(gamma.value), [0.5 * (p.value + p.value.T) for p in Pk]


def _check_brl(
    loops: list[SS],
    rho: np.ndarray,
    basis: Basis,
    vertices: tuple[float, ...],
    Pv: list[np.ndarray],
    g: float,
) -> tuple[float, float]:
    """Largest relative BRL eigenvalue and smallest eigenvalue of P over the grid."""
    worst, min_p = -np.inf, np.inf
    for cl, r in zip(loops, rho, strict=True):
        f, df = basis.f(r), basis.df(r)
        P = sum(fk * p for fk, p in zip(f, Pv, strict=True))
        min_p = min(min_p, np.linalg.eigvalsh(P)[0])
        for v in vertices:
            dP = sum(d * v * p for d, p in zip(df, Pv, strict=True))
            ev = np.linalg.eigvalsh(_brl_matrix(cl, P, dP, g).value)
            worst = max(worst, ev[-1] / max(1.0, np.abs(ev).max()))
    return float(worst), float(min_p)
