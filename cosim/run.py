"""Run scenarios through the FMUs: Run objects, one CSV per run and metrics.json."""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import logging
import math
import multiprocessing
import threading
import time
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from threadpoolctl import threadpool_limits

from maglev_lpv.design.designfile import DESIGN_FILE_NAME
from maglev_lpv.errors import FmuError, ParameterError
from maglev_lpv.interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU
from maglev_lpv.metadata import environment, package_version, usable_cores

from .fmi import check_archive
from .master import CoSimulation
from .metrics import compute_metrics
from .scenario import Scenario
from .trajectory import Trajectory

log = logging.getLogger(__name__)


@dataclass
class Run:
    """One finished run: its scenario, controller, trajectory (SI) and metrics."""

    scenario: Scenario
    controller: str
    trajectory: Trajectory
    metrics: dict[str, float | None]
    seconds: float  # wall-clock time of the simulation [s]
    tables: list[dict] = field(default_factory=list)  # CoSimulation.controller_tables
    provenance: dict = field(default_factory=dict)  # what produced the run (provenance())

    @property
    def csv(self) -> str:
        """CSV path relative to the runs folder."""
        return f"{self.scenario.name}/{self.controller}.csv"

    def record(self) -> dict:
        """The metrics.json entry of this run."""
        return {
            "scenario": self.scenario.name,
            "controller": self.controller,
            "csv": self.csv,
            "step_s": self.scenario.step,
            "disturbance_scale": self.scenario.disturbance_scale,
            "disturbance_sign": self.scenario.disturbance_sign,
            "anti_windup": self.scenario.anti_windup,
            "controller_parameters": dict(
                self.scenario.controller_parameters.get(self.controller, {})
            ),
            "table_representation": "+".join(t["representation"] for t in self.tables),
            "table_entries": [t["entries"] for t in self.tables],
            **self.metrics,
            "provenance": self.provenance,
        }


