"""The master's per-step path (FMI functions called through ctypes with prebuilt arguments, the
status checked by the master) gives exactly what fmpy's checked FMU2Slave wrappers give: the same
trajectories bit for bit, for both FMU kinds and both orders, and the same errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from maglev_lpv.cosim.fmi import Slave
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.scenario import Scenario
from maglev_lpv.errors import FmuError
from maglev_lpv.interface import (
    CONTROLLER_FMUS,
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    PLANT_FMU,
    PLANT_INPUTS,
    PLANT_OUTPUTS,
    REFERENCE_FMU,
    REFERENCE_OUTPUTS,
)
from support import scenario

STOP_S = 60.0  # [s] of each shipped scenario: 601 rows at its 0.1 s step


def checked_run(sim: CoSimulation, sc: Scenario, controller: str, order: str) -> np.ndarray:
    """The rows of `run` (module docstring of cosim.master) computed with fmpy's checked
    setReal / doStep / getReal of the same instances."""
    ref, ctrl, plant = (
        sim.slave(m) for m in (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
    )

    def vrs(slave: Slave, names: tuple[str, ...]) -> list[int]:
        return [slave.variables[name].valueReference for name in names]

    r_out, c_in, c_out = (
        vrs(ref, REFERENCE_OUTPUTS),
        vrs(ctrl, CONTROLLER_INPUTS),
        vrs(ctrl, CONTROLLER_OUTPUTS),
    )
    p_in, p_out = vrs(plant, PLANT_INPUTS), vrs(plant, PLANT_OUTPUTS)
    ref.initialize(sc.reference.fmu_parameters())
    plant.initialize(sc.plant_parameters())
    th_ref, th_final = ref.fmu.getReal(r_out)
    theta, omega, tau_applied, tau_dist = plant.fmu.getReal(p_out)
    ctrl.initialize(sc.controller_fmu_parameters(controller), (th_ref, th_final, theta))
    tau_cmd, rho = ctrl.fmu.getReal(c_out)
    n, h = sc.n_steps, sc.step
    rows = []
    for k in range(n + 1):
        t = k * h
        ctrl.fmu.setReal(c_in, [th_ref, th_final, theta])
        if order == "gauss-seidel":
            ctrl.fmu.doStep(t, h)
            tau_cmd, rho = ctrl.fmu.getReal(c_out)
            plant.fmu.setReal(p_in, [tau_cmd])
            plant.fmu.doStep(t, h)
            after = plant.fmu.getReal(p_out)  # at t_k+1; τ_applied held on [t_k, t_k+1)
            rows.append((t, th_ref, theta, omega, tau_cmd, after[2], tau_dist, rho))
            theta, omega, _, tau_dist = after
        else:
            plant.fmu.setReal(p_in, [tau_cmd])
            theta, omega, tau_applied, tau_dist = plant.fmu.getReal(p_out)
            rows.append((t, th_ref, theta, omega, tau_cmd, tau_applied, tau_dist, rho))
            if k == n:
                break
            ctrl.fmu.doStep(t, h)
            tau_cmd, rho = ctrl.fmu.getReal(c_out)
            plant.fmu.doStep(t, h)
            theta, omega, tau_applied, tau_dist = plant.fmu.getReal(p_out)
        ref.fmu.doStep(t, h)
        th_ref, th_final = ref.fmu.getReal(r_out)
    return np.array(rows)


@pytest.mark.parametrize("order", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize(
    ("scenario_name", "controller"),
    [("paper_ramp_nominal", "lpv"), ("step_slew", "switching"), ("step_slew", "hinf_pointing")],
)
def test_the_fast_path_equals_fmpys_checked_calls(built_kind, scenario_name, controller, order):
    sc = dataclasses.replace(scenario(scenario_name), stop_time=STOP_S)
    with CoSimulation(built_kind.folder) as sim:
        fast = sim.run(sc, controller, order).as_array()
        checked = checked_run(sim, sc, controller, order)
        again = sim.run(sc, controller, order).as_array()  # after the checked run: reset works
    assert fast.shape == checked.shape == (sc.n_steps + 1, 8)
    assert fast.tobytes() == checked.tobytes()
    assert again.tobytes() == fast.tobytes()
    assert np.ptp(fast[:, 2]) > 0.1  # θ [rad] moves: the comparison is not of constants


def test_a_refused_call_raises_what_fmpys_wrapper_raises(built_native):
    """setReal after terminate: fmi2Error. fmpy's FMICallException for set/get, the FmuError
    with the status name and the FMU's messages for doStep (as with the checked wrappers)."""
    slave = Slave(built_native.paths[PLANT_FMU], PLANT_INPUTS, PLANT_OUTPUTS)
    try:
        slave.initialize({})
        slave.fmu.terminate()
        with pytest.raises(FMICallException) as checked:
            slave.fmu.setReal(list(slave.u_vr), list(slave.u))
        with pytest.raises(FMICallException) as fast:
            slave.set()
        assert str(fast.value) == str(checked.value) == "fmi2SetReal failed with status 3 (error)."
        assert fast.value.status == checked.value.status
        with pytest.raises(FmuError) as failed:
            slave.step(0.0, 0.1)
        assert str(failed.value) == (
            "MagLevPlant: doStep(t = 0 s, h = 0.1 s) failed: fmi2DoStep failed with status 3 "
            "(error): MagLevPlant: cannot set 'tau_cmd' after terminate: ignored; "
            "MagLevPlant: doStep is illegal in terminated: refused"
        )
    finally:
        slave._fresh = True  # terminated already
        slave.close()
