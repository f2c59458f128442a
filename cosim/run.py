"""Run scenarios through the FMUs: Run objects, one CSV per run and metrics.json."""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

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
    return Run(scenario, controller, traj, metrics, seconds, sim.controller_tables(controller))


def run_scenario(
    scenario: Scenario, sim: CoSimulation, controllers: Iterable[str] | None = None
) -> list[Run]:
    """Run `controllers` (default: the scenario's) through the FMUs of `sim`."""
    chosen = scenario.controllers if controllers is None else tuple(controllers)
    return [run_one(scenario, sim, c) for c in chosen]


def _clean(value: object) -> object:
    """JSON-safe value: non-finite floats become null."""
    return None if isinstance(value, float) and not math.isfinite(value) else value


def write_runs(runs: list[Run], out: Path) -> Path:
    """Write each run's CSV under `out` and merge its entry into out/metrics.json.

    Entries of other (scenario, controller) pairs already in metrics.json are kept.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "metrics.json"
    entries = json.loads(path.read_text()) if path.is_file() else []
    done = {(r.scenario.name, r.controller) for r in runs}
    entries = [e for e in entries if (e.get("scenario"), e.get("controller")) not in done]
    for r in runs:
        r.trajectory.write_csv(out / r.csv)
        entries.append({k: _clean(v) for k, v in r.record().items()})
    path.write_text(json.dumps(entries, indent=1))
    log.info("wrote %d CSV files and %s", len(runs), path)
    return path
