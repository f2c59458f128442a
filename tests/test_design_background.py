"""design.background: a call in a forked child gives what the call gives in this process."""

import os
import threading

import pytest

from maglev_lpv.design.background import Background, can_fork


def where() -> tuple[int, float]:
    return os.getpid(), sum(i * 0.5 for i in range(1000))


def test_the_call_runs_in_a_child_and_returns_its_value():
    job = Background(where)
    assert job.forked == can_fork()
    pid, value = job.result()
    assert value == 249750.0 and (pid != os.getpid()) == job.forked
    assert job.result() == (pid, value) and job.seconds >= 0.0  # the result is kept


def test_fork_false_calls_it_here_at_result():
    job = Background(where, fork=False)
    assert not job.forked
    assert job.result()[0] == os.getpid()


def fails() -> None:
    raise ValueError("the child's reason")


@pytest.mark.parametrize("fork", [True, False])
def test_the_calls_exception_is_raised_by_result(fork):
    job = Background(fails, fork=fork)
    with pytest.raises(ValueError, match="the child's reason"):
        job.result()


def test_no_fork_while_another_thread_runs():
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        job = Background(where)
        assert not job.forked and job.result()[0] == os.getpid()
    finally:
        stop.set()
        other.join()
