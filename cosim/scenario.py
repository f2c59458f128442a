"""Scenario files (TOML): reference profile, timing, plant overrides and the controllers to run.

Format (all keys optional except ``controllers`` and ``[reference]``; units in the key names, plant
and controller parameters in SI under their FMU names)::

    description = "free text"
    controllers = ["lpv", "hinf_pointing", "hinf_slewing", "switching"]
    stop_time_s = 600.0            # simulated time [s]
    step_s = 0.1                   # communication step = controller sample time [s]
    anti_windup = false            # the controllers' anti-windup (all of them)

    [reference]
    profile = "ramp"               # "ramp" or "step"
    start_time_s = 20.0            # ramp start / step time [s]
    rate_deg_s = 1.0               # ramp slope [deg/s] (ramp only)
    start_deg = 0.0                # initial attitude [deg]
    final_deg = 180.0              # final attitude θ_final [deg]

    [plant]                        # MagLevPlant.fmu parameters [SI]
    disturbance_scale = 1.6        # also disturbance_sign (+1 as printed, -1 opposing the
                                   # slew), J, tau_max, tau_d0, tau_d1, theta0, omega0

    [sensor]                       # the attitude sensor in front of every controller
    bias_deg = 0.0                 # constant error [deg]
    noise_deg = 0.0                # standard deviation of the white noise per sample [deg]
    seed = 0                       # of the noise (0 to 2147483647)
    delay_steps = 0                # measurement delay [communication steps] (0 to 1000)

    [controller_parameters.switching]
    rho_switch = 0.35              # controller FMU parameters [SI], by FMU variable name
                                   # (numbers or true/false), e.g. lpv.schedule = 1

The plant starts at rest at the reference's start attitude unless ``theta0``/``omega0`` are given.
Every controller FMU gets the plant's ``tau_max`` (the anti-windup's limit) and ``anti_windup``.
The scenario's name is the file name without ``.toml``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev_lpv.design.plant import MagLevPlant
from maglev_lpv.errors import ParameterError, ScenarioError
from maglev_lpv.fields import Fields, read_toml, shipped_or_path
from maglev_lpv.interface import (
    CONTROLLER_FMUS,
    MAX_SENSOR_DELAY,
    MAX_SENSOR_SEED,
    PAPER_RAMP,
    PLANT_INITIAL_STATE,
    SENSOR_PARAMETERS,
)

SCENARIO_DIR = Path(__file__).parent / "scenarios"
"""The shipped scenario files."""

PROFILES = ("ramp", "step")
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_-]*"
MAX_STEPS = 10_000_000  # communication steps of one run
BYTES_PER_STEP = 280
"""Peak memory of a run per communication step [B]: the bus frames as bytes objects, their
join, the trajectory's columns and the CSV. Measured as the growth of the peak RSS of
`maglev-lpv simulate` (one controller, native FMUs) over a 10-step run: 255 B/step at 1e5
steps, 264 B/step at 1e6 (the signals alone are 64 B/step)."""


MAX_ANGLE_DEG = 36_000.0  # |angles| of a scenario [deg]: 100 turns
MAX_RATE_RAD_S = 100.0  # |initial rate| [rad/s]
TOP_KEYS = (
    "description",
    "controllers",
    "stop_time_s",
    "step_s",
    "anti_windup",
    "reference",
    "plant",
    "sensor",
    "controller_parameters",
)
SENSOR_KEYS = ("bias_deg", "noise_deg", "seed", "delay_steps")
"""[sensor] keys, in the order of interface.SENSOR_PARAMETERS (the controller FMU parameters)."""
REFERENCE_KEYS = ("profile", "start_time_s", "rate_deg_s", "start_deg", "final_deg")
PLANT_CONSTANTS = tuple(f.name for f in dataclasses.fields(MagLevPlant))
PLANT_KEYS = (*PLANT_CONSTANTS, *PLANT_INITIAL_STATE)


@dataclass(frozen=True)
class Reference:
    """Slew reference θ_ref(t) from `start` to `final` [rad]; ramp at `rate` [rad/s] or a step.

    The defaults are the paper's slew: 0 → 180° at 1 °/s from t = 20 s.
    """

    profile: str = "step" if PAPER_RAMP["step"] else "ramp"
    start_time: float = PAPER_RAMP["t_start"]  # [s]
    rate: float = PAPER_RAMP["rate"]  # [rad/s], > 0
    start: float = PAPER_RAMP["theta_start"]  # [rad]
    final: float = PAPER_RAMP["theta_end"]  # [rad]

    def theta_ref(self, t: float | np.ndarray) -> float | np.ndarray:
        """Reference attitude θ_ref(t) [rad] at time t [s]."""
        t = np.asarray(t, dtype=float)
        if self.profile == "step":
            out = np.where(t >= self.start_time, self.final, self.start)
        else:
            travel = np.clip(self.rate * (t - self.start_time), 0.0, abs(self.final - self.start))
            out = self.start + math.copysign(1.0, self.final - self.start) * travel
        return out if out.ndim else float(out)

    def fmu_parameters(self) -> dict[str, float | bool]:
        """SlewReference FMU parameters [SI]."""
        return {
            "t_start": self.start_time,
            "rate": self.rate,
            "theta_start": self.start,
            "theta_end": self.final,
            "step": self.profile == "step",
        }

    def to_toml(self) -> dict[str, object]:
        """The [reference] table of a scenario file (degrees, as the file has them)."""
        return {
            "profile": self.profile,
            "start_time_s": self.start_time,
            "rate_deg_s": math.degrees(self.rate),
            "start_deg": math.degrees(self.start),
            "final_deg": math.degrees(self.final),
        }


@dataclass(frozen=True)
class Scenario:
    """One scenario: a reference, timing, plant parameters and the controllers to run."""

    name: str
    controllers: tuple[str, ...]
    reference: Reference = field(default_factory=Reference)
    stop_time: float = 600.0  # [s]
    step: float = 0.1  # [s]
    plant: dict[str, float] = field(default_factory=dict)  # MagLevPlant.fmu parameters [SI]
    sensor: dict[str, float | int] = field(default_factory=dict)  # [sensor] keys as in a file
    controller_parameters: dict[str, dict[str, float | bool]] = field(default_factory=dict)
    description: str = ""
    anti_windup: bool = False  # the anti-windup of every controller FMU
    sha256: str = ""  # of the scenario file it was read from ("" if none)

    @property
    def fingerprint(self) -> str:
        """SHA-256 of the scenario file, or of its canonical content if it has none."""
        if self.sha256:
            return self.sha256
        canonical = json.dumps(self.to_toml(), sort_keys=True).encode()
        return hashlib.sha256(canonical).hexdigest()

    @property
    def n_steps(self) -> int:
        """Number of communication steps from 0 to stop_time."""
        return round(self.stop_time / self.step)

    @property
    def disturbance_scale(self) -> float:
        """Disturbance scale factor s of this scenario."""
        return self.plant_model().disturbance_scale

    def plant_model(self) -> MagLevPlant:
        """The plant constants of this scenario (defaults from design.plant, then overrides)."""
        return MagLevPlant(**{k: v for k, v in self.plant.items() if k in PLANT_CONSTANTS})

    @property
    def theta0(self) -> float:
        """Initial attitude [rad]."""
        return self.plant.get("theta0", self.reference.start)

    @property
    def omega0(self) -> float:
        """Initial rate [rad/s]."""
        return self.plant.get("omega0", 0.0)

    @property
    def disturbance_sign(self) -> float:
        """Disturbance direction σ: +1 as printed in the paper, −1 opposing the slew."""
        return self.plant_model().disturbance_sign

    def on_plant(self, constants: dict[str, float]) -> Scenario:
        """A copy whose plant constants not given in the scenario are `constants` (e.g. those
        of the designed plant an FMU set carries) instead of design.plant's defaults; its
        fingerprint stays that of the scenario as given."""
        base = {k: float(v) for k, v in constants.items() if k in PLANT_CONSTANTS}
        return dataclasses.replace(self, plant={**base, **self.plant}, sha256=self.fingerprint)

    def plant_parameters(self) -> dict[str, float]:
        """All MagLevPlant.fmu parameters for this scenario [SI]."""
        return {**self.plant_model().to_dict(), "theta0": self.theta0, "omega0": self.omega0}

    def sensor_parameters(self) -> dict[str, float | int]:
        """The [sensor] keys given, as controller FMU parameters (rad, steps)."""
        fmu = dict(zip(SENSOR_KEYS, SENSOR_PARAMETERS, strict=True))
        return {
            fmu[k]: math.radians(v) if k.endswith("_deg") else v for k, v in self.sensor.items()
        }

    def controller_fmu_parameters(self, controller: str) -> dict[str, float | bool]:
        """The parameters of `controller`'s FMU [SI]: the plant's tau_max, anti_windup, the
        sensor, then the scenario's own controller_parameters."""
        return {
            "tau_max": self.plant_model().tau_max,
            "anti_windup": self.anti_windup,
            **self.sensor_parameters(),
            **self.controller_parameters.get(controller, {}),
        }

    def to_toml(self) -> dict[str, object]:
        """The scenario as the dict of a scenario file (parse_scenario(to_toml()) == self)."""
        return {
            "description": self.description,
            "controllers": list(self.controllers),
            "stop_time_s": self.stop_time,
            "step_s": self.step,
            "anti_windup": self.anti_windup,
            "reference": self.reference.to_toml(),
            "plant": dict(self.plant),
            "sensor": dict(self.sensor),
            "controller_parameters": {c: dict(p) for c, p in self.controller_parameters.items()},
        }

    def with_overrides(self, **overrides: object) -> Scenario:
        """A copy with scenario-file keys replaced and validated like a file.

        Keys as in a scenario file (stop_time_s, step_s, controllers, description); the tables
        reference, plant, sensor and controller_parameters are merged key by key. Example:
        ``s.with_overrides(stop_time_s=60, plant={"disturbance_scale": 1.6})``.
        """
        d = self.to_toml()
        for key, value in overrides.items():
            if key not in TOP_KEYS:
                raise ScenarioError(
                    f"{self.name}: unknown override {key!r}: allowed {', '.join(TOP_KEYS)}"
                )
            if key in ("reference", "plant", "sensor") and isinstance(value, dict):
                d[key] = {**d[key], **value}
            elif key == "controller_parameters" and isinstance(value, dict):
                merged = dict(d[key])
                for c, p in value.items():
                    merged[c] = {**merged.get(c, {}), **p} if isinstance(p, dict) else p
                d[key] = merged
            else:
                d[key] = value
        return parse_scenario(d, self.name, f"{self.name} (with overrides)")


