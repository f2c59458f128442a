"""H∞ / induced-L2 synthesis by LMIs (cvxpy + Clarabel), LTI and grid-based rate-bounded LPV.

One code path for both: an LTI design is an LPV design on one grid point with a constant basis.
Change-of-variables form (Scherer, Gahinet & Chilali 1997; Apkarian & Adams 1998) at every grid
point ρ_i and rate vertex ρ̇ = ±ν:

  [He(𝒜) + diag(−∂Y, ∂X)   𝓑     𝒞']
  [𝓑'                      −γI   𝒟' ]  < 0,     [Y I; I X] > 0
  [𝒞                        𝒟    −γI]

  𝒜 = [[A Y + B2 Ĉ, A + B2 D̂ C2], [Â, X A + B̂ C2]],  𝓑 = [[B1 + B2 D̂ D21], [X B1 + B̂ D21]],
  𝒞 = [C1 Y + D12 Ĉ, C1 + D12 D̂ C2],  𝒟 = D11 + D12 D̂ D21.

Storage functions X(ρ) = Σ f_k(ρ) X_k, Y(ρ) = Σ f_k(ρ) Y_k over a basis of scalar functions
f_k (f_0 = 1): powers of r = ρ/ρ_scale, or of the weights' tanh blend σ(ρ).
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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from maglev_lpv.errors import ParameterError, SynthesisError

from .artifacts import interpolate
from .genplant import GenPlant
from .sdp import AffineSdp, InfeasibleSdp, block, scal, tr
from .settings import BASES, Structure
from .weights import ScheduledWeights

log = logging.getLogger(__name__)


class BasisFunction(Protocol):
    """One scalar basis function f(ρ) of the storage functions."""

    label: str  # as describe() prints it, e.g. "r^2"

    def value(self, rho: float) -> float:
        """f(ρ), ρ [rad]."""

    def slope(self, rho: float) -> float:
        """∂f/∂ρ [1/rad]."""


@dataclass(frozen=True)
class Power:
    """f(ρ) = r^p of r = ρ/ρ_scale (ρ_scale [rad])."""

    p: int
    rho_scale: float = np.pi

    @property
    def label(self) -> str:
        return "1" if self.p == 0 else f"r^{self.p}"

    def value(self, rho: float) -> float:
        return (rho / self.rho_scale) ** self.p

    def slope(self, rho: float) -> float:
        r = rho / self.rho_scale
        return self.p * r ** (self.p - 1) / self.rho_scale if self.p > 0 else 0.0


@dataclass(frozen=True)
class BlendPower:
    """f(ρ) = σ(ρ)^p of the weights' own tanh blend σ (design.weights.ScheduledWeights.blend)."""

    p: int
    weights: ScheduledWeights

    @property
    def label(self) -> str:
        return "1" if self.p == 0 else "s" if self.p == 1 else f"s^{self.p}"

    def value(self, rho: float) -> float:
        return self.weights.blend(rho) ** self.p

    def slope(self, rho: float) -> float:
        if self.p == 0:
            return 0.0
        return self.p * self.weights.blend(rho) ** (self.p - 1) * self.weights.blend_slope(rho)


@dataclass(frozen=True)
class Basis:
    """Scalar basis functions f_k(ρ) of the storage functions (f_0 = 1) and their
    ρ-derivatives; `variable` says what the functions' variable is (for describe())."""

    terms: tuple[BasisFunction, ...]
    variable: str

    def __post_init__(self) -> None:
        if not self.terms or self.terms[0].label != "1":
            labels = [t.label for t in self.terms]
            raise ValueError(f"basis terms {labels}: must start with the constant 1")

    def __len__(self) -> int:
        return len(self.terms)

    def f(self, rho: float) -> np.ndarray:
        """f_k(ρ)."""
        return np.array([t.value(rho) for t in self.terms], dtype=float)

    def df(self, rho: float) -> np.ndarray:
        """∂f_k/∂ρ [1/rad]."""
        return np.array([t.slope(rho) for t in self.terms])

    def combine(
        self, coeffs: Sequence[np.ndarray], rho: float, v: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray | float]:
        """(V(ρ), ∂V(ρ, ρ̇ = v)) of the storage Σ f_k(ρ) V_k with coefficients `coeffs` (a
        single coefficient: a constant storage), v [rad/s]."""
        if len(coeffs) == 1:
            return coeffs[0], 0.0
        f, df = self.f(rho), self.df(rho)
        return sum(fk * V for fk, V in zip(f, coeffs, strict=True)), sum(
            dk * v * V for dk, V in zip(df, coeffs, strict=True)
        )

    def describe(self) -> str:
        """Human-readable basis, e.g. '{1, r^2, r^4}, r = rho/3.14159 rad'."""
        return "{" + ", ".join(t.label for t in self.terms) + "}, " + self.variable


