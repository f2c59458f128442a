"""What the FMUs are, for both builders (pythonfmu_build, native): one FmuSpec per FMU (model
name, runtime slave class, resources) and the strict check of the controller files they carry.

The plant FMU's parameters (J, tau_max, the disturbance) and the controllers' tau_max are the
design's: those of the design file next to the controller files (design.toml, written by
`maglev-lpv design`), checked like any design file, or the paper's (design.plant.NOMINAL_PLANT)
if there is none. Every FMU carries that design.toml in its resources/."""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev_lpv.design.analysis import feedback_poles
from maglev_lpv.design.artifacts import ControllerTable, read_controller
from maglev_lpv.design.designfile import DESIGN_FILE_NAME, design_text
from maglev_lpv.design.plant import NOMINAL_PLANT, MagLevPlant
from maglev_lpv.errors import ParameterError
from maglev_lpv.interface import (
    CONTROLLER_DATA,
    CONTROLLER_FMUS,
    PAPER_RAMP,
    PLANT_FMU,
    REFERENCE_FMU,
)

log = logging.getLogger(__name__)

LPV_FILE, POINTING_FILE, SLEWING_FILE = "lpv.json", "hinf_pointing.json", "hinf_slewing.json"


def data_files(controller: str) -> tuple[str, ...]:
    """The controller JSON files the FMU of `controller` carries (interface.CONTROLLER_DATA)."""
    return tuple(f"{name}.json" for name in CONTROLLER_DATA[controller])


@dataclass(frozen=True)
class FmuSpec:
    """One FMU: model name (= modelIdentifier), runtime slave class, resources."""

    name: str
    slave: str  # "module.Class" in the runtime package
    description: str
    controller_files: tuple[str, ...] = ()
    parameters: dict[str, float | bool] = field(default_factory=dict)
    resource_files: tuple[str, ...] = ()  # other files of the controllers folder it carries


def check_controller(path: Path, plant: MagLevPlant = NOMINAL_PLANT) -> ControllerTable:
    """Read a controller file strictly (design.artifacts.read_controller) and check that it
    stabilizes the plant's linear loop at every table entry and between entries (midpoints, as
    the FMU interpolates); ParameterError names the file and the ρ where it does not."""
    table = read_controller(path)
    rho = (
        table.rho
        if table.rho.size == 1
        else np.sort(np.r_[table.rho, 0.5 * (table.rho[1:] + table.rho[:-1])])
    )
    for r in rho:
        worst = float(np.max(feedback_poles(plant, table.at(r)).real))
        if not worst < 0:
            raise ParameterError(
                f"{path}: the loop with the plant is unstable at ρ = {math.degrees(r):.4g}° "
                f"(closed-loop pole real part {worst:.3g} 1/s): allowed stabilizing controllers"
            )
    return table


def design_plant(controllers_dir: Path) -> tuple[MagLevPlant, tuple[str, ...]]:
    """(the plant of the design file in `controllers_dir`, (its name,)), or (the paper's plant,
    ()) if the folder has none; ParameterError if the file is not a valid design file."""
    path = Path(controllers_dir) / DESIGN_FILE_NAME
    if not path.is_file():
        return NOMINAL_PLANT, ()
    return MagLevPlant(**design_text(path.read_text(), str(path)).plant), (DESIGN_FILE_NAME,)


def fmu_specs(controllers_dir: Path) -> list[FmuSpec]:
    """The FMUs to build from `controllers_dir`; LpvController only if lpv.json exists.

    The plant's parameters are the design's (design_plant); the controllers' tau_max (the
    anti-windup's limit) starts at its thruster limit.
    """
    controllers_dir = Path(controllers_dir)
    plant, extra = design_plant(controllers_dir)
    limit = {"tau_max": plant.tau_max}
    missing = [f for f in (POINTING_FILE, SLEWING_FILE) if not (controllers_dir / f).is_file()]
    if missing:
        raise ParameterError(
            f"controller file(s) {', '.join(missing)} not found in "
            f"{controllers_dir} (run `maglev-lpv design` first)"
        )
    specs = [
        FmuSpec(
            PLANT_FMU,
            "plant.PlantSlave",
            "MagLev CubeSat testbed plant: J*theta'' = sat(tau_cmd) + tau_d(theta)",
            parameters=plant.to_dict(),
        ),
        FmuSpec(
            CONTROLLER_FMUS["hinf_pointing"],
            "controllers.ControllerSlave",
            "H-infinity pointing controller (LTI), exact ZOH per communication step",
            data_files("hinf_pointing"),
            limit,
        ),
        FmuSpec(
            CONTROLLER_FMUS["hinf_slewing"],
            "controllers.ControllerSlave",
            "H-infinity slewing controller (LTI), exact ZOH per communication step",
            data_files("hinf_slewing"),
            limit,
        ),
        FmuSpec(
            CONTROLLER_FMUS["switching"],
            "controllers.SwitchingControllerSlave",
            "Switching baseline: H-infinity slewing controller, pointing below rho_switch",
            data_files("switching"),
            limit,
        ),
        FmuSpec(
            REFERENCE_FMU,
            "reference.SlewReferenceSlave",
            "Slew reference: ramp or step from theta_start to theta_end",
            parameters=dict(PAPER_RAMP),
        ),
    ]
    specs = [dataclasses.replace(spec, resource_files=extra) for spec in specs]
    if (controllers_dir / LPV_FILE).is_file():
        specs.insert(
            1,
            FmuSpec(
                CONTROLLER_FMUS["lpv"],
                "controllers.LpvControllerSlave",
                "LPV controller scheduled on rho = |theta - theta_final|, "
                "exact ZOH per communication step",
                data_files("lpv"),
                limit,
                extra,
            ),
        )
    return specs


def checked_specs(controllers_dir: Path) -> list[FmuSpec]:
    """fmu_specs with every controller file they carry checked (check_controller), before a
    builder writes anything; LpvController skipped with a message if lpv.json is missing."""
    controllers_dir = Path(controllers_dir)
    specs = fmu_specs(controllers_dir)
    plant, _ = design_plant(controllers_dir)
    for name in sorted({f for s in specs for f in s.controller_files}):
        check_controller(controllers_dir / name, plant)
    if all(s.name != CONTROLLER_FMUS["lpv"] for s in specs):
        log.warning(
            "skipping %s: %s not found in %s (run the LPV synthesis first)",
            CONTROLLER_FMUS["lpv"],
            LPV_FILE,
            controllers_dir,
        )
    return specs