DEFAULTS = Scenario("defaults", ("lpv",))
"""A scenario with every default; the parser takes its defaults from here."""


def _sensor(f: Fields, d: dict) -> dict[str, float | int]:
    f.keys("sensor", d, SENSOR_KEYS)
    sensor: dict[str, float | int] = {}
    for key, value in d.items():
        if key == "seed":
            sensor[key] = f.integer("sensor.seed", value, 0, MAX_SENSOR_SEED)
        elif key == "delay_steps":
            sensor[key] = f.integer("sensor.delay_steps", value, 0, MAX_SENSOR_DELAY)
        else:
            sensor[key] = x = f.number(f"sensor.{key}", value)
            if key == "noise_deg" and x < 0:
                f.fail("sensor.noise_deg", x, "a finite number ≥ 0")
            if abs(x) > MAX_ANGLE_DEG:
                f.fail(f"sensor.{key}", x, f"|{key}| ≤ {MAX_ANGLE_DEG:g}")
    return sensor


def _reference(f: Fields, d: dict) -> Reference:
    f.keys("reference", d, REFERENCE_KEYS)
    profile = d.get("profile", Reference.profile)
    if profile not in PROFILES:
        f.fail("reference.profile", profile, " or ".join(repr(p) for p in PROFILES))
    if "final_deg" not in d:
        f.fail("reference.final_deg", None, "a finite number (required)")
    num = {k: f.number(f"reference.{k}", d[k]) for k in REFERENCE_KEYS[1:] if k in d}
    for k in ("start_deg", "final_deg"):
        if abs(num.get(k, 0.0)) > MAX_ANGLE_DEG:
            f.fail(f"reference.{k}", num[k], f"|{k}| ≤ {MAX_ANGLE_DEG:g}")
    if "rate_deg_s" in num:
        f.number("reference.rate_deg_s", num["rate_deg_s"], positive=True)
    if num.get("start_time_s", 0.0) < 0:
        f.fail("reference.start_time_s", num["start_time_s"], "a finite number ≥ 0")
    default = Reference()
    return Reference(
        profile=profile,
        start_time=num.get("start_time_s", default.start_time),
        rate=math.radians(num["rate_deg_s"]) if "rate_deg_s" in num else default.rate,
        start=math.radians(num["start_deg"]) if "start_deg" in num else default.start,
        final=math.radians(num["final_deg"]),
    )


