"""Stopping a co-simulation: Ctrl-C / SIGTERM end `maglev-lpv simulate` (and any
CoSimulation.run) promptly with exit code 130 / 143, never by a signal death, and a
KeyboardInterrupt inside an FMU call does not become fmi2Fatal.

Before: the SIGINT handler raised KeyboardInterrupt inside the FMU's Python code (pythonfmu runs
it in the caller's main thread), pythonfmu reported fmi2Fatal and the process died (rc -11 or
-2); SIGTERM killed it (rc -15).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.errors import Interrupted
from support import scenario

STOP_WITHIN = 5.0  # [s] allowed from the signal to the process exit (measured: ~0.1 s)
TRIES = 3


@pytest.fixture(scope="module")
def long_ramp(tmp_path_factory) -> Path:
    """The paper ramp with a 2 ms step: 300001 steps per controller (minutes of run time)."""
    text = (Path(__file__).parents[1] / "cosim/scenarios/paper_ramp_nominal.toml").read_text()
    assert "step_s = 0.1" in text
    path = tmp_path_factory.mktemp("long") / "long_ramp.toml"
    path.write_text(text.replace("step_s = 0.1", "step_s = 0.002"))
    return path


def interrupt_simulate(fmus: Path, toml: Path, out: Path, signum: int) -> tuple[int, float, str]:
    """Start `maglev-lpv simulate`, send `signum` about a second into the run; return
    (exit code, seconds from the signal to the exit, stderr)."""
    exe = Path(sys.executable).with_name("maglev-lpv")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "maglev_lpv.cli"]
    proc = subprocess.Popen(
        [*cmd, "simulate", str(toml), "--fmus", str(fmus), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    try:
        first = proc.stderr.readline()  # "scenario ...": logged right before the runs start
        assert first.startswith("scenario"), first
        time.sleep(1.0)
        sent = time.monotonic()
        proc.send_signal(signum)
        rest = proc.communicate(timeout=60)[1]
        return proc.returncode, time.monotonic() - sent, first + rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_simulate_with_its_exit_code(built, long_ramp, tmp_path, signum) -> None:
    name = signal.Signals(signum).name
    for i in range(TRIES):
        rc, seconds, stderr = interrupt_simulate(
            built.folder, long_ramp, tmp_path / f"out{i}", signum
        )
        assert rc == 128 + signum, (i, rc, stderr)
        assert seconds < STOP_WITHIN, (i, seconds)
        assert "Segmentation fault" not in stderr and "Traceback" not in stderr, stderr
        assert f"maglev-lpv simulate: stopped by {name}: lpv run stopped by {name}" in stderr
        assert not (tmp_path / f"out{i}" / "metrics.json").exists()


def test_should_stop_ends_the_run_and_frees_the_instances(built) -> None:
    calls = []

    def should_stop() -> bool:
        calls.append(1)
        return len(calls) > 50

    with CoSimulation(built.folder) as sim:
        with pytest.raises(Interrupted, match="stopped by should_stop after 49 of 6001 steps"):
            sim.run(scenario("paper_ramp_nominal"), "lpv", should_stop=should_stop)
        assert sim._slaves == {}  # terminated and freed before the exception
        assert len(sim.run(scenario("step_slew"), "lpv").time) > 1  # new instances work


def test_sigint_during_a_run_is_deferred_to_the_master(built) -> None:
    """The signal arrives while FMUs run: recorded, the run stops at the next step, the
    exception is raised from master code, the previous handler is back."""
    before = signal.getsignal(signal.SIGINT)
    steps = []

    def send_once() -> bool:  # runs between FMI calls; the handler runs at the next bytecode
        steps.append(1)
        if len(steps) == 20:
            os.kill(os.getpid(), signal.SIGINT)
        return False

    with CoSimulation(built.folder) as sim:
        with pytest.raises(KeyboardInterrupt) as stopped:
            sim.run(scenario("paper_ramp_nominal"), "hinf_slewing", should_stop=send_once)
        assert isinstance(stopped.value, Interrupted) and stopped.value.signum == signal.SIGINT
        assert sim._slaves == {}
    assert signal.getsignal(signal.SIGINT) is before


KEYBOARD_INTERRUPT_CHILD = r"""
import json, signal, sys
sys.path.insert(0, sys.argv[2])
from support import Fmu

plant = Fmu(sys.argv[1]).init(tau_cmd=1e-6)
raised = []


def interrupt(signum, frame):
    # the default SIGINT behaviour, but only inside the FMU's own code past the guard's entry:
    # deterministic where a real Ctrl-C lands anywhere
    code = frame.f_code
    if "maglev_rt_" in code.co_filename and code.co_name not in ("wrapper", "decorate"):
        raised.append(code.co_name)
        signal.setitimer(signal.ITIMER_REAL, 0)
        raise KeyboardInterrupt


signal.signal(signal.SIGALRM, interrupt)
statuses = []
try:
    signal.setitimer(signal.ITIMER_REAL, 0.0003, 0.0003)
    for k in range(100000):
        statuses.append(plant.step(k * 0.01, 0.01))
        if raised:
            break
finally:
    signal.setitimer(signal.ITIMER_REAL, 0)
after = [plant.step((k + 1 + i) * 0.01, 0.01) for i in range(3)]
print(json.dumps({"raised_in": raised, "errors": plant.errors(), "statuses": statuses[-3:],
                  "after": after}))
plant.close()
"""


@pytest.mark.slow
def test_keyboard_interrupt_inside_an_fmu_call_is_not_fatal(built) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            KEYBOARD_INTERRUPT_CHILD,
            str(built.paths["MagLevPlant"]),
            str(Path(__file__).parent),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.splitlines()[-1])
    assert result["raised_in"], result
    assert any("failed: KeyboardInterrupt" in m for m in result["errors"]), result
    assert 4 not in result["statuses"]  # never fmi2Fatal
    assert result["after"] == [2, 2, 2]  # the instance remembers it: doStep discards
    assert any(
        "interrupted by KeyboardInterrupt (reset the instance)" in m for m in result["errors"]
    )
