"""Hostile tests of the campaigns: a worker SIGKILLed mid-run, the CLI SIGKILLed while it
writes, a rerun with another campaign file or other FMUs into the same folder, and campaign
files built to break the checks."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import zipfile
from collections.abc import Iterator

import psutil
import pyarrow.parquet as pq
import pytest

import maglev_lpv
from maglev_lpv.campaign import job
from maglev_lpv.campaign.results import JOURNAL, TABLE, read_journal
from maglev_lpv.cli import main

from .test_campaign import START_WITHIN, STOP_WITHIN, wait_for, write_campaign

SHORT = """scenario = "base.toml"
[parameters]
plant.disturbance_scale = { grid = [0.0, 0.5, 1.0] }
"""  # 3 samples x 2 controllers


@contextlib.contextmanager
def campaign_process(args: list[str]) -> Iterator[subprocess.Popen]:
    """`maglev-lpv campaign ARGS` in its own process group; the whole group (the CLI and its
    worker processes) SIGKILLed afterwards if anything is left."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "maglev_lpv.cli", "-q", "campaign", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=STOP_WITHIN)


def worker_processes(pid: int) -> list[psutil.Process]:
    """The Dask worker processes of the local cluster of the campaign process `pid`."""
    return [
        p
        for p in psutil.Process(pid).children(recursive=True)
        if any("spawn_main" in a for a in p.cmdline())
    ]


@pytest.mark.slow
def test_a_worker_killed_mid_run_is_retried_and_the_campaign_completes(built, tmp_path) -> None:
    path = write_campaign(tmp_path, SHORT, stop=300.0)
    out = tmp_path / "out"
    args = [str(path), "--fmus", str(built.folder), "--out", str(out), "--workers", "1"]
    with campaign_process(args) as proc:
        wait_for(lambda: len(read_journal(out)) >= 1, START_WITHIN, "a finished run")
        (victim,) = worker_processes(proc.pid)
        victim.send_signal(signal.SIGKILL)  # in the middle of the second run (3001 steps)
        err = proc.communicate(timeout=START_WITHIN)[1]
    assert proc.returncode == 0, err
    rows = pq.read_table(out / TABLE).to_pylist()
    assert sorted((r["sample"], r["controller"]) for r in rows) == [
        (s, c) for s in range(3) for c in ("hinf_pointing", "lpv")
    ]
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    assert len({r["worker"] for r in rows}) == 2  # the nanny's new worker did the rest
    assert len((out / JOURNAL).read_text().splitlines()) == 6
    assert (out / "report.md").exists()


@pytest.mark.slow
def test_a_cli_killed_while_writing_loses_and_duplicates_nothing(built, tmp_path) -> None:
    path = write_campaign(tmp_path, SHORT, stop=300.0)
    out = tmp_path / "out"
    args = [str(path), "--fmus", str(built.folder), "--out", str(out), "--workers", "1"]
    with campaign_process(args) as proc:
        wait_for(lambda: len(read_journal(out)) >= 2, START_WITHIN, "two finished runs")
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=STOP_WITHIN)
    first = read_journal(out)
    with open(out / JOURNAL, "ab") as f:  # the CLI killed in the middle of a line
        f.write(b'{"sample": 2, "controller": "lpv", "status": "o')
    res = maglev_lpv.run_campaign(path, built.folder, out, workers=1)
    assert res.complete and res.ran == 6 - len(first)
    rows = pq.read_table(out / TABLE).to_pylist()
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows)
    by_key = {(r["sample"], r["controller"]): r for r in rows}
    for key, row in first.items():  # kept, not run again
        assert by_key[key]["worker"] == row["worker"]
    lines = (out / JOURNAL).read_text().splitlines()
    assert len(lines) == 7 and lines[len(first)].endswith('"status": "o')  # only the torn one
    again = maglev_lpv.run_campaign(path, built.folder, out, workers=1)
    assert again.ran == 0 and again.table.equals(res.table)


