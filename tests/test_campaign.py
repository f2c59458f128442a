"""Robustness campaigns: the campaign file checked before any work, the sample table from the
seed alone, failing runs as rows, Ctrl-C and a rerun, and a real Dask scheduler with two
worker processes."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import maglev_lpv
from maglev_lpv.campaign import execute
from maglev_lpv.campaign.results import JOURNAL, TABLE, read_journal
from maglev_lpv.campaign.spec import load_campaign, resolve_campaign
from maglev_lpv.campaign.stats import paper_high_scale
from maglev_lpv.cli import main
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.metadata import environment, environment_line

SCENARIO = """controllers = ["lpv", "hinf_pointing"]
stop_time_s = {stop}
step_s = 0.1
[reference]
profile = "ramp"
start_time_s = 2.0
rate_deg_s = 1.0
final_deg = 10.0
"""
GRID = """scenario = "base.toml"
[success]
band_deg = 1.0
[parameters]
plant.disturbance_scale = { grid = [0.0, 0.5, 1.0, 1.5, 2.0] }
plant.disturbance_sign = { grid = [1.0, -1.0] }
"""
RANDOM = """scenario = "base.toml"
samples = 3
seed = 7
[parameters]
plant.J = { normal = [0.006, 0.0006], min = 0.005 }
thruster_authority = { uniform = [0.8, 1.0] }
plant.disturbance_sign = { choice = [1.0, -1.0] }
sensor.noise_deg = { log_uniform = [0.001, 0.1] }
sensor.delay_steps = { choice = [0, 2] }
"""
STOP_WITHIN = 30.0  # [s] from SIGINT to the exit of the campaign (local cluster shut down)
START_WITHIN = 90.0  # [s] for processes to come up on a loaded 2-core machine


def write_campaign(folder: Path, text: str, stop: float = 20.0, name: str = "c") -> Path:
    """The campaign `text` beside its base scenario base.toml (`stop` [s] simulated)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "base.toml").write_text(SCENARIO.format(stop=stop))
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


