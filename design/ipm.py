"""A primal-dual interior-point method for small block LMI problems with sparse coupling.

Problem: minimize c'x subject to F_g(x) = Σ_j x[idx_g,j] F_g,j + f0_g ≼ 0 for every block g,
each block touching only the variables idx_g. Written as the dual form of a standard SDP
(S_g = −f0_g − Σ_j x_j F_g,j ⪰ 0, maximize −c'x), with the primal multipliers X_g ⪰ 0.

Method: infeasible-start primal-dual path following with the Nesterov–Todd direction and
Mehrotra's predictor-corrector, in the scaled variables of Vandenberghe's CVXOPT notes ("The
CVXOPT linear and quadratic cone program solvers", 2010, §4) and with the step rules and
stopping tests of SDPT3 (Toh, Todd, Tütüncü, "SDPT3 — a MATLAB software package for
semidefinite programming", 1999). The Schur complement M_ij = Σ_g ⟨R'F_i R, R'F_j R⟩ (W = RR'
the NT scaling point of block g) is formed per block on the variables the block touches,
batched over blocks of equal size with numpy, and summed by a sparse 0/1 matrix into a band
plus a dense border (`_Normal`: the certificate's node values and its γ, t) or, where the
coupling is not banded, a dense matrix; either is factored by Cholesky.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

log = logging.getLogger(__name__)

# Relative primal and dual residuals and relative gap at which the iterate is optimal: the
# defaults of Clarabel (tol_feas, tol_gap_rel), so that both solvers stop at the same accuracy.
TOL = 1e-8
# An iterate that stalls (or runs out of iterations) meeting this looser level is returned as
# "inaccurate", like Clarabel's AlmostSolved (reduced_tol_feas 1e-4, reduced_tol_gap_rel 5e-5);
# the caller verifies it.
TOL_INACCURATE = 1e-5
# Infeasibility: a primal (resp. dual) iterate whose normalized ray residual is this small
# shows that every feasible x (resp. every dual multiplier) has a norm ≥ 1/TOL_INFEASIBLE.
TOL_INFEASIBLE = 1e-8
MAX_ITERATIONS = 100
# Fraction of the step to the boundary of the cone (SDPT3: 0.9 + 0.09 min(α_p, α_d)).
STEP_MIN, STEP_GAIN = 0.9, 0.09
# Variables in more than this fraction of the blocks are the dense border of the normal
# equations; the rest is factored as a band if its bandwidth is at most 1/BAND_FACTOR of its size.
BORDER_FRACTION = 0.25
BAND_FACTOR = 3
# Steps of iterative refinement of each normal-equations solve (M grows ill-conditioned near the
# optimum): on the certificate of the quartic basis the last primal residual is 3e-9 with one,
# 1e-7 without.
REFINEMENT_STEPS = 1
STALL_ITERATIONS = 5  # iterations without a better worst relative measure: stalled

STATUSES = (
    "converged",
    "inaccurate",
    "max_iterations",
    "numerical_failure",
    "infeasible",
    "unbounded",
)


@dataclass(frozen=True)
class Blocks:
    """G LMIs of one size m, each touching p variables: Σ_j x[idx[g, j]] F[g, j] + f0[g] ≼ 0."""

    idx: np.ndarray  # (G, p) int, indices into x
    F: np.ndarray  # (G, p, m, m) symmetric coefficient matrices
    f0: np.ndarray  # (G, m, m) symmetric constant terms


@dataclass
class Result:
    """One interior-point solve: x, its status (one of STATUSES) and the final measures."""

    x: np.ndarray
    status: str
    iterations: int
    solve_s: float
    primal_residual: float  # relative residuals of the multiplier and LMI equations, gap
    dual_residual: float
    gap: float

    @property
    def ok(self) -> bool:
        return self.status in ("converged", "inaccurate")


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def _scatter(idx: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Σ over blocks of values (G, p) into the n variables idx (G, p)."""
    return np.bincount(idx.ravel(), weights=values.ravel(), minlength=n)


def _lmi_op(b: Blocks, y: np.ndarray) -> np.ndarray:
    """Σ_j y[idx_j] F_j per block: (G, m, m)."""
    return np.einsum("gp,gpij->gij", y[b.idx], b.F)


def _max_step(lam: np.ndarray, D: np.ndarray) -> float:
    """Largest α with Λ + α D ⪰ 0 for each block (Λ = diag(lam) ≻ 0); inf if unbounded."""
    r = 1.0 / np.sqrt(lam)
    e = np.linalg.eigvalsh(_sym(D * r[:, :, None] * r[:, None, :]))[:, 0].min()
    return np.inf if e >= 0 else -1.0 / e


