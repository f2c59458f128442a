"""The FMU variable table: one `Var` per variable with unit, description, start and dependencies,
and the unit definitions the modelDescription declares."""

from __future__ import annotations

import math
from dataclasses import dataclass

PARAMETERS_FILE = "parameters.json"
"""Resource with the parameter start values written by the builder (plant constants, reference)."""

# name -> (BaseUnit exponents, display units {name: factor})
UNITS: dict[str, tuple[dict[str, str], dict[str, float]]] = {
    "rad": ({"rad": "1"}, {"deg": 180.0 / math.pi}),
    "rad/s": ({"rad": "1", "s": "-1"}, {"deg/s": 180.0 / math.pi}),
    "N.m": ({"kg": "1", "m": "2", "s": "-2"}, {}),
    "kg.m2": ({"kg": "1", "m": "2"}, {}),
    "s": ({"s": "1"}, {}),
}


@dataclass(frozen=True)
class Var:
    """One FMU variable. causality: "parameter" | "input" | "output"; kind: float | bool | int.

    start None (parameters only): the value must come from the FMU's resources/parameters.json.
    depends: inputs an output depends on directly (feedthrough) during stepping;
    initial_depends: inputs and parameters it depends on in initialization mode.
    """

    name: str
    causality: str
    description: str
    unit: str | None = None
    start: float | bool | int | None = 0.0
    variability: str | None = None
    kind: type = float
    depends: tuple[str, ...] = ()
    initial_depends: tuple[str, ...] = ()

    @property
    def fmi_variability(self) -> str:
        """Explicit variability: parameters fixed unless tunable; signals continuous/discrete."""
        if self.variability is not None:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.kind is float else "discrete"
