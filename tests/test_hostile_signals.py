"""Ctrl-C and SIGTERM at any moment of a command's life: during the start-up imports and in the
moments after the work (the interpreter's teardown). The handlers hold until the process exits:
exit code 130 / 143 with one line, never a traceback or a death by the signal. Each case sends
its signal at random offsets to a loop of child processes (TRIES of each), bounded in time."""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

TRIES = 8  # child processes per case
TIMEOUT_S = 60.0
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def program() -> list[str]:
    exe = Path(sys.executable).with_name("maglev-lpv")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "maglev_lpv.cli"]


def export_ssp(fmus: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*program(), "export-ssp", "paper_ramp_nominal", "--fmus", str(fmus), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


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


START_UP_S = (0.1, 0.25)
"""Offsets [s] of the start-up signals, from the moment the interpreter catches SIGINT (its own
initialization done): the package's imports before `main` and the command's own imports. The
interpreter's site and the console script's `import re` before the package (about 0.03 s idle,
more on a busy machine) are not covered."""


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
@pytest.mark.slow
def test_a_signal_during_the_start_up_imports_ends_with_one_line(built, tmp_path):
    rng = random.Random(25)
    for i in range(TRIES):
        signum, offset = SIGNALS[i % 2], rng.uniform(*START_UP_S)
        proc = export_ssp(built.folder, tmp_path / f"x{i}.ssp")
        deadline = time.monotonic() + TIMEOUT_S
        while not catches(proc.pid, signal.SIGINT) and time.monotonic() < deadline:
            time.sleep(0.001)
        time.sleep(offset)
        proc.send_signal(signum)
        err = proc.communicate(timeout=TIMEOUT_S)[1]
        check_stopped(proc, signum, err, (i, signum, offset))
        assert proc.returncode != 0 and not (tmp_path / f"x{i}.ssp").exists()


@pytest.mark.slow
def test_a_signal_after_the_work_ends_with_one_line_and_the_output_whole(built, tmp_path):
    rng = random.Random(25)
    for i in range(TRIES):
        signum, offset = SIGNALS[i % 2], rng.uniform(0.0, 0.05)
        out = tmp_path / f"x{i}.ssp"
        proc = export_ssp(built.folder, out)
        seen = proc.stderr.readline()  # "wrote ...": the output is in, main is about to return
        assert seen.startswith("wrote"), seen
        time.sleep(offset)
        proc.send_signal(signum)
        err = seen + proc.communicate(timeout=TIMEOUT_S)[1]
        check_stopped(proc, signum, err, (i, signum, offset))
        assert zipfile.ZipFile(out).testzip() is None
