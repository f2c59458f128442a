"""MagLev 1-DOF CubeSat testbed: the one source of truth for the plant constants.

J θ̈ = sat(τ_cmd) + τ_d,   τ_d = σ · s · (τ_d0 + τ_d1 sin θ)

σ = +1 is the disturbance as the paper prints it (it pushes along a 0 → 180° slew); σ = −1 opposes
that slew, the direction that the paper's simulation results fit (see the report).

All values in SI units: kg·m², N·m, rad. The defaults are the [plant] of the shipped
designs/paper.toml (design.designfile); design, FMUs and co-simulation read them from here (the
FMU builder copies a design's plant into each FMU's resources, so the FMU runtime needs no import
of this package).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from maglev_lpv.errors import ParameterError

from .designfile import paper_file

SS = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""A continuous-time state-space model (A, B, C, D) as numpy arrays."""

_PAPER = paper_file()
THRUST_PAIR_N: float = _PAPER.values["plant"]["thrust_N"]  # one thruster pair [N]
LEVER_ARM_M: float = _PAPER.values["plant"]["lever_arm_m"]  # lever arm of a pair [m]


def require(condition: bool, field: str, value: object, allowed: str) -> None:
    """Raise ParameterError naming `field`, `value` and the `allowed` range unless `condition`."""
    if not condition:
        raise ParameterError(f"{field} = {value!r} is invalid: allowed {allowed}")


def require_positive(field: str, value: float) -> None:
    """Raise ParameterError unless `value` is a finite number > 0."""
    ok = isinstance(value, int | float) and math.isfinite(value) and value > 0
    require(ok, field, value, "a finite number > 0")


def require_finite(field: str, value: float) -> None:
    """Raise ParameterError unless `value` is a finite number."""
    ok = isinstance(value, int | float) and math.isfinite(value)
    require(ok, field, value, "a finite number")


@dataclass(frozen=True)
class MagLevPlant:
    """Rigid-body rotation of the levitated 1U CubeSat about its z-axis.

    J: moment of inertia [kg·m²]; tau_max: thruster torque limit [N·m];
    tau_d0: constant disturbance torque [N·m]; tau_d1: amplitude of the sin θ torque [N·m];
    disturbance_scale: factor s on the whole disturbance (1.0 nominal, 1.6 robustness case);
    disturbance_sign: σ = +1 (as printed in the paper) or −1 (opposing a 0 → 180° slew).
    """

    J: float = _PAPER.plant["J"]
    tau_max: float = _PAPER.plant["tau_max"]  # one pair per direction: 6.3e-6 N·m
    tau_d0: float = _PAPER.plant["tau_d0"]
    tau_d1: float = _PAPER.plant["tau_d1"]
    disturbance_scale: float = 1.0
    disturbance_sign: float = _PAPER.plant["disturbance_sign"]

    def __post_init__(self) -> None:
        require_positive("J", self.J)
        require_positive("tau_max", self.tau_max)
        require_finite("tau_d0", self.tau_d0)
        require_finite("tau_d1", self.tau_d1)
        ok = math.isfinite(self.disturbance_scale) and self.disturbance_scale >= 0
        require(ok, "disturbance_scale", self.disturbance_scale, "a finite number >= 0")
        sign = self.disturbance_sign
        require(sign in (1.0, -1.0), "disturbance_sign", sign, "+1 (as printed) or -1 (opposing)")

    def saturate(self, tau_cmd: float | np.ndarray) -> float | np.ndarray:
        """Thruster saturation: clip the commanded torque to [-tau_max, tau_max] [N·m]."""
        return np.clip(tau_cmd, -self.tau_max, self.tau_max)

    def disturbance(self, theta: float | np.ndarray) -> float | np.ndarray:
        """Disturbance torque τ_d(θ) [N·m] at attitude θ [rad]."""
        s = self.disturbance_sign * self.disturbance_scale
        return s * (self.tau_d0 + self.tau_d1 * np.sin(theta))

    def linear_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Linear model P(s) = 1/(J s²) from torque [N·m] to θ [rad]; states (θ, ω)."""
        A = np.array([[0.0, 1.0], [0.0, 0.0]])
        B = np.array([[0.0], [1.0 / self.J]])
        C = np.array([[1.0, 0.0]])
        D = np.zeros((1, 1))
        return A, B, C, D

    def to_dict(self) -> dict[str, float]:
        """Constants as a plain dict (SI units), for summary.json and FMU resources."""
        return asdict(self)


NOMINAL_PLANT = MagLevPlant()
"""The paper's plant (designs/paper.toml)."""
