"""Mixed-sensitivity weights of the paper, at the two design points and scheduled on ρ.

W_e(s) = (s/M + ω_B)/(s + ω_B·A)        (A = ε, the allowed steady-state error ratio)
W_u(s) = (s/ω_u + 1)/(s/(ω_u·h) + 1)    (h: high-frequency roll-off factor)
R_eu [rad/(N·m)]: allowed error per unit torque; R_du [-]: expected disturbance per unit torque.

Scheduling over ρ ∈ [ρ_p, ρ_a] [rad] by the paper's tanh interpolation (eq. "quadDomain"):
  p(ρ) = p_p + (p_a − p_p)/2 · (1 + tanh(k (ρ − β))),  β = (ρ_a − ρ_p)/2 + ρ_p
Taken literally (k = 1/rad) the end points miss the design points (R_eu(ρ_p) ≈ 1.37 R_eu,p).
The default "normalized" variant rescales the tanh so that p(ρ_p) = p_p and p(ρ_a) = p_a exactly.
The paper's values are the [pointing], [slewing] and [schedule] of designs/paper.toml.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from .designfile import INTERPOLATIONS, paper_file
from .plant import require, require_positive

DEG = math.pi / 180.0

Interpolation = Literal["normalized", "literal"]

# Roll-off factor of W_u: |W_u| rises 40 dB from ω_u = 10 rad/s and flattens at h·ω_u = 1000 rad/s.
# The paper's sketch shows 60 dB (h = 1000), but the flat part then starts at 1e4 rad/s, far above
# the Nyquist frequency of any communication step the FMUs run at (314 rad/s at 10 ms), so it
# shapes nothing a sampled controller can do; γ changes by < 0.01 % (slycot: 0.95860 vs 0.95867
# pointing, 1.08935 vs 1.08946 slewing), while the SDP's dynamic range shrinks tenfold.
DEFAULT_H: float = paper_file().values["pointing"]["h"]


@dataclass(frozen=True)
class DesignPoint:
    """Weights at one design point (SI units: rad/s, rad/(N·m))."""

    M: float  # high-frequency bound on |S| (peak sensitivity), M = 2 → 6 dB
    wB: float  # closed-loop bandwidth ω_B [rad/s]
    A: float  # allowed steady-state error ε (0 < A < 1)
    wu: float  # control roll-off frequency ω_u [rad/s]
    h: float  # roll-off factor: |W_u(j∞)| = h
    Reu: float  # R_eu [rad/(N·m)]
    Rdu: float  # R_du [-]

    def __post_init__(self) -> None:
        for name in ("M", "wB", "wu", "Reu", "Rdu"):
            require_positive(name, getattr(self, name))
        require(math.isfinite(self.A) and 0 < self.A < 1, "A (epsilon)", self.A, "0 < A < 1")
        require(math.isfinite(self.h) and self.h > 1, "h", self.h, "a finite number > 1")
        require(self.M > self.A, "M", self.M, f"M > A = {self.A}")

    def We_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """State space of W_e(s): ẋ = −ω_B A x + v, W_e v = ω_B (1 − A/M) x + v/M."""
        return (
            np.array([[-self.wB * self.A]]),
            np.array([[1.0]]),
            np.array([[self.wB * (1.0 - self.A / self.M)]]),
            np.array([[1.0 / self.M]]),
        )

    def Wu_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """State space of W_u(s) = h (s + ω_u)/(s + h ω_u): ẋ = −hω_u x + u, y = hω_u(1−h)x + hu."""
        p = self.h * self.wu
        return (
            np.array([[-p]]),
            np.array([[1.0]]),
            np.array([[p * (1.0 - self.h)]]),
            np.array([[self.h]]),
        )

    def We(self, w: np.ndarray) -> np.ndarray:
        """Frequency response W_e(jω), ω [rad/s]."""
        s = 1j * np.asarray(w)
        return (s / self.M + self.wB) / (s + self.wB * self.A)

    def Wu(self, w: np.ndarray) -> np.ndarray:
        """Frequency response W_u(jω), ω [rad/s]."""
        s = 1j * np.asarray(w)
        return (s / self.wu + 1.0) / (s / (self.wu * self.h) + 1.0)

    def to_dict(self) -> dict[str, float]:
        """Field values (SI units)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}  # asdict: 5× slower


def pointing_point(h: float | None = None, tau_max: float | None = None) -> DesignPoint:
    """The paper's pointing weights (1° error at 75 % of τ_max, ε_p = 1e-3, ω_B = 0.05 rad/s),
    with R_eu for `tau_max` [N·m] and roll-off `h` if given (default the paper's)."""
    return DesignPoint(**paper_file().point("pointing", tau_max, h))


