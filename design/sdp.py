"""Small SDPs whose constraints are affine matrix functions written with numpy.

Every LMI of the design (synthesis, certificate) is an affine function of a few matrix
variables. `AffineSdp` holds the variables as one vector x and gets each LMI's coefficients by
probing its numpy function at zero and at each unit vector of its own variables, which is exact
for an affine function. cvxpy then sees one small expression per LMI, reshape(F x + f0) ≼ 0,
instead of a tree of thousands of matrix products: it compiles in a fraction of the time, and
the compiled problem is re-solved with new Parameter values (cvxpy DPP) where only the
objective or a scalar bound changes (γ, the back-off, the certificate's slack ladder).
The same numpy functions verify the solution afterwards, so what is checked is what was solved.
`solve(..., solver="ipm")` hands the same coefficients, grouped by LMI size, to `design.ipm`
instead, without cvxpy.
"""

from __future__ import annotations

import functools
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

from maglev_lpv.errors import SynthesisError

from . import ipm


def tr(M: np.ndarray) -> np.ndarray:
    """Transpose of a matrix or of each matrix in a stack."""
    return np.swapaxes(M, -1, -2)


def scal(x: float | np.ndarray) -> np.ndarray:
    """A scalar, or a stack of scalars, shaped to multiply a (stack of) matrices."""
    return np.asarray(x)[..., None, None]


def block(rows: list[list[np.ndarray]]) -> np.ndarray:
    """np.block for matrices or stacks of matrices (the leading axes broadcast)."""
    lead = np.broadcast_shapes(*(np.shape(b)[:-2] for row in rows for b in row))
    return np.concatenate(
        [
            np.concatenate([np.broadcast_to(b, lead + np.shape(b)[-2:]) for b in row], axis=-1)
            for row in rows
        ],
        axis=-2,
    )


class VerifiedClarabel(CLARABEL):
    """Clarabel that also returns its last iterate when it stops with NumericalError or
    InsufficientProgress (as "optimal_inaccurate"), which it often does close to the optimum of
    these SDPs. Such a point is only accepted after the caller has verified it.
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


@dataclass(frozen=True)
class Var:
    """A block of the decision vector: a (symmetric) matrix or a scalar."""

    offset: int
    shape: tuple[int, int]
    symmetric: bool
    scalar: bool = False  # a scalar (its value is a float, not a 1×1 matrix)

    @property
    def size(self) -> int:
        r, c = self.shape
        return r * (r + 1) // 2 if self.symmetric else r * c

    def unpack(self, x: np.ndarray) -> np.ndarray:
        """The block's value from the decision vector."""
        v = x[self.offset : self.offset + self.size]
        r, c = self.shape
        if self.scalar:
            return float(v[0])
        if not self.symmetric:
            return v.reshape(r, c)
        M = np.zeros((r, r))
        M[np.triu_indices(r)] = v
        return M + np.triu(M, 1).T

    def units(self) -> np.ndarray:
        """The block's value for each of its coordinates set to 1 (the others 0), stacked."""
        return _units(self.shape, self.symmetric, self.scalar)

    def zero(self) -> np.ndarray | float:
        return 0.0 if self.scalar else np.zeros(self.shape)


@functools.cache
def _units(shape: tuple[int, int], symmetric: bool, scalar: bool) -> np.ndarray:
    """Var.units of a block of this kind (they do not depend on its offset); read-only."""
    v = Var(0, shape, symmetric, scalar)
    out = np.array([v.unpack(e) for e in np.eye(v.size)])
    out.setflags(write=False)
    return out


@dataclass
class Solution:
    """One solve of a compiled AffineSdp."""

    x: np.ndarray
    status: str  # cvxpy's status word (optimal or optimal_inaccurate), for either solver
    raw_status: str  # the solver's own status word (Clarabel's, or "ipm <ipm.STATUSES word>")
    iterations: int
    solve_s: float

    def __getitem__(self, var: Var) -> np.ndarray | float:
        return var.unpack(self.x)


