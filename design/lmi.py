"""H∞ / induced-L2 synthesis by LMIs (cvxpy + Clarabel), LTI and grid-based rate-bounded LPV.

One code path for both: an LTI design is an LPV design on one grid point with a constant basis.
Change-of-variables form (Scherer, Gahinet & Chilali 1997; Apkarian & Adams 1998) at every grid
point ρ_i and rate vertex ρ̇ = ±ν:

  [He(𝒜) + diag(−∂Y, ∂X)   𝓑     𝒞']
  [𝓑'                      −γI   𝒟' ]  < 0,     [Y I; I X] > 0
  [𝒞                        𝒟    −γI]

  𝒜 = [[A Y + B2 Ĉ, A + B2 D̂ C2], [Â, X A + B̂ C2]],  𝓑 = [[B1 + B2 D̂ D21], [X B1 + B̂ D21]],
  𝒞 = [C1 Y + D12 Ĉ, C1 + D12 D̂ C2],  𝒟 = D11 + D12 D̂ D21.

Storage functions X(ρ) = Σ f_k(ρ) X_k, Y(ρ) = Σ f_k(ρ) Y_k over a basis of r = ρ/ρ_scale.
`structure` says which one is constant: "Y_const" (inverse-type storage constant, controller
state z = N' x_K with N = I − X Y, M = I) or "X_const" (N = I, M' = I − X Y). Either way the
controller needs no ρ̇. "both" lets both vary; the exact A_K would then need ρ̇, so the
controller is rebuilt at ρ̇ = 0 (LmiSolution.controller(drop_rate_term=True)) and the closed loop
that runs has to be proven separately (design.certificate).
Â, B̂, Ĉ, D̂ are free at each grid point and linear between grid points.

The plant must be scaled first (see design.genplant); every result is checked a posteriori.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

from ..errors import SynthesisError
from .artifacts import interpolate
from .genplant import GenPlant
from .settings import Structure

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Basis:
    """Scalar basis functions f_k(r) of r = ρ/ρ_scale and their ρ-derivatives."""

    powers: tuple[int, ...] = (0, 2, 4)
    rho_scale: float = np.pi

    def __post_init__(self) -> None:
        if not self.powers or self.powers[0] != 0 or any(p < 0 for p in self.powers):
            raise ValueError(f"basis powers {self.powers}: must start with 0 and be >= 0")
        if not self.rho_scale > 0:
            raise ValueError(f"basis rho_scale = {self.rho_scale}: must be > 0")

    def f(self, rho: float) -> np.ndarray:
        """f_k(ρ)."""
        r = rho / self.rho_scale
        return np.array([r**p for p in self.powers], dtype=float)

    def df(self, rho: float) -> np.ndarray:
        """∂f_k/∂ρ [1/rad]."""
        r = rho / self.rho_scale
        return np.array([p * r ** (p - 1) / self.rho_scale if p > 0 else 0.0 for p in self.powers])

    def describe(self) -> str:
        """Human-readable basis, e.g. '{1, r^2, r^4}, r = rho/3.1416'."""
        terms = ", ".join("1" if p == 0 else f"r^{p}" for p in self.powers)
        return f"{{{terms}}}, r = rho/{self.rho_scale:.6g} rad"


CONSTANT_BASIS = Basis(powers=(0,))


@dataclass
class LmiSolution:
    """Solution of the synthesis LMIs (in the scaled coordinates of the plants)."""

    gamma: float
    rho: np.ndarray
    X: list[np.ndarray]  # X_k coefficients
    Y: list[np.ndarray]  # Y_k coefficients
    Ahat: np.ndarray  # (m, n, n) at the grid points
    Bhat: np.ndarray  # (m, n, ny)
    Chat: np.ndarray  # (m, nu, n)
    Dhat: np.ndarray  # (m, nu, ny)
    basis: Basis
    structure: Structure
    status: str
    solve_time: float
    min_eig_coupling: float = np.nan
    max_eig_lmi: float = np.nan  # largest eigenvalue over all LMIs (must be < 0)
    info: dict = field(default_factory=dict)

    def storage(self, rho: float) -> tuple[np.ndarray, np.ndarray]:
        """X(ρ), Y(ρ)."""
        f = self.basis.f(rho)
        return sum(fk * Xk for fk, Xk in zip(f, self.X, strict=True)), sum(
            fk * Yk for fk, Yk in zip(f, self.Y, strict=True)
        )

    def hats(self, rho: float) -> tuple[np.ndarray, ...]:
        """Â, B̂, Ĉ, D̂ at ρ: linear interpolation between grid points (clipped)."""
        return interpolate(self.rho, (self.Ahat, self.Bhat, self.Chat, self.Dhat), rho)

    def controller(
        self, g: GenPlant, rho: float, drop_rate_term: bool = False
    ) -> tuple[np.ndarray, ...]:
        """Reconstruct (A_K, B_K, C_K, D_K) at ρ for the (scaled) plant g = G(ρ).

        Factorization N = I, M' = I − X Y (controller coordinates that stay well conditioned
        over ρ) for "X_const" and "both"; M = I, N = I − X Y for "Y_const". With "both" the
        exact A_K has an extra term in (∂X/∂ρ) ρ̇; `drop_rate_term=True` builds it at ρ̇ = 0.
        The synthesis LMIs then no longer cover it: certify the closed loop separately.
        """
        if self.structure == "both" and not drop_rate_term:
            raise SynthesisError(
                "structure 'both' gives a controller that needs ρ̇; pass drop_rate_term=True "
                "to build it at ρ̇ = 0 and certify the closed loop"
            )
        X, Y = self.storage(rho)
        Ah, Bh, Ch, Dh = self.hats(rho)
        n = g.n
        I_n = np.eye(n)
        if self.structure == "Y_const":
            M_t, N = I_n, I_n - X @ Y  # M' = I
        else:
            M_t, N = I_n - X @ Y, I_n
        DK = Dh
        CK = np.linalg.solve(M_t.T, (Ch - DK @ g.C2 @ Y).T).T
        BK = np.linalg.solve(N, Bh - X @ g.B2 @ DK)
        inner = Ah - X @ (g.A + g.B2 @ DK @ g.C2) @ Y - N @ BK @ g.C2 @ Y - X @ g.B2 @ CK @ M_t
        AK = np.linalg.solve(M_t.T, np.linalg.solve(N, inner).T).T
        return AK, BK, CK, DK


class VerifiedClarabel(CLARABEL):
    """Clarabel that also returns its last iterate when it stops with NumericalError or
    InsufficientProgress (as "optimal_inaccurate"), which it often does close to the optimum of
    these SDPs. Such a point is only accepted after `check_lmis` has verified it.
    `raw_status` keeps Clarabel's own status word for the report.
    """

    STATUS_MAP = {
        **CLARABEL.STATUS_MAP,
        CLARABEL.NUMERICAL_ERROR: cp.OPTIMAL_INACCURATE,
        CLARABEL.INSUFFICIENT_PROGRESS: cp.OPTIMAL_INACCURATE,
    }
    raw_status = ""

    def name(self) -> str:
        return "VERIFIED_CLARABEL"

    def invert(self, solution, inverse_data):  # noqa: ANN001, ANN201 (cvxpy's signature)
        VerifiedClarabel.raw_status = str(solution.status)
        return super().invert(solution, inverse_data)


def _sym(M: cp.Expression) -> cp.Expression:
    return 0.5 * (M + M.T)


def _hinf_lmi(
    g: GenPlant,
    X: cp.Expression,
    Y: cp.Expression,
    dX: cp.Expression | None,
    dY: cp.Expression | None,
    Ah: cp.Variable,
    Bh: cp.Variable,
    Ch: cp.Variable,
    Dh: cp.Variable,
    gamma: cp.Expression,
) -> cp.Expression:
    """The synthesis LMI matrix at one grid point and rate vertex (must be < 0)."""
    A, B1, B2, C1, C2, D11, D12, D21 = g.A, g.B1, g.B2, g.C1, g.C2, g.D11, g.D12, g.D21
    nw, nz = B1.shape[1], C1.shape[0]
    a11 = A @ Y + B2 @ Ch
    a12 = A + B2 @ Dh @ C2
    a22 = X @ A + Bh @ C2
    h11 = a11 + a11.T - (dY if dY is not None else 0)
    h22 = a22 + a22.T + (dX if dX is not None else 0)
    h12 = a12 + Ah.T
    b1 = B1 + B2 @ Dh @ D21
    b2 = X @ B1 + Bh @ D21
    c1 = C1 @ Y + D12 @ Ch
    c2 = C1 + D12 @ Dh @ C2
    d = D11 + D12 @ Dh @ D21
    M = cp.bmat(
        [
            [h11, h12, b1, c1.T],
            [h12.T, h22, b2, c2.T],
            [b1.T, b2.T, -gamma * np.eye(nw), d.T],
            [c1, c2, d, -gamma * np.eye(nz)],
        ]
    )
    return _sym(M)


def solve_lmis(
    plants: list[GenPlant],
    rho: np.ndarray,
    basis: Basis = CONSTANT_BASIS,
    nu: float = 0.0,
    structure: Structure = "Y_const",
    gamma_fixed: float | None = None,
    bound: float = 1e8,
    margin: float = 1e-7,
) -> LmiSolution:
    """Minimize γ over the grid (or, with gamma_fixed, maximize the coupling margin at that γ).

    plants: scaled generalized plants G(ρ_i); rho: grid [rad]; nu: rate bound |ρ̇| ≤ ν [rad/s].
    bound: upper bound on the storage matrices; margin: strictness of the LMIs.
    Raises SynthesisError with the solver status when the SDP fails.
    """
    say = log.debug
    t0 = time.perf_counter()
    rho = np.atleast_1d(np.asarray(rho, dtype=float))
    n = plants[0].n
    nu_in, ny = plants[0].B2.shape[1], plants[0].C2.shape[0]
    nb = len(basis.powers)
    X_const = structure == "X_const"
    Y_const = structure == "Y_const"
    Xk = [cp.Variable((n, n), symmetric=True) for _ in range(1 if X_const else nb)]
    Yk = [cp.Variable((n, n), symmetric=True) for _ in range(1 if Y_const else nb)]
    gamma = cp.Variable() if gamma_fixed is None else cp.Constant(gamma_fixed)
    t_cpl = cp.Variable()
    cons: list[cp.Constraint] = []
    hats = []
    rate_vertices = (-nu, nu) if nu > 0 else (0.0,)
    I_n = np.eye(n)
    for i, (g, r) in enumerate(zip(plants, rho, strict=True)):
        f, df = basis.f(r), basis.df(r)
        X = Xk[0] if X_const else sum(f[k] * Xk[k] for k in range(nb))
        Y = Yk[0] if Y_const else sum(f[k] * Yk[k] for k in range(nb))
        Ah = cp.Variable((n, n))
        Bh = cp.Variable((n, ny))
        Ch = cp.Variable((nu_in, n))
        Dh = cp.Variable((nu_in, ny))
        hats.append((Ah, Bh, Ch, Dh))
        for v in rate_vertices:
            dX = None if X_const or v == 0 else sum(df[k] * v * Xk[k] for k in range(nb))
            dY = None if Y_const or v == 0 else sum(df[k] * v * Yk[k] for k in range(nb))
            L = _hinf_lmi(g, X, Y, dX, dY, Ah, Bh, Ch, Dh, gamma)
            cons.append(L << -margin * np.eye(L.shape[0]))
        cpl = _sym(cp.bmat([[Y, I_n], [I_n, X]]))
        if gamma_fixed is None:
            cons.append(cpl >> margin * np.eye(2 * n))
        else:
            cons.append(cpl >> t_cpl * np.eye(2 * n))
        # a constant storage needs its bound once, a varying one at every grid point
        if i == 0 or not X_const:
            cons.append(_sym(X) << bound * I_n)
        if i == 0 or not Y_const:
            cons.append(_sym(Y) << bound * I_n)
    if gamma_fixed is None:
        objective = cp.Minimize(gamma)
    else:
        objective = cp.Maximize(t_cpl)
        cons.append(t_cpl <= 1.0)
    prob = cp.Problem(objective, cons)
    t1 = time.perf_counter()
    say(f"  SDP: {len(cons)} constraints, {sum(v.size for v in prob.variables())} variables")
    try:
        with warnings.catch_warnings():  # inaccurate iterates are verified below
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=VerifiedClarabel())
    except cp.error.SolverError as exc:
        raise SynthesisError(
            f"Clarabel failed ({exc}); the problem is probably badly scaled: "
            "scale the generalized plant (design.genplant) before solving"
        ) from exc
    t2 = time.perf_counter()
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(
            f"SDP status {prob.status!r}: "
            + (
                "no controller reaches this γ / rate bound; raise γ, lower ν or relax the weights"
                if "infeasible" in prob.status
                else "numerical failure; rescale the plant or change the grid"
            )
        )
    sol = LmiSolution(
        gamma=float(gamma.value),
        rho=rho,
        X=[np.asarray(0.5 * (x.value + x.value.T)) for x in Xk],
        Y=[np.asarray(0.5 * (y.value + y.value.T)) for y in Yk],
        Ahat=np.array([h[0].value for h in hats]),
        Bhat=np.array([h[1].value for h in hats]),
        Chat=np.array([h[2].value for h in hats]),
        Dhat=np.array([h[3].value for h in hats]),
        basis=basis,
        structure=structure,
        status=prob.status,
        solve_time=t2 - t0,
        info={
            "build_s": t1 - t0,
            "solve_s": t2 - t1,
            "solver_iterations": prob.solver_stats.num_iters,
            "clarabel_status": VerifiedClarabel.raw_status,
        },
    )
    # a constant storage is stored as its f_0 = 1 coefficient, so storage() stays uniform
    if X_const:
        sol.X = [sol.X[0]] + [np.zeros((n, n))] * (nb - 1)
    if Y_const:
        sol.Y = [sol.Y[0]] + [np.zeros((n, n))] * (nb - 1)
    check_lmis(sol, plants, nu)
    say(
        f"  Clarabel: {VerifiedClarabel.raw_status} (verified), γ = {sol.gamma:.6g}, "
        f"{sol.info['solver_iterations']} iterations, {t2 - t1:.2f} s (build {t1 - t0:.2f} s)"
    )
    return sol


def check_lmis(sol: LmiSolution, plants: list[GenPlant], nu: float, tol: float = 1e-6) -> None:
    """Evaluate every LMI at the numerical solution; raise SynthesisError if one is violated.

    tol is relative to the size of each matrix (its largest absolute eigenvalue); the coupling
    [Y I; I X] may touch singularity at the optimal γ (the back-off step moves away from it).
    """
    worst_lmi, worst_cpl = -np.inf, np.inf
    n = plants[0].n
    rate_vertices = (-nu, nu) if nu > 0 else (0.0,)
    for i, (g, r) in enumerate(zip(plants, sol.rho, strict=True)):
        X, Y = sol.storage(r)
        df = sol.basis.df(r)
        Ah, Bh, Ch, Dh = sol.Ahat[i], sol.Bhat[i], sol.Chat[i], sol.Dhat[i]
        for v in rate_vertices:
            dX = sum(d * v * Xk for d, Xk in zip(df, sol.X, strict=True))
            dY = sum(d * v * Yk for d, Yk in zip(df, sol.Y, strict=True))
            L = _hinf_lmi(g, X, Y, dX, dY, Ah, Bh, Ch, Dh, sol.gamma).value
            ev = np.linalg.eigvalsh(L)
            worst_lmi = max(worst_lmi, ev[-1] / max(1.0, np.abs(ev).max()))
        ev = np.linalg.eigvalsh(np.block([[Y, np.eye(n)], [np.eye(n), X]]))
        worst_cpl = min(worst_cpl, ev[0] / max(1.0, np.abs(ev).max()))
    sol.max_eig_lmi = float(worst_lmi)
    sol.min_eig_coupling = float(worst_cpl)
    if worst_lmi > tol or worst_cpl < -tol:
        raise SynthesisError(
            f"solution does not verify (status {sol.status}): largest relative LMI eigenvalue "
            f"{worst_lmi:.3g} (must be ≤ {tol:g}), smallest relative coupling eigenvalue "
            f"{worst_cpl:.3g} (must be ≥ {-tol:g}); the SDP is too badly conditioned"
        )
