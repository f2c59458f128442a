"""One function call in a forked child process while this process goes on (the design's
independent steps on the two cores: the frozen grid beside the LPV synthesis, the dense checks
beside the certificate)."""

from __future__ import annotations

import multiprocessing
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

T = TypeVar("T")


def shared_counter() -> Any:
    """A counter for run_shared, shared with the processes forked after it is made."""
    return multiprocessing.get_context("fork").Value("i", 0)


def run_shared(jobs: Sequence[Callable[[], T]], counter: Any) -> dict[int, T]:
    """Call the jobs whose index the shared counter hands out next, until none is left: every
    process that shares the counter takes its share. {index: value} of those called here."""
    done = {}
    while True:
        with counter.get_lock():
            k = counter.value
            counter.value += 1
        if k >= len(jobs):
            return done
        done[k] = jobs[k]()


def can_fork() -> bool:
    """Whether a child can be forked safely: fork exists and no other thread runs (forking a
    threaded process may deadlock the child)."""
    return "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1


def _child(fn: Callable[[], Any], conn: Any) -> None:
    start = time.perf_counter()
    try:
        value = fn()
        conn.send((True, value, time.perf_counter() - start))
    except BaseException as exc:  # noqa: BLE001  (re-raised in the parent)
        conn.send((False, exc, time.perf_counter() - start))
    finally:
        conn.close()


class Background(Generic[T]):
    """fn() running in a forked child from construction on (or, when `can_fork` is false or
    fork=False, called in this process at `result()`).

    result() waits for it and returns its value, or raises its exception; `seconds` is then the
    wall time of the call itself [s] (in the child: without the wait).
    """

    def __init__(self, fn: Callable[[], T], fork: bool = True) -> None:
        self._fn: Callable[[], T] | None = fn
        self._conn = self._process = None
        self._outcome: tuple[bool, Any] | None = None
        self.seconds = float("nan")
        if fork and can_fork():
            ctx = multiprocessing.get_context("fork")
            self._conn, send = ctx.Pipe(duplex=False)
            self._process = ctx.Process(target=_child, args=(fn, send), daemon=True)
            self._process.start()
            send.close()
            self._fn = None

    @property
    def forked(self) -> bool:
        """Whether fn runs in a child process."""
        return self._process is not None

    def result(self) -> T:
        if self._outcome is None:
            if self._fn is not None:
                start = time.perf_counter()
                try:
                    self._outcome = (True, self._fn())
                except Exception as exc:
                    self._outcome = (False, exc)
                self.seconds = time.perf_counter() - start
            else:
                try:
                    ok, value, self.seconds = self._conn.recv()
                except EOFError:
                    ok, value = False, RuntimeError("background child died without a result")
                finally:
                    self._conn.close()
                    self._process.join()
                self._outcome = (ok, value)
        ok, value = self._outcome
        if not ok:
            raise value
        return value
