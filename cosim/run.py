"""Run scenarios through the FMUs: Run objects, one CSV per run and metrics.json."""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import logging
import math
import time
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from maglev_lpv.errors import FmuError, ParameterError
from maglev_lpv.interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU
from maglev_lpv.metadata import environment, package_version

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


def provenance(scenario: Scenario, sim: CoSimulation, controller: str) -> dict:
    """SHA-256 of the scenario and of each FMU of the loop, the FMUs' kind, the package
    version, the UTC time and the environment (numeric stack, BLAS, CPU, Python)."""
    models = (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
    return {
        "scenario_sha256": scenario.fingerprint,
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


def run_one(scenario: Scenario, sim: CoSimulation, controller: str) -> Run:
    """Run `controller` in `scenario` through the FMUs of `sim` and compute its metrics."""
    start = time.perf_counter()
    traj = sim.run(scenario, controller)
    seconds = time.perf_counter() - start
    metrics = compute_metrics(
        traj, scenario.reference.start, scenario.reference.final, scenario.plant_model().tau_max
    )
    log.info(
        "  [%s] %s: %d steps of %g s in %.1f s; %s",
        scenario.name,
        controller,
        scenario.n_steps,
        scenario.step,
        seconds,
        summary_line(metrics),
        extra={"run": f"{scenario.name} @ {scenario.step:g} s / {controller}", "seconds": seconds},
    )
    tables = sim.controller_tables(controller)
    return Run(
        scenario, controller, traj, metrics, seconds, tables, provenance(scenario, sim, controller)
    )


def run_scenario(
    scenario: Scenario, sim: CoSimulation, controllers: Iterable[str] | None = None
) -> list[Run]:
    """Run `controllers` (default: the scenario's) through the FMUs of `sim`."""
    chosen = scenario.controllers if controllers is None else tuple(controllers)
    return [run_one(scenario, sim, c) for c in chosen]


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


def write_runs(runs: list[Run], out: Path) -> Path:
    """Write each run's CSV under `out` and merge its entry into out/metrics.json.

    Entries of other (scenario, controller) pairs already in metrics.json are kept.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "metrics.json"
    entries = read_metrics(out)
    done = {(r.scenario.name, r.controller) for r in runs}
    entries = [e for e in entries if (e.get("scenario"), e.get("controller")) not in done]
    for r in runs:
        r.trajectory.write_csv(out / r.csv)
        entries.append({k: _clean(v) for k, v in r.record().items()})
    path.write_text(json.dumps(entries, indent=1))
    log.info("wrote %d CSV files and %s", len(runs), path)
    return path