BAD = {
    "unknown key": ("bogus = 1\n" + GRID, "unknown key 'bogus'"),
    "unknown parameter": (
        GRID + "plant.mass = { grid = [1.0] }\n",
        "unknown parameter 'plant.mass'",
    ),
    "unknown distribution": (
        GRID + "plant.J = { gaussian = [1.0, 2.0] }\n",
        "unknown key [parameters.plant.J] 'gaussian': allowed keys are grid, uniform",
    ),
    "empty range": (
        GRID + "plant.J = { uniform = [2.0, 1.0] }\n",
        "parameters.plant.J.uniform = [2.0, 1.0] is invalid: allowed [low, high] with low < high",
    ),
    "bad samples": ("samples = 0\n" + GRID, "samples = 0 is invalid"),
    "grid-only samples": ("samples = 3\n" + GRID, "samples = 3 is invalid: allowed 1 when"),
    "out-of-range sample": (
        GRID.replace("0.0, 0.5", "-1.0, 0.5"),
        "sample 0 {'plant.disturbance_scale': -1.0, 'plant.disturbance_sign': 1.0}: "
        "plant.disturbance_scale = -1.0 is invalid",
    ),
    "missing FMU parameter": (
        GRID + "controllers.gain = { grid = [1.0, 2.0] }\n",
        "controllers.gain: parameter 'gain' does not exist in LpvController.fmu",
    ),
    "wrong FMU parameter type": (
        GRID + "controllers.anti_windup = { grid = [1.0] }\n",
        "controllers.anti_windup: LpvController.fmu: parameter anti_windup = 1.0 is invalid",
    ),
    "non-integer delay": (
        GRID + "sensor.delay_steps = { choice = [1.5] }\n",
        "sensor.delay_steps = 1.5 is invalid",
    ),
    "success after the end": (
        GRID.replace("band_deg = 1.0", "by_s = 100.0"),
        "success.by_s = 100.0 is invalid: allowed ≤ the stop time of every run",
    ),
    "unknown controller": (
        'controllers = ["pid"]\n' + GRID,
        "controllers = 'pid' is invalid",
    ),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_campaign_files_are_rejected_naming_the_key(built, tmp_path, capsys, case) -> None:
    text, message = BAD[case]
    path = write_campaign(tmp_path, text)
    out = tmp_path / "out"
    rc = main(["campaign", str(path), "--fmus", str(built.folder), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("maglev-lpv campaign: CampaignError: ") and message in err, err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()  # rejected before any work


def test_the_sample_table_comes_from_the_seed_and_the_index_only(tmp_path) -> None:
    path = write_campaign(tmp_path, RANDOM)
    table = load_campaign(path).sample_table()
    assert table == load_campaign(path).sample_table()
    assert [s.index for s in table] == [0, 1, 2]
    assert len({s.sensor_seed for s in table}) == 3
    for s in table:
        assert 0.005 <= s.values["plant.J"] and 0.8 <= s.values["thruster_authority"] <= 1.0
        assert 0.001 <= s.values["sensor.noise_deg"] <= 0.1
        assert s.values["sensor.delay_steps"] in (0, 2)
    more = write_campaign(tmp_path / "more", RANDOM.replace("samples = 3", "samples = 5"))
    assert load_campaign(more).sample_table()[:3] == table  # sample i does not depend on n
    other = write_campaign(tmp_path / "other", RANDOM.replace("seed = 7", "seed = 8"))
    assert [s.values for s in load_campaign(other).sample_table()] != [s.values for s in table]
    grid = load_campaign(write_campaign(tmp_path / "grid", GRID)).sample_table()
    assert [tuple(s.values.values()) for s in grid[:3]] == [(0.0, 1.0), (0.0, -1.0), (0.5, 1.0)]


def test_a_sample_becomes_a_scenario_with_the_derived_parameters(tmp_path) -> None:
    campaign = load_campaign(write_campaign(tmp_path, RANDOM))
    sample = campaign.sample_table()[1]
    scenario = campaign.scenario(sample)
    factor = sample.values["thruster_authority"]
    nominal = NOMINAL_PLANT.tau_max
    assert scenario.plant_model().tau_max == pytest.approx(factor * nominal, rel=1e-12)
    for c in ("lpv", "hinf_pointing"):
        p = scenario.controller_fmu_parameters(c)
        assert p["tau_max"] == nominal  # the controllers do not know the factor
        assert p["sensor_seed"] == sample.sensor_seed  # the same noise for every controller
        assert p["sensor_delay"] == sample.values["sensor.delay_steps"]


def test_the_shipped_campaigns_fit_the_fmus(built) -> None:
    assert set(maglev_lpv.campaigns()) == {"paper_robustness", "monte_carlo"}
    paper = resolve_campaign("paper_robustness")
    runs = paper.check(built.folder)
    assert paper.n_runs == 168 and len(runs) == 42
    scales = sorted({s.values["plant.disturbance_scale"] for s, _ in runs})
    assert scales[0] == 0.0 and scales[-1] == 2.0
    assert min(abs(x - paper_high_scale()) for x in scales) < 1e-12  # the paper's 1.6× is run
    assert {s.values["plant.disturbance_sign"] for s, _ in runs} == {1.0, -1.0}
    mc = resolve_campaign("monte_carlo")
    assert len(mc.check(built.folder)) == 200 and mc.noisy


@pytest.mark.slow
def test_a_failing_run_becomes_a_row_and_the_campaign_completes(built, tmp_path) -> None:
    text = GRID.split("[parameters]")[0] + (
        "[parameters]\ncontroller_parameters.lpv.tau_max = "
        f"{{ grid = [{NOMINAL_PLANT.tau_max!r}, -1.0] }}\n"
    )
    path = write_campaign(tmp_path, text)
    res = maglev_lpv.run_campaign(path, built.folder, tmp_path / "out", workers=2)
    assert res.complete and res.total == res.ran == 4 and res.failed == 1
    rows = res.table.to_pylist()
    failed = [r for r in rows if r["status"] == "failed"]
    assert [(r["sample"], r["controller"]) for r in failed] == [(1, "lpv")]
    assert "tau_max" in failed[0]["error"] and failed[0]["success"] is False
    assert [r["status"] for r in rows if r not in failed] == ["ok"] * 3
    report = res.report.read_text()
    assert "## Failed runs" in report and "| 1 | LPV | FmuError: " in report
    assert "| LPV | 2 |" in report and "| 1 |\n" in report.split("## Where")[0]


def start_campaign(args: list[str]) -> subprocess.Popen:
    """`maglev-lpv campaign ARGS` in a child process (stderr piped)."""
    return subprocess.Popen(
        [sys.executable, "-m", "maglev_lpv.cli", "campaign", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for(condition, within: float, what: str) -> None:
    deadline = time.monotonic() + within
    while not condition():
        assert time.monotonic() < deadline, f"no {what} within {within:g} s"
        time.sleep(0.05)


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_runs_and_a_rerun_does_only_the_rest(built, tmp_path) -> None:
    path = write_campaign(tmp_path, GRID, stop=300.0)  # 20 runs of 3001 steps
    out = tmp_path / "out"
    args = [str(path), "--fmus", str(built.folder), "--out", str(out), "--workers", "1"]
    proc = start_campaign(args)
    try:
        wait_for(lambda: len(read_journal(out)) >= 3, START_WITHIN, "three finished runs")
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=STOP_WITHIN)[1]
        stopped = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "maglev-lpv campaign: stopped by SIGINT" in err and "Traceback" not in err, err
    assert stopped < STOP_WITHIN
    first = read_journal(out)
    assert 3 <= len(first) < 20
    assert pq.read_table(out / TABLE).num_rows == len(first)
    assert not (out / "report.md").exists()
    res = maglev_lpv.run_campaign(path, built.folder, out, workers=2)
    assert res.ran == 20 - len(first) and res.complete
    rows = {(r["sample"], r["controller"]): r for r in res.table.to_pylist()}
    for key, row in first.items():  # the finished runs were not run again
        assert (rows[key]["worker"], rows[key]["seconds"]) == (row["worker"], row["seconds"])
    assert len((out / JOURNAL).read_text().splitlines()) == 20
    report = res.report.read_text()
    assert "## Where each controller stops succeeding" in report
    assert (out / "fig_robustness_map.png").read_bytes()[:4] == b"\x89PNG"
    manifest = json.loads((out / "campaign.json").read_text())
    assert manifest["runs"] == 20 and manifest["environment"] == environment()
    assert f"Environment (the campaign's client): {environment_line()}." in report


@contextlib.contextmanager
def dask_processes(folder: Path, workers: int) -> Iterator[str]:
    """A `dask scheduler` (a free port) and `workers` `dask worker` processes (one thread each)
    on localhost; yields the scheduler's address; every process ended afterwards."""
    file = folder / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [*dask, "scheduler", "--port", "0", "--no-dashboard", "--scheduler-file", file],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        wait_for(file.exists, START_WITHIN, "scheduler file")
        wait_for(lambda: "address" in file.read_text(), 10, "scheduler address")
        for _ in range(workers):
            procs.append(
                subprocess.Popen(
                    [*dask, "worker", "--scheduler-file", file, "--nthreads", "1"]
                    + ["--no-dashboard", "--no-nanny"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        address = json.loads(file.read_text())["address"]
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(workers, timeout=START_WITHIN)
        yield address
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.slow
def test_a_campaign_runs_on_a_real_scheduler_and_two_workers(built, tmp_path) -> None:
    path = write_campaign(tmp_path, RANDOM, stop=60.0)  # 6 runs, sensor noise
    with dask_processes(tmp_path, 2) as address:
        far = maglev_lpv.run_campaign(path, built.folder, tmp_path / "far", scheduler=address)
    near = maglev_lpv.run_campaign(path, built.folder, tmp_path / "near", workers=1)
    assert far.complete and near.complete and far.failed == near.failed == 0
    assert len(set(far.table.column("worker").to_pylist())) == 2
    assert len(set(near.table.column("worker").to_pylist())) == 1
    same = [c for c in far.table.column_names if c not in ("worker", "seconds")]
    assert far.table.select(same).equals(near.table.select(same))  # parameters and metrics


def test_a_scheduler_that_is_not_there_is_refused(built, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(execute, "CONNECT_TIMEOUT_S", 1.0)
    path = write_campaign(tmp_path, GRID)
    args = ["--fmus", str(built.folder), "--out", str(tmp_path / "out")]
    rc = main(["campaign", str(path), *args, "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 2 and "--scheduler = 'tcp://127.0.0.1:9' is invalid" in err, err


@pytest.mark.slow
def test_a_campaign_on_native_fmus_matches_the_pythonfmu_one(built, built_native, tmp_path) -> None:
    path = write_campaign(tmp_path, RANDOM, stop=60.0)
    native = maglev_lpv.run_campaign(path, built_native.folder, tmp_path / "native", workers=1)
    python = maglev_lpv.run_campaign(path, built.folder, tmp_path / "python", workers=1)
    assert set(native.table.column("fmu_kind").to_pylist()) == {"native"}
    assert set(python.table.column("fmu_kind").to_pylist()) == {"pythonfmu"}
    for a, b in zip(native.table.to_pylist(), python.table.to_pylist(), strict=True):
        for key in ("sample", "controller", "plant.J", "sensor.noise_deg", "sensor_seed"):
            assert a[key] == b[key], key
        assert (a["status"], a["success"]) == (b["status"], b["success"]) == ("ok", b["success"])
        for key in ("overshoot_deg", "final_error_deg", "impulse_Ns"):  # agree to round-off
            assert a[key] == pytest.approx(b[key], rel=1e-6, abs=1e-9), key
