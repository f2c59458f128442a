"""The FMI 2.0 co-simulation state machine of both FMU kinds, invalid value references and the
memory of repeated instantiate/free cycles.

Every refused call logs its reason with status fmi2Error (Fmu.errors()). The native FMUs return
fmi2Error; pythonfmu 0.7 cannot (every Python exception becomes fmi2Fatal, see the runtime's
pythonfmu_fixes): its illegal doStep returns fmi2Discard, the other refused calls fmi2OK
(support.REFUSED_STEP, REFUSED_CALL).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from support import DISCARD, REFUSED_CALL, REFUSED_STEP, Fmu

H = 0.1


@pytest.fixture(scope="module")
def fmus(built_kind) -> dict[str, Path]:
    return built_kind.paths


@pytest.fixture(scope="module")
def kind(built_kind) -> str:
    return built_kind.kind


def test_do_step_outside_step_mode_is_refused(fmus, kind, open_fmu) -> None:
    f: Fmu = open_fmu(fmus["MagLevPlant"], "early")
    assert f.step(0.0, H) == REFUSED_STEP[kind]  # before initialization
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    assert f.step(0.0, H) == REFUSED_STEP[kind]  # in initialization mode
    f.fmu.exitInitializationMode()
    assert f.step(0.0, H) == 0
    f.fmu.terminate()
    assert f.step(H, H) == REFUSED_STEP[kind]  # after terminate
    errors = " | ".join(f.errors())
    for phase in ("instantiated", "initialization mode", "terminated"):
        assert f"doStep is illegal in {phase}: refused" in errors


def test_lifecycle_calls_out_of_order_are_refused(fmus, kind, open_fmu) -> None:
    f: Fmu = open_fmu(fmus["SlewReference"], "order")
    assert f.call("exitInitializationMode") == REFUSED_CALL[kind]  # before enter
    f.init()
    # after initialization: must not move the time
    assert f.call("setupExperiment", None, 5.0) == REFUSED_CALL[kind]
    assert f.call("enterInitializationMode") == REFUSED_CALL[kind]
    assert f.step(0.0, H) == 0
    errors = " | ".join(f.errors())
    assert "exitInitializationMode is illegal in instantiated" in errors
    assert "setupExperiment is illegal in step mode" in errors
    assert "enterInitializationMode is illegal in step mode" in errors


@pytest.mark.parametrize("name", ["SlewReference", "MagLevPlant", "LpvController"])
def test_communication_point_must_be_the_fmus_time(fmus, open_fmu, name: str) -> None:
    f: Fmu = open_fmu(fmus[name], "time").init()
    assert f.step(0.0, H) == 0 and f.step(H, H) == 0
    out = next(v for v in f.vars.values() if v.causality == "output")
    before = f.get(out.name)
    assert f.step(0.0, H) == DISCARD  # backwards
    assert f.step(5.0, H) == DISCARD  # forwards, skipping time
    assert f.get(out.name) == before  # nothing advanced
    assert any("is not the FMU's time 0.2 s" in m for m in f.errors())
    assert f.step(2 * H, H) == 0  # the master's k·h (rounding differs from 0.1 + 0.1)


@pytest.mark.parametrize("name", ["SlewReference", "MagLevPlant"])
def test_a_step_must_end_at_a_finite_time(fmus, open_fmu, name: str) -> None:
    """Both kinds: t + h = inf is refused (an FMU at an infinite time could not be restored)."""
    f: Fmu = open_fmu(fmus[name], "huge").init(t0=1.7e308)
    assert f.step(1.7e308, 1.7e308) == DISCARD
    assert any("the step would end at t + h = inf s" in m for m in f.errors()), f.errors()
    assert f.step(1.7e308, 1.0) == 0  # the time did not move


def test_set_fmu_state_moves_the_time(fmus, open_fmu) -> None:
    f: Fmu = open_fmu(fmus["SlewReference"], "state").init(t0=30.0)
    state = f.fmu.getFMUstate()
    for k in range(3):
        assert f.step(30.0 + k * H, H) == 0
    theta = f.get("theta_ref")
    f.fmu.setFMUstate(state)  # back to t = 30 s: a doStep from there is legal again
    assert f.step(30.0 + 3 * H, H) == DISCARD
    for k in range(3):
        assert f.step(30.0 + k * H, H) == 0
    assert f.get("theta_ref") == theta
    f.fmu.freeFMUstate(state)


def test_set_output_fixed_parameter_and_after_terminate_are_refused(fmus, kind, open_fmu) -> None:
    f: Fmu = open_fmu(fmus["MagLevPlant"], "set").init(theta0=0.1)
    refs = {n: [f.vars[n].valueReference] for n in ("theta", "J", "tau_cmd")}
    assert f.call("setReal", refs["theta"], [0.5]) == REFUSED_CALL[kind]  # an output
    assert f.call("setReal", refs["J"], [1.0]) == REFUSED_CALL[kind]  # fixed, after init
    assert f.get("theta") == 0.1 and f.get("J") != 1.0
    assert f.step(0.0, H) == 0
    f.fmu.terminate()
    assert f.call("setReal", refs["tau_cmd"], [1e-6]) == REFUSED_CALL[kind]  # after terminate
    assert f.get("tau_cmd") == 0.0
    errors = " | ".join(f.errors())
    assert "cannot set output 'theta'" in errors
    assert "cannot set fixed parameter 'J' after initialization" in errors
    assert "cannot set 'tau_cmd' after terminate" in errors


def test_invalid_value_reference_spoils_only_its_own_value(fmus, kind, open_fmu) -> None:
    f: Fmu = open_fmu(fmus["MagLevPlant"], "vr").init(theta0=0.1)
    theta, omega = f.vars["theta"].valueReference, f.vars["omega"].valueReference
    status, values = f.get_real_status([theta, 999, omega])
    assert status == REFUSED_CALL[kind]
    assert values[0] == 0.1 and math.isnan(values[1]) and values[2] == f.get("omega")
    tau_cmd = f.vars["tau_cmd"].valueReference
    assert f.call("setReal", [999, tau_cmd], [1.0, 2e-6]) == REFUSED_CALL[kind]
    assert f.get("tau_cmd") == 2e-6  # the valid one is set
    errors = " | ".join(f.errors())
    assert "getReal: value reference 999 is unknown: refused" in errors
    assert "setReal: value reference 999 is unknown: refused" in errors
    assert np.isfinite(f.get("theta"))
    ref: Fmu = open_fmu(fmus["SlewReference"], "vr_bool").init()
    step = ref.vars["step"].valueReference  # a Boolean
    status, values = ref.get_real_status([step])
    assert status == REFUSED_CALL[kind] and math.isnan(values[0])
    assert any(f"getReal: value reference {step} is not a Real ('step')" in m for m in ref.errors())


LEAK_CHILD = r"""
import ctypes, gc, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