@functools.cache
def _sha256(path: Path, size: int, mtime_ns: int) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file (cached while its size and modification time stay the same)."""
    st = Path(path).stat()
    return _sha256(Path(path).resolve(), st.st_size, st.st_mtime_ns)


def design_resource(sim: CoSimulation) -> Path | None:
    """The design file the plant FMU carries (resources/design.toml), None if it has none."""
    path = Path(sim.slave(PLANT_FMU).unzipped) / "resources" / DESIGN_FILE_NAME
    return path if path.is_file() else None


def provenance(scenario: Scenario, sim: CoSimulation, controller: str) -> dict:
    """SHA-256 of the scenario, of the design file the FMUs carry and of each FMU of the loop,
    the FMUs' kind, the package version, the UTC time and the environment (numeric stack,
    BLAS, CPU, Python)."""
    models = (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
    design = design_resource(sim)
    return {
        "scenario_sha256": scenario.fingerprint,
        "design_sha256": None if design is None else file_sha256(design),
        "fmu_kind": sim.kind(controller),
        "fmu_sha256": {m: file_sha256(sim.fmus / f"{m}.fmu") for m in models},
        "maglev_lpv": package_version(),
        "utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "environment": environment(),
    }


def _fmt(value: float | None, unit: str, digits: int = 1) -> str:
    return "never" if value is None else f"{value:.{digits}f} {unit}"


def summary_line(metrics: dict[str, float | None]) -> str:
    """The main metrics of a run in one line."""
    return (
        f"reach {_fmt(metrics['t_first_reach_s'], 's')}, "
        f"1° band {_fmt(metrics['t_settle_1deg_s'], 's')}, "
        f"0.1° band {_fmt(metrics['t_settle_0p1deg_s'], 's')}, "
        f"overshoot {_fmt(metrics['overshoot_deg'], '°', 2)}, "
        f"saturated {_fmt(metrics['saturation_time_s'], 's')}"
    )


def simulate_one(scenario: Scenario, sim: CoSimulation, controller: str) -> Run:
    """Run `controller` in `scenario` through the FMUs of `sim` and compute its metrics (no log
    record: `log_run` writes it where the run is collected); the plant constants the scenario
    does not set are those the plant FMU was built with (the design's)."""
    scenario = scenario.on_plant(sim.slave(PLANT_FMU).resource_json("parameters.json") or {})
    start = time.perf_counter()
    traj = sim.run(scenario, controller)
    seconds = time.perf_counter() - start
    metrics = compute_metrics(
        traj, scenario.reference.start, scenario.reference.final, scenario.plant_model().tau_max
    )
    tables = sim.controller_tables(controller)
    return Run(
        scenario, controller, traj, metrics, seconds, tables, provenance(scenario, sim, controller)
    )


def log_run(run: Run) -> None:
    """The log record of a finished run (its `run` and `seconds` extras are what the benchmarks
    collect)."""
    scenario = run.scenario
    log.info(
        "  [%s] %s: %d steps of %g s in %.1f s; %s",
        scenario.name,
        run.controller,
        scenario.n_steps,
        scenario.step,
        run.seconds,
        summary_line(run.metrics),
        extra={
            "run": f"{scenario.name} @ {scenario.step:g} s / {run.controller}",
            "seconds": run.seconds,
        },
    )


def run_one(scenario: Scenario, sim: CoSimulation, controller: str) -> Run:
    """Run `controller` in `scenario` through the FMUs of `sim` and compute its metrics."""
    run = simulate_one(scenario, sim, controller)
    log_run(run)
    return run


def run_scenario(
    scenario: Scenario, sim: CoSimulation, controllers: Iterable[str] | None = None
) -> list[Run]:
    """Run `controllers` (default: the scenario's) through the FMUs of `sim`."""
    chosen = scenario.controllers if controllers is None else tuple(controllers)
    return [run_one(scenario, sim, c) for c in chosen]


_worker_sim: CoSimulation | None = None  # the FMUs of a run_tasks worker process


def _worker_start(fmus: Path) -> None:
    """Initializer of a run_tasks worker: one BLAS thread (the workers fill the cores; OpenBLAS's
    own threads would oversubscribe them) and the worker's own instances of the FMUs."""
    global _worker_sim
    threadpool_limits(1)
    _worker_sim = CoSimulation(fmus)


def _worker_run(scenario: Scenario, controller: str, csv_dir: Path | None) -> Run:
    assert _worker_sim is not None, "run_tasks worker without FMUs"
    run = simulate_one(scenario, _worker_sim, controller)
    if csv_dir is not None:
        run.trajectory.write_csv(csv_dir / run.csv)
    return run


def default_workers() -> int:
    """Worker processes of run_tasks: one per core this process may use."""
    return usable_cores()


def run_tasks(
    fmus: Path,
    tasks: Sequence[tuple[Scenario, str]],
    workers: int | None = None,
    csv_dir: Path | None = None,
) -> Iterator[Run]:
    """The runs of `tasks` ((scenario, controller) pairs), in task order, with the FMUs in
    folder `fmus`: on `workers` forked worker processes (default: default_workers()) each with
    its own FMU instances, or in this process when workers is 1, fork is not available or
    another thread runs (forking a threaded process may deadlock the child). Every run is
    independent (its FMUs are initialized from the scenario), so the results are the same
    either way. The log record of each run is written here, in task order. csv_dir: each
    run's CSV is written there (Run.csv) where the run is made (write_runs(..., csv=False)
    then writes only metrics.json).
    """
    workers = default_workers() if workers is None else workers
    if not (isinstance(workers, int) and workers >= 1):
        raise ParameterError(f"workers = {workers!r} is invalid: allowed an integer >= 1")
    workers = min(workers, len(tasks))
    if (
        workers <= 1
        or "fork" not in multiprocessing.get_all_start_methods()
        or threading.active_count() > 1
    ):
        log.info("%d runs in this process", len(tasks))
        with CoSimulation(fmus) as sim:
            for scenario, controller in tasks:
                run = run_one(scenario, sim, controller)
                if csv_dir is not None:
                    run.trajectory.write_csv(Path(csv_dir) / run.csv)
                yield run
        return
    log.info("%d runs on %d worker processes", len(tasks), workers)
    pool = ProcessPoolExecutor(
        workers, multiprocessing.get_context("fork"), _worker_start, (Path(fmus),)
    )
    try:
        folder = None if csv_dir is None else Path(csv_dir)
        futures = [pool.submit(_worker_run, s, c, folder) for s, c in tasks]
        for future in futures:
            run = future.result()
            log_run(run)
            yield run
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _clean(value: object) -> object:
    """JSON-safe value: non-finite floats become null."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


def check_fmus(folder: Path, controllers: Iterable[str]) -> None:
    """FmuError unless the FMUs the controllers' loops need are in `folder` as zip archives
    that are safe to load (fmi.check_archive), before any of them is loaded."""
    models = {REFERENCE_FMU, PLANT_FMU, *(CONTROLLER_FMUS[c] for c in controllers)}
    for model in sorted(models):
        path = Path(folder) / f"{model}.fmu"
        if not path.is_file():
            raise FmuError(f"FMU not found: {path} (run `maglev-lpv build-fmus`)")
        if not zipfile.is_zipfile(path):
            raise FmuError(
                f"{path}: not an FMU (not a zip archive): rebuild it with `maglev-lpv build-fmus`"
            )
        check_archive(path)


def read_metrics(out: Path) -> list[dict]:
    """The entries of out/metrics.json ([] if there is none); ParameterError if it is not a
    list of entries written by write_runs."""
    path = Path(out) / "metrics.json"
    if not path.exists():
        return []
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParameterError(
            f"{path}: not a metrics file ({exc}): allowed a JSON list written "
            "by maglev-lpv simulate; move it away"
        ) from None
    if not (isinstance(entries, list) and all(isinstance(e, dict) for e in entries)):
        raise ParameterError(f"{path}: not a metrics file: allowed a JSON list of run entries")
    return entries


def write_runs(runs: list[Run], out: Path, csv: bool = True) -> Path:
    """Write each run's CSV under `out` (csv=False: run_tasks wrote them) and merge its entry
    into out/metrics.json.

    Entries of other (scenario, controller) pairs already in metrics.json are kept.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "metrics.json"
    entries = read_metrics(out)
    done = {(r.scenario.name, r.controller) for r in runs}
    entries = [e for e in entries if (e.get("scenario"), e.get("controller")) not in done]
    for r in runs:
        if csv:
            r.trajectory.write_csv(out / r.csv)
        entries.append({k: _clean(v) for k, v in r.record().items()})
    path.write_text(json.dumps(entries, indent=1))
    log.info("wrote %d CSV files and %s", len(runs), path)
    return path
