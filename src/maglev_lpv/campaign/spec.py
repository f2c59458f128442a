"""Campaign files (TOML): the base scenario, controllers, parameters to vary, samples, seed and the
success criterion, validated as a whole before any run (the samples: campaign.samples).

Format (every key optional except ``scenario`` and ``[parameters]``)::

    description = "free text"
    scenario = "paper_ramp_nominal"  # shipped scenario name, or a .toml path (relative to here)
    controllers = ["lpv", "switching"]  # default: the scenario's
    samples = 100                    # random draws per grid point (default 1; > 1 needs a random
                                     # parameter)
    seed = 1                         # of the sample table and the per-run sensor noise seeds

    [overrides]                      # scenario-file keys for every run (as `simulate`'s overrides)
    stop_time_s = 300.0

    [success]                        # a run succeeds when it does not fail (no FMU discard or
    band_deg = 1.0                   # error) and |θ − θ_final| stays inside band_deg from by_s
    by_s = 500.0                     # [s] on (default: the stop time); optionally
    max_overshoot_deg = 20.0         # overshoot beyond θ_final at most this [deg]

    [parameters]                     # name = distribution; names are scenario-file keys:
    plant.disturbance_scale = { grid = { start = 0.0, stop = 2.0, count = 21 } }
    plant.disturbance_sign = { grid = [1.0, -1.0] }
    plant.J = { normal = [0.006, 0.0006], min = 0.003 }     # mean, std [SI]; truncated to min/max
    thruster_authority = { uniform = [0.7, 1.0] }           # low, high
    sensor.noise_deg = { log_uniform = [0.001, 0.1] }       # the scenario's [sensor] keys
    sensor.delay_steps = { choice = [0, 1, 2] }             # (integers stay integers)
    controllers.anti_windup = { choice = [false, true] }    # every controller FMU [SI]
    controller_parameters.lpv.schedule = { choice = [0, 1] }   # one controller FMU
    reference.profile = { choice = ["ramp", "step"] }
    step_s = { choice = [0.05, 0.1] }

Parameter names (campaign.parameters): ``stop_time_s``, ``step_s``, ``anti_windup``,
``reference.<key>``, ``plant.<key>`` and ``sensor.<key>`` (the scenario file's keys and units;
the sensor model of the controller FMUs), ``controllers.<FMU parameter>`` (every controller of
the campaign), ``controller_parameters.<controller>.<FMU parameter>`` (one), and
the derived ``thruster_authority``: the plant's ``tau_max`` = factor × the base scenario's, while
the controllers' ``tau_max`` (their anti-windup limit) keeps the base value (the controllers do
not know the factor; ``plant.tau_max`` instead changes both, a known thruster).

Samples: the grid parameters span a Cartesian product (in file order, the last one fastest);
each grid point gets `samples` draws of the random parameters (uniform, log_uniform, normal,
choice). Sample i draws from numpy's PCG64 seeded with SeedSequence(seed, spawn_key=(i,)), the
parameters in name order; its sensor noise seed (the scenario's sensor.seed, unless the campaign
varies that itself) comes from SeedSequence(seed, spawn_key=(i, 1)) and is used whenever a run
has sensor noise. The table depends on the file only, never on the workers. Every controller
runs every sample (with the same noise seed: common random numbers).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import norm

from maglev_lpv.cosim.scenario import Scenario, parse_scenario, resolve_scenario

from ..errors import CampaignError, ScenarioError
from ..fields import Fields, read_toml, shipped_or_path
from ..interface import CONTROLLER_FMUS
from .parameters import AUTHORITY, ParameterName
from .samples import (
    KINDS,
    NOISE,
    SEED,
    Distribution,
    Sample,
    check_fmu_parameters,
    sample_scenario,
    sample_table,
)

CAMPAIGN_DIR = Path(__file__).parent / "campaigns"
"""The shipped campaign files."""

TOP_KEYS = (
    "description",
    "scenario",
    "controllers",
    "samples",
    "seed",
    "overrides",
    "success",
    "parameters",
)
SUCCESS_KEYS = ("band_deg", "by_s", "max_overshoot_deg")
DISTRIBUTION_KEYS = (*KINDS, "min", "max")
MAX_RUNS = 1_000_000
MAX_SEED = 2**63 - 1


def _values(f: Fields, key: str, value: object) -> tuple:
    """A non-empty list of integers, numbers (floats if any is one), booleans or strings."""
    if not (isinstance(value, list) and value):
        f.fail(key, value, "a non-empty list of numbers, true/false or strings")
    kinds = {
        float if isinstance(v, int | float) and not isinstance(v, bool) else type(v) for v in value
    }
    if len(kinds) > 1 or not kinds <= {float, bool, str}:
        f.fail(key, value, "values of one kind (numbers, true/false or strings)")
    if kinds == {float}:
        values = tuple(f.number(key, v) for v in value)
        return tuple(int(v) for v in value) if all(isinstance(v, int) for v in value) else values
    return tuple(value)


def _pair(f: Fields, key: str, value: object) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2):
        f.fail(key, value, "two numbers [a, b]")
    return f.number(key, value[0]), f.number(key, value[1])


def parse_distribution(f: Fields, name: ParameterName, d: dict) -> Distribution:
    """One [parameters] entry; `name` the parameter (for messages: parameters.<name>)."""
    key = f"parameters.{name}"
    f.keys(key, d, DISTRIBUTION_KEYS)
    kinds = [k for k in KINDS if k in d]
    if len(kinds) != 1:
        f.fail(key, d, f"exactly one of {', '.join(KINDS)}")
    kind = kinds[0]
    value, where = d[kind], f"{key}.{kind}"
    bounds = {b: f.number(f"{key}.{b}", d[b]) for b in ("min", "max") if b in d}
    if bounds and kind != "normal":
        f.fail(f"{key}.{next(iter(bounds))}", bounds, "min/max only with normal")
    if kind == "grid" and isinstance(value, dict):
        f.keys(where, value, ("start", "stop", "count"))
        if set(value) != {"start", "stop", "count"}:
            f.fail(where, value, "{ start = a, stop = b, count = n } or a list")
        start, stop = (f.number(f"{where}.{k}", value[k]) for k in ("start", "stop"))
        count = f.integer(f"{where}.count", value["count"], 2, MAX_RUNS)
        values = tuple(float(v) for v in np.linspace(start, stop, count))
    elif kind in ("grid", "choice"):
        values = _values(f, where, value)
    else:
        values = _pair(f, where, value)
        a, b = values
        if kind == "uniform" and not a < b:
            f.fail(where, list(values), "[low, high] with low < high")
        if kind == "log_uniform" and not 0 < a < b:
            f.fail(where, list(values), "[low, high] with 0 < low < high")
        if kind == "normal" and not b > 0:
            f.fail(where, list(values), "[mean, std] with std > 0")
    low, high = bounds.get("min", -math.inf), bounds.get("max", math.inf)
    if kind == "normal":
        mean, std = values
        if not low < high:
            f.fail(f"{key}.max", high, f"> min = {low}")
        if norm.cdf((high - mean) / std) - norm.cdf((low - mean) / std) < 1e-6:
            f.fail(key, d, "min/max that keep more than 1e-6 of the normal distribution")
    return Distribution(name, kind, values, low, high)


def _flatten(f: Fields, table: dict, prefix: str = "") -> dict[str, dict]:
    """[parameters] as {dotted name: distribution table}: a table with a distribution kind is
    an entry, any other table a level of the name (TOML's dotted keys)."""
    out: dict[str, dict] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if not isinstance(value, dict):
            f.fail(f"parameters.{name}", value, f"a table with one of {', '.join(KINDS)}")
        if any(k in value for k in KINDS) or not any(isinstance(v, dict) for v in value.values()):
            entries = {name: value}  # a distribution (parse_distribution names a wrong key)
        else:
            entries = _flatten(f, value, f"{name}.")
        for dotted, entry in entries.items():
            if dotted in out:  # "plant.J" (quoted) and plant.J (dotted): two TOML keys, one name
                f.fail(f"parameters.{dotted}", entry, "one entry per parameter (given twice)")
            out[dotted] = entry
    return out


@dataclass(frozen=True)
class Success:
    """The success criterion: no failure, |θ − θ_final| ≤ band_deg [deg] from by_s [s] (None:
    the stop time) on, overshoot ≤ max_overshoot_deg [deg] (None: any)."""

    band_deg: float = 1.0
    by_s: float | None = None
    max_overshoot_deg: float | None = None

    def judge(self, settle_s: float | None, overshoot_deg: float, stop_time: float) -> bool:
        """Whether a finished run succeeded: its settling time into the band [s] (None: it
        ends outside), its overshoot [deg] and its stop time [s]."""
        by = stop_time if self.by_s is None else self.by_s
        within = self.max_overshoot_deg is None or overshoot_deg <= self.max_overshoot_deg
        return settle_s is not None and settle_s <= by and within

    def describe(self) -> str:
        by = "the end of the run" if self.by_s is None else f"{self.by_s:g} s"
        extra = (
            "" if self.max_overshoot_deg is None else f", overshoot ≤ {self.max_overshoot_deg:g}°"
        )
        return f"inside {self.band_deg:g}° of θ_final from {by} on{extra}, and no failure"


def _success(f: Fields, d: dict) -> Success:
    f.keys("success", d, SUCCESS_KEYS)
    got = {k: f.number(f"success.{k}", v) for k, v in d.items()}
    for k, v in got.items():
        if not v > 0:
            f.fail(f"success.{k}", v, "a finite number > 0")
    return Success(**got)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file (see the module docstring)."""

    name: str
    base: Scenario  # the base scenario with the overrides and the campaign's controllers
    controllers: tuple[str, ...]
    parameters: tuple[Distribution, ...]
    samples: int  # random draws per grid point
    seed: int
    success: Success
    description: str = ""
    sha256: str = ""  # of the campaign file
    source: str = "<campaign>"

    @property
    def grid(self) -> tuple[Distribution, ...]:
        return tuple(p for p in self.parameters if p.is_grid)

    @property
    def random(self) -> tuple[Distribution, ...]:
        return tuple(sorted((p for p in self.parameters if not p.is_grid), key=lambda p: p.name))

    @property
    def n_samples(self) -> int:
        return math.prod(len(p.values) for p in self.grid) * self.samples

    @property
    def n_runs(self) -> int:
        return self.n_samples * len(self.controllers)

    @property
    def noisy(self) -> bool:
        """Whether the runs have sensor noise and the campaign does not set their seed itself
        (then each sample's noise seed is its sensor.seed)."""
        names = {p.name for p in self.parameters}
        noise = NOISE in names or self.base.sensor.get("noise_deg", 0.0) > 0
        return noise and SEED not in names

    def sample_table(self) -> list[Sample]:
        """Every sample, in index order (see the module docstring)."""
        return sample_table(self.grid, self.random, self.samples, self.seed)

    def table_sha256(self) -> str:
        """SHA-256 of the sample table (what a rerun into the same folder must reproduce)."""
        rows = [[s.index, s.values, s.sensor_seed] for s in self.sample_table()]
        return hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()

    def scenario(self, sample: Sample) -> Scenario:
        """The scenario of `sample` (all its controllers), validated like a scenario file."""
        return sample_scenario(self.base, self.controllers, self.parameters, sample, self.noisy)

    def check(self, fmus: Path | None = None) -> list[tuple[Sample, Scenario]]:
        """Every sample with its scenario, each validated (and, with `fmus`, every controller
        FMU parameter checked against the controller FMUs' modelDescription); CampaignError
        naming the sample and the key otherwise. Runs nothing."""
        return list(self._checked(fmus))

    def validate(self, fmus: Path | None = None) -> list[Sample]:
        """As check, keeping only the samples (about 1.4 kB less per sample than with their
        scenarios: a large campaign makes each scenario again when it submits its runs)."""
        return [sample for sample, _ in self._checked(fmus)]

    def _checked(self, fmus: Path | None) -> Iterator[tuple[Sample, Scenario]]:
        if fmus is not None:
            check_fmu_parameters(
                self.source,
                Path(fmus),
                self.controllers,
                self.parameters,
                self.base.sensor,
                self.noisy,
            )
        for sample in self.sample_table():
            try:
                scenario = self.scenario(sample)
            except ScenarioError as e:
                detail = str(e).split(": ", 1)[-1]
                raise CampaignError(
                    f"{self.source}: sample {sample.index} {sample.values}: {detail}"
                ) from None
            by = self.success.by_s
            if by is not None and by > scenario.stop_time:
                Fields(self.source, CampaignError).fail(
                    "success.by_s",
                    by,
                    f"≤ the stop time of every run (sample {sample.index}: "
                    f"{scenario.stop_time:g} s)",
                )
            yield sample, scenario


def parse_campaign(d: dict, name: str, source: str = "<campaign>", root: Path = Path()) -> Campaign:
    """Validate a campaign given as a dict (parsed TOML); `source` names it in messages, `root`
    is the folder a relative scenario path starts from."""
    f = Fields(source, CampaignError)
    f.keys("", d, TOP_KEYS)
    if "scenario" not in d:
        f.fail("scenario", None, "a shipped scenario name or a .toml path (required)")
    ref = d["scenario"]
    if not isinstance(ref, str):
        f.fail("scenario", ref, "a shipped scenario name or a .toml path")
    try:
        base = resolve_scenario(root / ref if ref.endswith(".toml") else ref)
    except ScenarioError as e:
        raise CampaignError(f"{source}: scenario: {e}") from None
    controllers = f.subset(
        "controllers",
        d.get("controllers", list(base.controllers)),
        tuple(CONTROLLER_FMUS),
        "controller",
    )
    overrides = f.table("overrides", d.get("overrides", {}), "a table of scenario-file keys")
    if "controllers" in overrides:
        f.fail("overrides.controllers", overrides["controllers"], "the key controllers")
    table = base.to_toml()
    table["controller_parameters"] = {
        c: p for c, p in table["controller_parameters"].items() if c in controllers
    }
    table["controllers"] = list(controllers)
    try:
        base = parse_scenario(table, base.name, source).with_overrides(**overrides)
    except ScenarioError as e:
        raise CampaignError(f"{source}: overrides: {str(e).split(': ', 1)[-1]}") from None
    params = d.get("parameters")
    if not isinstance(params, dict) or not params:
        f.fail("parameters", params, "a non-empty table of name = distribution")
    parameters = []
    set_by: dict[str, str] = {}  # target (ParameterName.targets) -> the parameter that sets it
    for pname, entry in _flatten(f, params).items():
        try:
            parameter = ParameterName.parse(pname, controllers)
        except CampaignError as e:
            raise CampaignError(f"{source}: {e}") from None
        for target in sorted(parameter.targets(controllers)):
            if target in set_by:
                f.fail(
                    f"parameters.{pname}",
                    entry,
                    f"a parameter no other one sets (parameters.{set_by[target]} sets {target})",
                )
            set_by[target] = pname
        dist = parse_distribution(f, parameter, entry)
        if pname == AUTHORITY and not all(
            isinstance(v, float) and v > 0 for v in (*dist.possible(), dist.low) if v != -math.inf
        ):
            f.fail(f"parameters.{pname}", entry, "factors > 0 (normal: with min > 0)")
        parameters.append(dist)
    samples = f.integer("samples", d.get("samples", 1), 1, MAX_RUNS)
    if samples > 1 and all(p.is_grid for p in parameters):
        f.fail("samples", samples, "1 when no parameter is random (grids only)")
    seed = f.integer("seed", d.get("seed", 0), 0, MAX_SEED)
    success = _success(f, f.table("success", d.get("success", {})))
    campaign = Campaign(
        name=name,
        base=base,
        controllers=controllers,
        parameters=tuple(parameters),
        samples=samples,
        seed=seed,
        success=success,
        description=f.string("description", d.get("description", "")),
        source=source,
    )
    if campaign.n_runs > MAX_RUNS:
        f.fail("samples", samples, f"at most {MAX_RUNS} runs in all ({campaign.n_runs})")
    return campaign


def load_campaign(path: Path) -> Campaign:
    """Read and validate a campaign TOML file (its samples are checked by Campaign.check)."""
    path = Path(path)
    d, raw = read_toml(path, "campaign", CampaignError)
    campaign = parse_campaign(d, path.stem, str(path), path.parent)
    return dataclasses.replace(campaign, sha256=hashlib.sha256(raw).hexdigest())


def campaign_names() -> list[str]:
    """Names of the shipped campaigns (file names without .toml), sorted."""
    return sorted(p.stem for p in CAMPAIGN_DIR.glob("*.toml"))


def resolve_campaign(campaign: Campaign | str | Path) -> Campaign:
    """A Campaign from a Campaign, a campaign file path, or the name of a shipped campaign."""
    if isinstance(campaign, Campaign):
        return campaign
    return load_campaign(shipped_or_path(campaign, CAMPAIGN_DIR, "campaign", CampaignError))
