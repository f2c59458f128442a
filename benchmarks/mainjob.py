"""The main job: `maglev-lpv paper` (maglev_lpv.paper.job.run_paper) end to end, and how it splits.

Stage times come from run_paper's own stage log records (design, FMUs, simulation, fine,
report), the simulation stages split further per run (the run log records), the design stage by
the design's own step times (out/design/summary.json times_s, LPV times_s). The log of run_paper
goes to <out>/paper.log.
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from benchmarks.timing import Stat, timed


class _Records(logging.Handler):
    """Collects the stage and run durations that run_paper logs (records with `seconds`)."""

    def __init__(self, stages: dict[str, Stat], runs: dict[str, Stat]) -> None:
        super().__init__(logging.INFO)
        self.stages, self.runs = stages, runs

    def emit(self, record: logging.LogRecord) -> None:
        seconds = getattr(record, "seconds", None)
        if seconds is None:
            return
        if hasattr(record, "stage"):
            self.stages[record.stage].add(seconds)
        elif hasattr(record, "run"):
            self.runs[record.run].add(seconds)


def run(
    repeats: int = 1, keep: Path | None = None, run_paper: Callable[[Path], Any] | None = None
) -> dict[str, Any]:
    """Wall time of run_paper in a fresh folder, `repeats` times; medians of every stage."""
    if run_paper is None:
        from maglev_lpv.paper.job import run_paper

    total, stages, runs = Stat(), defaultdict(Stat), defaultdict(Stat)
    design = defaultdict(Stat)  # the design's own step times (out/design/summary.json)
    logger = logging.getLogger("maglev_lpv")
    records = _Records(stages, runs)
    level = logger.level
    logger.addHandler(records)
    logger.setLevel(logging.INFO)
    try:
        for i in range(max(1, repeats)):
            with tempfile.TemporaryDirectory(prefix="maglev_bench_paper_") as tmp:
                out = Path(keep) / f"paper_{i}" if keep else Path(tmp) / "out"
                out.mkdir(parents=True, exist_ok=True)
                log_file = logging.FileHandler(out / "paper.log")
                logger.addHandler(log_file)
                try:
                    dt, _ = timed(lambda o=out: run_paper(o))
                finally:
                    logger.removeHandler(log_file)
                    log_file.close()
                total.add(dt)
                summary = out / "design" / "summary.json"
                if summary.is_file():
                    sj = json.loads(summary.read_text())
                    for k, v in (sj.get("times_s") or {}).items():
                        design[k].add(v)
                    for k, v in ((sj.get("lpv") or {}).get("times_s") or {}).items():
                        design[f"lpv/{k}"].add(v)
                print(f"    maglev-lpv paper: {dt:.1f} s", flush=True)
    finally:
        logger.removeHandler(records)
        logger.setLevel(level)
    return {
        "total_s": total.to_dict(),
        "stages_s": {k: s.to_dict() for k, s in stages.items()},
        "runs_s": {k: s.median for k, s in runs.items()},
        "design_steps_s": {k: s.median for k, s in design.items()},
    }