@dataclass
class AffineSdp:
    """Decision variables and LMIs fn(values) ≼ 0, affine in their variables.

    Build with `sym`, `full`, `scalar` and `nsd`; `solve` minimizes a linear cost over the
    scalars with some scalars fixed to values. Each choice of which scalars are fixed compiles
    once; the fixed values are cvxpy Parameters, so a re-solve at new values skips the compile.
    Raises InfeasibleSdp with the solver status when there is no solution.
    """

    size: int = 0
    lmis: list[tuple[sp.csc_matrix, np.ndarray, int]] = field(default_factory=list)
    _compiled: dict = field(default_factory=dict)

    def _new(self, shape: tuple[int, int], symmetric: bool, scalar: bool = False) -> Var:
        if self._compiled:
            raise RuntimeError("AffineSdp: no new variables after the first solve")
        v = Var(self.size, shape, symmetric, scalar)
        self.size += v.size
        return v

    def sym(self, n: int) -> Var:
        """A symmetric n×n matrix variable."""
        return self._new((n, n), True)

    def full(self, rows: int, cols: int) -> Var:
        """A rows×cols matrix variable."""
        return self._new((rows, cols), False)

    def scalar(self) -> Var:
        """A scalar variable (it can be fixed to a value at each solve)."""
        return self._new((1, 1), False, scalar=True)

    def nsd(self, fn: Callable[..., np.ndarray], args: Sequence[Var]) -> None:
        """Constrain fn(*values of args) ≼ 0; fn must be affine in its arguments and return a
        symmetric matrix. Its coefficients are read off by probing: fn is called once on stacks
        of values (zero, then each unit vector of each argument), so it must accept stacks
        (leading axes; see `tr`, `scal`, `block`)."""
        if self._compiled:
            raise RuntimeError("AffineSdp: no new constraints after the first solve")
        sizes = [a.size for a in args]
        count = 1 + sum(sizes)
        stacks, row = [], 1
        for a, size in zip(args, sizes, strict=True):
            stack = np.zeros((count, *(() if a.scalar else a.shape)))
            stack[row : row + size] = a.units()
            stacks.append(stack)
            row += size
        out = np.asarray(fn(*stacks), dtype=float)
        m = out.shape[-1]
        f0 = out[0].ravel()
        coef = (out[1:].reshape(count - 1, m * m) - f0).T  # (m², Σ sizes)
        cols = np.concatenate([a.offset + np.arange(a.size) for a in args])
        rows_nz, k_nz = np.nonzero(coef)
        self.lmis.append(
            (
                sp.csc_matrix(
                    (coef[rows_nz, k_nz], (rows_nz, cols[k_nz])), shape=(m * m, self.size)
                ),
                f0,
                m,
            )
        )

    def _compile(self, fixed: tuple[Var, ...], upper: tuple[tuple[Var, float], ...]) -> tuple:
        fixed_idx = [v.offset for v in fixed]
        free_idx = np.setdiff1d(np.arange(self.size), fixed_idx)
        x = cp.Variable(free_idx.size)
        values = cp.Parameter(len(fixed_idx)) if fixed_idx else None
        cost = cp.Parameter(free_idx.size)
        cons = []
        for F, f0, m in self.lmis:
            F = (
                F
                if F.shape[1] == self.size
                else sp.hstack([F, sp.csc_matrix((F.shape[0], self.size - F.shape[1]))]).tocsc()
            )
            expr = F[:, free_idx] @ x + f0
            if values is not None:
                expr = expr + F[:, fixed_idx] @ values
            cons.append(cp.reshape(expr, (m, m), order="C") << 0)
        where = {int(i): k for k, i in enumerate(free_idx)}
        cons += [x[where[v.offset]] <= bound for v, bound in upper if v.offset in where]
        return cp.Problem(cp.Minimize(cost @ x), cons), x, values, cost, free_idx, fixed_idx

    def _compile_ipm(
        self, fixed: tuple[Var, ...], upper: tuple[tuple[Var, float], ...]
    ) -> tuple[list[tuple], np.ndarray, list[int]]:
        """The LMIs as `ipm.Blocks` data over the free variables, grouped by (size, number of
        variables touched): per group (idx, F, f0 without the fixed values, the fixed values'
        coefficients (G, m, m, fixed)); an upper bound is a 1×1 block x − bound ≼ 0."""
        fixed_idx = [v.offset for v in fixed]
        free_idx = np.setdiff1d(np.arange(self.size), fixed_idx)
        where = np.full(self.size, -1)
        where[free_idx] = np.arange(free_idx.size)
        groups: dict[tuple[int, int], list] = {}
        for F, f0, m in self.lmis:
            F = F.tocsc()
            support = np.flatnonzero(np.diff(F.indptr))
            free = support[where[support] >= 0]
            coef = F[:, free].toarray().T.reshape(free.size, m, m)
            at_fixed = np.zeros((m * m, len(fixed_idx)))
            for j, col in enumerate(fixed_idx):
                if col < F.shape[1]:
                    at_fixed[:, j] = F[:, col].toarray().ravel()
            entry = (where[free], coef, f0.reshape(m, m), at_fixed.reshape(m, m, -1))
            groups.setdefault((m, free.size), []).append(entry)
        for v, bound in upper:
            if where[v.offset] >= 0:
                entry = (where[[v.offset]], np.ones((1, 1, 1)), np.full((1, 1), -bound))
                groups.setdefault((1, 1), []).append((*entry, np.zeros((1, 1, len(fixed_idx)))))
        stacked = [
            tuple(np.stack(parts) for parts in zip(*g, strict=True)) for g in groups.values()
        ]
        return stacked, free_idx, fixed_idx

    def solve(
        self,
        cost: dict[Var, float],
        fixed: dict[Var, float] | None = None,
        upper: dict[Var, float] | None = None,
        options: dict[str, object] | None = None,
        solver: str = "clarabel",
    ) -> Solution:
        """Minimize Σ cost[v]·v over the scalars in `cost`, the scalars in `fixed` held at their
        values and those in `upper` kept ≤ their bounds (only scalars: a matrix variable here
        would be read as its first entry). solver: "clarabel" (through cvxpy; options are
        Clarabel settings, DefaultSettings names) or "ipm" (`ipm.solve`, without cvxpy; options
        are its keyword arguments)."""
        fixed, upper = fixed or {}, upper or {}
        if solver not in ("clarabel", "ipm"):
            raise ValueError(f"AffineSdp.solve: solver {solver!r} is not one of 'clarabel', 'ipm'")
        for name, given in (("cost", cost), ("fixed", fixed), ("upper", upper)):
            for v in given:
                if not v.scalar:
                    raise ValueError(
                        f"AffineSdp.solve: {name} takes scalar variables only, got a "
                        f"{v.shape[0]}×{v.shape[1]} matrix variable"
                    )
        for v, value in fixed.items():
            if v in upper and not value <= upper[v]:
                raise ValueError(
                    f"AffineSdp.solve: fixed value {value} is above the scalar's upper bound "
                    f"{upper[v]}: must be <= it"
                )
        key = (tuple(fixed), tuple(upper.items()))
        full_cost = np.zeros(self.size)
        for v, w in cost.items():
            full_cost[v.offset] = w
        values = np.array([fixed[v] for v in fixed])
        if solver == "ipm":
            return self._solve_ipm(key, full_cost, values, options or {})
        return self._solve_clarabel(key, full_cost, values, options or {})

    def _solve_ipm(
        self, key: tuple, full_cost: np.ndarray, values: np.ndarray, options: dict
    ) -> Solution:
        if ("ipm", key) not in self._compiled:
            self._compiled["ipm", key] = self._compile_ipm(*key)
        groups, free_idx, fixed_idx = self._compiled["ipm", key]
        blocks = [
            ipm.Blocks(idx, F, f0 + (at_fixed @ values if fixed_idx else 0.0))
            for idx, F, f0, at_fixed in groups
        ]
        res = ipm.solve(full_cost[free_idx], blocks, **options)
        raw = f"ipm {res.status}"
        if not res.ok:
            status = {"infeasible": cp.INFEASIBLE, "unbounded": cp.UNBOUNDED}.get(
                res.status, cp.SOLVER_ERROR
            )
            raise InfeasibleSdp(status, raw)
        xv = np.zeros(self.size)
        xv[free_idx] = res.x
        xv[fixed_idx] = values
        status = cp.OPTIMAL if res.status == "converged" else cp.OPTIMAL_INACCURATE
        return Solution(xv, status, raw, res.iterations, res.solve_s)

    def _solve_clarabel(
        self, key: tuple, full_cost: np.ndarray, values_in: np.ndarray, options: dict
    ) -> Solution:
        if key not in self._compiled:
            self._compiled[key] = self._compile(*key)
        prob, x, values, c, free_idx, fixed_idx = self._compiled[key]
        c.value = full_cost[free_idx]
        if values is not None:
            values.value = values_in
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():  # inaccurate iterates are verified by the caller
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=VerifiedClarabel(), **options)
        except cp.error.SolverError as exc:
            raise SynthesisError(
                f"Clarabel failed ({exc}); the problem is probably badly scaled: "
                "scale the generalized plant (design.genplant) before solving"
            ) from exc
        dt = time.perf_counter() - t0
        if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            raise InfeasibleSdp(prob.status, VerifiedClarabel.raw_status)
        xv = np.zeros(self.size)
        xv[free_idx] = x.value
        if fixed_idx:
            xv[fixed_idx] = values.value
        return Solution(
            xv,
            prob.status,
            VerifiedClarabel.raw_status,
            int(prob.solver_stats.num_iters or 0),
            dt,
        )


class InfeasibleSdp(SynthesisError):
    """The SDP has no (verified) solution: `status` is cvxpy's word, `raw_status` the solver's
    (Clarabel's word, or "ipm <status>")."""

    def __init__(self, status: str, raw_status: str) -> None:
        self.status, self.raw_status = status, raw_status
        solver = "" if raw_status.startswith("ipm") else "Clarabel "
        super().__init__(f"SDP status {status!r} ({solver}{raw_status})")

    @property
    def infeasible(self) -> bool:
        return "infeasible" in self.status
