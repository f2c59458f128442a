"""run_tasks: the runs of a task list on worker processes are the runs of the same tasks in one
process, in task order, each logged once by the caller's process."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_cosim_fmu import short

from maglev_lpv.cosim.run import run_tasks
from maglev_lpv.errors import ParameterError


def ramp(stop: float, disturbance_scale: float = 1.0):
    controllers = ("lpv", "switching", "hinf_pointing")
    return short(stop, controllers, "ramp", disturbance_scale=disturbance_scale)


def tasks():
    a, b = ramp(40.0), ramp(25.0, 1.6)
    b = dataclasses.replace(b, name="ramp_high")
    return [(a, "lpv"), (b, "switching"), (a, "hinf_pointing"), (b, "lpv"), (a, "switching")]


# run in a fresh interpreter: run_tasks forks only a thread-free process (as the paper job's
# is), and earlier tests of the same pytest worker may have left threads (Dask's, fmpy's)
WORKERS_CHECK = """
import json, logging, sys
import numpy as np
from maglev_lpv.cosim.run import run_tasks
from test_cosim_workers import tasks

records = []
handler = logging.Handler()
handler.emit = records.append
logging.getLogger("maglev_lpv").addHandler(handler)
logging.getLogger("maglev_lpv").setLevel(logging.INFO)
one = list(run_tasks(sys.argv[1], tasks(), workers=1))
two = list(run_tasks(sys.argv[1], tasks(), workers=2))
runs = [r for r in records if getattr(r, "run", None)]
print(json.dumps({
    "messages": [r.getMessage() for r in records],
    "order": [[r.scenario.name, r.controller] for r in two],
    "same": [bool(np.array_equal(a.trajectory.as_array(), b.trajectory.as_array())
                  and a.metrics == b.metrics and a.tables == b.tables)
             for a, b in zip(one, two, strict=True)],
    "logged": [r.run for r in runs],
}))
"""


def test_workers_give_the_runs_of_one_process_in_task_order(built):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    done = subprocess.run(
        [sys.executable, "-c", WORKERS_CHECK, str(built.folder)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=True,
    )
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert "5 runs on 2 worker processes" in got["messages"]
    assert got["order"] == [[s.name, c] for s, c in tasks()]
    assert got["same"] == [True] * 5
    assert len(got["logged"]) == 10  # each run logged once, by the calling process
    assert got["logged"][5:7] == ["ramp @ 0.1 s / lpv", "ramp_high @ 0.1 s / switching"]


def test_a_failing_run_in_a_worker_is_raised_here(built):
    bad = dataclasses.replace(ramp(10.0), controller_parameters={"lpv": {"no_such": 1.0}})
    with pytest.raises(Exception, match="no_such"):
        list(run_tasks(built.folder, [(ramp(10.0), "lpv"), (bad, "lpv")], workers=2))


@pytest.mark.parametrize("workers", [0, -1, 1.5, "2"])
def test_bad_worker_count_is_refused(built, workers):
    with pytest.raises(ParameterError, match="workers"):
        list(run_tasks(built.folder, tasks(), workers=workers))


def test_the_step_sensitivity_runs_use_native_fmus_where_they_build(built, tmp_path):
    """run_paper's fine runs: native FMUs of the host built beside the job's pythonfmu ones
    (their runs agree to round-off: test_native_agreement); a native job keeps its own."""
    import shutil

    from maglev_lpv.cosim.master import CoSimulation
    from maglev_lpv.fmu_src.native.compiler import toolchain
    from maglev_lpv.paper.job import FINE_STEP_PLATFORM, _native_fmus

    out = tmp_path / "out"
    shutil.copytree(built.controllers, out / "controllers")
    assert _native_fmus(out, "native") == out / "fmus"
    if not toolchain(FINE_STEP_PLATFORM).available:
        pytest.skip(f"no toolchain for {FINE_STEP_PLATFORM}")
    folder = _native_fmus(out, "pythonfmu")
    assert folder == out / "studies" / "fmus"
    with CoSimulation(folder) as sim:
        assert sim.kind("lpv") == "native" and sim.kind("hinf_pointing") == "native"


@pytest.mark.parametrize("workers", [1, 2])
def test_csv_files_written_where_the_runs_are_made_are_write_runs_files(built, tmp_path, workers):
    from maglev_lpv.cosim.run import write_runs

    chosen = tasks()[:3]
    runs = list(run_tasks(built.folder, chosen, workers, csv_dir=tmp_path / "here"))
    write_runs(runs, tmp_path / "here", csv=False)
    write_runs(runs, tmp_path / "there")
    for r in runs:
        assert (tmp_path / "here" / r.csv).read_bytes() == (tmp_path / "there" / r.csv).read_bytes()
    assert (tmp_path / "here" / "metrics.json").read_text() == (
        tmp_path / "there" / "metrics.json"
    ).read_text()
