"""Sensitivity studies of what the paper does not state: which values of each unstated quantity
(the switching baseline's ρ_switch and hysteresis, the communication step, the sensor delay, J and
τ_max within ±20 %, the disturbance scale) reproduce each of the paper's statements about its
Fig. 6 runs. Every study is a campaign (maglev_lpv.campaign) of the paper's ramp with τ_d
opposing the slew, run on the native FMUs by one local Dask cluster shared by the studies."""

from __future__ import annotations

import importlib
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from maglev_lpv.design.plant import NOMINAL_PLANT

from ..campaign.spec import Campaign, parse_campaign
from ..extras import missing
from .numbers import NAMES, NOMINAL, OPPOSING, RAMPS

log = logging.getLogger(__name__)

SCALE = "plant.disturbance_scale"
BAND_S = 0.1  # a time statement holds within ± this fraction of the paper's time


@dataclass(frozen=True)
class Statement:
    """A statement of the paper about one controller on its ramp at disturbance scale `scale`,
    judged from a run's time inside 1° [s] (None: never by the end, 600 s)."""

    paper: str
    controller: str
    scale: float
    criterion: str
    holds: Callable[[float | None], bool]


def _near(target_s: float) -> Callable[[float | None], bool]:
    return lambda t: t is not None and abs(t - target_s) <= BAND_S * target_s


def _window(target_s: float) -> str:
    low, high = (1 - BAND_S) * target_s, (1 + BAND_S) * target_s
    return f"inside 1° at {low:.0f}–{high:.0f} s ({target_s:g} s ± {100 * BAND_S:g} %)"


POINTING, SWITCHING, LPV = "pointing", "switching", "lpv"
STATEMENTS = {
    POINTING: Statement(
        "pointing H∞: inside 1° at 490 s (1.6×)", "hinf_pointing", 1.6, _window(490), _near(490)
    ),
    SWITCHING: Statement(
        "switching: fails to acquire the attitude (1.6×)",
        "switching",
        1.6,
        "never inside 1° by 600 s",
        lambda t: t is None,
    ),
    LPV: Statement("LPV: inside 1° at ≈ 225 s (nominal)", "lpv", 1.0, _window(225), _near(225)),
}
"""The statements the studies test, by key (items 1–3 of what our runs do not reproduce)."""


def _seconds(t: float | None) -> str:
    return "never" if t is None else f"{t:.0f} s"


def _deg(x: float) -> str:
    return f"{math.degrees(x):g}°"


def _factor(nominal: float) -> Callable[[float], str]:
    return lambda x: f"{x / nominal:g}×"


@dataclass(frozen=True)
class Study:
    """One quantity (or two) the paper does not state: the campaign parameters (name → grid
    values, scenario-file units), how a value reads, and the statements it is tested on."""

    name: str
    label: str
    grids: dict[str, tuple]
    text: Callable[[dict], tuple[str, str]]  # a row's value(s) as text: (main, second or "")
    statements: tuple[str, ...]

    def campaigns(self) -> list[Campaign]:
        """The study as campaigns of the paper's ramp, τ_d opposing the slew: over its own
        disturbance-scale grid, or one per scale its statements are made at (with only the
        controllers stated there: no run that no statement reads)."""
        if SCALE in self.grids:
            groups = {None: {STATEMENTS[s].controller for s in self.statements}}
        else:
            groups = {}
            for key in self.statements:
                st = STATEMENTS[key]
                groups.setdefault(st.scale, set()).add(st.controller)
        out = []
        for scale, controllers in groups.items():
            d = {
                "description": f"sensitivity study: {self.label}",
                "scenario": RAMPS[NOMINAL, OPPOSING],
                "controllers": sorted(controllers),
                "overrides": {} if scale is None else {"plant": {"disturbance_scale": scale}},
                "parameters": {k: {"grid": list(v)} for k, v in self.grids.items()},
            }
            name = f"study_{self.name}" + ("" if scale is None else f"_{scale:g}x")
            out.append(parse_campaign(d, name, f"<{name}>"))
        return out


def _unit(unit: str) -> Callable[[float], str]:
    return lambda x: f"{x:g} {unit}"


def _steps(n: int) -> str:
    """A sensor delay of n communication steps of the paper's 0.1 s."""
    return f"{0.1 * n:g} s"


def _one(name: str, fmt: Callable[[float], str]) -> Callable[[dict], tuple[str, str]]:
    return lambda row: (fmt(row[name]), "")


SW = "controller_parameters.switching."
LATCH = math.pi  # rho_hysteresis ≥ π: the switch to pointing is never undone
STUDIES = (
    Study(
        "switching",
        "ρ_switch (switching; hysteresis 1° and a latch)",
        {
            SW + "rho_switch": tuple(math.radians(x) for x in (2, 5, 10, 15, 20, 30, 45, 60, 90)),
            SW + "rho_hysteresis": (math.radians(1), LATCH),
        },
        lambda row: (
            _deg(row[SW + "rho_switch"]),
            "latch" if row[SW + "rho_hysteresis"] >= LATCH else _deg(row[SW + "rho_hysteresis"]),
        ),
        (SWITCHING,),
    ),
    *(
        Study(name, label, {key: values}, _one(key, fmt), (POINTING, SWITCHING, LPV))
        for name, label, key, values, fmt in (
            ("step", "communication step", "step_s", (0.05, 0.1, 0.2, 0.5), _unit("s")),
            ("delay", "sensor delay", "sensor.delay_steps", (0, 1, 2, 5, 10), _steps),
            (
                "inertia",
                "J (designed for 0.006 kg·m²)",
                "plant.J",
                tuple(f * NOMINAL_PLANT.J for f in (0.8, 0.9, 1.0, 1.1, 1.2)),
                _factor(NOMINAL_PLANT.J),
            ),
            (
                "authority",
                "τ_max (controllers assume 6.3 µN·m)",
                "thruster_authority",
                (0.8, 0.9, 1.0, 1.1, 1.2),
                _factor(1.0),
            ),
            (
                "scale",
                "disturbance scale",
                SCALE,
                tuple(round(0.8 + 0.1 * i, 1) for i in range(13)),
                _factor(1.0),
            ),
        )
    ),
)
"""The studies, in the order of the report's table (the step study's 0.1 s, the delay's 0, J's
and τ_max's 1.0× are our runs' values)."""


