"""Hostile sizes: the memory a run and a campaign are estimated to take, measured, and a
campaign too large for this machine's memory refused before any work."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from maglev_lpv.campaign import execute, job
from maglev_lpv.campaign.results import fmu_sha256
from maglev_lpv.campaign.spec import Campaign, load_campaign
from maglev_lpv.cli import main
from maglev_lpv.cosim.scenario import run_bytes

from .test_campaign import SCENARIO, STOP_WITHIN, wait_for, write_campaign

PEAK = (
    "import sys\n"
    "from maglev_lpv.cli import main\n"
    "rc = main(sys.argv[1:])\n"
    "status = open('/proc/self/status').read().split('VmHWM:')[1]\n"
    "print(int(status.split()[0]) * 1024)\n"
    "sys.exit(rc)\n"
)
"""The peak RSS [B] of one command in a fresh process (VmHWM; ru_maxrss would start from the
RSS of the process that forked it)."""


def peak_rss(args: list[str]) -> int:
    """The peak RSS [B] of `maglev-lpv ARGS` run in a child process."""
    done = subprocess.run(
        [sys.executable, "-c", PEAK, "-q", *args], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return int(done.stdout.split()[-1])


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
@pytest.mark.slow
def test_the_memory_estimate_of_a_run_is_within_1p5x_of_its_measured_growth(
    built_native, tmp_path
) -> None:
    peaks = {}
    for steps in (10, 200_000):
        path = tmp_path / f"s{steps}.toml"
        text = SCENARIO.format(stop=steps * 0.1).replace('"lpv", "hinf_pointing"', '"lpv"')
        path.write_text(text)
        args = ["simulate", str(path), "--fmus", str(built_native.folder), "--out"]
        peaks[steps] = peak_rss([*args, str(tmp_path / f"out{steps}")])
    growth = peaks[200_000] - peaks[10]
    estimate = run_bytes(200_000 - 10)
    assert growth / 1.5 < estimate < growth * 1.5, (estimate, growth, peaks)


TINY = """scenario = "base.toml"
[parameters]
plant.disturbance_scale = {{ grid = {{ start = 0.0, stop = 1.0, count = {count} }} }}
"""  # 2 * count runs of 10 steps (write_campaign(..., stop=1.0))


def test_a_campaign_too_large_for_the_memory_is_refused_before_any_work(
    built, tmp_path, capsys, monkeypatch
) -> None:
    def no_work(*args: object) -> None:
        raise AssertionError("samples drawn or a cluster started for a refused campaign")

    monkeypatch.setattr(job, "available_memory", lambda: 512 * 2**20)
    monkeypatch.setattr(job, "client", no_work)
    monkeypatch.setattr(Campaign, "validate", no_work)
    path = write_campaign(tmp_path, TINY.format(count=499_999), stop=1.0)  # 999 998 runs
    out = tmp_path / "out"
    rc = main(["campaign", str(path), "--fmus", str(built.folder), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    need = job.memory_estimate(load_campaign(path), job.default_workers()) / 2**30
    assert (
        f"999998 runs need about {need:.1f} GiB of memory, more than the 0.5 GiB available" in err
    )
    most = (512 * 2**20 - job.CLIENT_BYTES - job.default_workers() * run_bytes(10)) // 1500
    assert f"allowed at most about {most} runs here" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_runs_are_submitted_in_a_bounded_window_and_journaled_as_they_finish(
    built, tmp_path
) -> None:
    spec = load_campaign(write_campaign(tmp_path, TINY.format(count=1000), stop=1.0))
    drawn = 0

    def runs() -> Iterator[tuple]:
        nonlocal drawn
        for sample in spec.validate():
            for controller in spec.controllers:
                drawn += 1
                yield sample, spec.scenario(sample), controller

    hashes = fmu_sha256(built.folder, spec)
    rows: list[dict] = []
    seen: list[int] = []  # runs drawn when each row arrived

    def record(row: dict) -> None:
        rows.append(row)
        seen.append(drawn)
        if len(rows) == 30:
            raise KeyboardInterrupt  # Ctrl-C: the runs in flight are cancelled

    with execute.client(None, 1) as c:
        limit = execute.window(c)
        with pytest.raises(KeyboardInterrupt):
            execute.execute(c, built.folder, hashes, runs(), spec.success, record, total=2000)
        wait_for(lambda: not c.who_has(), STOP_WITHIN, "the cancelled runs gone")
    assert len(rows) == 30 and all(r["status"] == "ok" for r in rows), rows[0]
    assert seen[0] <= limit and all(s <= limit + i for i, s in enumerate(seen)), (limit, seen)
    assert drawn <= limit + 30
