"""`maglev-lpv paper`: design → FMUs → every shipped scenario → figures → report.md."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..api import build_fmus, design
from ..cosim.master import CoSimulation
from ..cosim.run import Run, run_scenario, write_runs
from ..cosim.scenario import load_scenario, shipped_scenarios
from ..design.settings import PAPER_DESIGN
from .figures import plot_figures
from .numbers import HIGH, NOMINAL
from .report import write_report

log = logging.getLogger(__name__)

FINE_STEP_S = 0.02  # communication step of the step-sensitivity runs [s]
FINE_STEP_CONTROLLERS = ("lpv", "hinf_pointing")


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


def run_paper(out: Path, make_design: Callable[[], Any] = design) -> Path:
    """The paper job: the paper's design, FMUs, every shipped scenario, figures, report.md.

    make_design: returns the design (an object with write(out) and summary(), by default
    maglev_lpv.design() with the paper's settings).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stages: dict[str, float] = {}
    s = PAPER_DESIGN
    with stage("design", f"design (ν = {s.nu_deg_s:g} deg/s, {s.grid_points} grid points)", stages):
        d = make_design()
        d.write(out)
    with stage("FMUs", "FMUs", stages):
        build_fmus(out / "controllers", out / "fmus")
    runs: dict[tuple[str, str], Run] = {}
    first = (NOMINAL, HIGH)
    paths = sorted(
        shipped_scenarios(), key=lambda p: (first.index(p.stem) if p.stem in first else 2, p.stem)
    )
    scenarios = {p.stem: load_scenario(p) for p in paths}
    fine_runs: list[Run] = []
    with CoSimulation(out / "fmus") as sim:
        with stage("simulation", "co-simulation of every shipped scenario", stages):
            for scenario in scenarios.values():
                for run in run_scenario(scenario, sim):
                    runs[scenario.name, run.controller] = run
            write_runs(list(runs.values()), out / "runs")
        with stage("fine", f"paper runs again at a {FINE_STEP_S} s step", stages):
            for name in first:
                scenario = dataclasses.replace(scenarios[name], step=FINE_STEP_S)
                fine_runs += run_scenario(scenario, sim, FINE_STEP_CONTROLLERS)
    with stage("report", "figures and report", stages):
        plot_figures(runs, out)
        report = write_report(out, runs, stages, d.summary(), fine_runs)
    log.info("report: %s", report)
    return report
