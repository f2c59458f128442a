"""Closed-loop induced-L2 certificate, independent of the synthesis LMIs (cf. LPVTools lpvnorm).

Rate-bounded bounded real lemma on the closed loop T(ρ) = F_l(G(ρ), K(ρ)) over a grid, with a
storage function P(ρ) that is linear between nodes (continuous and Lipschitz, so the dissipation
inequality along any ρ(t) with |ρ̇| ≤ ν holds almost everywhere):
  P(ρ) ≻ 0,
  [P A + A'P + ∂P(ρ, ±ν)   P B    C' ]
  [B'P                     −γI    D' ]  < 0   at every grid point (with the slope of each
  [C                        D    −γI ]        interval it belongs to) and rate vertex.
The SDP only proposes P; `brl_gain` then proves the bound for that P in floating point.
Any such γ bounds the induced L2 gain of the LPV closed loop for |ρ̇| ≤ ν (on the grid, as all
grid-based methods).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from maglev_lpv.errors import SynthesisError

from .genplant import osborne
from .hinf import hinf_norm
from .sdp import AffineSdp, InfeasibleSdp, Solution, block, scal, tr

log = logging.getLogger(__name__)

# When the minimum's storage does not prove a bound, feasibility problems (strictness maximized)
# are solved at γ these fractions above max(minimum, largest frozen norm); the first storage
# that proves a bound gives the certificate.
BRL_SLACKS = (0.01, 0.03, 0.1, 0.3, 1.0)
# γ above the Schur-complement value at which the BRL matrices are checked: the first step at
# which every matrix passes `certainly_negative` gives the certificate
GAMMA_STEPS = (1e-9, 1e-7, 1e-5, 1e-4, 1e-3, 1e-2, 0.03, 0.1, 0.3, 1.0)
EPS = np.finfo(float).eps
# Clarabel settings of the certificate SDP. Its equilibration (diagonal rescaling of the
# constraints) slows these SDPs, posed in each node's Riccati coordinates already: measured on
# the paper's design without an upper bound on P, 49 → 40 interior-point iterations.
SOLVER_OPTIONS: dict[str, object] = {"equilibrate_enable": False}
# The solvers that propose a storage, in order: design.ipm exploits the SDP's block-tridiagonal
# structure (several times faster than Clarabel on the paper's design); Clarabel is the fallback
# when no storage of the IPM proves a bound.
SOLVERS = ("ipm", "clarabel")
# The SDP's γ in units of the largest frozen norm (w and z scaled by 1/√norm; the storage is the
# same): on the stiff test loops a γ of 4e7 next to P̃ ≈ I stalls the IPM's infeasible start.
FROZEN_UNITS = True
# relative accuracy of hinf_norm, against which a proved bound is cross-checked (measured:
# python-control's linfnorm over- and underestimates stiff loops by up to 1.8e-5; against a
# 50-digit peak of σ_max: 1.2e-7 low on the pointing and slewing loops, and against the exact
# rational norms of tests/test_design_certificate.py's STIFF and STIFF_D: 3.6e-7 low, 2.8e-7 high)
FROZEN_NORM_ACCURACY = 1e-4
LD = np.longdouble  # extended precision where numpy has it (else double: bounds stay valid)
EPS_LD = float(np.finfo(LD).eps)

SS = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass
class Certificate:
    """Result of the rate-bounded BRL analysis."""

    gamma: float  # proved bound on the induced L2 gain
    nu: float  # rate bound [rad/s]
    grid_points: int
    max_eig_lmi: float  # largest BRL eigenvalue at γ relative to its matrix's norm (< 0)
    min_eig_P: float
    status: str  # solver and its status word of the solve whose storage proved γ ("ipm converged")
    solve_time_s: float
    max_frozen_hinf: float  # largest frozen H∞ norm of the loops (γ can be no smaller)
    solver_gamma: float = float("nan")  # the γ that SDP solve was asked for or returned


@dataclass(frozen=True)
class PiecewiseLinear:
    """Storage P(ρ) linear between nodes ρ_0 < … < ρ_N [rad] (one node: constant)."""

    nodes: np.ndarray

    def cases(self, rho: np.ndarray) -> list[tuple[int, int, float]]:
        """(index into rho, interval k, position s ∈ [0, 1] in it) for every grid point and
        every interval it belongs to (two at an interior node: both slopes are checked)."""
        x, out = self.nodes, []
        if x.size == 1:
            return [(i, 0, 0.0) for i in range(len(rho))]
        for i, r in enumerate(rho):
            if not x[0] - 1e-12 <= r <= x[-1] + 1e-12:
                raise ValueError(f"ρ = {r} rad is outside the storage nodes [{x[0]}, {x[-1]}]")
            for k in range(x.size - 1):
                s = (r - x[k]) / (x[k + 1] - x[k])
                if -1e-12 <= s <= 1 + 1e-12:
                    out.append((i, k, float(min(max(s, 0.0), 1.0))))
        return out

    def ends(self, k: int) -> range:
        """The nodes that interval k blends (the one node of a constant storage)."""
        return range(k, k + 2) if self.nodes.size > 1 else range(1)

    def at(self, Pn: list[np.ndarray], k: int, s: float, v: float = 0.0) -> tuple:
        """(P, ∂P at rate v [rad/s]) in interval k at position s, from the node values Pn."""
        if self.nodes.size == 1:
            return Pn[0], 0.0
        h = self.nodes[k + 1] - self.nodes[k]
        return (1.0 - s) * Pn[k] + s * Pn[k + 1], v * (Pn[k + 1] - Pn[k]) / h


def certify(
    loops: list[SS],
    rho: np.ndarray,
    nu: float,
    nodes: np.ndarray | None = None,
    bound: float = 1e6,
    margin: float = 1e-9,
    solvers: tuple[str, ...] | None = None,
) -> Certificate:
    """Proved upper bound on the induced L2 gain of the closed loops `loops` (one per grid ρ
    [rad]) for |ρ̇| ≤ ν [rad/s], with a storage function linear between `nodes` (default the
    grid itself; every node must be a grid point).

    Steps: one diagonal state scaling for all loops (Osborne); then the SDP is posed in the
    coordinates where each node's frozen BRL Riccati solution is I (`riccati_factor`): the slow
    weight poles, −5e-5 1/s against −1000 1/s, otherwise leave P with a condition number of
    1e10 and Clarabel's answers are not accurate enough to prove anything. Minimize γ; the
    storage it returns is checked by `brl_gain`, which does not trust the solver's γ or
    residuals. If that proves nothing, the strictness is maximized at γ BRL_SLACKS above
    max(minimum, largest frozen norm) until a storage proves a bound. The storage is sought
    without an upper bound first, and again with P̃ ⪯ bound·I in those coordinates only if it
    exceeds that: on a stiff loop the solver then wanders along P̃'s unbounded directions
    (eigenvalues 4e9) and its storage proves a bound 2e-4 above the norm instead of 1e-7, but
    on the paper's design the upper-bound cones only cost time (Clarabel 71 → 40 iterations
    without them, the proved bound 1.7089 → 1.7058). solvers: those that propose the storage,
    in order (default SOLVERS); the next is tried when no storage of one proves a bound.
    Raises SynthesisError if the SDP fails or nothing is proved.
    """
    say = log.debug
    t0 = time.perf_counter()
    rho = np.asarray(rho, dtype=float)
    norms = np.array([hinf_norm(cl) for cl in loops])
    frozen = float(norms.max())
    if not np.isfinite(frozen):
        bad = rho[~np.isfinite(norms)]
        raise SynthesisError(
            f"no certificate: the frozen closed loop is unstable at ρ = "
            f"{', '.join(f'{np.degrees(r):.3g}°' for r in bad)}"
        )
    storage = PiecewiseLinear(np.asarray(rho if nodes is None else nodes, dtype=float))
    at_node = [int(np.argmin(np.abs(rho - x))) for x in storage.nodes]
    if not np.allclose(rho[at_node], storage.nodes, rtol=0, atol=1e-12):
        raise ValueError("certify: every storage node must be one of the grid points rho")
    cases = storage.cases(rho)
    vertices = (-nu, nu) if nu > 0 else (0.0,)
    t = osborne([cl[:3] for cl in loops])
    unit = frozen if FROZEN_UNITS and frozen > 0 else 1.0
    scaled = _scaled(loops, t, unit)
    say(f"  certificate SDP: {len(rho)} grid points × {len(vertices)} rate vertices")
    # the solver works on P_k = T_k' P̃_k T_k, with T_k from each node's Riccati solution
    riccati = [riccati_factor(scaled[i], 1.2 * norms[i] / unit) for i in at_node]
    # the proof is about the loops as given (the scaling, rounded, is not a similarity):
    # the state scaling becomes part of each node's coordinates
    factors = [T / t[None, :] for T in riccati]
    solvers = SOLVERS if solvers is None else solvers
    sdps: dict[float | None, BrlSdp] = {}  # built once, shared by the solvers

    def sdp(upper: float | None) -> BrlSdp:
        if upper not in sdps:
            sdps[upper] = BrlSdp(scaled, cases, storage, vertices, riccati, upper, margin)
        return sdps[upper]

    def propose(solver: str) -> tuple[float, float, float, Solution, float]:
        """(proved γ, worst, min_p, the solve whose storage proved it, its γ) with storage
        proposed by `solver`; raises SynthesisError if none proves a bound."""
        brl = sdp(None)
        res = brl.minimize_gamma(solver)
        largest = max(float(np.linalg.eigvalsh(P)[-1]) for P in brl.node_values(res))
        if largest > bound:
            say(f"  certificate: storage eigenvalue {largest:.3g} > {bound:g}: again with P̃ ⪯ it")
            brl = sdp(bound)
            res = brl.minimize_gamma(solver)
        g_solver = res[brl.gamma] * unit
        gain, worst, min_p = brl_gain(
            loops, cases, storage, vertices, brl.node_values(res), factors
        )
        word = solver_status(solver, res.raw_status)
        say(f"  certificate: SDP γ {g_solver:.5g} ({word}), proved by its P {gain:.5g}")
        g_start = max(g_solver, frozen)
        for slack in BRL_SLACKS:
            if np.isfinite(gain):
                break
            g_solver = (1.0 + slack) * g_start
            res = brl.maximize_strictness(g_solver / unit, solver)
            gain, worst, min_p = brl_gain(
                loops, cases, storage, vertices, brl.node_values(res), factors
            )
            word = solver_status(solver, res.raw_status)
            say(f"  certificate: at γ {g_solver:.5g} ({word}), proved by its P {gain:.5g}")
        if not np.isfinite(gain):
            raise SynthesisError(
                f"certificate does not verify ({word}): no storage function "
                f"found proves a bound up to γ = {g_solver:.4g}: smallest eigenvalue of P "
                f"{min_p:.3g} (must be > 0), largest relative BRL eigenvalue {worst:.3g} (must "
                "be < 0 beyond rounding)"
            )
        return gain, worst, min_p, res, g_solver

    for solver in solvers:
        try:
            gain, worst, min_p, res, g_solver = propose(solver)
            break
        except SynthesisError as exc:
            if solver == solvers[-1]:
                raise
            log.info(
                "certificate: %s proposed no storage that proves a bound (%s); next %s",
                solver,
                exc,
                solvers[solvers.index(solver) + 1],
            )
    status = solver_status(solver, res.raw_status)
    # hinf_norm (python-control's linfnorm) is itself off by up to 2e-5 relative on stiff
    # loops; a proved bound further below it than that means something is wrong
    if gain < (1.0 - FROZEN_NORM_ACCURACY) * frozen:
        raise SynthesisError(
            f"certificate inconsistent: bound {gain:.6g} below the largest frozen H∞ norm "
            f"{frozen:.6g} of its own loops"
        )
    dt = time.perf_counter() - t0
    say(f"  certificate: induced L2 gain ≤ {gain:.5g} ({status}, {dt:.2f} s)")
    return Certificate(gain, nu, len(rho), worst, min_p, status, dt, frozen, g_solver)


def solver_status(solver: str, raw: str) -> str:
    """The solver's name and its status word: "clarabel Solved", "ipm converged"."""
    return raw if raw.startswith(f"{solver} ") else f"{solver} {raw}"


