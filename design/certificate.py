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
from .hinf import hinf_norm
from .lmi import Basis, VerifiedClarabel

log = logging.getLogger(__name__)

# When the minimum does not verify, feasibility problems (strictness maximized) are solved at γ
# these fractions above it; the first one that verifies is the certified γ.
BRL_SLACKS = (0.01, 0.03, 0.1, 0.3, 1.0)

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
    max_frozen_hinf: float  # largest frozen H∞ norm of the loops (γ can be no smaller)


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
    (the bound does not depend on it). A solution is accepted only if
    - every P(ρ) is positive definite,
    - no BRL matrix has an eigenvalue above tol·(its largest |eigenvalue|): the LMIs hold to a
      relative residual of 1e-6, the accuracy Clarabel reaches on them, not strictly (with the
      closed loop's weight poles from −5e-5 to −1000 1/s the strictness left for the slowest
      mode, about 1e-10 relative, is below what a double-precision SDP resolves);
    - γ is not below the largest frozen H∞ norm of the loops (a constant ρ is an admissible
      trajectory, so no true bound is smaller; the residual test alone once accepted γ = 0.72
      for loops with a frozen norm of 1.14).
    When the minimum does not pass, feasibility problems (strictness maximized) at γ
    BRL_SLACKS above max(minimum, largest frozen norm) are tried; the first that passes is the
    certificate. Raises SynthesisError if the SDP fails or nothing passes.
    """
    say = log.debug
    t0 = time.perf_counter()
    frozen = max(hinf_norm(cl) for cl in loops)
    if not np.isfinite(frozen):
        bad = [float(r) for r, cl in zip(rho, loops, strict=True) if not np.isfinite(hinf_norm(cl))]
        raise SynthesisError(
            f"no certificate: the frozen closed loop is unstable at ρ = "
            f"{', '.join(f'{np.degrees(r):.3g}°' for r in bad)}"
        )
    t = osborne([cl[:3] for cl in loops])
    loops = [
        (A * t[None, :] / t[:, None], B / t[:, None], C * t[None, :], D) for A, B, C, D in loops
    ]
    vertices = (-nu, nu) if nu > 0 else (0.0,)
    say(f"  certificate SDP: {len(rho)} grid points × {len(vertices)} rate vertices")
    g, Pv = _solve_brl(loops, rho, basis, vertices, None, bound, margin)
    worst, min_p = _check_brl(loops, rho, basis, vertices, Pv, g)

    def verified() -> bool:
        return worst <= tol and min_p > 0 and g >= (1.0 - 1e-9) * frozen

    g_start = max(g, frozen)
    for slack in BRL_SLACKS:
        if verified():
            break
        g, Pv = _solve_brl(loops, rho, basis, vertices, (1.0 + slack) * g_start, bound, margin)
        worst, min_p = _check_brl(loops, rho, basis, vertices, Pv, g)
        say(f"  certificate: γ {g:.5g}: largest relative eigenvalue {worst:.3g}")
    if not verified():
        raise SynthesisError(
            f"certificate does not verify (Clarabel {VerifiedClarabel.raw_status}): largest "
            f"relative LMI eigenvalue {worst:.3g} (must be ≤ {tol:g}), smallest eigenvalue of P "
            f"{min_p:.3g} (must be > 0), γ {g:.5g} (must be ≥ the largest frozen H∞ norm "
            f"{frozen:.5g})"
        )
    dt = time.perf_counter() - t0
    say(f"  certificate: induced L2 gain ≤ {g:.5g} ({VerifiedClarabel.raw_status}, {dt:.2f} s)")
    return Certificate(
        g, nu, len(rho), float(worst), float(min_p), VerifiedClarabel.raw_status, dt, float(frozen)
    )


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
