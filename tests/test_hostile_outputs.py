"""Outputs under hostile timing: a command on a folder while another writes inside it, a signal
between the two renames of a swap, SIGKILL in the middle of the work. Each case runs in child
processes, bounded in time, a few times over (REPEATS)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from maglev_lpv.outputs import output_file, output_folder

REPEATS = 3  # of each race / signal case
TIMEOUT_S = 60.0  # a child process that runs longer has hung

WRITER = r"""
import sys, time
from pathlib import Path
from maglev_lpv.outputs import output_folder

out, name, text, hold = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
with output_folder(Path(out), keep=True) as tmp:
    print("writing", flush=True)
    time.sleep(hold)
    (tmp / name).write_text(text)
print("done", flush=True)
"""


def writer(out: Path, name: str, text: str, hold: float) -> subprocess.Popen:
    """A child writing `name` = `text` into the output folder `out` (keeping what is there),
    `hold` s after it took the output."""
    return subprocess.Popen(
        [sys.executable, "-c", WRITER, str(out), name, text, str(hold)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(proc: subprocess.Popen) -> str:
    out, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 0, err
    return out


@pytest.mark.parametrize(
    ("outer_first", "holds"),
    [(True, (1.5, 0.0)), (False, (1.0, 2.0))],
    ids=["folder-first", "inner-first"],
)
def test_an_output_inside_another_running_output_is_not_lost(tmp_path, outer_first, holds):
    """`design --out D` and `build-fmus --out D/fmus` at once: before, the design's copy of D
    (taken at its start) was swapped in over the new D/fmus, whichever started first; now the
    second waits for the first."""
    for i in range(REPEATS):
        d = tmp_path / f"d{i}"
        (d / "fmus").mkdir(parents=True)
        (d / "fmus" / "fmu").write_text("old")
        first, second = (d, d / "fmus") if outer_first else (d / "fmus", d)
        a = writer(first, "fmu" if first.name == "fmus" else "design", "new", holds[0])
        assert a.stdout.readline() == "writing\n", a.stderr.read()
        b = writer(second, "fmu" if second.name == "fmus" else "design", "new", holds[1])
        finish(a), finish(b)
        assert (d / "fmus" / "fmu").read_text() == "new", i
        assert (d / "design").read_text() == "new", i


def test_outputs_side_by_side_in_one_folder_do_not_wait(tmp_path):
    a = writer(tmp_path / "d" / "a", "x", "1", 3.0)
    assert a.stdout.readline() == "writing\n"
    start = time.monotonic()
    finish(writer(tmp_path / "d" / "b", "x", "1", 0.0))
    assert time.monotonic() - start < 2.5 and a.poll() is None  # b did not wait for a
    finish(a)


SWAP = r"""
import os, signal, sys
from pathlib import Path
from maglev_lpv.outputs import output_folder

out, signum = Path(sys.argv[1]), int(sys.argv[2])
replace = os.replace


def terminated(signum, frame):  # as the command line has it
    raise KeyboardInterrupt


signal.signal(signal.SIGTERM, terminated)


def replace_then_signal(src, dst):
    replace(src, dst)
    if ".old-" in str(dst):  # the old output moved away, the new one not yet in
        os.kill(os.getpid(), signum)


os.replace = replace_then_signal
try:
    with output_folder(out) as tmp:
        (tmp / "version").write_text("2")
except KeyboardInterrupt:
    sys.exit(130)
"""


def swap_with_signal(out: Path, signum: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", SWAP, str(out), str(int(signum))],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_between_the_renames_of_a_swap_loses_nothing(tmp_path, signum):
    for i in range(REPEATS):
        out = tmp_path / f"out{i}"
        out.mkdir()
        (out / "version").write_text("1")
        proc = swap_with_signal(out, signum)
        # the signal waits for the swap to end: the new output is in, nothing is left over
        assert proc.returncode == 130, proc.stderr
        assert (out / "version").read_text() == "2", (i, proc.returncode)
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(f".out{i}.")) == [
            f".out{i}.lock"
        ]


def test_an_output_stranded_by_sigkill_in_a_swap_is_moved_back(tmp_path):
    """SIGKILL cannot be held back: the old output stays in .NAME.old-<pid>-*, and the next
    command on the output moves it back before it starts."""
    for i in range(REPEATS):
        out = tmp_path / f"out{i}"
        out.mkdir()
        (out / "version").write_text("1")
        proc = swap_with_signal(out, signal.SIGKILL)
        assert proc.returncode == -signal.SIGKILL and not out.exists()
        with output_folder(out, keep=True) as tmp:
            assert (tmp / "version").read_text() == "1"
        assert (out / "version").read_text() == "1"
        assert not list(tmp_path.glob(f".out{i}.old-*"))


KILLED = r"""
import sys, time
from pathlib import Path
from maglev_lpv.outputs import output_file, output_folder

out, kind = Path(sys.argv[1]), sys.argv[2]
with (output_folder if kind == "folder" else output_file)(out) as tmp:
    (tmp / "x" if kind == "folder" else tmp).write_text("half")
    print("writing", flush=True)
    time.sleep(60)
"""


@pytest.mark.parametrize("kind", ["folder", "file"])
def test_leftovers_of_a_killed_command_are_cleaned_by_the_next(tmp_path, kind):
    make = output_folder if kind == "folder" else output_file
    for i in range(REPEATS):
        out = tmp_path / f"out{i}"
        proc = subprocess.Popen(
            [sys.executable, "-c", KILLED, str(out), kind], stdout=subprocess.PIPE, text=True
        )
        try:
            assert proc.stdout.readline() == "writing\n"
        finally:
            proc.kill()
            proc.wait(timeout=TIMEOUT_S)
        assert len(list(tmp_path.glob(f".out{i}.new-*"))) == 1  # what SIGKILL leaves
        with make(out) as tmp:
            (tmp / "x" if kind == "folder" else tmp).write_text("whole")
        assert not list(tmp_path.glob(f".out{i}.new-*")), i


def test_a_leftover_of_a_live_process_is_kept(tmp_path):
    """Only leftovers whose owner has ended are deleted (the pid is in the name)."""
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        other = tmp_path / f".out.new-{live.pid}-abc"
        other.mkdir()
        dead = tmp_path / ".out.new-abc"  # no pid (an older version's name): stale
        dead.mkdir()
        with output_folder(tmp_path / "out") as tmp:
            (tmp / "x").write_text("1")
        assert other.is_dir() and not dead.exists()
    finally:
        live.kill()
        live.wait()
    assert os.path.isdir(other)