def _scaled(loops: list[SS], t: np.ndarray, unit: float) -> list[SS]:
    """The loops in the state coordinates x = diag(t) x̃ and with w, z scaled by 1/√unit, so
    that their gains are in units of `unit` (rounded: for the solver only)."""
    r = 1.0 / np.sqrt(unit)
    return [
        (A * t[None, :] / t[:, None], B * r / t[:, None], C * (r * t[None, :]), D / unit)
        for A, B, C, D in loops
    ]


def congruence(storage: PiecewiseLinear, factors: list[np.ndarray], k: int, s: float) -> np.ndarray:
    """T̄⁻¹ for interval k at position s, T̄ blended between the node factors like P: the
    BRL matrix's state block is checked (and solved) as T̄⁻ᵀ (P A + A'P + ∂P) T̄⁻¹, where P ≈ I."""
    return np.linalg.inv(storage.at(factors, k, s)[0])


def riccati_factor(cl: SS, gamma: float) -> np.ndarray:
    """T with T'T = X, the stabilizing solution of the bounded-real Riccati equation of the
    loop at γ (A'X + XA + C'C/γ + (XB + C'D/γ)(γI − D'D/γ)⁻¹(B'X + D'C/γ) = 0); the identity
    if there is none (γ not above the loop's H∞ norm, or X not positive definite) or γ is not
    a positive finite number (a loop of norm 0)."""
    A, B, C, D = cl
    if not (np.isfinite(gamma) and gamma > 0):
        return np.eye(A.shape[0])
    try:
        X = scipy.linalg.solve_continuous_are(
            A,
            B,
            C.T @ C / gamma,
            -(gamma * np.eye(B.shape[1]) - D.T @ D / gamma),
            s=C.T @ D / gamma,
        )
        return np.linalg.cholesky(0.5 * (X + X.T)).T
    except (np.linalg.LinAlgError, ValueError):
        return np.eye(A.shape[0])


