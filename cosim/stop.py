"""Signals during FMI calls. Python runs a signal handler in the main thread at the next
bytecode, which during an FMI call is the FMU's own Python code (pythonfmu runs it in the caller's
thread): a KeyboardInterrupt raised there becomes fmi2Fatal and crashed the process. While a
master runs or closes FMUs, SIGINT and SIGTERM only set a flag (StopRequest) that the master
checks between FMI calls."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable


class StopRequest:
    """A stop flag for a master loop: set by SIGINT/SIGTERM while active (as a context manager,
    main thread only: the signals' handlers are replaced and restored) or by `should_stop()`.

    Calling it returns whether a stop was requested. A signal that arrived and was not taken
    (`take()`) is delivered again to the restored handler on exit, in the caller's code.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, should_stop: Callable[[], bool] | None = None) -> None:
        self.should_stop = should_stop
        self.signum: int | None = None
        self.requested = False
        self._saved: dict[int, object] = {}

    def _handler(self, signum: int, frame: object) -> None:
        if self.signum is None:
            self.signum = signum
        self.requested = True

    def __call__(self) -> bool:
        if not self.requested and self.should_stop is not None and self.should_stop():
            self.requested = True
        return self.requested

    def take(self) -> int | None:
        """The signal that requested the stop (None: should_stop), marked as handled."""
        signum, self.signum = self.signum, None
        return signum

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._saved[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._saved.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        self._saved.clear()
        if self.signum is not None:  # not taken: the restored handler decides
            signal.raise_signal(self.take())
