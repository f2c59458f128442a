"""A design as objects: DesignSpec (plant, weights, settings, margin requirements) from a design
file (design.designfile), what design_controllers, `maglev-lpv design FILE` and the paper job
run."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from maglev_lpv.errors import ParameterError

from .designfile import POINTS, DesignFile, paper_file, read_design
from .plant import MagLevPlant
from .settings import DesignSettings
from .weights import DesignPoint, ScheduledWeights


@dataclass(frozen=True)
class DesignSpec:
    """One design: its file and the objects the synthesis takes (SI)."""

    file: DesignFile
    plant: MagLevPlant
    weights: ScheduledWeights
    settings: DesignSettings

    def weights_for(self, tau_max: float) -> ScheduledWeights:
        """The file's weights with R_eu for another thruster limit `tau_max` [N·m] (R_eu is
        set in the file per τ_max)."""
        points = [DesignPoint(**self.file.point(name, tau_max)) for name in POINTS]
        return ScheduledWeights(*points, **self.file.schedule)

    @property
    def checks(self) -> dict[str, float]:
        """The margin requirements (reported, not enforced): min_pm_deg, min_gm_db."""
        return self.file.checks


def design_spec(f: DesignFile) -> DesignSpec:
    """The objects of a checked design file. Their own checks passed already in the file's
    (stricter) ones; a ParameterError here would name the file."""
    try:
        plant = MagLevPlant(**f.plant)
        points = [DesignPoint(**f.point(name)) for name in POINTS]
        weights = ScheduledWeights(*points, **f.schedule)
        settings = DesignSettings(**f.synthesis)
    except ParameterError as e:
        raise ParameterError(f"{f.source}: {e}") from None
    return DesignSpec(f, plant, weights, settings)


def load_design(design: str | Path | DesignSpec | None = None) -> DesignSpec:
    """A DesignSpec from a design file (a path or the name of a shipped design), a DesignSpec
    (returned as it is) or None (the shipped paper.toml)."""
    if isinstance(design, DesignSpec):
        return design
    if design is None:
        return design_spec(paper_file())
    if not isinstance(design, str | Path):
        raise ParameterError(
            f"design = {design!r} is invalid: allowed a design file path, the name of a shipped "
            "design, a DesignSpec or None (the paper's)"
        )
    return design_spec(read_design(design))