class _Scaled:
    """NT scaling of one group of blocks: R with R'SR = R⁻¹XR⁻ᵀ = Λ, and svec(R'F_jR)."""

    def __init__(self, b: Blocks, X: np.ndarray, S: np.ndarray) -> None:
        Lx, Ls = np.linalg.cholesky(X), np.linalg.cholesky(S)
        U, lam, Vt = np.linalg.svd(np.swapaxes(Ls, -1, -2) @ Lx)
        self.lam = lam  # (G, m)
        self.R = Lx @ np.swapaxes(Vt, -1, -2) / np.sqrt(lam)[:, None, :]
        self.Rt = np.swapaxes(self.R, -1, -2)
        G, p, m, _ = b.F.shape
        FR = (b.F.reshape(G, p * m, m) @ self.R).reshape(G, p, m, m)
        iu = np.triu_indices(m)
        self.flat = iu[0] * m + iu[1]
        self.w = np.where(iu[0] == iu[1], 1.0, np.sqrt(2.0))
        self.Fs = self.svec(self.Rt[:, None] @ FR)  # (G, p, m(m+1)/2)

    def svec(self, M: np.ndarray) -> np.ndarray:
        """The upper triangles, off-diagonal entries times √2: ⟨A, B⟩ = svec(A)·svec(B)."""
        m = M.shape[-1]
        return np.take(M.reshape(*M.shape[:-2], m * m), self.flat, axis=-1) * self.w

    def schur(self) -> np.ndarray:
        """Each block's Schur complement ⟨R'F_iR, R'F_jR⟩: (G, p, p)."""
        return self.Fs @ np.swapaxes(self.Fs, -1, -2)

    def congruence(self, M: np.ndarray) -> np.ndarray:
        """R' M R."""
        return self.Rt @ M @ self.R


def _assembly(targets: np.ndarray, size: int) -> sp.csr_matrix:
    """The 0/1 matrix that sums entry j of a vector into entry targets[j] < size of the result
    (targets[j] = size: left out)."""
    keep = np.flatnonzero(targets < size)
    return sp.csr_matrix((np.ones(keep.size), (targets[keep], keep)), shape=(size, targets.size))