def slewing_point(h: float | None = None, tau_max: float | None = None) -> DesignPoint:
    """The paper's slewing (acquisition) weights: ε_a = 0.1, ω_B = 0.025 rad/s, R_eu ×10."""
    return DesignPoint(**paper_file().point("slewing", tau_max, h))


@dataclass(frozen=True)
class ScheduledWeights:
    """Weights scheduled on ρ [rad] between the pointing (ρ_p) and slewing (ρ_a) design points.

    steepness k [1/rad] of the tanh (the paper's formula has k = 1/rad); interpolation
    "normalized" (default: end points exact) or "literal" (the paper's formula as printed).
    """

    pointing: DesignPoint
    slewing: DesignPoint
    rho_p: float = paper_file().schedule["rho_p"]
    rho_a: float = paper_file().schedule["rho_a"]
    steepness: float = paper_file().schedule["steepness"]
    interpolation: Interpolation = paper_file().schedule["interpolation"]

    def __post_init__(self) -> None:
        require(
            math.isfinite(self.rho_p) and self.rho_p >= 0, "rho_p", self.rho_p, "finite, >= 0 rad"
        )
        require(
            math.isfinite(self.rho_a) and self.rho_a > self.rho_p,
            "rho_a",
            self.rho_a,
            f"rho_a > rho_p = {self.rho_p} rad",
        )
        require(self.rho_a <= math.pi, "rho_a", self.rho_a, "<= pi rad (ρ is wrapped to [0, π])")
        require_positive("steepness", self.steepness)
        require(
            self.interpolation in INTERPOLATIONS,
            "interpolation",
            self.interpolation,
            " or ".join(repr(i) for i in INTERPOLATIONS),
        )

    def _tanh_frame(self) -> tuple[float, float, float, float]:
        """(k [1/rad], β [rad], tanh(k (ρ_p − β)), tanh(k (ρ_a − β))) of the blend."""
        k, beta = self.steepness, 0.5 * (self.rho_a - self.rho_p) + self.rho_p
        return k, beta, math.tanh(k * (self.rho_p - beta)), math.tanh(k * (self.rho_a - beta))

    def blend(self, rho: float) -> float:
        """Blending factor σ(ρ): 0 at the pointing point, 1 at the slewing point (ρ clipped)."""
        r = min(max(float(rho), self.rho_p), self.rho_a)
        k, beta, t_p, t_a = self._tanh_frame()
        t = math.tanh(k * (r - beta))
        if self.interpolation == "literal":
            return 0.5 * (1.0 + t)
        return (t - t_p) / (t_a - t_p)

    def blend_slope(self, rho: float) -> float:
        """∂σ/∂ρ [1/rad] inside [ρ_p, ρ_a] (end points included); 0 outside, where σ is clipped."""
        r = float(rho)
        if not self.rho_p <= r <= self.rho_a:
            return 0.0
        k, beta, t_p, t_a = self._tanh_frame()
        dt = k * (1.0 - math.tanh(k * (r - beta)) ** 2)  # ∂/∂ρ tanh(k (ρ − β))
        return 0.5 * dt if self.interpolation == "literal" else dt / (t_a - t_p)

    def at(self, rho: float) -> DesignPoint:
        """Weights at ρ [rad]: every parameter blended by σ(ρ) between the two design points."""
        s = self.blend(rho)
        p, a = self.pointing.to_dict(), self.slewing.to_dict()
        return DesignPoint(**{key: p[key] + s * (a[key] - p[key]) for key in p})

    def grid(self, n: int) -> np.ndarray:
        """n synthesis grid points over [ρ_p, ρ_a] [rad], evenly spaced (as in the paper)."""
        require(isinstance(n, int) and n >= 1, "grid points", n, "an integer >= 1")
        if n == 1:
            return np.array([self.rho_p])
        return np.linspace(self.rho_p, self.rho_a, n)


def paper_weights(
    h: float | None = None,
    interpolation: Interpolation | None = None,
    steepness: float | None = None,
    tau_max: float | None = None,
) -> ScheduledWeights:
    """The paper's parameter-varying weights over ρ ∈ [0.01°, 180°] (designs/paper.toml), with
    h, interpolation, steepness [1/rad] and the R_eu's τ_max [N·m] replaced where given."""
    schedule = paper_file().schedule
    return ScheduledWeights(
        pointing_point(h, tau_max),
        slewing_point(h, tau_max),
        rho_p=schedule["rho_p"],
        rho_a=schedule["rho_a"],
        steepness=schedule["steepness"] if steepness is None else steepness,
        interpolation=schedule["interpolation"] if interpolation is None else interpolation,
    )
