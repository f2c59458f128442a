"""The design settings: the API, the command line, the paper job, the benchmarks and the tests
take their defaults from PAPER_DESIGN, the [synthesis] of the shipped designs/paper.toml (read on
first use: design.designfile checks its names against BASES, STRUCTURES and REPRESENTATIONS)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Structure = Literal["Y_const", "X_const", "both"]
STRUCTURES: tuple[Structure, ...] = ("both", "X_const", "Y_const")
Representation = Literal["grid", "dense"]
REPRESENTATIONS: tuple[Representation, ...] = ("grid", "dense")
BasisName = Literal["paper", "quartic", "sigma"]
# the storage functions' bases by name: (variable, powers of it); variable "r" = ρ/ρ_a or
# "sigma" = σ(ρ), the weights' own tanh blend (0 at ρ_p, 1 at ρ_a)
BASES: dict[BasisName, tuple[Literal["r", "sigma"], tuple[int, ...]]] = {
    "paper": ("r", (0, 2, 4)),  # the paper's p0 + p1 ρ² + p2 ρ⁴
    "quartic": ("r", (0, 1, 2, 3, 4)),  # the full quartic
    "sigma": ("sigma", (0, 1, 2)),  # {1, σ, σ²}: shaped like the weights' schedule
}


@dataclass(frozen=True)
class DesignSettings:
    """Settings of the LTI and LPV syntheses (SI units).

    nu: rate bound |ρ̇| ≤ ν of the LPV synthesis and certificate [rad/s] (paper: 0.1 °/s);
    grid_points: LPV synthesis grid over [ρ_p, ρ_a] (paper: 20); structure: which LPV storage
    functions vary with ρ (see design.lmi); basis: the storage functions' basis, a name in BASES
    (the paper's {1, r², r⁴}, r = ρ/ρ_a; the full quartic; {1, σ, σ²} of the weights' blend);
    backoff: LPV γ = backoff·γ_opt before the controller
    is built; lti_backoff: the same for the LTI H∞ controllers; representation: the shipped LPV
    controller table, "grid" (the controller at the synthesis grid points, linear in ρ between
    them, as a grid-based LPVTools controller) or "dense" (the reconstruction formula at
    table_points ρ); check_points: the frozen checks (H∞ norms, poles, margins) run on this many
    evenly spaced ρ; check_tolerance: certificate and frozen norms must stay ≤
    check_tolerance·γ.
    """

    nu: float
    grid_points: int
    structure: Structure
    basis: BasisName
    backoff: float
    lti_backoff: float
    # "grid" (the paper's): measured better in the time domain in both disturbance directions
    # (τ_d opposing, 1.6×: overshoot 12.1 % and inside 1° at 510 s, where the 361-entry formula
    # table never reaches 180°) and on its frozen checks (max frozen norm 1.46 vs 1.59, min PM
    # 36.4° vs 35.2°)
    representation: Representation
    table_points: int = 361
    check_points: int = 400
    check_tolerance: float = 1.05

    @property
    def nu_deg_s(self) -> float:
        """The rate bound in deg/s."""
        return math.degrees(self.nu)


PAPER_DESIGN: DesignSettings  # provided by __getattr__


def __getattr__(name: str) -> object:
    """PAPER_DESIGN: the paper's design, ν = 0.1 °/s, 20 grid points, both storage functions
    varying (the [synthesis] of designs/paper.toml; read when first asked for, since the file's
    checks need this module's names)."""
    if name == "PAPER_DESIGN":
        from .designfile import paper_file

        globals()[name] = value = DesignSettings(**paper_file().synthesis)
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