def test_a_rerun_with_another_campaign_file_or_other_fmus_is_refused(
    built, tmp_path, capsys, monkeypatch
) -> None:
    path = write_campaign(tmp_path, SHORT + "# first\n", stop=5.0)
    out = tmp_path / "out"
    fmus = tmp_path / "fmus"
    shutil.copytree(built.folder, fmus)
    assert main(["-q", "campaign", str(path), "--fmus", str(fmus), "--out", str(out)]) == 0
    before = (out / JOURNAL).read_bytes()
    capsys.readouterr()

    def no_cluster(*args: object) -> None:
        raise AssertionError("a cluster started for a campaign that is refused")

    monkeypatch.setattr(job, "client", no_cluster)
    path.write_text(SHORT.replace("0.5, ", ""))
    assert main(["-q", "campaign", str(path), "--fmus", str(fmus), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds runs of another campaign (campaign_sha256, sample_table_sha256" in err, err
    assert len(err.strip().splitlines()) == 1
    path.write_text(SHORT + "# first\n")
    with zipfile.ZipFile(fmus / "LpvController.fmu", "a") as z:  # another, still valid, FMU
        z.writestr("documentation/extra.txt", "changed")
    assert main(["-q", "campaign", str(path), "--fmus", str(fmus), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds runs of another campaign (fmu_sha256 differ)" in err, err
    assert (out / JOURNAL).read_bytes() == before  # nothing run, nothing lost


PARAMS = 'scenario = "base.toml"\n{top}[parameters]\n{params}\n'
HOSTILE = {
    "nan min": (
        "plant.J = { normal = [0.006, 0.0006], min = nan }",
        "parameters.plant.J.min = nan",
    ),
    "inf high": ("plant.J = { uniform = [0.005, inf] }", "parameters.plant.J.uniform = inf"),
    "nan grid value": ("plant.J = { grid = [0.006, nan] }", "parameters.plant.J.grid = nan"),
    "-inf grid start": (
        "plant.J = { grid = { start = -inf, stop = 1.0, count = 3 } }",
        "parameters.plant.J.grid.start = -inf is invalid: allowed a finite number",
    ),
    "min > max": (
        "plant.J = { normal = [0.006, 0.0006], min = 0.007, max = 0.005 }",
        "parameters.plant.J.max = 0.005 is invalid: allowed > min = 0.007",
    ),
    "grid of 0 points": (
        "plant.J = { grid = { start = 0.005, stop = 0.007, count = 0 } }",
        "parameters.plant.J.grid.count = 0 is invalid",
    ),
    "empty grid": ("plant.J = { grid = [] }", "parameters.plant.J.grid = [] is invalid"),
    "grid of 10^9 points": (
        "plant.J = { grid = { start = 0.005, stop = 0.007, count = 1_000_000_000 } }",
        "parameters.plant.J.grid.count = 1000000000 is invalid",
    ),
    "grids of 10^12 runs": (
        "plant.J = { grid = { start = 0.005, stop = 0.007, count = 1_000_000 } }\n"
        "plant.omega0 = { grid = { start = 0.0, stop = 0.001, count = 1_000_000 } }",
        "at most 1000000 runs in all (2000000000000)",
    ),
    "samples = 0": (
        "plant.J = { uniform = [0.005, 0.007] }",
        "samples = 0 is invalid",
        "samples = 0",
    ),
    "samples = 10^9": (
        "plant.J = { uniform = [0.005, 0.007] }",
        "samples = 1000000000 is invalid",
        "samples = 1_000_000_000",
    ),
    "unknown distribution": ("plant.J = { lognormal = [0.0, 1.0] }", "unknown key [parameters."),
    "no distribution": ("plant.J = { }", "parameters.plant.J = {} is invalid: allowed exactly one"),
    "two distributions": (
        "plant.J = { uniform = [0.005, 0.007], grid = [0.006] }",
        "allowed exactly one of grid",
    ),
    "FMU parameter that does not exist": (
        "controller_parameters.lpv.bogus = { grid = [1.0] }",
        "controller_parameters.lpv.bogus: parameter 'bogus' does not exist in LpvController.fmu",
    ),
    "parameter of a controller not in the campaign": (
        "controller_parameters.switching.rho_switch = { grid = [1.0] }",
        "unknown parameter 'controller_parameters.switching.rho_switch'",
    ),
    "the same parameter twice (quoted and dotted)": (
        'plant.J = { grid = [0.005] }\n"plant.J" = { grid = [0.007] }',
        "parameters.plant.J = {'grid': [0.007]} is invalid: allowed one entry per parameter",
    ),
    "thruster_authority and plant.tau_max": (
        "thruster_authority = { grid = [0.5] }\nplant.tau_max = { grid = [1e-5] }",
        "parameters.plant.tau_max = {'grid': [1e-05]} is invalid: allowed a parameter no other "
        "one sets (parameters.thruster_authority sets plant.tau_max)",
    ),
    "anti_windup and controllers.anti_windup": (
        "anti_windup = { grid = [true] }\ncontrollers.anti_windup = { grid = [false] }",
        "(parameters.anti_windup sets hinf_pointing/anti_windup)",
    ),
    "controllers.X and controller_parameters.c.X": (
        "controllers.anti_windup = { grid = [true] }\n"
        "controller_parameters.lpv.anti_windup = { grid = [false] }",
        "parameters.controller_parameters.lpv.anti_windup = {'grid': [False]} is invalid: "
        "allowed a parameter no other one sets (parameters.controllers.anti_windup sets "
        "lpv/anti_windup)",
    ),
    "negative seed": (
        "plant.J = { uniform = [0.005, 0.007] }",
        "seed = -1 is invalid",
        "seed = -1",
    ),
    "seed above 2^63 - 1": (
        "plant.J = { uniform = [0.005, 0.007] }",
        "seed = 9223372036854775808 is invalid",
        "seed = 9223372036854775808",
    ),
    "float seed": ("plant.J = { uniform = [0.005, 0.007] }", "seed = 1.5 is invalid", "seed = 1.5"),
    "negative sensor seed": ("sensor.seed = { grid = [-1] }", "sensor.seed = -1 is invalid"),
}


@pytest.mark.parametrize("case", HOSTILE, ids=list(HOSTILE))
def test_hostile_campaign_files_are_rejected_before_any_work(built, tmp_path, capsys, case) -> None:
    params, message, *top = HOSTILE[case]
    path = write_campaign(
        tmp_path, PARAMS.format(top="".join(f"{t}\n" for t in top), params=params)
    )
    out = tmp_path / "out"
    rc = main(["campaign", str(path), "--fmus", str(built.folder), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("maglev-lpv campaign: CampaignError: ") and message in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_campaign_file_that_is_not_utf8_is_rejected(built, tmp_path, capsys) -> None:
    path = write_campaign(tmp_path, "")
    path.write_bytes(b'scenario = "base.toml"\ndescription = "\xff"\n[parameters]\n')
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--fmus", str(built.folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: not UTF-8 text (invalid start byte at byte 38)" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.slow
def test_a_run_whose_worker_dies_past_the_retries_becomes_a_failed_row(built, tmp_path) -> None:
    import threading

    import dask

    path = write_campaign(tmp_path, SHORT, stop=300.0)
    out = tmp_path / "out"
    killed: list[int] = []

    def kill_one_worker() -> None:
        wait_for(lambda: len(read_journal(out)) >= 1, START_WITHIN, "a finished run")
        victim = worker_processes(os.getpid())[0]
        killed.append(victim.pid)
        victim.send_signal(signal.SIGKILL)

    killer = threading.Thread(target=kill_one_worker, daemon=True)
    killer.start()
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # no retry
        res = maglev_lpv.run_campaign(path, built.folder, out, workers=1)
    killer.join(timeout=STOP_WITHIN)
    assert killed and res.complete and res.ran == 6
    failed = [r for r in res.table.to_pylist() if r["status"] == "failed"]
    assert failed, res.table.column("error").to_pylist()
    for row in failed:  # the run it was running (and any queued on it: Dask counts them too)
        assert row["error"].startswith("KilledWorker: ") and row["success"] is False, row
        assert row["worker"] == "" and row["seconds"] is None
    assert len(failed) < 6 and len({r["worker"] for r in res.table.to_pylist()}) == 3
    assert "## Failed runs" in res.report.read_text()


TINY = """scenario = "base.toml"
[parameters]
plant.disturbance_scale = { grid = { start = 0.0, stop = 1.0, count = 10_000 } }
"""  # 20 000 runs of 10 steps (stop = 1 s)


@pytest.mark.slow
def test_ctrl_c_in_a_campaign_of_20000_runs_keeps_what_finished_and_resumes(
    built_native, tmp_path
) -> None:
    path = write_campaign(tmp_path, TINY, stop=1.0)
    out = tmp_path / "out"
    args = [str(path), "--fmus", str(built_native.folder), "--out", str(out), "--workers", "1"]
    for _ in range(2):  # interrupted, then resumed and interrupted again
        before = len(read_journal(out))
        with campaign_process(args) as proc:
            wait_for(
                lambda n=before: len(read_journal(out)) >= n + 50,
                START_WITHIN,
                "50 runs journaled while the campaign runs",
            )
            os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the CLI and its workers
            err = proc.communicate(timeout=STOP_WITHIN)[1]
        assert proc.returncode == 130, err
        assert err.strip() == "maglev-lpv campaign: stopped by SIGINT", err
        lines = (out / JOURNAL).read_text().splitlines()
        keys = [(r["sample"], r["controller"]) for r in map(json.loads, lines)]
        assert len(keys) >= before + 50 and len(set(keys)) == len(keys)  # none run twice
        assert pq.read_table(out / TABLE).num_rows == len(keys)
