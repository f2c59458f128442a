"""The MagLev FMU slaves: plant, ρ-table controller, switching controller, slew reference.

Timing convention (all FMUs; no output has direct feedthrough except the plant's tau_applied):
do_step(t, h) samples the inputs set before the call (their values at t), holds them constant
over [t, t+h] (zero-order hold) and leaves the outputs at their values for t+h.
- Plant: exact for the held torque up to the RK4 sub-step error (sub-steps <= max_substep).
- Controllers: x(t+h) = Ad x(t) + Bd e(t) (exact ZOH of the continuous controller for this h),
  then τ_cmd(t+h) = C x(t+h) + D e(t) and rho(t+h) = ρ(t): the strictly proper part is exact
  at the communication points, the feedthrough D e and ρ lag by one step. In a Jacobi or
  Gauss-Seidel loop this is a sampled controller with period h plus one step of delay on D e
  (one communication step of delay on the measurement in the D path); keep h well below the
  closed-loop time constants. At initialization τ_cmd = C x0 + D e0 with x0 = 0 and e0, ρ0
  from the inputs set in initialization mode.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from .base import SlaveBase
from .numerics import ControllerData, attitude_error
from .variables import Var

MAX_SUBSTEPS = 10_000_000  # per communication step: refuse steps that would hang the host


class PlantSlave(SlaveBase):
    """MagLev 1-DOF plant J θ̈ = sat(τ_cmd) + τ_d(θ), τ_d = s·(τ_d0 + τ_d1 sin θ).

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
            "Disturbance torque s*(tau_d0 + tau_d1*sin(theta))",
            "N.m",
            initial_depends=("tau_d0", "tau_d1", "disturbance_scale", "theta0"),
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
        return self.disturbance_scale * (self.tau_d0 + self.tau_d1 * math.sin(self._theta))

    def _problems(self) -> list[str]:
        problems = self._finite_problems()
        for name in ("J", "tau_max", "max_substep"):
            if not getattr(self, name) > 0:
                problems.append(f"parameter {name} = {getattr(self, name)!r} must be > 0")
        if not self.disturbance_scale >= 0:
            s = self.disturbance_scale
            problems.append(f"parameter disturbance_scale = {s!r} must be >= 0")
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
        d0, d1 = self.disturbance_scale * self.tau_d0, self.disturbance_scale * self.tau_d1

        def acc(th: float) -> float:
            return (u + d0 + d1 * math.sin(th)) * inv_j

        th, om = self._theta, self._omega
        for _ in range(n):
            k1t, k1o = om, acc(th)
            k2t, k2o = om + 0.5 * dt * k1o, acc(th + 0.5 * dt * k1t)
            k3t, k3o = om + 0.5 * dt * k2o, acc(th + 0.5 * dt * k2t)
            k4t, k4o = om + dt * k3o, acc(th + dt * k3t)
            th += dt / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
            om += dt / 6.0 * (k1o + 2.0 * k2o + 2.0 * k3o + k4o)
        return th, om

    def _internal_state(self) -> dict[str, Any]:
        return {"theta": self._theta, "omega": self._omega}

    def _restore_internal_state(self, state: dict[str, Any]) -> None:
        self._theta, self._omega = float(state["theta"]), float(state["omega"])


CONTROLLER_IO = (
    Var("theta_ref", "input", "Reference attitude", "rad"),
    Var("theta_final", "input", "Final attitude of the manoeuvre (for rho)", "rad"),
    Var("theta", "input", "Measured attitude", "rad"),
    Var(
        "tau_cmd",
        "output",
        "Commanded torque",
        "N.m",
        initial_depends=("theta_ref", "theta_final", "theta"),
    ),
    Var(
        "rho",
        "output",
        "Scheduling variable |theta - theta_final| wrapped to [0, pi] "
        "(clipped to the table range) used for tau_cmd",
        "rad",
        initial_depends=("theta_final", "theta"),
    ),
)


