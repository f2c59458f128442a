"""The controller FMUs: a ρ-table controller (LTI or LPV) and the switching baseline.

Timing (no output has direct feedthrough): do_step(t, h) samples the inputs set before the call
(their values at t), then x(t+h) = Ad x(t) + Bd e(t) (exact ZOH of the continuous controller for
this h), τ_cmd(t+h) = C x(t+h) + D e(t) and rho(t+h) = ρ(t): the strictly proper part is exact at
the communication points, the feedthrough D e and ρ lag by one step. In a Jacobi or Gauss-Seidel
loop this is a sampled controller with period h plus one step of delay on D e; keep h well below
the closed-loop time constants. At initialization τ_cmd = C x0 + D e0 with x0 = 0 and e0, ρ0 from
the inputs set in initialization mode.

Anti-windup (parameter anti_windup, off by default so that the controllers are the paper's): the
slowest real mode of the controller, Π = v wᵀ/(wᵀv) of A(ρ) (numerics.slow_mode_projector), is
frozen for a step whose new output would exceed tau_max and whose change of that mode pushes the
output further out: x⁺ ← x⁺ − Π (x⁺ − x) when |C x⁺ + D e| > tau_max and
(C Π (x⁺ − x))·(C x⁺ + D e) > 0. It needs only A, C and tau_max and is a no-op while the torque
stays inside the limit. The controllers' near-integrators (the W_e pole at ω_B·ε) are that mode.

Sensor model (parameters sensor_*, all zero by default: the controllers see the theta input as it
is). The controller uses the measured attitude θ_m in place of θ, in e and in ρ:
θ_m(j) = θ(t_j−d) + sensor_bias + sensor_noise·n_j for the j-th doStep (j = 0, 1, …), with
d = sensor_delay communication steps (θ(t_i) for i < 0: the θ input at the end of
initialization) and n_j white N(0, 1) noise from sensor_seed (numerics.standard_normal). The
initial outputs use θ_m = θ + sensor_bias.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from .base import SlaveBase
from .numerics import ControllerData, attitude_error, standard_normal
from .variables import Var

MAX_SENSOR_DELAY = 1000  # [communication steps]
MAX_SENSOR_SEED = 2**31 - 1  # an FMI Integer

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
    Var(
        "anti_windup",
        "parameter",
        "Freeze the slowest controller mode while it drives the torque beyond tau_max",
        None,
        False,
        kind=bool,
    ),
    # start value from resources/parameters.json: the plant's thruster limit
    Var("tau_max", "parameter", "Thruster torque limit seen by the anti-windup", "N.m", None),
    Var("sensor_bias", "parameter", "Constant error of the measured attitude", "rad", 0.0),
    Var(
        "sensor_noise",
        "parameter",
        "Standard deviation of the white Gaussian noise on each attitude sample",
        "rad",
        0.0,
    ),
    Var(
        "sensor_seed",
        "parameter",
        f"Seed of the sensor noise (0 to {MAX_SENSOR_SEED})",
        None,
        0,
        kind=int,
    ),
    Var(
        "sensor_delay",
        "parameter",
        f"Delay of the measured attitude in communication steps (0 to {MAX_SENSOR_DELAY})",
        None,
        0,
        kind=int,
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

    def _error(self, theta_m: float) -> tuple[float, float]:
        """(e, unclipped ρ) [rad] from the inputs and the measured attitude θ_m [rad]."""
        return self.theta_ref - theta_m, attitude_error(theta_m, self.theta_final)

    def _initial_measurement(self) -> float:
        """θ_m [rad] in initialization (no noise); starts the delay line with the θ input."""
        delay = min(max(self.sensor_delay, 0), MAX_SENSOR_DELAY)  # a bad value is a _problem
        self._sensor_line = collections.deque([self.theta] * (delay + 1), maxlen=delay + 1)
        self._sensor_sample = 0
        return self.theta + self.sensor_bias

    def _measure(self) -> float:
        """θ_m [rad] for this doStep: the delayed θ input plus bias and noise (module docstring)."""
        self._sensor_line.append(self.theta)
        theta_m = self._sensor_line[0] + self.sensor_bias
        if self.sensor_noise != 0.0:
            theta_m += self.sensor_noise * standard_normal(self.sensor_seed, self._sensor_sample)
        self._sensor_sample += 1
        return theta_m

    def _active(self) -> int:
        return 0

    def _start_mode(self, rho: float) -> None:
        """Choose the initial active controller from the initial ρ [rad] (one: nothing to do)."""

    def _initialize(self) -> None:
        e, rho = self._error(self._initial_measurement())
        self._start_mode(rho)
        self._x = [np.zeros(t.order) for t in self._tables]
        table = self._tables[self._active()]
        _, _, c, d = table.at(rho)
        self._tau = float(c[0] @ self._x[self._active()] + d[0, 0] * e)
        self._rho = table.clip(rho)

    def _output(self, name: str) -> float:
        return self._tau if name == "tau_cmd" else self._rho

    def _problems(self) -> list[str]:
        problems = super()._problems()
        if not self.tau_max > 0:
            problems.append(f"parameter tau_max = {self.tau_max!r} must be > 0")
        if not self.sensor_noise >= 0:
            problems.append(f"parameter sensor_noise = {self.sensor_noise!r} must be >= 0")
        if not 0 <= self.sensor_seed <= MAX_SENSOR_SEED:
            seed = self.sensor_seed
            problems.append(f"parameter sensor_seed = {seed!r} must be in [0, {MAX_SENSOR_SEED}]")
        if not 0 <= self.sensor_delay <= MAX_SENSOR_DELAY:
            d = self.sensor_delay
            problems.append(f"parameter sensor_delay = {d!r} must be in [0, {MAX_SENSOR_DELAY}]")
        return problems

    def _advance(self, k: int, e: float, rho: float, h: float) -> None:
        """Step controller k over h with e, ρ held; set τ_cmd and ρ outputs (anti-windup: see
        the module docstring)."""
        table = self._tables[k]
        ad, bd, c, d = table.discrete(rho, h)
        x0 = self._x[k]
        x = ad @ x0 + bd[:, 0] * e
        tau = float(c[0] @ x + d[0, 0] * e)
        if self.anti_windup and abs(tau) > self.tau_max:
            slow = table.projector(rho) @ (x - x0)
            if float(c[0] @ slow) * tau > 0.0:
                x = x - slow
                tau = float(c[0] @ x + d[0, 0] * e)
        if not (math.isfinite(tau) and np.isfinite(x).all()):
            raise FloatingPointError("controller state became non-finite")
        self._x[k], self._tau, self._rho = x, tau, table.clip(rho)

    def _step(self, t: float, h: float) -> None:
        e, rho = self._error(self._measure())
        self._advance(0, e, rho, h)

    def _internal_state(self) -> dict[str, Any]:
        return {
            "x": [x.tolist() for x in self._x],
            "tau": self._tau,
            "rho": self._rho,
            "sensor_line": list(self._sensor_line),
            "sensor_sample": self._sensor_sample,
        }

    def _restore_internal_state(self, state: dict[str, Any]) -> None:
        x = [
            np.array(xi, dtype=float).reshape(t.order)
            for xi, t in zip(state["x"], self._tables, strict=True)
        ]
        line = [float(v) for v in state["sensor_line"]]
        if not 1 <= len(line) <= MAX_SENSOR_DELAY + 1:
            raise ValueError(f"sensor_line has {len(line)} samples")
        sample = int(state["sensor_sample"])
        self._x, self._tau, self._rho = x, float(state["tau"]), float(state["rho"])
        self._sensor_line = collections.deque(line, maxlen=len(line))
        self._sensor_sample = sample


class LpvControllerSlave(ControllerSlave):
    """The LPV controller: a ρ-scheduled table; ρ from the measured θ (schedule = 0, the
    paper's ρ = |θ − θ_final|) or from the reference (schedule = 1, ρ = |θ_ref − θ_final|: no
    feedback path through the schedule, but a step reference gives ρ = 0 at once)."""

    MEASURED, REFERENCE = 0, 1
    variables = (
        *(
            dataclasses.replace(
                v, initial_depends=("theta_ref", "theta_final", "theta", "schedule")
            )
            if v.name == "rho"
            else v
            for v in CONTROLLER_IO
        ),
        Var(
            "schedule",
            "parameter",
            "Scheduling source: 0 measured theta (the paper), 1 reference theta_ref",
            None,
            0,
            kind=int,
        ),
    )

    def _error(self, theta_m: float) -> tuple[float, float]:
        source = self.theta_ref if self.schedule == self.REFERENCE else theta_m
        return self.theta_ref - theta_m, attitude_error(source, self.theta_final)

    def _problems(self) -> list[str]:
        problems = super()._problems()
        if self.schedule not in (self.MEASURED, self.REFERENCE):
            problems.append(f"parameter schedule = {self.schedule!r} must be 0 or 1")
        return problems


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

    def _start_mode(self, rho: float) -> None:
        self._mode = self.POINTING if rho < self.rho_switch else self.SLEWING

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
        e, rho = self._error(self._measure())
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
