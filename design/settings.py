"""The paper's design settings in one place: the API, the command line, the paper job, the
benchmarks and the tests take their defaults from PAPER_DESIGN."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Structure = Literal["Y_const", "X_const", "both"]
STRUCTURES: tuple[Structure, ...] = ("both", "X_const", "Y_const")


@dataclass(frozen=True)
class DesignSettings:
    """Settings of the LTI and LPV syntheses (SI units).

    nu: rate bound |ρ̇| ≤ ν of the LPV synthesis and certificate [rad/s] (paper: 0.1 °/s);
    grid_points: LPV synthesis grid over [ρ_p, ρ_a] (paper: 20); structure: which LPV storage
    functions vary with ρ (see design.lmi); backoff: LPV γ = backoff·γ_opt before the controller
    is built; lti_backoff: the same for the LTI H∞ controllers; table_points: entries of the
    shipped LPV controller table; dense_factor: the checks run on a grid dense_factor× denser than
    the synthesis grid; check_tolerance: certificate and frozen norms must stay ≤ this·γ.
    """

    nu: float = math.radians(0.1)
    grid_points: int = 20
    structure: Structure = "both"
    backoff: float = 1.05
    lti_backoff: float = 1.02
    table_points: int = 361
    dense_factor: int = 10
    check_tolerance: float = 1.05

    @property
    def nu_deg_s(self) -> float:
        """The rate bound in deg/s."""
        return math.degrees(self.nu)


PAPER_DESIGN = DesignSettings()
"""The paper's design: ν = 0.1 °/s, 20 grid points, both storage functions varying."""
