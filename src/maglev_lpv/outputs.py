"""Outputs that never mix, tear or get lost: every command writes into a fresh temporary sibling
of its output and swaps it in only when complete, under a lock; the output path is checked
before any work.

    with output_folder("out/runs", keep=True) as tmp:   # tmp starts as a copy of out/runs
        write_runs(runs, tmp)                            # swapped in on success only

A failed or interrupted command leaves the previous complete output as it was. Two commands on
one output: the second waits for the lock (up to `wait` seconds) and then refuses.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import ParameterError

LOCK_WAIT_S = 60.0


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


@contextlib.contextmanager
def locked(out: Path, wait: float = LOCK_WAIT_S) -> Iterator[None]:
    """Hold the lock of output `out` (a file `.<name>.lock` beside it); wait up to `wait` s."""
    lock = out.parent / f".{out.name}.lock"
    with open(lock, "a") as f:
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise ParameterError(
                        f"--out = {str(out)!r} is in use by another maglev-lpv command (waited "
                        f"{wait:g} s for {lock.name}): allowed one command per output"
                    ) from None
                time.sleep(0.1)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _swap_in(tmp: Path, out: Path) -> None:
    """Replace `out` by `tmp` (both in one folder): rename the old one away, rename the new one
    in, delete the old one."""
    old = None
    if out.exists() or out.is_symlink():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.replace(out, old / out.name)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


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
        tmp = _fresh(Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent)), 0o777)
        try:
            if keep and out.is_dir():
                shutil.copytree(out, tmp, dirs_exist_ok=True, symlinks=True)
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
        fd, name = tempfile.mkstemp(prefix=f".{out.name}.new-", dir=out.parent)
        os.close(fd)
        tmp = _fresh(Path(name), 0o666)
        try:
            yield tmp
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)