class _Normal:
    """The Schur complement (normal equations) matrix M = Σ_g (block g's Schur complement on
    its variables), assembled and factored once per iteration.

    Variables that touch more than BORDER_FRACTION of all blocks (the certificate's γ and t)
    form a dense border; if the rest, in their given order, is banded narrowly enough (the
    certificate's block-tridiagonal node values), it is factored as a band (LAPACK pbtrf) and
    the border by its Schur complement; otherwise M is factored dense."""

    def __init__(self, groups: list[Blocks], n: int) -> None:
        counts = np.bincount(np.concatenate([g.idx.ravel() for g in groups]), minlength=n)
        total = sum(g.idx.shape[0] for g in groups)
        border = counts > BORDER_FRACTION * total
        self.inner, self.border = np.flatnonzero(~border), np.flatnonzero(border)
        self.order = np.concatenate([self.inner, self.border])
        pos = np.empty(n, dtype=int)
        pos[self.order] = np.arange(n)
        ni, k = self.inner.size, self.border.size
        width = 0
        for g in groups:
            p = np.where(border[g.idx], -1, pos[g.idx])
            lo = np.where(p >= 0, p, n).min(axis=1)
            width = max(width, int((p.max(axis=1) - np.where(lo == n, 0, lo)).clip(0).max()))
        self.n, self.ni, self.k, self.width = n, ni, k, width
        self.banded = ni > 0 and BAND_FACTOR * (width + 1) <= ni
        if not self.banded:
            self.size = n * n
            self.assembly = [
                _assembly((g.idx[:, :, None] * n + g.idx[:, None, :]).ravel(), self.size)
                for g in groups
            ]
            return
        # compact storage: band ab[i − j, j] (i ≥ j, inner positions), then the border
        # columns Bm[i, b] (inner i), then the border block D[a, b]; the other pairs (each
        # pair is stored once) are marked with the index `size` and left out
        band, cols = (width + 1) * ni, ni * k
        self.size = band + cols + k * k
        self.assembly = []
        for g in groups:
            pi, pj = pos[g.idx][:, :, None], pos[g.idx][:, None, :]
            t = np.full(np.broadcast_shapes(pi.shape, pj.shape), self.size)
            lower = (pi < ni) & (pj < ni) & (pi >= pj)
            t = np.where(lower, (pi - pj) * ni + pj, t)
            t = np.where((pi < ni) & (pj >= ni), band + pi * k + (pj - ni), t)
            t = np.where((pi >= ni) & (pj >= ni), band + cols + (pi - ni) * k + (pj - ni), t)
            self.assembly.append(_assembly(t.ravel(), self.size))

    def factor(self, blocks: list[np.ndarray], untouched: np.ndarray) -> None:
        """Sum the blocks' Schur complements (G, p, p) into M and factor it: by Cholesky, or
        where that fails (M is numerically indefinite close to the optimum) by LU of the dense
        M; LinAlgError if that fails too."""
        M = sum(a @ B.ravel() for a, B in zip(self.assembly, blocks, strict=True))
        self.lu = None
        try:
            self._cholesky(M, untouched)
        except np.linalg.LinAlgError:
            self.lu = scipy.linalg.lu_factor(self._dense(M), check_finite=False)

    def _cholesky(self, M: np.ndarray, untouched: np.ndarray) -> None:
        if not self.banded:
            M = M.reshape(self.n, self.n)
            M[untouched, untouched] = 1.0  # variables in no block: their step is 0
            self.chol = scipy.linalg.cho_factor(M, lower=True, check_finite=False)
            return
        ni, k, w = self.ni, self.k, self.width
        band = (w + 1) * ni
        ab = M[:band].reshape(w + 1, ni)
        ab[0, untouched[self.inner]] = 1.0
        self.L = scipy.linalg.cholesky_banded(ab, lower=True, check_finite=False)
        self.Bm = M[band : band + ni * k].reshape(ni, k)
        D = M[band + ni * k : band + ni * k + k * k].reshape(k, k)
        if k:
            self.Y = scipy.linalg.cho_solve_banded((self.L, True), self.Bm, check_finite=False)
            self.chol = scipy.linalg.cho_factor(
                D - self.Bm.T @ self.Y, lower=True, check_finite=False
            )

    def _dense(self, M: np.ndarray) -> np.ndarray:
        """M (as `_cholesky` left it) as a dense matrix over the variables in `order`."""
        if not self.banded:
            return M.reshape(self.n, self.n)[np.ix_(self.order, self.order)]
        ni, k, w = self.ni, self.k, self.width
        band = (w + 1) * ni
        ab = M[:band].reshape(w + 1, ni)
        out = np.zeros((self.n, self.n))
        for d in range(w + 1):
            i = np.arange(ni - d)
            out[i + d, i] = out[i, i + d] = ab[d, : ni - d]
        out[:ni, ni:] = M[band : band + ni * k].reshape(ni, k)
        out[ni:, :ni] = out[:ni, ni:].T
        out[ni:, ni:] = M[band + ni * k : band + ni * k + k * k].reshape(k, k)
        return out

    def solve(self, r: np.ndarray) -> np.ndarray:
        """M⁻¹ r."""
        if self.lu is not None:
            out = np.empty(self.n)
            out[self.order] = scipy.linalg.lu_solve(self.lu, r[self.order], check_finite=False)
            return out
        if not self.banded:
            return scipy.linalg.cho_solve(self.chol, r, check_finite=False)
        z = scipy.linalg.cho_solve_banded((self.L, True), r[self.inner], check_finite=False)
        out = np.empty(self.n)
        if self.k:
            d = scipy.linalg.cho_solve(self.chol, r[self.border] - self.Bm.T @ z)
            z = z - self.Y @ d
            out[self.border] = d
        out[self.inner] = z
        return out


def solve(
    c: np.ndarray,
    groups: list[Blocks],
    max_iterations: int = MAX_ITERATIONS,
) -> Result:
    """Minimize c'x subject to the LMIs of `groups` (see `Blocks`). Never raises on a hard
    problem: the status says what happened, and x is the last iterate (meaningless unless the
    status is converged or inaccurate). BLAS runs on one thread here: the matrices are small
    (measured on 2 busy cores: the band Cholesky of the certificate 0.5 ms on one OpenBLAS
    thread, 330 ms on two)."""
    with threadpool_limits(1, user_api="blas"):
        return _solve(c, groups, max_iterations)


