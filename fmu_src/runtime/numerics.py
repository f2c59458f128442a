"""Numerics of the FMU runtime: matrix exponential, exact ZOH discretization, controller tables.

Only numpy and the standard library (no scipy inside an FMU).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

_PADE_ORDER = 6
_PADE_COEFFS = [1.0]
for _k in range(1, _PADE_ORDER + 1):
    _PADE_COEFFS.append(
        _PADE_COEFFS[-1] * (_PADE_ORDER - _k + 1) / (_k * (2 * _PADE_ORDER - _k + 1))
    )
_PADE_SIGNED = [(-1) ** _k * _c for _k, _c in enumerate(_PADE_COEFFS)]  # denominator coefficients


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ b for a square, nonsingular, finite a: LAPACK gesv, the gufunc np.linalg.solve calls
    (the same numbers), without its argument checks and error-state context (about 10 µs of a
    5×5 solve); a singular a is detected from the result (gesv fills it with NaN)."""
    if _GESV is None:
        return np.linalg.solve(a, b)
    x = _GESV(a, b, signature="dd->d")
    if not math.isfinite(float(x.sum())) and not np.all(np.isfinite(x)):
        raise np.linalg.LinAlgError("Singular matrix")
    return x


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential e^a by scaling and squaring with a [6/6] Padé approximant.

    a is scaled by 2^-s so that ||a||_1 / 2^s <= 1/2; the [6/6] Padé error is then below
    about 4e-16 relative (Golub & Van Loan, Matrix Computations, alg. 11.3.1).
    """
    a = np.ascontiguousarray(a, dtype=float)  # BLAS products below, as `@` makes them
    # ||a||_1 as np.linalg.norm(a, 1) computes it (column sums of |a|), without its overhead
    norm = float(np.abs(a).sum(axis=0).max()) if a.size else 0.0
    if not math.isfinite(norm):
        raise ValueError("expm: matrix has non-finite entries")
    s = max(0, math.frexp(norm / 0.5)[1]) if norm > 0.5 else 0
    x = a / 2.0**s if s else a  # a / 1 is a, bit for bit
    n = a.shape[0]
    eye = _identity(n)
    num = eye.copy()  # = _PADE_COEFFS[0] * eye, coefficient 1
    den = eye.copy()
    # np.dot into preallocated buffers: the same BLAS dgemm as `@`, with less overhead per call
    power, spare, term = eye, np.empty((n, n)), np.empty((n, n))
    for k in range(1, _PADE_ORDER + 1):
        np.dot(power, x, out=spare)
        power, spare = spare, (np.empty((n, n)) if power is eye else power)
        num += np.multiply(_PADE_COEFFS[k], power, out=term)
        den += np.multiply(_PADE_SIGNED[k], power, out=term)
    result = _solve(den, num)
    for _ in range(s):
        np.dot(result, result, out=spare)
        result, spare = spare, result
    return result


def _identity(n: int) -> np.ndarray:
    """The n×n identity, read-only and shared (copy it to modify)."""
    eye = _IDENTITY.get(n)
    if eye is None:
        eye = _IDENTITY[n] = np.eye(n)
        eye.flags.writeable = False
    return eye


_IDENTITY: dict[int, np.ndarray] = {}
_GESV = getattr(getattr(np.linalg, "_umath_linalg", None), "solve", None)


def zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization of ẋ = a x + b u for the step h [s].

    Returns (Ad, Bd) with x(t+h) = Ad x(t) + Bd u(t) for u held constant over [t, t+h], from
    the exponential of the augmented matrix [[a, b], [0, 0]]·h.
    """
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * h
    aug[:n, n:] = b * h
    e = expm(aug)
    return e[:n, :n], e[:n, n:]


def slow_mode_projector(a: np.ndarray) -> np.ndarray:
    """Spectral projector Π = v wᵀ/(wᵀv) onto the slowest mode (largest real part) of ẋ = a x.

    v, w: right and left eigenvectors of that eigenvalue (Π does not depend on their scaling).
    Zero when the slowest eigenvalue is complex or repeated (no single real mode to freeze) or
    its eigenvectors are ill-conditioned.
    """
    n = a.shape[0]
    zero = np.zeros((n, n))
    if n == 0:
        return zero
    lam, vecs = np.linalg.eig(a)
    i = int(np.argmax(lam.real))
    li = lam[i]
    size = max(abs(li), 1e-300)
    if abs(li.imag) > 1e-9 * size:
        return zero
    others = np.delete(lam, i)
    if others.size and np.min(np.abs(others - li)) < 1e-6 * size:
        return zero
    if np.linalg.cond(vecs) > 1e12:
        return zero
    w = np.linalg.inv(vecs)[i]  # left eigenvector with w v = 1
    return np.outer(vecs[:, i], w).real


_GAMMA = 0x9E3779B97F4A7C15  # splitmix64's increment (2^64 / golden ratio)
_MASK64 = (1 << 64) - 1