@dataclass(frozen=True)
class Entry:
    """One value of a study judged for one statement: the value as text (its main part and,
    for a two-quantity study, the second) and our run's time inside 1° [s] (None: never)."""

    main: str
    sub: str
    t: float | None
    failed: bool = False

    @property
    def outcome(self) -> str:
        return "run failed" if self.failed else _seconds(self.t)


@dataclass(frozen=True)
class StudyRow:
    """One row of the report's table: a statement, a study, the values it holds for and those it
    does not."""

    statement: str  # key of STATEMENTS
    study: Study
    holds: list[Entry]
    fails: list[Entry]

    def nearest(self, target_s: float) -> Entry | None:
        """The value whose time inside 1° is nearest `target_s` (None if none gets inside)."""
        timed = [e for e in self.fails if e.t is not None]
        return min(timed, key=lambda e: abs(e.t - target_s)) if timed else None


@dataclass
class StudyResults:
    """The studies' table rows (STUDIES order) and each study's campaign rows by study name."""

    rows: list[StudyRow]
    raw: dict[str, list[dict]]


def grouped(entries: Sequence[Entry], every: Sequence[str] = ()) -> str:
    """Entries as text; a two-quantity study's values with the same main value and outcome in
    one group, its second values listed unless they are all of `every`: '15°: 568 s',
    '20° (1°): 506 s'."""
    groups: dict[tuple[str, str], list[str]] = {}
    for e in entries:
        groups.setdefault((e.main, e.outcome), []).append(e.sub)
    return ", ".join(
        f"{main}: {outcome}"
        if not subs[0] or sorted(subs) == sorted(every)
        else f"{main} ({', '.join(subs)}): {outcome}"
        for (main, outcome), subs in groups.items()
    )


def second_values(row: StudyRow) -> list[str]:
    """The second values a two-quantity study ran (empty for one quantity)."""
    return sorted({e.sub for e in (*row.holds, *row.fails) if e.sub})


def study_rows(study: Study, rows: Sequence[dict]) -> list[StudyRow]:
    """The statements of `study` judged on its campaigns' rows (a failed run is listed as such
    on the side of "does not hold"); the scale of a row is its campaign's unless it varies."""
    out = []
    for key in study.statements:
        st = STATEMENTS[key]
        holds, fails = [], []
        for row in rows:
            if row["controller"] != st.controller:
                continue
            if SCALE not in study.grids and row["scale"] != st.scale:
                continue
            main, sub = study.text(row)
            if row["status"] != "ok":
                fails.append(Entry(main, sub, None, failed=True))
                continue
            t = row["t_settle_1deg_s"]
            (holds if st.holds(t) else fails).append(Entry(main, sub, t))
        out.append(StudyRow(key, study, holds, fails))
    return out


def _local_cluster(workers: int) -> object:
    """A local cluster whose workers have imported the campaign's task module already."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    )
    with Client(cluster) as c:  # measured: the first campaign's runs took 5 s longer without
        c.run(importlib.import_module, "maglev_lpv.campaign.execute")
    return cluster


def run_studies(out: Path, fmus: Path | None, workers: int = 2) -> StudyResults | None:
    """Run every study's campaigns (out/studies/<campaign>/: its folder, results.parquet
    without a report) through the native FMUs in `fmus` on a local cluster of `workers`
    one-thread processes. None (logged) without native FMUs or the campaign extra."""
    if fmus is None:
        log.warning("studies skipped: they run on native FMUs of this host")
        return None
    if absent := missing("campaign"):
        log.warning("studies skipped: they need %s (maglev-lpv[campaign])", ", ".join(absent))
        return None
    from ..campaign.job import run_campaign  # the campaign extra (pyarrow) only here

    raw: dict[str, list[dict]] = {s.name: [] for s in STUDIES}
    with _local_cluster(workers) as cluster:
        for study in STUDIES:
            for campaign in study.campaigns():
                res = run_campaign(
                    campaign,
                    fmus,
                    Path(out) / "studies" / campaign.name,
                    cluster.scheduler_address,
                    report=False,
                )
                scale = None if SCALE in study.grids else campaign.base.disturbance_scale
                table = res.table.to_pylist()
                raw[study.name] += [{**r, "scale": r.get(SCALE, scale)} for r in table]
                log.info("%s: %d runs, %d failed", campaign.name, res.ran, res.failed)
    rows = [row for study in STUDIES for row in study_rows(study, raw[study.name])]
    return StudyResults(rows, raw)


def controller_name(statement: str) -> str:
    """The paper's name of the controller a statement is about."""
    return NAMES[STATEMENTS[statement].controller]