class ControllerSlave(SlaveBase):
    """Continuous-time controller from a ρ table (resources/<controller_files[0]>), ZOH-exact.

    e = θ_ref − θ; ρ = |θ − θ_final| wrapped to [0, π], clipped to the table's ρ range (not
    clipped for a one-entry LTI table); (A, B, C, D) interpolated linearly in ρ and frozen at
    ρ(t) over each step. See the module docstring for the timing.
    """

    description = "MagLev attitude controller (continuous-time, exact ZOH per communication step)"
    controller_files: ClassVar[tuple[str, ...]] = ()
    variables = CONTROLLER_IO

    def _setup(self) -> None:
        files = self.controller_files
        self._tables = [ControllerData(self._read_resource_json(f), f) for f in files]
        if not self._tables:
            raise ValueError(f"{type(self).__name__}: no controller file")

    def _error(self) -> tuple[float, float]:
        """(e, unclipped ρ) from the current inputs [rad]."""
        return self.theta_ref - self.theta, attitude_error(self.theta, self.theta_final)

    def _active(self) -> int:
        return 0

    def _initialize(self) -> None:
        e, rho = self._error()
        self._x = [np.zeros(t.order) for t in self._tables]
        table = self._tables[self._active()]
        _, _, c, d = table.at(rho)
        self._tau = float(c[0] @ self._x[self._active()] + d[0, 0] * e)
        self._rho = table.clip(rho)

    def _output(self, name: str) -> float:
        return self._tau if name == "tau_cmd" else self._rho

    def _advance(self, k: int, e: float, rho: float, h: float) -> None:
        """Step controller k over h with e, ρ held; set τ_cmd and ρ outputs."""
        table = self._tables[k]
        ad, bd, c, d = table.discrete(rho, h)
        x = ad @ self._x[k] + bd[:, 0] * e
        tau = float(c[0] @ x + d[0, 0] * e)
        if not (math.isfinite(tau) and np.all(np.isfinite(x))):
            raise FloatingPointError("controller state became non-finite")
        self._x[k], self._tau, self._rho = x, tau, table.clip(rho)

    def _step(self, t: float, h: float) -> None:
        e, rho = self._error()
        self._advance(0, e, rho, h)

    def _internal_state(self) -> dict[str, Any]:
        return {"x": [x.tolist() for x in self._x], "tau": self._tau, "rho": self._rho}

    def _restore_internal_state(self, state: dict[str, Any]) -> None:
        x = [
            np.array(xi, dtype=float).reshape(t.order)
            for xi, t in zip(state["x"], self._tables, strict=True)
        ]
        self._x, self._tau, self._rho = x, float(state["tau"]), float(state["rho"])


