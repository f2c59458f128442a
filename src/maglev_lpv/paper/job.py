"""`maglev-lpv paper`: design → FMUs → every shipped scenario → figures → report.md."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.run import Run, run_scenario, write_runs
from maglev_lpv.cosim.scenario import load_scenario, shipped_scenarios
from maglev_lpv.design.settings import PAPER_DESIGN

from ..api import build_fmus, design_controllers
from .bases import OTHER_BASES, compare_bases
from .figures import SIGNALS, anti_windup_figure, fig6, study_scale_figure
from .numbers import DIRECTIONS, HIGH, NOMINAL, OPPOSING, RAMPS
from .report import write_report
from .studies import prepare_studies, run_studies

log = logging.getLogger(__name__)

FINE_STEP_S = 0.02  # communication step of the step-sensitivity runs [s]
FINE_STEP_CONTROLLERS = ("lpv", "hinf_pointing")
ANTI_WINDUP = (
    *RAMPS.values(),
    "step_slew",
    "step_slew_opposing",
    "small_slew_10deg",
    "small_slew_10deg_opposing",
)
"""Scenarios run again with every controller's anti-windup on (name + AW_SUFFIX)."""
AW_SUFFIX = "_aw"
AW_STEP = "step_slew_opposing"  # the 180° step whose settling the report checks
AW_FIGURE = ("step_slew_opposing", "small_slew_10deg_opposing", RAMPS[HIGH, OPPOSING])


@contextmanager
def stage(key: str, title: str, times: dict[str, float]) -> Iterator[None]:
    """Log a stage's start and duration; store the duration [s] in times[key]."""
    log.info("== %s …", title)
    start = time.perf_counter()
    yield
    times[key] = time.perf_counter() - start
    log.info(
        "== %s: done in %.1f s", title, times[key], extra={"stage": key, "seconds": times[key]}
    )


def run_paper(
    out: Path,
    make_design: Callable[[], Any] = design_controllers,
    label: str | None = None,
    kind: str = "pythonfmu",
    bases: tuple[str, ...] = OTHER_BASES,
) -> Path:
    """The paper job: the paper's design, FMUs, every shipped scenario, figures, report.md.

    make_design: returns the design (an object with write(out) and summary(), by default
    maglev_lpv.design_controllers() with the paper's settings); label: the output folder as the
    report names it (default `out`; the command line writes into a temporary folder that becomes
    --out); kind: the FMUs to build and run (interface.FMU_KINDS), named in the report;
    bases: the storage bases whose LPV designs are compared with the shipped one.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stages: dict[str, float] = {}
    s = PAPER_DESIGN
    with stage("design", f"design (ν = {s.nu_deg_s:g} deg/s, {s.grid_points} grid points)", stages):
        d = make_design()
        d.write(out)
    with stage("FMUs", "FMUs", stages):
        build_fmus(out / "controllers", out / "fmus", kind=kind)
    prepared = prepare_studies(out, kind)  # native FMUs and a cluster for the studies, meanwhile
    runs: dict[tuple[str, str], Run] = {}
    first = [RAMPS[c, d] for d in DIRECTIONS for c in (NOMINAL, HIGH)]
    paths = sorted(
        shipped_scenarios(),
        key=lambda p: (first.index(p.stem) if p.stem in first else len(first), p.stem),
    )
    scenarios = {p.stem: load_scenario(p) for p in paths}
    fine_runs: list[Run] = []
    with CoSimulation(out / "fmus") as sim:
        with stage("simulation", "co-simulation of every shipped scenario", stages):
            for scenario in scenarios.values():
                for run in run_scenario(scenario, sim):
                    runs[scenario.name, run.controller] = run
        with stage("anti-windup", "the slews again with anti-windup", stages):
            for name in ANTI_WINDUP:
                scenario = dataclasses.replace(
                    scenarios[name].with_overrides(anti_windup=True), name=name + AW_SUFFIX
                )
                for run in run_scenario(scenario, sim):
                    runs[scenario.name, run.controller] = run
            write_runs(list(runs.values()), out / "runs")
        with stage("fine", f"paper runs again at a {FINE_STEP_S} s step", stages):
            for name in first:
                scenario = dataclasses.replace(scenarios[name], step=FINE_STEP_S)
                fine_runs += run_scenario(scenario, sim, FINE_STEP_CONTROLLERS)
    summary = d.summary()
    with stage("studies", "sensitivity studies (native FMUs, campaigns)", stages):
        studies, native = run_studies(out, kind, prepared)
    with stage("bases", f"the LPV design with the bases {', '.join(bases) or '—'}", stages):
        frozen = [row["gamma_lmi"] for row in summary.get("frozen_grid", [])] or None
        compared = compare_bases(out / "bases", out / "controllers", native, frozen, bases)
    with stage("report", "figures and report", stages):
        if studies is not None and studies.raw.get("scale"):
            study_scale_figure(studies.raw["scale"], out)
        for direction in DIRECTIONS:
            for signal in SIGNALS:
                fig6(runs, out, direction, signal)
        anti_windup_figure(runs, out, list(AW_FIGURE), AW_SUFFIX)
        report = write_report(
            out, runs, stages, summary, fine_runs, (AW_STEP, AW_SUFFIX), label, studies, compared
        )
    log.info("report: %s", report)
    return report