def _block_congruence(Sx: np.ndarray, cl: SS) -> np.ndarray:
    """diag(Sx, I, I) for the BRL matrix of loop cl."""
    n = cl[0].shape[0]
    S = np.eye(n + cl[1].shape[1] + cl[2].shape[0])
    S[:n, :n] = Sx
    return S


def brl_matrix(cl: SS, P: np.ndarray, dP: np.ndarray | float, g: float) -> np.ndarray:
    """The bounded-real-lemma matrix of closed loop cl (must be < 0); affine in (P, dP, γ)."""
    A, B, C, D = cl
    nw, nz = B.shape[1], C.shape[0]
    M = block(
        [
            [P @ A + A.T @ P + dP, P @ B, C.T],
            [B.T @ P, -scal(g) * np.eye(nw), D.T],
            [C, D, -scal(g) * np.eye(nz)],
        ]
    )
    return 0.5 * (M + tr(M))


def brl_rounding(cl: SS, P: np.ndarray, dP: np.ndarray | float) -> np.ndarray:
    """Componentwise bound on the rounding error of brl_matrix(cl, P, dP, γ) (standard bounds for
    products and sums: |fl(P A) − P A| ≤ n ε |P| |A|; C, D and γ I enter exactly)."""
    A, B, C, D = cl
    n, m = A.shape[0], A.shape[0] + B.shape[1] + C.shape[0]
    aP, aA, aB = np.abs(P), np.abs(A), np.abs(B)
    E = np.zeros((m, m))
    E[:n, :n] = (n + 3) * EPS * (aP @ aA + aA.T @ aP + np.abs(dP))
    E[:n, n : n + B.shape[1]] = (n + 1) * EPS * (aP @ aB)
    return E + E.T


