"""Outputs that never mix, tear or get lost: every command writes into a fresh temporary sibling
of its output and swaps it in only when complete, under a lock; the output path is checked
before any work.

    with output_folder("out/runs", keep=True) as tmp:   # tmp starts as a copy of out/runs
        write_runs(runs, tmp)                            # swapped in on success only

A failed or interrupted command leaves the previous complete output as it was. Two commands on
one output, or on two outputs one inside the other (`design --out D` and `build-fmus --out
D/fmus`): the second waits for the first (up to `wait` seconds) and then refuses. The swap (two
renames) runs with SIGINT/SIGTERM/SIGHUP held back; what a killed command left beside its output
(`.NAME.new-<pid>-*`, `.NAME.old-<pid>-*`) is cleaned up, or moved back, by the next command on
that output.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import logging
import os
import random
import shutil
import signal
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from .errors import ParameterError

log = logging.getLogger(__name__)

LOCK_WAIT_S = 60.0
HELD_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
"""Signals held back during a swap (delivered right after it)."""

_HELD: set[Path] = set()
"""The outputs this process holds the lock of (nested commands of one process do not wait for
themselves: a campaign writes results.parquet inside the folder it holds)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fresh(path: Path, mode: int) -> Path:
    """Give a mkdtemp/mkstemp path (0700/0600) the permissions a plain mkdir/open would give."""
    os.chmod(path, mode & ~_umask())
    return path


def check_output(out: Path, inputs: Iterable[Path] = (), field: str = "--out") -> Path:
    """`out` resolved, after checking that it can be written and touches no input.

    Its parent must be a writable folder (created if missing); `out` must not be an existing file
    (folders) and must not be, contain or lie inside any of `inputs`. ParameterError names
    `field` and what is allowed.
    """
    out = Path(out).resolve()
    for item in inputs:
        item = Path(item).resolve()
        if out == item or item.is_relative_to(out) or out.is_relative_to(item):
            raise ParameterError(
                f"{field} = {str(out)!r} is invalid: allowed a path that is "
                f"neither {str(item)!r} nor inside or around it (an input)"
            )
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(
            f"{field} = {str(out)!r} is invalid: its folder cannot be created ({exc.strerror})"
        ) from None
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(
            f"{field} = {str(out)!r} is invalid: allowed a path in a writable folder"
        )
    return out


def lock_path(out: Path) -> Path:
    """The lock file of output `out`: `.<name>.lock` beside it."""
    return out.parent / f".{out.name}.lock"


def _held_elsewhere(lock: Path) -> bool:
    """Whether another command holds the lock file `lock` (False if there is none)."""
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def _busy_around(out: Path) -> Path | None:
    """An output of another running command that contains `out` or lies inside it (None:
    none). Each command takes its own lock before it looks, so of two that start together at
    least one sees the other."""
    for folder in out.parents:
        if folder not in _HELD and _held_elsewhere(lock_path(folder)):
            return folder
    if not out.is_dir() or out.is_symlink():
        return None
    for root, _, files in os.walk(out):
        for name in files:
            if name.startswith(".") and name.endswith(".lock") and len(name) > 6:
                inner = Path(root) / name[1:-5]
                if inner not in _HELD and _held_elsewhere(Path(root) / name):
                    return inner
    return None


def _try_lock(out: Path) -> tuple[IO | None, Path | None]:
    """(the open lock file, None) when `out` is ours; (None, the output in the way) if not."""
    f = open(lock_path(out), "a")  # noqa: SIM115 (closed by locked())
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        return None, out
    busy = _busy_around(out)
    if busy is not None:
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()
        return None, busy
    return f, None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner_gone(leftover: Path, prefix: str) -> bool:
    """Whether the process named in `leftover` (`<prefix><pid>-*`) has ended (True for a name
    without a pid: under the output's lock no live command owns one)."""
    pid = leftover.name[len(prefix) :].split("-", 1)[0]
    return not (pid.isdigit() and int(pid) != os.getpid() and _pid_alive(int(pid)))


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def recover(out: Path) -> None:
    """Clean up what killed commands left beside `out` (call it holding the output's lock): a
    `.NAME.new-*` is deleted; a `.NAME.old-*` (the previous output, renamed away by a swap) is
    moved back if `out` is missing (the command died between the swap's two renames), deleted
    otherwise. Only leftovers whose owner process has ended."""
    name = glob.escape(out.name)
    for kind in ("new", "old"):
        prefix = f".{out.name}.{kind}-"
        for leftover in sorted(out.parent.glob(f".{name}.{kind}-*")):
            if not _owner_gone(leftover, prefix):
                continue
            kept = leftover / out.name
            if kind == "old" and not os.path.lexists(out) and os.path.lexists(kept):
                os.replace(kept, out)
                log.warning("%s: restored from %s (a command was killed in its swap)", out, kept)
            _remove(leftover)


