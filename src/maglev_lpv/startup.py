"""Imported first by the package: when this process is the `maglev-lpv` program, SIGINT and
SIGTERM during the start-up imports (before `cli.main` installs its own handlers) end it with
one line and exit code 130 / 143, instead of a KeyboardInterrupt traceback or a death by the
signal. Nothing has started then, so there is nothing to clean up. Imports only the standard
library; does nothing when the package is imported by another program."""

from __future__ import annotations

import contextlib
import os
import signal
import sys


def is_program() -> bool:
    """Whether this process runs the command line (the console script or `-m maglev_lpv.cli`)."""
    argv = getattr(sys, "orig_argv", [])
    script = os.path.basename(sys.argv[0]) if sys.argv else ""
    return script == "maglev-lpv" or argv[1:3] == ["-m", "maglev_lpv.cli"]


def _starting(signum: int, frame: object) -> None:
    name = signal.Signals(signum).name
    try:
        print(f"maglev-lpv: stopped by {name} while starting", file=sys.stderr, flush=True)
    finally:
        os._exit(128 + signum)


if is_program():
    for _signum in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread: not the program's start
            signal.signal(_signum, _starting)
