"""Smoke test of benchmarks.pystep at tiny sizes (nothing timed against a target here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from support import write_controllers


@pytest.mark.slow
def test_pystep_benchmark_runs_at_tiny_sizes(tmp_path: Path) -> None:
    """benchmarks.pystep builds the baseline runtime's FMUs beside this runtime's and finds
    the same trajectories."""
    from benchmarks import pystep, report

    controllers = write_controllers(tmp_path / "controllers")
    res = pystep.run(controllers, 1, scenarios=("step_slew", "step_slew+aw"), stop_s=0.5)
    assert set(res["runs"]) == {
        f"{s}/{c}" for s in ("step_slew", "step_slew+aw") for c in pystep.CONTROLLERS
    }
    assert res["all_identical"] and res["baseline_ref"] == pystep.BASELINE_REF
    for r in res["runs"].values():
        assert r["steps"] == 5 and r["current_us_per_step"] > 0 and r["ratio"]["median"] > 0
    rows = report.pystep_rows(res)
    assert len(rows) == len(res["runs"]) and all("identical" in r[1] for r in rows)
