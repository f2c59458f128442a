"""The slew reference FMU: θ_ref(t), a ramp or a step, and θ_final."""

from __future__ import annotations

import math
from typing import Any

from .base import SlaveBase
from .variables import Var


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