def _splitmix64(z: int) -> int:
    """splitmix64's output function (Steele, Lea & Flood 2014) on the uint64 z."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


def _uniform(seed: int, m: int) -> float:
    """Output m of the splitmix64 stream seeded with `seed`, as a double in (0, 1)."""
    return ((_splitmix64((seed + m * _GAMMA) & _MASK64) >> 11) + 0.5) * 2.0**-53


def standard_normal(seed: int, j: int) -> float:
    """Sample j = 0, 1, … of white N(0, 1) noise from `seed`: Box–Muller on outputs 2j+1 and
    2j+2 of splitmix64. Counter-based (a function of seed and j only), so that an FMU state needs
    only j, and simple enough to give the same numbers in C."""
    radius = math.sqrt(-2.0 * math.log(_uniform(seed, 2 * j + 1)))
    return radius * math.cos(2.0 * math.pi * _uniform(seed, 2 * j + 2))


def attitude_error(theta: float, theta_final: float) -> float:
    """ρ = |θ − θ_final| wrapped to [0, π] [rad]."""
    d = math.fmod(abs(theta - theta_final), 2.0 * math.pi)
    return min(d, 2.0 * math.pi - d)


class ControllerData:
    """A (possibly ρ-scheduled) continuous-time controller e [rad] → τ_cmd [N·m] from its JSON.

    Same schema and interpolation rule as design.artifacts.ControllerTable (which this runtime
    must not import): ẋ = A x + B e, τ = C x + D e; matrices linear in ρ between table entries,
    ρ clipped to [rho[0], rho[-1]].
    """

    SCHEMA = "maglev-lpv/controller/1"

    def __init__(self, data: dict, source: str = "controller") -> None:
        if data.get("schema") != self.SCHEMA:
            got = data.get("schema")
            raise ValueError(f"{source}: schema is {got!r}, expected {self.SCHEMA!r}")
        self.name = str(data.get("name", source))
        self.rho = np.atleast_1d(np.asarray(data["rho"], dtype=float))
        m = self.rho.size
        mats = [np.asarray(data[k], dtype=float) for k in ("A", "B", "C", "D")]
        self.A, self.B, self.C, self.D = (x.reshape(m, *x.shape[-2:]) for x in mats)
        n = self.A.shape[1]
        if self.A.shape != (m, n, n) or self.B.shape != (m, n, 1) or self.C.shape != (m, 1, n):
            raise ValueError(f"{source}: inconsistent matrix shapes")
        if self.D.shape != (m, 1, 1):
            raise ValueError(f"{source}: D must be 1x1 per rho entry")
        if m > 1 and np.any(np.diff(self.rho) <= 0):
            raise ValueError(f"{source}: rho must be strictly ascending")
        for key, x in zip("ABCD", (self.A, self.B, self.C, self.D), strict=True):
            if not np.all(np.isfinite(x)):
                raise ValueError(f"{source}: {key} has non-finite entries")
        if not np.all(np.isfinite(self.rho)):
            raise ValueError(f"{source}: rho has non-finite entries")
        self.order = n
        self._grid = self.rho.tolist()  # Python floats: bisect and min/max instead of numpy calls
        self._lo, self._hi = self._grid[0], self._grid[-1]
        self._zoh_cache: dict[tuple[float, float], tuple[np.ndarray, ...]] = {}
        # [[A, B], [0, 0], [C, D]] per entry: one interpolation instead of four, the same
        # numbers entry by entry; its first n + 1 rows are zoh's augmented matrix / h
        self._abcd = np.zeros((m, n + 2, n + 1))
        self._abcd[:, :n, :n], self._abcd[:, :n, n:] = self.A, self.B
        self._abcd[:, n + 1 :, :n], self._abcd[:, n + 1 :, n:] = self.C, self.D
        self.P = np.array([slow_mode_projector(x) for x in self.A])  # anti-windup projectors

    @property
    def scheduled(self) -> bool:
        """True if the table has more than one ρ entry."""
        return self.rho.size > 1

    def clip(self, rho: float) -> float:
        """ρ clipped to the table range [rad] (unchanged for a single-entry LTI table)."""
        if not self.scheduled:
            return rho
        return min(max(rho, self._lo), self._hi)

    def _weights(self, rho: float) -> tuple[int, float]:
        """(i, t): ρ (clipped) lies a fraction t of the way from entry i to entry i + 1."""
        r = self.clip(rho)
        grid = self._grid  # bisect_left = np.searchsorted(side="left"); same index, same t
        i = min(max(bisect.bisect_left(grid, r) - 1, 0), len(grid) - 2)
        return i, (r - grid[i]) / (grid[i + 1] - grid[i])

    def at(self, rho: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous-time (A, B, C, D) at ρ [rad]: linear interpolation, ρ clipped."""
        if not self.scheduled:
            return self.A[0], self.B[0], self.C[0], self.D[0]
        i, t = self._weights(rho)
        mats = (self.A, self.B, self.C, self.D)
        return tuple((1 - t) * x[i] + t * x[i + 1] for x in mats)  # type: ignore[return-value]

    def projector(self, rho: float) -> np.ndarray:
        """Anti-windup projector at ρ [rad]: the entries' slow-mode projectors, interpolated."""
        if not self.scheduled:
            return self.P[0]
        i, t = self._weights(rho)
        return (1 - t) * self.P[i] + t * self.P[i + 1]

    def discrete(self, rho: float, h: float) -> tuple[np.ndarray, ...]:
        """(Ad, Bd, C, D) at ρ [rad] for the ZOH step h [s], cached per (h, clipped ρ): zoh of
        at(ρ), the same numbers."""
        key = (h, self.clip(rho) if self.scheduled else 0.0)
        hit = self._zoh_cache.get(key)
        if hit is None:
            if self.scheduled:
                i, t = self._weights(rho)
                abcd = (1 - t) * self._abcd[i] + t * self._abcd[i + 1]
            else:
                abcd = self._abcd[0]
            n = self.order
            e = expm(abcd[: n + 1] * h)
            hit = (e[:n, :n], e[:n, n:], abcd[n + 1 :, :n], abcd[n + 1 :, n:])
            if len(self._zoh_cache) >= 256:
                self._zoh_cache.clear()
            self._zoh_cache[key] = hit
        return hit  # type: ignore[return-value]