def _check_powers(powers: Sequence[int]) -> None:
    if not powers or powers[0] != 0 or any(p < 0 for p in powers):
        raise ValueError(f"basis powers {tuple(powers)}: must start with 0 and be >= 0")


def power_basis(powers: Sequence[int], rho_scale: float = np.pi) -> Basis:
    """The basis {r^p for p in powers} of r = ρ/rho_scale [rad]; powers start with 0."""
    _check_powers(powers)
    if not rho_scale > 0:
        raise ValueError(f"basis rho_scale = {rho_scale}: must be > 0")
    return Basis(tuple(Power(p, rho_scale) for p in powers), f"r = rho/{rho_scale:.6g} rad")


def blend_basis(powers: Sequence[int], weights: ScheduledWeights) -> Basis:
    """The basis {σ(ρ)^p for p in powers} of the weights' tanh blend σ (0 at ρ_p, 1 at ρ_a)."""
    _check_powers(powers)
    variable = (
        f"s = sigma(rho), the weights' tanh blend ({weights.interpolation}, "
        f"k = {weights.steepness:g}/rad)"
    )
    return Basis(tuple(BlendPower(p, weights) for p in powers), variable)


CONSTANT_BASIS = power_basis((0,))


def named_basis(name: str, weights: ScheduledWeights) -> Basis:
    """The basis called `name` in BASES for the scheduled weights `weights` (its r = ρ/ρ_a, or
    its blend σ)."""
    if name not in BASES:
        raise ParameterError(f"basis = {name!r} is invalid: allowed {', '.join(BASES)}")
    variable, powers = BASES[name]
    if variable == "sigma":
        return blend_basis(powers, weights)
    return power_basis(powers, rho_scale=weights.rho_a)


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
        return self.basis.combine(self.X, rho)[0], self.basis.combine(self.Y, rho)[0]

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


def synthesis_lmi(
    g: GenPlant,
    X: np.ndarray,
    Y: np.ndarray,
    dX: np.ndarray | float,
    dY: np.ndarray | float,
    Ah: np.ndarray,
    Bh: np.ndarray,
    Ch: np.ndarray,
    Dh: np.ndarray,
    gamma: float,
) -> np.ndarray:
    """The synthesis LMI matrix at one grid point and rate vertex (must be < 0); affine in
    (X, Y, dX, dY, Â, B̂, Ĉ, D̂, γ)."""
    A, B1, B2, C1, C2, D11, D12, D21 = g.A, g.B1, g.B2, g.C1, g.C2, g.D11, g.D12, g.D21
    nw, nz = B1.shape[1], C1.shape[0]
    a11 = A @ Y + B2 @ Ch
    a12 = A + B2 @ Dh @ C2
    a22 = X @ A + Bh @ C2
    h12 = a12 + tr(Ah)
    b1 = B1 + B2 @ Dh @ D21
    b2 = X @ B1 + Bh @ D21
    c1 = C1 @ Y + D12 @ Ch
    c2 = C1 + D12 @ Dh @ C2
    d = D11 + D12 @ Dh @ D21
    M = block(
        [
            [a11 + tr(a11) - dY, h12, b1, tr(c1)],
            [tr(h12), a22 + tr(a22) + dX, b2, tr(c2)],
            [tr(b1), tr(b2), -scal(gamma) * np.eye(nw), tr(d)],
            [c1, c2, d, -scal(gamma) * np.eye(nz)],
        ]
    )
    return 0.5 * (M + tr(M))


