"""The compiled stepping loop and CSV writer (cosim.native_loop): the same trajectories bit for
bit as the Python loop for both orders, the same errors for a refused call, stops between
chunks, the Python loop without a compiler (said once), and byte for byte np.savetxt's CSV."""

from __future__ import annotations

import dataclasses
import io
import logging
import os
import re
import shutil
import signal
import sys
import threading

import numpy as np
import pytest

from maglev_lpv.cosim import native_loop
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.stop import StopRequest
from maglev_lpv.cosim.trajectory import COLUMNS, Trajectory
from maglev_lpv.errors import Interrupted
from maglev_lpv.interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU
from support import scenario

ROWS = 2 * native_loop.CHUNK_ROWS + 100  # three chunks


@pytest.fixture
def fresh_library():
    """native_loop.library() computed anew in the test (and again after it)."""
    native_loop.library.cache_clear()
    yield
    native_loop.library.cache_clear()


def long_scenario(name: str = "paper_ramp_nominal", rows: int = ROWS):
    sc = scenario(name)
    return dataclasses.replace(sc, stop_time=(rows - 1) * sc.step)


class Spy:
    """Counts the calls of CoSimulation._python_loop (the compiled path makes none)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.calls, orig = 0, CoSimulation._python_loop

        def spy(*args: object) -> int:
            self.calls += 1
            return orig(*args)

        monkeypatch.setattr(CoSimulation, "_python_loop", staticmethod(spy))


@pytest.mark.parametrize("order", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize(
    ("scenario_name", "controller"), [("paper_ramp_nominal", "lpv"), ("step_slew", "switching")]
)
def test_the_compiled_loop_equals_the_python_loop(
    built_native, monkeypatch, scenario_name, controller, order
):
    assert native_loop.library() is not None, "this machine has a C compiler: the test needs it"
    sc = long_scenario(scenario_name)
    spy = Spy(monkeypatch)
    with CoSimulation(built_native.folder) as sim:
        fast = sim.run(sc, controller, order).as_array()
        assert spy.calls == 0
        again = sim.run(sc, controller, order).as_array()  # reset instances: the same
    with CoSimulation(built_native.folder, compiled=False) as sim:
        slow = sim.run(sc, controller, order).as_array()
        assert spy.calls == 1
    assert fast.shape == slow.shape == (sc.n_steps + 1, len(COLUMNS)) and sc.n_steps >= ROWS - 1
    assert fast.tobytes() == slow.tobytes() == again.tobytes()
    assert np.ptp(fast[:, 2]) > 0.1  # θ [rad] moves: the comparison is not of constants


def test_pythonfmu_loops_are_stepped_from_python(built, monkeypatch):
    spy = Spy(monkeypatch)
    with CoSimulation(built.folder) as sim:
        sim.run(dataclasses.replace(scenario("step_slew"), stop_time=1.0), "lpv")
    assert spy.calls == 1


def initialized(sim: CoSimulation, sc, controller: str):
    """The loop's slaves (reference, controller, plant) initialized as CoSimulation.run does."""
    ref, ctrl, plant = (
        sim.slave(m) for m in (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
    )
    ref.initialize(sc.reference.fmu_parameters())
    plant.initialize(sc.plant_parameters())
    ctrl.initialize(sc.controller_fmu_parameters(controller), (ref.y[0], ref.y[1], plant.y[0]))
    sim.bus.step.value = sc.step
    return ref, ctrl, plant


def refusal(folder, compiled: bool, broken: str, order: str) -> BaseException:
    """The exception of the loop when the FMU `broken` ("reference", "controller", "plant") was
    terminated after initialization, or ("late") the loop restarted at t = 0 after a run."""
    sc = long_scenario(rows=50)
    with CoSimulation(folder, compiled=compiled) as sim:
        slaves = initialized(sim, sc, "lpv")
        if broken == "late":  # the FMUs are at the run's end: doStep(t = 0) refused
            sim.run(sc, "lpv", order)
        else:
            slave = slaves[("reference", "controller", "plant").index(broken)]
            slave.fmu.terminate()
            slave._fresh = True  # (terminated already: close() only frees it)
        with pytest.raises(Exception) as failed:
            sim._loop(*slaves, sc.n_steps, StopRequest(), order == "jacobi", compiled)
        return failed.value


@pytest.mark.parametrize("order", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("broken", ["reference", "controller", "plant", "late"])
def test_a_refused_call_raises_what_the_python_loop_raises(built_native, broken, order):
    fast = refusal(built_native.folder, True, broken, order)
    slow = refusal(built_native.folder, False, broken, order)
    assert type(fast) is type(slow)
    assert str(fast) == str(slow)
    assert "failed" in str(fast)


def test_should_stop_is_polled_between_chunks(built_native):
    calls = []

    def should_stop() -> bool:
        calls.append(1)
        return len(calls) > 3  # run's check, then before the 1st, 2nd chunk: go on; then stop

    sc = long_scenario()
    with CoSimulation(built_native.folder) as sim:
        with pytest.raises(Interrupted) as stopped:
            sim.run(sc, "lpv", should_stop=should_stop)
    chunk = native_loop.CHUNK_ROWS
    assert str(stopped.value) == (
        f"lpv run stopped by should_stop after {2 * chunk} of {sc.n_steps + 1} steps"
    )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_compiled_loop_runs_stops_it_between_chunks(built_native, signum):
    """The signal comes from another thread 1 ms after the run's first stop check (its handler
    is the run's then), while the C loop runs (it releases the GIL: 60 chunks, at least 0.2 s);
    the run stops at a chunk boundary, before its end."""
    sc = long_scenario(rows=60 * native_loop.CHUNK_ROWS)
    timer = threading.Timer(0.001, os.kill, (os.getpid(), signum))

    def should_stop() -> bool:
        if not timer.is_alive() and not timer.finished.is_set():
            timer.start()
        return False

    with CoSimulation(built_native.folder) as sim:
        with pytest.raises(Interrupted) as stopped:
            sim.run(sc, "lpv", should_stop=should_stop)
    timer.join()
    assert stopped.value.signum == signum
    done = int(re.search(r"after (\d+) of", str(stopped.value)).group(1))
    assert done % native_loop.CHUNK_ROWS == 0 and done < sc.n_steps + 1


def test_without_a_compiler_the_python_loop_runs_and_the_log_says_so_once(
    built_native, monkeypatch, caplog, fresh_library, tmp_path
):
    monkeypatch.setenv("MAGLEV_LPV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(native_loop, "system_c_compiler", lambda: None)
    spy = Spy(monkeypatch)
    sc = long_scenario(rows=200)
    with caplog.at_level(logging.INFO, logger=native_loop.__name__):
        with CoSimulation(built_native.folder) as sim:
            a = sim.run(sc, "lpv").as_array()
            b = sim.run(sc, "lpv").as_array()
        a_csv = Trajectory(*a.T.copy()).write_csv(tmp_path / "a.csv")
    said = [r.getMessage() for r in caplog.records if "no C compiler" in r.getMessage()]
    assert len(said) == 1 and spy.calls == 2
    assert a.tobytes() == b.tobytes()
    assert not (tmp_path / "cache").exists()
    assert a_csv.read_bytes() == savetxt_bytes(a)


def test_the_library_is_compiled_once_into_the_cache(fresh_library, monkeypatch, tmp_path):
    monkeypatch.setenv("MAGLEV_LPV_CACHE", str(tmp_path))
    assert native_loop.library() is not None
    (binary,) = tmp_path.glob("native_loop-*.so")
    stamps = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    assert sorted(stamps) == sorted([binary.name, binary.with_suffix(".sha256").name])
    native_loop.library.cache_clear()
    assert native_loop.library() is not None  # another process: loads the cached file
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == stamps


def test_a_compiler_that_fails_leaves_the_python_loop(fresh_library, monkeypatch, tmp_path, caplog):
    monkeypatch.setenv("MAGLEV_LPV_CACHE", str(tmp_path))
    monkeypatch.setattr(native_loop, "system_c_compiler", lambda: "false")
    with caplog.at_level(logging.INFO, logger=native_loop.__name__):
        assert native_loop.library() is None
    assert any("not available" in r.getMessage() for r in caplog.records)  # and why
    assert list(tmp_path.iterdir()) == []


def savetxt_bytes(data: np.ndarray) -> bytes:
    out = io.StringIO()
    np.savetxt(out, data, fmt="%.17g", delimiter=",", header=",".join(COLUMNS), comments="")
    return out.getvalue().encode()


SPECIAL = [
    0.0,
    -0.0,
    np.nan,
    -np.nan,
    np.inf,
    -np.inf,
    5e-324,  # the smallest subnormal
    -2.5e-323,
    2.225073858507201e-308,  # the largest subnormal
    2.2250738585072014e-308,  # the smallest normal
    sys.float_info.max,
    -sys.float_info.max,
    1e16,
    1e17,  # %.17g switches to the exponent form
    99999999999999999.0,
    9.999999999999999e16,
    1e-4,
    9.99999999999999e-5,  # and below 1e-4
    1e-5,
    0.1,
    0.3,
    0.5,
    1.0,
    1e22,
    1e23,
    1e-300,
    1e300,
    (2**53 - 1) / 4,  # 18 significant digits ending in 5: ties at 17
    (2**53 - 3) / 8,
    (2**53 - 1) * 2.0**-60,
    2.0**-1074 * 3,
]


def test_the_csv_rows_are_np_savetxts_bytes(tmp_path):
    """Special values, random bit patterns (every exponent, subnormals), values of every decade
    and the time column of a run, written with the C formatter and with np.savetxt."""
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2**64, 200_000, dtype=np.uint64, endpoint=False)
    decades = 10.0 ** np.arange(-323, 309)  # where the decimal exponent changes
    ties = np.ldexp(2.0**53 - np.arange(1, 400, 2), -np.arange(1, 200).repeat(2)[:200])
    values = np.concatenate(
        [
            np.array(SPECIAL),
            decades,
            np.nextafter(decades, 0),
            np.nextafter(decades, np.inf),
            ties,  # 17 digits and a 5 or more: rounding near half
            bits.view(np.float64),
            rng.standard_normal(40_000) * 10.0 ** rng.integers(-15, 15, 40_000),
            np.arange(20_001) * 0.01,
        ]
    )
    values = np.resize(values, (len(values) + 7) // 8 * 8).reshape(-1, 8)
    assert native_loop.library() is not None
    path = Trajectory(*values.T.copy()).write_csv(tmp_path / "sub" / "t.csv")
    assert path.read_bytes() == savetxt_bytes(values)
    back = Trajectory.read_csv(path).as_array()
    assert np.array_equal(back, values, equal_nan=True)


def test_the_csv_of_an_empty_or_one_row_trajectory(tmp_path):
    for rows in (0, 1):
        data = np.full((rows, len(COLUMNS)), -1.5)
        path = Trajectory(*data.T.copy()).write_csv(tmp_path / f"{rows}.csv")
        assert path.read_bytes() == savetxt_bytes(data)


@pytest.mark.parametrize("damage", ["cut short", "no digest"])
def test_a_damaged_cached_library_is_built_again_not_loaded(
    fresh_library, monkeypatch, tmp_path, damage
):
    """Loading a library cut short kills the process (SIGBUS in dlopen): its digest tells."""
    monkeypatch.setenv("MAGLEV_LPV_CACHE", str(tmp_path / "first"))
    assert native_loop.library() is not None
    (binary,) = (tmp_path / "first").glob("native_loop-*.so")
    # a copy in another cache (never changed in place: this process maps the first)
    copy = tmp_path / "second" / binary.name
    copy.parent.mkdir()
    whole = binary.read_bytes()
    copy.write_bytes(whole[: len(whole) // 3] if damage == "cut short" else whole)
    if damage == "cut short":
        shutil.copyfile(binary.with_suffix(".sha256"), copy.with_suffix(".sha256"))
    monkeypatch.setenv("MAGLEV_LPV_CACHE", str(copy.parent))
    native_loop.library.cache_clear()
    assert native_loop.library() is not None
    assert copy.read_bytes() == whole
    assert copy.with_suffix(".sha256").read_text() == binary.with_suffix(".sha256").read_text()