libc = ctypes.CDLL(None)


def rss():
    gc.collect()
    libc.malloc_trim(0)
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


out = {}
for path in json.loads(sys.argv[1]):  # one FMU per process (see the test)
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="leak")
    # fmi2FreeInstance only: fmpy's freeInstance also unloads the library (dlclose), which
    # really unloads a native binary (and the next instantiate would call into nothing)
    for _ in range(300):  # warm-up: allocator pools, caches
        fmu.instantiate()
        fmu.fmi2FreeInstance(fmu.component)
    before, n = rss(), int(sys.argv[2])
    for _ in range(n):
        fmu.instantiate()
        fmu.fmi2FreeInstance(fmu.component)
    out[path] = {"bytes_per_cycle": (rss() - before) / n, "sys_path": len(sys.path)}
print(json.dumps(out))
"""
CYCLES = 5000
ALLOWED_BYTES_PER_CYCLE = {"pythonfmu": 1024, "native": 4096 / CYCLES}
"""pythonfmu, measured: 5.2 KB per cycle before the FIND_CLASS_KEY / resources-path fixes,
0.1-0.3 KB after (below the Python level: tracemalloc's growth falls towards 0 with more
cycles). native: at most one page over all the cycles (measured 0 or 1 page, depending on
where the allocator's arenas fall; a leak of the smallest malloc block, 32 bytes, per cycle
would be 39 pages)."""


@pytest.mark.slow
def test_instantiate_free_cycles_do_not_grow_the_process(fmus, kind) -> None:
    # one FMU per child: dropping the first FMU2Slave of a process and loading a second FMU
    # in this bare pattern (no terminate, no freeLibrary) crashes already without this change
    for model in ("SlewReference", "MagLevPlant"):
        proc = subprocess.run(
            [sys.executable, "-c", LEAK_CHILD, json.dumps([str(fmus[model])]), str(CYCLES)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr
        (r,) = json.loads(proc.stdout).values()
        assert r["bytes_per_cycle"] <= ALLOWED_BYTES_PER_CYCLE[kind], (model, r)
        assert r["sys_path"] < 20, (model, r)  # one resources entry per FMU, not per instance