def coupling(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """[Y I; I X] (must be > 0)."""
    n = X.shape[-1]
    return block([[Y, np.eye(n)], [np.eye(n), X]])


class SynthesisSdp:
    """The synthesis LMIs of the scaled plants G(ρ_i) on the grid `rho`, built once.

    `minimize_gamma()` gives γ_opt; `maximize_coupling(γ)` re-solves the same compiled problem
    at γ (the back-off), maximizing t ≤ 1 in [Y I; I X] ⪰ t I. Every LMI holds with margin
    `margin`; the storage matrices stay ⪯ `bound`·I. Solutions are verified by check_lmis.
    """

    def __init__(
        self,
        plants: list[GenPlant],
        rho: np.ndarray,
        basis: Basis = CONSTANT_BASIS,
        nu: float = 0.0,
        structure: Structure = "Y_const",
        bound: float = 1e8,
        margin: float = 1e-7,
    ) -> None:
        t0 = time.perf_counter()
        self.plants, self.basis, self.nu, self.structure = plants, basis, nu, structure
        self.rho = np.atleast_1d(np.asarray(rho, dtype=float))
        self.margin = margin
        n = plants[0].n
        nu_in, ny = plants[0].B2.shape[1], plants[0].C2.shape[0]
        nb = len(basis)
        sdp = self.sdp = AffineSdp()
        self.gamma, self.t = sdp.scalar(), sdp.scalar()
        self.Xk = [sdp.sym(n) for _ in range(1 if structure == "X_const" else nb)]
        self.Yk = [sdp.sym(n) for _ in range(1 if structure == "Y_const" else nb)]
        self.hats = [
            (sdp.full(n, n), sdp.full(n, ny), sdp.full(nu_in, n), sdp.full(nu_in, ny))
            for _ in self.rho
        ]
        nx, I_n = len(self.Xk), np.eye(n)
        storage = basis.combine
        for i, (g, r) in enumerate(zip(plants, self.rho, strict=True)):
            for v in (-nu, nu) if nu > 0 else (0.0,):

                def lmi(gam, *vals, g=g, r=r, v=v):  # noqa: ANN001, ANN202
                    (X, dX), (Y, dY) = storage(vals[:nx], r, v), storage(vals[nx:-4], r, v)
                    L = synthesis_lmi(g, X, Y, dX, dY, *vals[-4:], gam)
                    return L + margin * np.eye(L.shape[-1])

                sdp.nsd(lmi, [self.gamma, *self.Xk, *self.Yk, *self.hats[i]])

            def cpl(t, *vals, r=r):  # noqa: ANN001, ANN202
                X, Y = storage(vals[:nx], r)[0], storage(vals[nx:], r)[0]
                return scal(t) * np.eye(2 * n) - coupling(X, Y)

            sdp.nsd(cpl, [self.t, *self.Xk, *self.Yk])
            # a constant storage needs its bound once, a varying one at every grid point
            for Vk in (self.Xk, self.Yk):
                if i == 0 or len(Vk) > 1:
                    sdp.nsd(lambda *vals, r=r: storage(vals, r)[0] - bound * I_n, Vk)
        self.build_s = time.perf_counter() - t0
        self._unreported_build_s = self.build_s  # counted in the first solve's solve_time

    def minimize_gamma(self) -> LmiSolution:
        """Minimize γ (coupling margin at least `margin`)."""
        return self._solve({self.gamma: 1.0}, {self.t: self.margin})

    def maximize_coupling(self, gamma: float) -> LmiSolution:
        """At γ, maximize the coupling margin t ≤ 1 (the back-off step)."""
        return self._solve({self.t: -1.0}, {self.gamma: gamma})

    def back_off(self, backoff: float) -> tuple[LmiSolution, LmiSolution]:
        """(γ-minimizing solution, solution at backoff·γ_opt with the coupling margin
        maximized), both from this one compiled problem."""
        opt = self.minimize_gamma()
        log.debug(f"  back-off to γ = {backoff * opt.gamma:.5g} ({backoff:g} × γ_opt)")
        return opt, self.maximize_coupling(backoff * opt.gamma)

    def _solve(self, cost: dict, fixed: dict) -> LmiSolution:
        gamma_fixed = fixed.get(self.gamma)
        t0 = time.perf_counter()
        try:
            res = self.sdp.solve(cost, fixed, upper={self.t: 1.0})
        except InfeasibleSdp as exc:
            raise SynthesisError(
                f"SDP status {exc.status!r} (Clarabel {exc.raw_status}): "
                + (
                    "no controller reaches this γ / rate bound; raise γ, lower ν or relax the "
                    "weights"
                    if exc.infeasible
                    else "numerical failure; rescale the plant or change the grid"
                )
            ) from exc
        if gamma_fixed is not None and res[self.t] <= 0:
            raise SynthesisError(
                f"no controller reaches γ = {gamma_fixed:.6g} at this rate bound: the largest "
                f"coupling margin of [Y I; I X] is {res[self.t]:.3g} ≤ 0 (Clarabel "
                f"{res.raw_status}); raise γ, lower ν or relax the weights"
            )
        n, nb = self.plants[0].n, len(self.basis)

        def coeffs(Vk: list) -> list[np.ndarray]:
            # a constant storage is stored as its f_0 = 1 coefficient, so storage() stays uniform
            vals = [np.asarray(res[V]) for V in Vk]
            return vals + [np.zeros((n, n))] * (nb - len(vals))

        sol = LmiSolution(
            gamma=float(res[self.gamma]) if gamma_fixed is None else gamma_fixed,
            rho=self.rho,
            X=coeffs(self.Xk),
            Y=coeffs(self.Yk),
            Ahat=np.array([res[h[0]] for h in self.hats]),
            Bhat=np.array([res[h[1]] for h in self.hats]),
            Chat=np.array([res[h[2]] for h in self.hats]),
            Dhat=np.array([res[h[3]] for h in self.hats]),
            basis=self.basis,
            structure=self.structure,
            status=res.status,
            solve_time=time.perf_counter() - t0 + self._unreported_build_s,
            info={
                "build_s": self.build_s,
                "solve_s": res.solve_s,
                "solver_iterations": res.iterations,
                "clarabel_status": res.raw_status,
            },
        )
        self._unreported_build_s = 0.0
        check_lmis(sol, self.plants, self.nu)
        log.debug(
            f"  Clarabel: {res.raw_status} (verified), γ = {sol.gamma:.6g}, "
            f"{res.iterations} iterations, {res.solve_s:.2f} s (build {self.build_s:.2f} s)"
        )
        return sol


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
    bound: upper bound on the storage matrices; margin: strictness of the LMIs. One solve of a
    SynthesisSdp (build one and call its methods to solve both steps without rebuilding).
    Raises SynthesisError with the solver status when the SDP fails.
    """
    sdp = SynthesisSdp(plants, rho, basis, nu, structure, bound, margin)
    return sdp.minimize_gamma() if gamma_fixed is None else sdp.maximize_coupling(gamma_fixed)


def check_lmis(sol: LmiSolution, plants: list[GenPlant], nu: float, tol: float = 1e-6) -> None:
    """Evaluate every LMI at the numerical solution; raise SynthesisError if one is violated.

    tol is relative to the size of each matrix (its largest absolute eigenvalue); the coupling
    [Y I; I X] may touch singularity at the optimal γ (the back-off step moves away from it).
    """
    worst_lmi, worst_cpl = -np.inf, np.inf
    rate_vertices = (-nu, nu) if nu > 0 else (0.0,)
    for i, (g, r) in enumerate(zip(plants, sol.rho, strict=True)):
        X, Y = sol.storage(r)
        Ah, Bh, Ch, Dh = sol.Ahat[i], sol.Bhat[i], sol.Chat[i], sol.Dhat[i]
        for v in rate_vertices:
            dX, dY = sol.basis.combine(sol.X, r, v)[1], sol.basis.combine(sol.Y, r, v)[1]
            ev = np.linalg.eigvalsh(synthesis_lmi(g, X, Y, dX, dY, Ah, Bh, Ch, Dh, sol.gamma))
            worst_lmi = max(worst_lmi, ev[-1] / max(1.0, np.abs(ev).max()))
        ev = np.linalg.eigvalsh(coupling(X, Y))
        worst_cpl = min(worst_cpl, ev[0] / max(1.0, np.abs(ev).max()))
    sol.max_eig_lmi = float(worst_lmi)
    sol.min_eig_coupling = float(worst_cpl)
    if worst_lmi > tol or worst_cpl < -tol:
        raise SynthesisError(
            f"solution does not verify (status {sol.status}): largest relative LMI eigenvalue "
            f"{worst_lmi:.3g} (must be ≤ {tol:g}), smallest relative coupling eigenvalue "
            f"{worst_cpl:.3g} (must be ≥ {-tol:g}); the SDP is too badly conditioned"
        )