def certainly_negative(M: np.ndarray, E: np.ndarray) -> tuple[bool, float]:
    """Whether the symmetric M is negative definite although each entry may be off by E (≥ 0).

    M is equilibrated by a diagonal congruence of powers of two (exact in floating point, and a
    congruence keeps the inertia), so a slow mode's small margin is not measured against a fast
    mode's large entries. Then λ_max + ‖E‖_F + (eigvalsh's backward error) < 0 proves it.
    Returns (proved, λ_max/‖M‖ of the equilibrated M).
    """
    d = np.abs(np.diag(M))
    s = np.exp2(-np.round(0.5 * np.log2(np.where(d > 0, d, 1.0))))
    Ms, Es = M * s[:, None] * s[None, :], E * s[:, None] * s[None, :]
    ev = np.linalg.eigvalsh(Ms)
    norm = max(np.abs(ev).max(), np.finfo(float).tiny)
    slack = np.linalg.norm(Es) + 10 * M.shape[0] * EPS * norm
    return bool(ev[-1] + slack < 0), float(ev[-1] / norm)


def brl_gain(
    loops: list[SS],
    cases: list[tuple[int, int, float]],
    storage: PiecewiseLinear,
    vertices: tuple[float, ...],
    Pn: list[np.ndarray],
    factors: list[np.ndarray],
) -> tuple[float, float, float]:
    """The induced-L2 bound that the storage with node values Pn proves on the grid; Pn[k] is
    given in node k's coordinates: the storage is P_k = F_k' Pn[k] F_k with F_k = factors[k].

    Each case is checked in the coordinates x̃ = T̄ x of `congruence` (where P ≈ I; the BRL
    matrix transforms by a congruence, which keeps its inertia). With Q = P A + A'P + ∂P ≺ 0
    and Z = [B'P; C], the BRL matrix is negative definite iff γ I ≻ [0 D'; D 0] − Z Q⁻¹ Z'
    (Schur complement), so the smallest γ is that matrix's largest eigenvalue. The bound is the
    largest of these, raised by GAMMA_STEPS until `certainly_negative` proves every BRL matrix
    negative definite in spite of the rounding in forming it and in transforming loop and
    storage to those coordinates (`_transformed`; P ≻ 0 is proved the same way). Returns (γ,
    the largest eigenvalue relative to its matrix's norm — of a Q if one fails, else of the BRL
    matrices at γ —, the smallest eigenvalue of the Pn); γ is inf when P proves nothing.
    """
    min_p = float(min(np.linalg.eigvalsh(P)[0] for P in Pn))
    terms = []
    for i, k, s in cases:
        Ti = congruence(storage, factors, k, s)
        terms += _transformed(loops[i], storage, Pn, factors, k, s, vertices, Ti)
    if not all(certainly_negative(-P, 2 * EPS * np.abs(P) + eP)[0] for _, P, _, eP, _ in terms):
        return np.inf, np.nan, min_p
    gamma, worst = 0.0, -np.inf
    for cl, P, dP, _, eM in terms:
        A, B, C, D = cl
        n = A.shape[0]
        Q = P @ A + A.T @ P + dP
        Q = 0.5 * (Q + Q.T)
        ok, rel = certainly_negative(Q, (brl_rounding(cl, P, dP) + eM)[:n, :n])
        worst = max(worst, rel)
        if not ok:
            return np.inf, worst, min_p
        Z = np.vstack([B.T @ P, C])
        nw, nz = B.shape[1], C.shape[0]
        H = np.block([[np.zeros((nw, nw)), D.T], [D, np.zeros((nz, nz))]])
        H = H - Z @ np.linalg.solve(Q, Z.T)
        gamma = max(gamma, float(np.linalg.eigvalsh(0.5 * (H + H.T))[-1]))
    # the Schur complement's γ is exact in exact arithmetic; it is raised until every BRL
    # matrix is proved negative definite in spite of rounding
    for step in GAMMA_STEPS:
        g = gamma * (1.0 + step)
        checks = [
            certainly_negative(brl_matrix(cl, P, dP, g), brl_rounding(cl, P, dP) + eM)
            for cl, P, dP, _, eM in terms
        ]
        worst = max(rel for _, rel in checks)
        if all(ok for ok, _ in checks):
            return g, worst, min_p
    return np.inf, worst, min_p


