"""The samples of a campaign: how each parameter varies (Distribution), the sample table drawn from
the seed (sample i from its index only), the scenario of a sample, and the check of the values
against the controller FMUs. The rules are in the docstring of campaign.spec."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import norm

from maglev_lpv.cosim.fmi import model_variables, typed_parameter
from maglev_lpv.cosim.scenario import Scenario

from ..errors import CampaignError, FmuError
from ..interface import CONTROLLER_FMUS, MAX_SENSOR_SEED
from .parameters import AUTHORITY, TABLES, ParameterName

GRID, RANDOM = ("grid",), ("uniform", "log_uniform", "normal", "choice")
KINDS = GRID + RANDOM
NOISE, SEED = "sensor.noise_deg", "sensor.seed"


@dataclass(frozen=True)
class Distribution:
    """How one parameter varies: `kind` in KINDS; `values` the grid or choice values, or the two
    numbers of uniform/log_uniform (low, high) and normal (mean, standard deviation); normal is
    truncated to [low, high]."""

    parameter: ParameterName
    kind: str
    values: tuple
    low: float = -math.inf
    high: float = math.inf

    @property
    def name(self) -> str:
        """The parameter's name as written (the results table's column)."""
        return self.parameter.text

    @property
    def is_grid(self) -> bool:
        return self.kind in GRID

    @property
    def dtype(self) -> type:
        """float, int, bool or str: the type of every value it gives."""
        return type(self.values[0]) if self.kind in ("grid", "choice") else float

    def possible(self) -> tuple:
        """Values to check against an FMU before any run: every grid/choice value, or the
        ends of the range."""
        if self.kind in ("grid", "choice"):
            return self.values
        if self.kind == "normal":
            return tuple(v for v in (self.low, self.high, self.values[0]) if math.isfinite(v))
        return self.values

    def draw(self, rng: np.random.Generator) -> object:
        """One random value (not for grids)."""
        a, *rest = self.values
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        if self.kind == "uniform":
            return float(rng.uniform(a, rest[0]))
        if self.kind == "log_uniform":
            return float(math.exp(rng.uniform(math.log(a), math.log(rest[0]))))
        lo, hi = norm.cdf((self.low - a) / rest[0]), norm.cdf((self.high - a) / rest[0])
        return float(a + rest[0] * norm.ppf(rng.uniform(lo, hi)))


@dataclass(frozen=True)
class Sample:
    """One row of the sample table: its index, a value per parameter and the noise seed."""

    index: int
    values: dict[str, object]
    sensor_seed: int


def sample_table(
    grid: Sequence[Distribution], random: Sequence[Distribution], samples: int, seed: int
) -> list[Sample]:
    """Every sample, in index order: the Cartesian product of the `grid` values (the last one
    fastest), `samples` draws of the `random` parameters (in this order) per grid point; sample
    i draws from PCG64 seeded with SeedSequence(seed, spawn_key=(i,)), its sensor noise seed
    from SeedSequence(seed, spawn_key=(i, 1))."""
    points = itertools.product(*(p.values for p in grid))
    table = []
    for g, point in enumerate(points):
        for r in range(samples):
            i = g * samples + r
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,)))
            values = {p.name: v for p, v in zip(grid, point, strict=True)}
            values |= {p.name: p.draw(rng) for p in random}
            state = np.random.SeedSequence(seed, spawn_key=(i, 1)).generate_state(1)
            table.append(Sample(i, values, int(state[0]) & MAX_SENSOR_SEED))
    return table


def sample_scenario(
    base: Scenario,
    controllers: tuple[str, ...],
    parameters: Sequence[Distribution],
    sample: Sample,
    noisy: bool,
) -> Scenario:
    """The scenario of `sample` (base with the sample's values; the noise seed the sample's
    if `noisy`), validated like a scenario file (ScenarioError)."""
    names = {p.name: p.parameter for p in parameters}
    tables: dict[str, dict[str, object]] = {group: {} for group in TABLES}
    if noisy:
        tables["sensor"]["seed"] = sample.sensor_seed
    own: dict[str, dict[str, object]] = {c: {} for c in controllers}
    top: dict[str, object] = {}
    for text, value in sample.values.items():
        name = names[text]
        if name.group in TABLES:
            tables[name.group][name.key] = value
        elif name.controllers(controllers):
            for c in name.controllers(controllers):
                own[c][name.key] = value
        elif name.text != AUTHORITY:
            top[name.key] = value
    if AUTHORITY in sample.values:
        nominal = base.plant_model().tau_max
        tables["plant"]["tau_max"] = float(sample.values[AUTHORITY]) * nominal
        for c in controllers:
            own[c].setdefault("tau_max", base.controller_fmu_parameters(c)["tau_max"])
    return base.with_overrides(**tables, controller_parameters=own, **top)


def check_fmu_parameters(
    source: str,
    fmus: Path,
    controllers: tuple[str, ...],
    parameters: Sequence[Distribution],
    sensor: dict,
    noisy: bool,
) -> None:
    """Every controller FMU parameter the campaign sets, with every value it may take, checked
    against the controller FMUs' modelDescription; the FMUs must have the sensor model when
    the campaign or the base scenario's `sensor` table use it. CampaignError naming the
    parameter otherwise (FmuError if an FMU cannot be read)."""
    variables = {c: model_variables(fmus / f"{CONTROLLER_FMUS[c]}.fmu") for c in controllers}
    checks = [(p.parameter, p.possible()) for p in parameters]
    given = {p.name for p in parameters}
    checks += [
        (ParameterName.parse(f"sensor.{k}"), ())
        for k in sorted(sensor)
        if f"sensor.{k}" not in given
    ]
    if noisy:
        checks.append((ParameterName.parse(SEED), ()))
    for name, values in checks:
        if name.group == "sensor":  # the FMUs must have the sensor model (values: the scenario)
            values = (0,)
        for c, key in name.fmu_parameters(controllers):
            for value in values:
                try:
                    typed_parameter(variables[c], f"{CONTROLLER_FMUS[c]}.fmu", key, value)
                except FmuError as e:
                    hint = " (FMUs without the sensor model: rebuild them)" * (
                        name.group == "sensor"
                    )
                    raise CampaignError(f"{source}: {name}: {e}{hint}") from None
