"""Ctrl-C and SIGTERM at any moment of a command's life: during the start-up imports and in the
moments after the work (the interpreter's teardown). The handlers hold until the process exits:
exit code 130 / 143 with one line, never a traceback or a death by the signal. Each case sends
its signal at random offsets to a loop of child processes (TRIES of each, for export-ssp,
simulate and build-fmus), bounded in time; the offsets come from an undisturbed run's timings
on the same machine (a slower one gets later signals)."""

from __future__ import annotations

import json
import random
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from .test_campaign import SCENARIO

TRIES = 8  # child processes per case
TIMEOUT_S = 60.0
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def program() -> list[str]:
    exe = Path(sys.executable).with_name("maglev-lpv")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "maglev_lpv.cli"]


def command(name: str, built: object, tmp: Path, out: Path) -> list[str]:
    """The arguments of `maglev-lpv NAME` writing `out` (simulate: a 20 s scenario in `tmp`)."""
    if name == "export-ssp":
        return ["export-ssp", "paper_ramp_nominal", "--fmus", str(built.folder), "--out", str(out)]
    if name == "simulate":
        scenario = tmp / "short.toml"
        scenario.write_text(SCENARIO.format(stop=20.0))
        return ["simulate", str(scenario), "--fmus", str(built.folder), "--out", str(out)]
    return ["build-fmus", "--controllers", str(built.controllers), "--out", str(out)]


COMMANDS = ("export-ssp", "simulate", "build-fmus")


