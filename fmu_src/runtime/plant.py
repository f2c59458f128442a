"""The MagLev plant FMU: J θ̈ = sat(τ_cmd) + τ_d(θ), integrated with RK4 sub-steps.

Timing (all the MagLev FMUs): do_step(t, h) samples the inputs set before the call (their values
at t), holds them constant over [t, t+h] (zero-order hold) and leaves the outputs at their values
for t+h. The plant is exact for the held torque up to the RK4 sub-step error; tau_applied is its
only output with direct feedthrough.
"""

from __future__ import annotations

import math
from typing import Any

from .base import SlaveBase
from .variables import Var

MAX_SUBSTEPS = 10_000_000  # per communication step: refuse steps that would hang the host


class PlantSlave(SlaveBase):
    """MagLev 1-DOF plant J θ̈ = sat(τ_cmd) + τ_d(θ), τ_d = σ·s·(τ_d0 + τ_d1 sin θ), σ = ±1.

    Parameter defaults come from resources/parameters.json, written by the builder from
    design.plant.MagLevPlant. Integration: classical RK4 with n = ceil(h / max_substep) equal
    sub-steps per communication step, with τ_cmd held constant (ZOH).
    """

    description = "MagLev CubeSat testbed: 1-DOF rotation with thruster saturation and disturbance"
    variables = (
        Var("tau_cmd", "input", "Commanded torque", "N.m"),
        Var("theta", "output", "Attitude angle", "rad", initial_depends=("theta0",)),
        Var("omega", "output", "Angular rate", "rad/s", initial_depends=("omega0",)),
        Var(
            "tau_applied",
            "output",
            "Applied torque sat(tau_cmd) (thruster saturation)",
            "N.m",
            depends=("tau_cmd",),
            initial_depends=("tau_cmd", "tau_max"),
        ),
        Var(
            "tau_dist",
            "output",
            "Disturbance torque sign*s*(tau_d0 + tau_d1*sin(theta))",
            "N.m",
            initial_depends=("tau_d0", "tau_d1", "disturbance_scale", "disturbance_sign", "theta0"),
        ),
        Var("J", "parameter", "Moment of inertia", "kg.m2", None),
        Var("tau_max", "parameter", "Thruster torque limit", "N.m", None),
        Var("tau_d0", "parameter", "Constant disturbance torque", "N.m", None),
        Var("tau_d1", "parameter", "Amplitude of the sin(theta) disturbance torque", "N.m", None),
        Var(
            "disturbance_scale",
            "parameter",
            "Factor s on the whole disturbance (1 nominal)",
            None,
            None,
            variability="tunable",
        ),
        Var(
            "disturbance_sign",
            "parameter",
            "Direction of the disturbance: +1 as printed in the paper, -1 opposing a 0 -> 180 deg"
            " slew",
            None,
            None,
            variability="tunable",
        ),
        Var("theta0", "parameter", "Initial attitude", "rad", 0.0),
        Var("omega0", "parameter", "Initial angular rate", "rad/s", 0.0),
        Var("max_substep", "parameter", "Largest internal RK4 sub-step", "s", 0.01),
    )

    def _initialize(self) -> None:
        self._theta, self._omega = self.theta0, self.omega0

    def _saturate(self, tau: float) -> float:
        return min(max(tau, -self.tau_max), self.tau_max)

    def _output(self, name: str) -> float:
        if name == "theta":
            return self._theta
        if name == "omega":
            return self._omega
        if name == "tau_applied":
            return self._saturate(self.tau_cmd)
        return self._gain() * (self.tau_d0 + self.tau_d1 * math.sin(self._theta))

    def _gain(self) -> float:
        """σ·s: the factor on τ_d0 + τ_d1 sin θ."""
        return self.disturbance_sign * self.disturbance_scale

    def _problems(self) -> list[str]:
        problems = self._finite_problems()
        for name in ("J", "tau_max", "max_substep"):
            if not getattr(self, name) > 0:
                problems.append(f"parameter {name} = {getattr(self, name)!r} must be > 0")
        if not self.disturbance_scale >= 0:
            s = self.disturbance_scale
            problems.append(f"parameter disturbance_scale = {s!r} must be >= 0")
        if self.disturbance_sign not in (1.0, -1.0):
            sign = self.disturbance_sign
            problems.append(f"parameter disturbance_sign = {sign!r} must be +1 or -1")
        return problems

    def _step(self, t: float, h: float) -> None:
        n = max(1, math.ceil(h / self.max_substep - 1e-9))
        if n > MAX_SUBSTEPS:
            raise ValueError(f"step h = {h} s needs {n} sub-steps (> {MAX_SUBSTEPS})")
        try:
            th, om = self._rk4(self._saturate(self.tau_cmd), h / n, n)
        except (ValueError, OverflowError):  # e.g. sin(inf)
            th = om = math.nan
        if not (math.isfinite(th) and math.isfinite(om)):
            raise FloatingPointError(
                "the state became non-finite: check J, tau_max, tau_d0, tau_d1 and the inputs"
            )
        self._theta, self._omega = th, om

    def _rk4(self, u: float, dt: float, n: int) -> tuple[float, float]:
        """(θ, ω) after n classical RK4 steps of dt [s] with the applied torque u [N·m]."""
        inv_j = 1.0 / self.J
        d0, d1 = self._gain() * self.tau_d0, self._gain() * self.tau_d1

        ud, sin, half, sixth = u + d0, math.sin, 0.5 * dt, dt / 6.0  # the same products
        th, om = self._theta, self._omega
        for _ in range(n):  # the acceleration (u + d0 + d1 sin θ) / J, inline
            k1t, k1o = om, (ud + d1 * sin(th)) * inv_j
            k2t, k2o = om + half * k1o, (ud + d1 * sin(th + half * k1t)) * inv_j
            k3t, k3o = om + half * k2o, (ud + d1 * sin(th + half * k2t)) * inv_j
            k4t, k4o = om + dt * k3o, (ud + d1 * sin(th + dt * k3t)) * inv_j
            th += sixth * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
            om += sixth * (k1o + 2.0 * k2o + 2.0 * k3o + k4o)
        return th, om

    def _internal_state(self) -> dict[str, Any]:
        return {"theta": self._theta, "omega": self._omega}

    def _restore_internal_state(self, state: dict[str, Any]) -> None:
        self._theta, self._omega = float(state["theta"]), float(state["omega"])