def check_name(name: str, source: str) -> str:
    """A scenario name, which becomes a folder name of the results: NAME_PATTERN only."""
    if not (isinstance(name, str) and re.fullmatch(NAME_PATTERN, name)):
        raise ScenarioError(
            f"{source}: scenario name {name!r} is invalid: allowed letters, digits, '_' and '-' "
            "(it names the results folder; the file name without .toml)"
        )
    return name


def run_bytes(n_steps: int) -> int:
    """The memory a run of `n_steps` communication steps takes beyond the program's [B]."""
    return n_steps * BYTES_PER_STEP


def parse_scenario(d: dict, name: str, source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as a dict (parsed TOML); `source` names it in error messages."""
    check_name(name, source)
    f = Fields(source, ScenarioError)
    f.keys("", d, TOP_KEYS)
    controllers = f.subset(
        "controllers", d.get("controllers"), tuple(CONTROLLER_FMUS), "controller"
    )
    stop = f.number("stop_time_s", d.get("stop_time_s", DEFAULTS.stop_time), positive=True)
    step = f.number("step_s", d.get("step_s", DEFAULTS.step), positive=True)
    if step > stop or abs(stop / step - round(stop / step)) > 1e-9 * stop / step:
        f.fail("step_s", step, f"a divisor of stop_time_s = {stop} that is ≤ it")
    if stop / step > MAX_STEPS:
        f.fail(
            "stop_time_s",
            stop,
            f"at most {MAX_STEPS:.0e} steps of step_s = {step} "
            f"(a run of that many takes about {run_bytes(MAX_STEPS) / 2**30:.1f} GiB of memory)",
        )
    reference = _reference(f, f.table("reference", d.get("reference")))
    plant = f.table("plant", d.get("plant", {}))
    f.keys("plant", plant, PLANT_KEYS)
    plant = {k: f.number(f"plant.{k}", v) for k, v in plant.items()}
    for key, limit in (("theta0", math.radians(MAX_ANGLE_DEG)), ("omega0", MAX_RATE_RAD_S)):
        if abs(plant.get(key, 0.0)) > limit:
            f.fail(f"plant.{key}", plant[key], f"|{key}| ≤ {limit:g} (SI)")
    sensor = _sensor(f, f.table("sensor", d.get("sensor", {})))
    params = f.table("controller_parameters", d.get("controller_parameters", {}))
    f.keys("controller_parameters", params, tuple(CONTROLLER_FMUS))
    params = {
        c: {
            k: f.number_or_bool(f"controller_parameters.{c}.{k}", v)
            for k, v in f.table(f"controller_parameters.{c}", p).items()
        }
        for c, p in params.items()
    }
    for c in params:
        if c not in controllers:
            f.fail(
                f"controller_parameters.{c}",
                params[c],
                f"parameters of the controllers the scenario runs ({', '.join(controllers)})",
            )
    scenario = Scenario(
        name=name,
        controllers=tuple(controllers),
        reference=reference,
        stop_time=stop,
        step=step,
        plant=plant,
        sensor=sensor,
        controller_parameters=params,
        anti_windup=f.boolean("anti_windup", d.get("anti_windup", DEFAULTS.anti_windup)),
        description=f.string("description", d.get("description", "")),
    )
    try:
        scenario.plant_model()
    except ParameterError as e:
        raise ScenarioError(f"{source}: plant.{e}") from None
    return scenario


def load_scenario(path: Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    d, raw = read_toml(path)
    scenario = parse_scenario(d, Path(path).stem, str(path))
    return dataclasses.replace(scenario, sha256=hashlib.sha256(raw).hexdigest())


def shipped_scenarios() -> list[Path]:
    """The scenario files shipped in cosim/scenarios/, sorted by name."""
    return sorted(SCENARIO_DIR.glob("*.toml"))


def scenario_names() -> list[str]:
    """Names of the shipped scenarios (file names without .toml), sorted."""
    return [p.stem for p in shipped_scenarios()]


def resolve_scenario(scenario: Scenario | str | Path) -> Scenario:
    """A Scenario from a Scenario, a scenario file path, or the name of a shipped scenario."""
    if isinstance(scenario, Scenario):
        return scenario
    return load_scenario(shipped_or_path(scenario, SCENARIO_DIR))