def gamma_k(k: int, eps: float = EPS) -> float:
    """γ_k = k ε / (1 − k ε): relative error bound of a k-term inner product (Higham)."""
    return k * eps / (1.0 - k * eps)


def _product(*factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The product of the matrices rounded to double, and a componentwise bound on its distance
    from the exact product: it is formed in extended precision (np.longdouble), so the
    cancellation in a similarity transform costs EPS_LD instead of EPS."""
    out = np.asarray(factors[0], dtype=LD)
    for f in factors[1:]:
        out = out @ np.asarray(f, dtype=LD)
    value = out.astype(float)
    size = np.abs(np.asarray(factors[0], dtype=float))
    for f in factors[1:]:
        size = size @ np.abs(np.asarray(f, dtype=float))
    inner = sum(np.shape(f)[0] for f in factors[1:])
    return value, EPS * np.abs(value) + gamma_k(inner, EPS_LD) * size


def _transformed(
    cl: SS,
    storage: PiecewiseLinear,
    Pn: list[np.ndarray],
    factors: list[np.ndarray],
    k: int,
    s: float,
    vertices: tuple[float, ...],
    Ti: np.ndarray,
) -> list[tuple[SS, np.ndarray, np.ndarray | float, np.ndarray, np.ndarray]]:
    """Loop and storage (P, ∂P at each rate vertex) of case (k, s) in the coordinates
    x̃ = T̄ x (Ti = T̄⁻¹), computed in floating point, with componentwise bounds on their
    distance from the exact similarity (Ti⁻¹ A Ti, Ti⁻¹ B, C Ti) and congruence (Ti' P_j Ti =
    W_j' Pn[j] W_j with W_j = F_j Ti ≈ I): per vertex (loop, P̃, ∂P̃, bound on |P̃ − exact|,
    bound on |BRL matrix − exact BRL matrix| at any γ).

    T ≈ Ti⁻¹ is refined by a Newton step in extended precision; with R = T Ti − I, the exact
    Ti⁻¹ = (I + R)⁻¹ T, so Ti⁻¹ A Ti − fl(T A Ti) = (I + R)⁻¹ (T A Ti − fl(T A Ti) −
    R fl(T A Ti)), and |(I + R)⁻¹| ≤ (I − |R|)⁻¹ (Neumann series; ‖R‖∞ must be < 1/2, else
    the bounds are infinite and nothing is proved). The bounds are doubled because they are
    themselves evaluated in floating point.
    """
    A, B, C, D = cl
    n, nw = B.shape
    m = n + nw + C.shape[0]
    I_ld = np.eye(n, dtype=LD)
    T = np.linalg.inv(Ti).astype(LD)
    T = T + T @ (I_ld - np.asarray(Ti, dtype=LD) @ T)
    aT, aTi = np.abs(T.astype(float)), np.abs(Ti)
    R = np.abs((T @ np.asarray(Ti, dtype=LD) - I_ld).astype(float)) * (1.0 + 2 * EPS) + gamma_k(
        n + 1, EPS_LD
    ) * (aT @ aTi + np.eye(n))
    r = float(R.sum(axis=1).max())
    (At, eA), (Bt, eB), (Ct, dC) = _product(T, A, Ti), _product(T, B), _product(C, Ti)
    # the storage's node values in these coordinates, W_j' Pn[j] W_j, and their error bounds
    ends = storage.ends(k)
    Z, eZ = {}, {}
    for j in ends:
        W, eW = _product(factors[j], Ti)
        Z[j], eZ[j] = _product(W.T, Pn[j], W)
        aW, aP = np.abs(W), np.abs(Pn[j])
        eZ[j] = eZ[j] + eW.T @ aP @ aW + aW.T @ aP @ eW + eW.T @ aP @ eW
    # blending (exact at a node; s itself is rounded) and the slope (h, difference, v, /h)
    eP = sum(eZ.values()) + (0.0 if s in (0.0, 1.0) else gamma_k(6) * sum(map(np.abs, Z.values())))
    eP = np.maximum(eP, eP.T)  # P̃ is symmetrized below
    dA = dB = None
    if r < 0.5:

        def neumann(X: np.ndarray) -> np.ndarray:  # bound on (I − |R|)⁻¹ X for X ≥ 0
            return X + r / (1.0 - r) * X.max(axis=0, keepdims=True)

        dA, dB = neumann(eA + R @ np.abs(At)), neumann(eB + R @ np.abs(Bt))
    out = []
    for v in vertices:
        Pt, dPt = storage.at(Z, k, s, v)
        Pt = 0.5 * (Pt + Pt.T)
        if dA is None:
            out.append(((At, Bt, Ct, D), Pt, dPt, np.full((n, n), np.inf), np.full((m, m), np.inf)))
            continue
        edP = 0.0
        if np.ndim(dPt):
            h = storage.nodes[k + 1] - storage.nodes[k]
            edP = gamma_k(4) * np.abs(dPt) + (1.0 + gamma_k(4)) * abs(v) / h * (eZ[k] + eZ[k + 1])
        K = eP @ np.abs(At) + np.abs(Pt) @ dA + eP @ dA
        Kb = eP @ np.abs(Bt) + np.abs(Pt) @ dB + eP @ dB
        E = np.zeros((m, m))
        E[:n, :n] = K + K.T + edP
        E[:n, n : n + nw], E[:n, n + nw :] = Kb, dC.T
        E = np.triu(E) + np.triu(E, 1).T
        out.append(((At, Bt, Ct, D), Pt, dPt, 2.0 * eP, 2.0 * E))
    return out


class BrlSdp:
    """The rate-bounded BRL SDP of the closed loops, built once: minimize γ, or at a fixed γ
    maximize the strictness t ≤ 1 of every BRL matrix (≼ −t I). Variables: P at each node."""

    def __init__(
        self,
        loops: list[SS],
        cases: list[tuple[int, int, float]],
        storage: PiecewiseLinear,
        vertices: tuple[float, ...],
        factors: list[np.ndarray],
        bound: float | None,
        margin: float,
    ) -> None:
        n = loops[0][0].shape[0]
        self.margin = margin
        sdp = self.sdp = AffineSdp()
        self.gamma, self.t = sdp.scalar(), sdp.scalar()
        self.Pn = [sdp.sym(n) for _ in storage.nodes]
        I_n = np.eye(n)
        for P in self.Pn:
            # P̃ ⪰ 1e-6 I (not just ⪰ 0) so that Clarabel's last iterate stays positive definite
            sdp.nsd(lambda P: 1e-6 * I_n - P, [P])
            if bound is not None:
                sdp.nsd(lambda P: P - bound * I_n, [P])
        for i, k, s in cases:
            ends = [self.Pn[j] for j in storage.ends(k)]
            T = [factors[j] for j in storage.ends(k)]
            S = _block_congruence(congruence(storage, factors, k, s), loops[i])
            for v in vertices:

                def lmi(g, t, *ends, cl=loops[i], k=k, s=s, v=v, T=T, S=S):  # noqa: ANN001, ANN202
                    Pn = {
                        k + j: Tj.T @ P @ Tj for j, (Tj, P) in enumerate(zip(T, ends, strict=True))
                    }
                    M = S.T @ brl_matrix(cl, *storage.at(Pn, k, s, v), g) @ S
                    return 0.5 * (M + tr(M)) + scal(t) * np.eye(M.shape[-1])

                sdp.nsd(lmi, [self.gamma, self.t, *ends])

    def node_values(self, res: Solution) -> list[np.ndarray]:
        """The node values P̃_k of P in a solution, each in its node's coordinates
        (P_k = T_k' P̃_k T_k)."""
        return [np.asarray(res[p]) for p in self.Pn]

    def minimize_gamma(self, solver: str = "clarabel") -> Solution:
        """Minimize γ with every BRL matrix ≼ −margin·I (solver: see AffineSdp.solve)."""
        return self._solve({self.gamma: 1.0}, {self.t: self.margin}, solver)

    def maximize_strictness(self, gamma: float, solver: str = "clarabel") -> Solution:
        """At γ, maximize t ≤ 1 with every BRL matrix ≼ −t I."""
        return self._solve({self.t: -1.0}, {self.gamma: gamma}, solver)

    def _solve(self, cost: dict, fixed: dict, solver: str) -> Solution:
        options = SOLVER_OPTIONS if solver == "clarabel" else None
        try:
            return self.sdp.solve(cost, fixed, upper={self.t: 1.0}, options=options, solver=solver)
        except InfeasibleSdp as exc:
            raise SynthesisError(
                f"certificate SDP status {exc.status!r} ({solver_status(solver, exc.raw_status)}): "
                + (
                    "no storage function proves a bound; the closed loop may be unstable for "
                    "some admissible ρ(t)"
                    if exc.infeasible
                    else "numerical failure of the solver, not a statement about the loop; "
                    "rescale the loops or change the grid"
                )
            ) from exc