@contextlib.contextmanager
def locked(out: Path, wait: float = LOCK_WAIT_S) -> Iterator[None]:
    """Hold the lock of output `out` (a file `.<name>.lock` beside it) while no other command
    writes an output inside or around it; wait up to `wait` s. Cleans up leftovers of killed
    commands (recover) first."""
    out = Path(out).resolve()
    deadline = time.monotonic() + wait
    while True:
        f, busy = _try_lock(out)
        if f is not None:
            break
        if time.monotonic() > deadline:
            inside = "" if busy == out else f" (it writes {str(busy)!r})"
            raise ParameterError(
                f"--out = {str(out)!r} is in use by another maglev-lpv command{inside}, waited "
                f"{wait:g} s: allowed one command per output, none inside another's"
            )
        time.sleep(0.05 + 0.1 * random.random())  # two commands that back off: one wins
    _HELD.add(out)
    try:
        recover(out)
        yield
    finally:
        _HELD.discard(out)
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold back HELD_SIGNALS in this thread for the block (a pending one arrives after it)."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _swap_in(tmp: Path, out: Path) -> None:
    """Replace `out` by `tmp` (both in one folder): rename the old one away, rename the new one
    in (signals held back between the two), delete the old one."""
    old = None
    try:
        with signals_held():
            if os.path.lexists(out):
                prefix = f".{out.name}.old-{os.getpid()}-"
                old = Path(tempfile.mkdtemp(prefix=prefix, dir=out.parent))
                os.replace(out, old / out.name)
            os.replace(tmp, out)
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _temp_prefix(out: Path) -> str:
    return f".{out.name}.new-{os.getpid()}-"


@contextlib.contextmanager
def output_folder(
    out: Path, inputs: Iterable[Path] = (), keep: bool = False, field: str = "--out"
) -> Iterator[Path]:
    """A fresh temporary sibling folder to write `out` into; swapped in when the block ends
    without an exception (KeyboardInterrupt included), deleted otherwise.

    keep=True starts it as a copy of the existing `out` (commands that add to an output, such as
    simulate's metrics.json). The lock is held from the copy to the swap.
    """
    out = check_output(out, inputs, field)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"{field} = {str(out)!r} is invalid: it is a file, allowed a folder")
    with locked(out):
        tmp = _fresh(Path(tempfile.mkdtemp(prefix=_temp_prefix(out), dir=out.parent)), 0o777)
        try:
            if keep and out.is_dir():
                # lock files stay with the folder they lock (a copy would be a new, unheld one)
                skip = shutil.ignore_patterns(".*.lock")
                shutil.copytree(out, tmp, dirs_exist_ok=True, symlinks=True, ignore=skip)
            yield tmp
            _swap_in(tmp, out)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def output_file(out: Path, inputs: Iterable[Path] = (), field: str = "--out") -> Iterator[Path]:
    """A temporary file beside `out` to write into; renamed onto `out` on success."""
    out = check_output(out, inputs, field)
    if out.is_dir():
        raise ParameterError(f"{field} = {str(out)!r} is invalid: it is a folder, allowed a file")
    with locked(out):
        fd, name = tempfile.mkstemp(prefix=_temp_prefix(out), dir=out.parent)
        os.close(fd)
        tmp = _fresh(Path(name), 0o666)
        try:
            yield tmp
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)