class SwitchingControllerSlave(ControllerSlave):
    """Discrete-switching baseline: slewing controller, pointing controller near the target.

    controller_files = (slewing, pointing). ρ = |θ − θ_final| wrapped to [0, π] (not clipped).
    Mode logic, evaluated at the start of each step from the sampled ρ:
      slewing → pointing when ρ < rho_switch;
      pointing → slewing when ρ > rho_switch + rho_hysteresis (a new target); rho_hysteresis >= π
      makes the switch a one-way latch. The initial mode is pointing if ρ0 < rho_switch.
    State handling: only the active controller's state evolves; the inactive one is frozen.
    At a switch (bumpless = true) the incoming state is set to the minimum-norm x with
    C x + D e = τ_cmd (the torque just commanded), so τ_cmd is continuous at the switch;
    with bumpless = false the incoming state starts at zero.
    Output mode: 0 = slewing, 1 = pointing (the mode that produced tau_cmd).
    """

    description = "MagLev switching baseline: H-inf slewing controller, then H-inf pointing"
    variables = (
        *CONTROLLER_IO,
        Var(
            "mode",
            "output",
            "Active controller: 0 slewing, 1 pointing",
            None,
            kind=int,
            initial_depends=("theta_final", "theta", "rho_switch"),
        ),
        # 15°: above the slewing H∞ controller's steady error under the nominal disturbance
        # (about 11° measured), so the hand-over to the pointing controller does happen; at 5°
        # it never does and the baseline is just the slewing controller.
        Var(
            "rho_switch",
            "parameter",
            "Switch to pointing when rho < rho_switch",
            "rad",
            math.radians(15.0),
            variability="tunable",
        ),
        Var(
            "rho_hysteresis",
            "parameter",
            "Back to slewing when rho > rho_switch + rho_hysteresis (>= pi: latch)",
            "rad",
            math.radians(1.0),
            variability="tunable",
        ),
        Var(
            "bumpless",
            "parameter",
            "Match the incoming controller's output at a switch",
            None,
            True,
            kind=bool,
        ),
    )

    SLEWING, POINTING = 0, 1

    def _setup(self) -> None:
        super()._setup()
        if len(self._tables) != 2:
            raise ValueError("SwitchingController needs two controller files (slewing, pointing)")

    def _active(self) -> int:
        return self._mode

    def _initialize(self) -> None:
        _, rho = self._error()
        self._mode = self.POINTING if rho < self.rho_switch else self.SLEWING
        super()._initialize()

    def _output(self, name: str) -> float | int:
        return self._mode if name == "mode" else super()._output(name)

    def _problems(self) -> list[str]:
        problems = super()._problems()
        if not self.rho_switch >= 0:
            problems.append(f"parameter rho_switch = {self.rho_switch!r} must be >= 0")
        if not self.rho_hysteresis >= 0:
            problems.append(f"parameter rho_hysteresis = {self.rho_hysteresis!r} must be >= 0")
        return problems

    def _step(self, t: float, h: float) -> None:
        e, rho = self._error()
        mode = self._mode
        if mode == self.SLEWING and rho < self.rho_switch:
            mode = self.POINTING
        elif mode == self.POINTING and rho > self.rho_switch + self.rho_hysteresis:
            mode = self.SLEWING
        if mode != self._mode:
            _, _, c, d = self._tables[mode].at(rho)
            x = np.zeros(self._tables[mode].order)
            cc = float(c[0] @ c[0])
            if self.bumpless and cc > 0:
                x = c[0] * (self._tau - d[0, 0] * e) / cc
            self._x[mode] = x
        self._advance(mode, e, rho, h)
        self._mode = mode

    def _internal_state(self) -> dict[str, Any]:
        return {**super()._internal_state(), "mode": self._mode}

    def _restore_internal_state(self, state: dict[str, Any]) -> None:
        super()._restore_internal_state(state)
        self._mode = int(state["mode"])


class SlewReferenceSlave(SlaveBase):
    """Slew reference: θ_ref = theta_start until t_start, then a ramp at `rate` to theta_end
    (or a step to theta_end if `step`); theta_final = theta_end. Outputs are exact at t+h.
    """

    description = "MagLev slew reference: ramp or step from theta_start to theta_end"
    variables = (
        Var(
            "theta_ref",
            "output",
            "Reference attitude",
            "rad",
            initial_depends=("t_start", "rate", "theta_start", "theta_end", "step"),
        ),
        Var(
            "theta_final",
            "output",
            "Final attitude of the manoeuvre",
            "rad",
            initial_depends=("theta_end",),
        ),
        # start values from resources/parameters.json: the paper's slew, written by the builder
        Var("t_start", "parameter", "Start time of the manoeuvre", "s", None),
        Var("rate", "parameter", "Slew rate of the ramp (> 0)", "rad/s", None),
        Var("theta_start", "parameter", "Attitude before the manoeuvre", "rad", None),
        Var("theta_end", "parameter", "Final attitude", "rad", None),
        Var("step", "parameter", "Step instead of ramp", None, None, kind=bool),
    )

    def profile(self, t: float) -> float:
        """θ_ref(t) [rad]."""
        if t < self.t_start:
            return self.theta_start
        delta = self.theta_end - self.theta_start
        if self.step:
            return self.theta_end
        return self.theta_start + math.copysign(
            min(self.rate * (t - self.t_start), abs(delta)), delta
        )

    def _output(self, name: str) -> float:
        return self.profile(self._time) if name == "theta_ref" else self.theta_end

    def _problems(self) -> list[str]:
        problems = self._finite_problems()
        if not self.step and not self.rate > 0:
            problems.append(f"parameter rate = {self.rate!r} must be > 0 (or step = true)")
        return problems

    def _step(self, t: float, h: float) -> None:
        pass  # outputs are a function of time, which do_step advances

    def _internal_state(self) -> dict[str, Any]:
        return {}