def _solve(c: np.ndarray, groups: list[Blocks], max_iterations: int) -> Result:
    t0 = time.perf_counter()
    n = c.size
    b = -np.asarray(c, dtype=float)
    # blocks that touch no variable are constants (an LMI in fixed values only): they hold or not
    for g in groups:
        if g.idx.shape[1] == 0:
            M = _sym(g.f0)
            if np.any(np.linalg.eigvalsh(M)[:, -1] > TOL * np.maximum(1.0, np.abs(M).max())):
                return Result(np.zeros(n), "infeasible", 0, time.perf_counter() - t0, *[np.nan] * 3)
    groups = [g for g in groups if g.idx.shape[1] > 0]
    C = [-_sym(g.f0) for g in groups]
    F = [_sym(g.F) for g in groups]
    groups = [Blocks(g.idx, Fg, g.f0) for g, Fg in zip(groups, F, strict=True)]
    touched = np.zeros(n, dtype=bool)
    for g in groups:
        touched[g.idx.ravel()] = True
    if not groups or np.any(b[~touched] != 0):  # a cost on a variable that no LMI bounds
        status = "unbounded" if np.any(b[~touched] != 0) else "converged"
        return Result(np.zeros(n), status, 0, time.perf_counter() - t0, 0.0, 0.0, 0.0)
    normal = _Normal(groups, n)
    degree = sum(g.f0.shape[0] * g.f0.shape[1] for g in groups)
    norm_b = np.linalg.norm(b)
    norm_C = np.sqrt(sum(float(np.sum(Cg**2)) for Cg in C))
    # SDPT3's starting point: multiples of I scaled to the data
    X, S = [], []
    for g, Cg in zip(groups, C, strict=True):
        G, p, m, _ = g.F.shape
        normF = np.sqrt(np.sum(g.F**2, axis=(2, 3)))  # (G, p)
        xi = np.maximum(
            10.0, np.maximum(np.sqrt(m), m * np.max((1 + np.abs(b[g.idx])) / (1 + normF), axis=1))
        )
        eta = np.maximum(
            10.0,
            np.maximum(np.sqrt(m), np.maximum(normF.max(axis=1), np.linalg.norm(Cg, axis=(1, 2)))),
        )
        X.append(xi[:, None, None] * np.eye(m))
        S.append(eta[:, None, None] * np.eye(m))
    y = np.zeros(n)
    best, best_measure, since_best = None, np.inf, 0
    status, it = "max_iterations", 0
    for it in range(max_iterations + 1):
        AX = sum(
            _scatter(g.idx, np.einsum("gpij,gij->gp", g.F, Xg), n)
            for g, Xg in zip(groups, X, strict=True)
        )
        rp = b - AX
        Rd = [Cg - Sg - _lmi_op(g, y) for g, Cg, Sg in zip(groups, C, S, strict=True)]
        pobj = sum(float(np.sum(Cg * Xg)) for Cg, Xg in zip(C, X, strict=True))
        dobj = float(b @ y)
        xs = sum(float(np.sum(Xg * Sg)) for Xg, Sg in zip(X, S, strict=True))
        relp = np.linalg.norm(rp) / (1 + norm_b)
        reld = np.sqrt(sum(float(np.sum(R**2)) for R in Rd)) / (1 + norm_C)
        relgap = abs(pobj - dobj) / (1 + abs(pobj) + abs(dobj))
        measure = max(relp, reld, relgap)
        log.debug(
            "ipm %2d: objective %.9g, residuals %.1e %.1e, gap %.1e, μ %.1e",
            it,
            -dobj,
            relp,
            reld,
            relgap,
            xs / degree,
        )
        if not np.isfinite(measure):
            status = "numerical_failure"
            break
        since_best += 1
        if measure < best_measure:
            best, best_measure, since_best = (y.copy(), relp, reld, relgap), measure, 0
        if measure <= TOL:
            status = "converged"
            break
        # rays: X with A(X) ≈ 0, ⟨C, X⟩ < 0 (the LMIs are infeasible), or y with A*(y) + S ≈ 0,
        # b'y > 0 (the cost is unbounded below), each normalized as SDPT3 does
        if pobj < 0 and np.linalg.norm(AX) <= TOL_INFEASIBLE * -pobj:
            status = "infeasible"
            break
        ATyS = np.sqrt(sum(float(np.sum((Cg - R) ** 2)) for Cg, R in zip(C, Rd, strict=True)))
        if dobj > 0 and ATyS <= TOL_INFEASIBLE * dobj:
            status = "unbounded"
            break
        if it == max_iterations or since_best > STALL_ITERATIONS:  # stalled: a numerical failure
            status = "max_iterations" if it == max_iterations else "numerical_failure"
            break
        try:
            step = _step(groups, normal, X, S, y, rp, Rd, xs / degree, degree, ~touched)
        except (np.linalg.LinAlgError, ValueError):
            status = "numerical_failure"
            break
        X, S, y = step
    if status != "converged" and best is not None and best_measure <= TOL_INACCURATE:
        status = "inaccurate"
    if status in ("converged", "inaccurate"):
        x, relp, reld, relgap = best
    else:
        x = y
    return Result(x, status, it, time.perf_counter() - t0, relp, reld, relgap)


