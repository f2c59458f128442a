"""`maglev-lpv paper`: design → FMUs → every shipped scenario → figures → report.md."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import logging
import platform
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from maglev_lpv.cosim.run import Run, run_tasks, write_runs
from maglev_lpv.cosim.scenario import load_scenario, shipped_scenarios
from maglev_lpv.design.background import Background
from maglev_lpv.design.spec import DesignSpec, load_design
from maglev_lpv.fmu_src.native.compiler import toolchain

from ..api import build_fmus, design_controllers
from .bases import OTHER_BASES, finish_bases, start_bases
from .figures import SIGNALS, anti_windup_figure, fig6, study_scale_figure
from .numbers import DIRECTIONS, HIGH, NOMINAL, OPPOSING, RAMPS
from .report import write_report
from .studies import run_studies

log = logging.getLogger(__name__)

FINE_STEP_S = 0.02  # communication step of the step-sensitivity runs [s]
FINE_STEP_CONTROLLERS = ("lpv", "hinf_pointing")
FINE_STEP_PLATFORM = "linux64"
"""The step-sensitivity runs use native FMUs of this platform when it is the host's and it can
be built, else the job's own: both kinds agree to round-off (2.1e-8 rad with the paper's design)
and the native ones step 20-30× faster, where these 5× finer runs were a third of the job."""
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


def _native_fmus(out: Path, kind: str) -> Path | None:
    """The host's native FMUs (the studies', and the step-sensitivity runs'): out/fmus if they
    are native already, else FINE_STEP_PLATFORM ones built into out/studies/fmus; None (logged)
    on another host or without its C compiler."""
    if kind == "native":
        return out / "fmus"
    host = sys.platform.startswith("linux") and platform.machine() == "x86_64"
    if not host or not toolchain(FINE_STEP_PLATFORM).available:
        log.warning("no native %s FMUs (another host or no C compiler)", FINE_STEP_PLATFORM)
        return None
    folder = out / "studies" / "fmus"
    build_fmus(out / "controllers", folder, kind="native", platforms=[FINE_STEP_PLATFORM])
    return folder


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
    make_design: Callable[[], Any] | None = None,
    label: str | None = None,
    kind: str = "pythonfmu",
    design: str | Path | DesignSpec | None = None,
    workers: int | None = None,
    fine_native: bool = True,
    bases: tuple[str, ...] = OTHER_BASES,
    platforms: Sequence[str] | None = None,
) -> Path:
    """The paper job: the paper's design, FMUs, every shipped scenario, figures, report.md.

    make_design: returns the design (an object with write(out) and summary(), by default
    maglev_lpv.design_controllers() with the paper's settings); label: the output folder as the
    report names it (default `out`; the command line writes into a temporary folder that becomes
    --out); kind: the FMUs to build and run (interface.FMU_KINDS), named in the report; design:
    the design file to design and evaluate (default the shipped paper.toml), checked before
    anything runs, named in the report; workers: processes that run the simulations
    (cosim.run.run_tasks; default one per core, 1: all in this process, as before; the results
    are the same); fine_native: the step-sensitivity runs on native FMUs where they can be
    built (FINE_STEP_PLATFORM), False: on the job's own FMUs;
    bases: the storage bases whose LPV designs are compared with the shipped one; platforms:
    with kind "native", the binaries to build (default every platform with a compiler).
    """
    out = Path(out)
    spec = load_design(design)
    if make_design is None:
        make_design = functools.partial(design_controllers, design=spec)
    out.mkdir(parents=True, exist_ok=True)
    stages: dict[str, float] = {}
    s = spec.settings
    with stage("design", f"design (ν = {s.nu_deg_s:g} deg/s, {s.grid_points} grid points)", stages):
        d = make_design()
        d.write(out)
    with stage("FMUs", "FMUs", stages):
        build_fmus(out / "controllers", out / "fmus", kind=kind, platforms=platforms)
        native = _native_fmus(out, kind)  # the studies', and the fine runs' where fine_native
    fine_fmus = native if fine_native and native is not None else out / "fmus"
    # the bases' designs (CPU-bound, each in a forked child) run beside the simulations and the
    # studies: they fill what the two cores leave idle there; forked now, while this process
    # has no other thread (the studies' Dask cluster leaves one)
    summary = d.summary()
    frozen = [row["gamma_lmi"] for row in summary.get("frozen_grid", [])] or None
    basis_runs = start_bases(out / "bases", out / "controllers", native, frozen, bases)
    runs: dict[tuple[str, str], Run] = {}
    first = [RAMPS[c, d] for d in DIRECTIONS for c in (NOMINAL, HIGH)]
    paths = sorted(
        shipped_scenarios(),
        key=lambda p: (first.index(p.stem) if p.stem in first else len(first), p.stem),
    )
    scenarios = {p.stem: load_scenario(p) for p in paths}
    anti_windup = [
        dataclasses.replace(scenarios[name].with_overrides(anti_windup=True), name=name + AW_SUFFIX)
        for name in ANTI_WINDUP
    ]
    fine = [dataclasses.replace(scenarios[name], step=FINE_STEP_S) for name in first]
    # the runs of the first two stages are queued at once (the workers never wait for a stage
    # to end); a stage's time is until its last run is in
    plain = [(sc, c) for sc in scenarios.values() for c in sc.controllers]
    aw = [(sc, c) for sc in anti_windup for c in sc.controllers]
    fine_tasks = [(sc, c) for sc in fine for c in FINE_STEP_CONTROLLERS]
    # the workers write the CSV files of the plain and anti-windup runs (not the fine ones)
    done = run_tasks(out / "fmus", plain + aw, workers, csv_dir=out / "runs")
    with stage("simulation", "co-simulation of every shipped scenario", stages):
        for run in itertools.islice(done, len(plain)):
            runs[run.scenario.name, run.controller] = run
    with stage("anti-windup", "the slews again with anti-windup", stages):
        for run in done:  # the rest (exhausting it ends the worker processes)
            runs[run.scenario.name, run.controller] = run
        write_runs(list(runs.values()), out / "runs", csv=False)

    def run_figures() -> None:
        for direction in DIRECTIONS:
            for signal in SIGNALS:
                fig6(runs, out, direction, signal)
        anti_windup_figure(runs, out, list(AW_FIGURE), AW_SUFFIX)

    # drawn in a forked child from now on (the report stage has one core to itself otherwise)
    figures_beside = Background(run_figures)
    with stage("fine", f"paper runs again at a {FINE_STEP_S} s step", stages):
        fine_runs = list(run_tasks(fine_fmus, fine_tasks, workers))
    with stage("studies", "sensitivity studies (native FMUs, campaigns)", stages):
        studies = run_studies(out, native)
    title = f"the LPV design with the bases {', '.join(bases) or '—'} (begun after the FMUs)"
    with stage("bases (the rest)", title, stages):
        compared = finish_bases(basis_runs)
    with stage("report", "figures and report", stages):
        if studies is not None and studies.raw.get("scale"):
            study_scale_figure(studies.raw["scale"], out)
        figures_beside.result()
        report = write_report(
            out, runs, stages, summary, fine_runs, (AW_STEP, AW_SUFFIX), label, studies, compared
        )
    log.info("report: %s", report)
    return report