def start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [*program(), *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


def whole(name: str, out: Path) -> bool:
    """Whether the output of command `name` is complete."""
    if name == "export-ssp":
        return zipfile.ZipFile(out).testzip() is None
    if name == "simulate":
        return bool(json.loads((out / "metrics.json").read_text()))
    fmus = sorted(out.glob("*.fmu"))
    return len(fmus) == 6 and all(zipfile.ZipFile(f).testzip() is None for f in fmus)


def catches(pid: int, signum: int) -> bool:
    """Whether process `pid` has a handler for `signum` (Linux: SigCgt in /proc/PID/status)."""
    status = Path(f"/proc/{pid}/status").read_text()
    mask = next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt"))
    return bool(int(mask, 16) >> (signum - 1) & 1)


def check_stopped(proc: subprocess.Popen, signum: int, err: str, context: object) -> None:
    """Exit 0 (the signal came after the exit) or 128 + signum with one line, no traceback."""
    lines = [line for line in err.splitlines() if line.strip()]
    if proc.returncode == 0:
        assert "Traceback" not in err, (context, err)
        return
    assert proc.returncode == 128 + signum, (context, proc.returncode, err)
    stopped = [line for line in lines if "stopped by" in line]
    assert len(stopped) == 1 and signal.Signals(signum).name in stopped[0], (context, err)
    assert "Traceback" not in err and "Exception ignored" not in err, (context, err)


def until(condition, what: str) -> float:
    """Poll `condition` every millisecond; the time it became true [s, monotonic]."""
    deadline = time.monotonic() + TIMEOUT_S
    while not condition():
        assert time.monotonic() < deadline, f"no {what} within {TIMEOUT_S:g} s"
        time.sleep(0.001)
    return time.monotonic()


def handling(proc: subprocess.Popen) -> float:
    """When the interpreter of `proc` catches SIGINT (its own initialization done; from here on
    the package's handlers must hold, bar the interpreter's site and the console script's
    `import re` before the package, which no code of the package can cover) [s, monotonic]."""
    return until(lambda: catches(proc.pid, signal.SIGINT), "SIGINT handler")


def placed(proc: subprocess.Popen, out: Path) -> float:
    """When `proc`'s output `out` is in place (or it exited) [s, monotonic]."""
    return until(lambda: out.exists() or proc.poll() is not None, "output")


def before_the_package() -> float:
    """How long this machine's interpreter takes from catching SIGINT to the end of `import re`
    and its exit, without the package [s] (the least of 3 runs)."""
    times = []
    for _ in range(3):
        proc = subprocess.Popen([sys.executable, "-c", "import re"])
        ready = handling(proc)
        proc.wait(timeout=TIMEOUT_S)
        times.append(time.monotonic() - ready)
    return min(times)


def timings(args: list[str], out: Path) -> tuple[float, float]:
    """Undisturbed runs of `args` (the least of 3): the start-up [s] (from handling to the
    command's first line on stderr, which comes after its imports) and the end [s] (from the
    output in place to the exit). Measured on this machine: the signals' offsets scale with
    its speed."""
    starts, ends = [], []
    for _ in range(3):
        if out.is_dir():
            shutil.rmtree(out)
        out.unlink(missing_ok=True)
        proc = start(args)
        ready = handling(proc)
        proc.stderr.readline()
        starts.append(time.monotonic() - ready)
        done = placed(proc, out)
        err = proc.communicate(timeout=TIMEOUT_S)[1]
        assert proc.returncode == 0, err
        ends.append(time.monotonic() - done)
    return min(starts), min(ends)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
@pytest.mark.slow
@pytest.mark.parametrize("name", COMMANDS)
def test_a_signal_during_the_start_up_imports_ends_with_one_line(built, tmp_path, name):
    rng = random.Random(25)
    starting, _ = timings(command(name, built, tmp_path, tmp_path / "t"), tmp_path / "t")
    early = 2 * before_the_package()
    assert early < 0.5 * starting, (early, starting)
    early_enough = 0
    for i in range(TRIES):
        # after the interpreter's own start (with a margin of 2x), within the first half of
        # the command's start-up: its imports and the start of its work
        signum, offset = SIGNALS[i % 2], rng.uniform(early, 0.5 * starting)
        out = tmp_path / f"x{i}"
        proc = start(command(name, built, tmp_path, out))
        handling(proc)
        time.sleep(offset)
        proc.send_signal(signum)
        err = proc.communicate(timeout=TIMEOUT_S)[1]
        check_stopped(proc, signum, err, (name, i, signum, offset, starting))
        if out.exists():  # the machine was faster than measured: the output came first
            assert whole(name, out), (name, i, offset, starting)
        else:
            assert proc.returncode != 0, (name, i, offset, starting, err)
            early_enough += 1
    # the machine's load varies (other jobs share it): most signals must still come early
    assert early_enough >= TRIES // 2, (name, early_enough, starting)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
@pytest.mark.slow
@pytest.mark.parametrize("name", COMMANDS)
def test_a_signal_after_the_work_ends_with_one_line_and_the_output_whole(built, tmp_path, name):
    rng = random.Random(25)
    _, ending = timings(command(name, built, tmp_path, tmp_path / "t"), tmp_path / "t")
    for i in range(TRIES):
        signum, offset = SIGNALS[i % 2], rng.uniform(0.0, ending)
        out = tmp_path / f"x{i}"
        proc = start(command(name, built, tmp_path, out))
        placed(proc, out)  # the swap is done
        time.sleep(offset)
        proc.send_signal(signum)
        err = proc.communicate(timeout=TIMEOUT_S)[1]
        check_stopped(proc, signum, err, (name, i, signum, offset, ending))
        assert whole(name, out), (name, i)


def test_a_signal_deferred_by_an_import_at_the_very_end_is_not_lost_nor_a_sigalrm_death():
    """A signal deferred during an import (re-delivered by SIGALRM) that is still pending when
    the program exits: its one line and 128 + signum, not a silent exit 0 or a death by
    SIGALRM in the interpreter's teardown (seen once in the whole suite as exit -14)."""
    code = (
        "import signal, time\n"
        "from maglev_lpv import cli\n"
        "cli.hold_signals()\n"
        "cli._Stop.working = False\n"
        "cli._Stop.deferred = signal.SIGTERM\n"
        "signal.setitimer(signal.ITIMER_REAL, 0.05)\n"
        "cli._ignore_from_here()\n"
        "time.sleep(0.3)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=TIMEOUT_S
    )
    assert done.returncode == 128 + signal.SIGTERM, (done.returncode, done.stderr)
    assert done.stderr.strip().splitlines() == ["maglev-lpv: stopped by SIGTERM as it exited"]