def _step(
    groups: list[Blocks],
    normal: _Normal,
    X: list[np.ndarray],
    S: list[np.ndarray],
    y: np.ndarray,
    rp: np.ndarray,
    Rd: list[np.ndarray],
    mu: float,
    degree: int,
    untouched: np.ndarray,
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """One Mehrotra predictor-corrector step in the NT scaling; the new (X, S, y)."""
    n = y.size
    sc = [_Scaled(g, Xg, Sg) for g, Xg, Sg in zip(groups, X, S, strict=True)]
    normal.factor([s.schur() for s in sc], untouched)
    RdT = [s.congruence(R) for s, R in zip(sc, Rd, strict=True)]

    def apply_m(v: np.ndarray) -> np.ndarray:
        """M v, from the blocks (not from the factored sum: for iterative refinement)."""
        out = np.where(untouched, v, 0.0)
        for g, s in zip(groups, sc, strict=True):
            u = np.einsum("gpq,gp->gq", s.Fs, v[g.idx])
            out += _scatter(g.idx, np.einsum("gpq,gq->gp", s.Fs, u), n)
        return out

    def direction(Q: list[np.ndarray]) -> tuple:
        """(dy, dS, dX̃, dS̃) with Λ∘(dX̃ + dS̃) given by Q = (Λ∘)⁻¹(rhs)."""
        rhs = rp - sum(
            _scatter(g.idx, s.Fs @ s.svec(Qg - Rg)[..., None], n)
            for g, s, Qg, Rg in zip(groups, sc, Q, RdT, strict=True)
        )
        dy = normal.solve(rhs)
        for _ in range(REFINEMENT_STEPS):
            dy = dy + normal.solve(rhs - apply_m(dy))
        dS = [R - _lmi_op(g, dy) for g, R in zip(groups, Rd, strict=True)]
        dSt = [s.congruence(D) for s, D in zip(sc, dS, strict=True)]
        dXt = [Qg - D for Qg, D in zip(Q, dSt, strict=True)]
        return dy, dS, dXt, dSt

    def steps(dXt: list[np.ndarray], dSt: list[np.ndarray]) -> tuple[float, float]:
        ap = min(_max_step(s.lam, D) for s, D in zip(sc, dXt, strict=True))
        ad = min(_max_step(s.lam, D) for s, D in zip(sc, dSt, strict=True))
        return ap, ad

    lam = [s.lam for s in sc]
    diag = [np.einsum("gi,ij->gij", L, np.eye(L.shape[1])) for L in lam]
    # predictor: Λ∘(dX̃ + dS̃) = −Λ², i.e. dX̃ + dS̃ = −Λ
    _, _, dXa, dSa = direction([-D for D in diag])
    ap, ad = steps(dXa, dSa)
    ap, ad = min(1.0, ap), min(1.0, ad)
    mu_a = (
        sum(
            float(np.sum((D + ap * dx) * (D + ad * ds)))
            for D, dx, ds in zip(diag, dXa, dSa, strict=True)
        )
        / degree
    )
    sigma = min(1.0, max(0.0, mu_a / mu)) ** 3
    # corrector: Λ∘(dX̃ + dS̃) = σμI − Λ² − dX̃ₐ∘dS̃ₐ
    Q = []
    for L, D, dx, ds in zip(lam, diag, dXa, dSa, strict=True):
        rc = sigma * mu * np.eye(L.shape[1]) - D * L[:, None, :] - _sym(dx @ ds)
        Q.append(rc * 2.0 / (L[:, :, None] + L[:, None, :]))
    dy, dS, dXt, dSt = direction(Q)
    ap, ad = steps(dXt, dSt)
    frac = STEP_MIN + STEP_GAIN * min(ap, ad, 1.0)
    ap, ad = min(1.0, frac * ap), min(1.0, frac * ad)
    Xn = [_sym(Xg + ap * (s.R @ D @ s.Rt)) for Xg, s, D in zip(X, sc, dXt, strict=True)]
    Sn = [_sym(Sg + ad * D) for Sg, D in zip(S, dS, strict=True)]
    return Xn, Sn, y + ad * dy
