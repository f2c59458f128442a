"""The options the paper-result work added: disturbance direction, anti-windup, schedule source;
in the FMUs, the scenarios, the in-process check and the metrics rows."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from maglev_lpv.cosim.fmi import parameter_starts
from maglev_lpv.cosim.inprocess import control_law, simulate_inprocess
from maglev_lpv.cosim.inprocess import slow_mode_projector as scipy_projector
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.scenario import parse_scenario
from maglev_lpv.design.artifacts import read_controller
from maglev_lpv.design.plant import NOMINAL_PLANT, MagLevPlant
from maglev_lpv.errors import FmuError, ParameterError, ScenarioError
from maglev_lpv.fmu_src.runtime.numerics import ControllerData, slow_mode_projector
from support import lead_lag_lag, lpv_systems, table


@pytest.fixture(scope="module")
def sim(built):
    with CoSimulation(built.folder) as s:
        yield s


def slew(stop: float = 60.0, final_deg: float = 30.0, profile: str = "ramp", **extra) -> object:
    """A short slew scenario (every controller), as a scenario file would give it."""
    d = {
        "controllers": ["lpv", "hinf_pointing", "hinf_slewing", "switching"],
        "stop_time_s": stop,
        "step_s": 0.1,
        "reference": {
            "profile": profile,
            "start_time_s": 5.0,
            "rate_deg_s": 1.0,
            "final_deg": final_deg,
        },
    }
    for key, value in extra.items():
        d[key] = value
    return parse_scenario(d, "slew")


def in_process(built, scenario, controller: str):
    tables = {
        n: read_controller(built.controllers / f"{n}.json")
        for n in ("lpv", "hinf_pointing", "hinf_slewing")
    }
    params = {
        **parameter_starts(built.folder / "SwitchingController.fmu"),
        **scenario.controller_fmu_parameters(controller),
    }
    return simulate_inprocess(scenario, control_law(controller, tables, scenario.step, params))


def test_disturbance_sign_is_plus_or_minus_one():
    plant = MagLevPlant(disturbance_sign=-1.0, disturbance_scale=1.6)
    assert plant.disturbance(0.5) == pytest.approx(-1.6 * (2.5e-6 + 1.6e-6 * math.sin(0.5)))
    with pytest.raises(ParameterError, match=r"disturbance_sign = 0.5 is invalid: allowed \+1"):
        MagLevPlant(disturbance_sign=0.5)
    with pytest.raises(ScenarioError, match="plant.disturbance_sign"):
        slew(plant={"disturbance_sign": 2.0})


def test_plant_fmu_applies_the_sign(sim):
    for sign in (1.0, -1.0):
        tr = sim.run(slew(stop=1.0, plant={"disturbance_sign": sign}), "hinf_pointing")
        assert tr.tau_dist[0] == pytest.approx(sign * NOMINAL_PLANT.tau_d0, rel=1e-12)


def test_plant_fmu_refuses_a_bad_sign(sim):
    bad = dataclasses.replace(slew(stop=1.0), plant={"disturbance_sign": 0.0})
    with pytest.raises((FmuError, ParameterError)):
        sim.run(bad, "lpv")


def test_scenario_anti_windup_and_boolean_parameters():
    sc = slew(anti_windup=True, controller_parameters={"lpv": {"schedule": 1}})
    assert sc.anti_windup is True
    p = sc.controller_fmu_parameters("lpv")
    assert p == {"tau_max": NOMINAL_PLANT.tau_max, "anti_windup": True, "schedule": 1.0}
    with pytest.raises(ScenarioError, match="anti_windup = 1 is invalid: allowed true or false"):
        slew(anti_windup=1)
    assert sc.with_overrides(anti_windup=False).anti_windup is False


def test_fmu_rejects_a_value_of_the_wrong_type(sim):
    with pytest.raises(FmuError, match="parameter schedule = 0.5 is invalid: allowed an integer"):
        sim.run(slew(stop=1.0, controller_parameters={"lpv": {"schedule": 0.5}}), "lpv")
    with pytest.raises(FmuError, match="anti_windup = 1.0 is invalid: allowed true or false"):
        sim.run(slew(stop=1.0, controller_parameters={"lpv": {"anti_windup": 1.0}}), "lpv")


@pytest.mark.parametrize(
    "A",
    [
        lead_lag_lag().A,
        lpv_systems()[1].A,
        np.array([[-1e-4, 1.0, 0.0], [0.0, -0.3, 2.0], [0.0, 0.0, -5.0]]),
    ],
)
def test_slow_mode_projector(A):
    P = slow_mode_projector(A)
    lam = np.linalg.eigvals(A)
    slow = lam[np.argmax(lam.real)].real
    assert np.allclose(P @ P, P, atol=1e-9 * np.abs(P).max())  # a projector
    assert np.linalg.matrix_rank(P, tol=1e-9 * np.abs(P).max()) == 1  # onto one mode
    np.testing.assert_allclose(A @ P, slow * P, atol=1e-9 * np.abs(A @ P).max())  # the slow one
    np.testing.assert_allclose(P @ A, A @ P, atol=1e-9 * np.abs(A @ P).max())  # spectral
    # measured against mpmath's 40-digit eigenvectors: scipy's projector within 1.3e-16, ours
    # 2.7e-16 of max|P|: round-off only, the bar is far above it
    np.testing.assert_allclose(P, scipy_projector(A), atol=1e-9 * np.abs(P).max())


def test_no_projector_for_a_complex_slowest_pair():
    A = np.array([[-0.1, 1.0], [-1.0, -0.1]])
    assert not slow_mode_projector(A).any() and not scipy_projector(A).any()


def test_projector_table_is_interpolated_like_the_matrices():
    data = table("lpv", lpv_systems(), [0.0, 0.5, 1.0]).to_json()
    c = ControllerData(data)
    np.testing.assert_allclose(c.projector(0.25), 0.5 * (c.P[0] + c.P[1]))
    np.testing.assert_array_equal(c.projector(7.0), c.P[-1])


@pytest.mark.parametrize("controller", ["lpv", "hinf_pointing", "hinf_slewing", "switching"])
def test_anti_windup_is_a_no_op_while_unsaturated(sim, controller):
    small = slew(stop=40.0, final_deg=0.5)  # a 0.5° slew: far inside τ_max
    off = sim.run(small, controller)
    assert np.max(np.abs(off.tau_cmd)) < NOMINAL_PLANT.tau_max
    on = sim.run(small.with_overrides(anti_windup=True), controller)
    np.testing.assert_array_equal(on.as_array(), off.as_array())


@pytest.mark.parametrize("controller", ["lpv", "hinf_pointing", "switching"])
def test_anti_windup_acts_when_saturated_and_matches_the_in_process_loop(built, sim, controller):
    """A 90° step against the disturbance saturates every controller: anti-windup changes the
    run, and the in-process loop (its own projector, scipy) gives the same trajectory."""
    step = slew(
        stop=120.0,
        final_deg=90.0,
        profile="step",
        anti_windup=True,
        plant={"disturbance_sign": -1.0},
    )
    on = sim.run(step, controller)
    off = sim.run(step.with_overrides(anti_windup=False), controller)
    assert np.max(np.abs(on.theta - off.theta)) > math.radians(1.0)
    ref = in_process(built, step, controller)
    assert np.degrees(np.max(np.abs(on.theta - ref.theta))) < 1e-6
    np.testing.assert_allclose(on.tau_cmd, ref.tau_cmd, rtol=0, atol=1e-12)


def test_lpv_scheduled_on_the_reference(built, sim):
    sc = slew(stop=40.0, controller_parameters={"lpv": {"schedule": 1}})
    tr = sim.run(sc, "lpv")
    table_max = read_controller(built.controllers / "lpv.json").rho[-1]
    rho_ref = np.minimum(np.abs(tr.theta_ref - sc.reference.final), table_max)
    # row k of the master holds the ρ the controller sampled at t_k
    np.testing.assert_allclose(tr.rho, rho_ref, rtol=0, atol=1e-12)
    measured = sim.run(slew(stop=40.0), "lpv")
    assert np.max(np.abs(measured.rho - tr.rho)) > 1e-3
    ref = in_process(built, sc, "lpv")
    assert np.max(np.abs(ref.theta - tr.theta)) < 1e-8


def test_lpv_fmu_refuses_an_unknown_schedule(sim):
    with pytest.raises(FmuError, match="doStep"):
        sim.run(slew(stop=1.0, controller_parameters={"lpv": {"schedule": 2}}), "lpv")


def test_simulate_runs_a_subset_of_a_scenario_with_parameters_for_others(built, tmp_path):
    import maglev_lpv

    path = tmp_path / "mixed.toml"
    path.write_text(
        'controllers = ["lpv", "switching"]\nstop_time_s = 2.0\n'
        "[reference]\nfinal_deg = 5.0\n[controller_parameters.switching]\n"
        "rho_switch = 0.1\n"
    )
    (run,) = maglev_lpv.simulate(path, built.folder, controllers=["lpv"])
    assert run.controller == "lpv" and run.trajectory.time[-1] == pytest.approx(2.0)
    with pytest.raises(ScenarioError, match="at most once"):
        maglev_lpv.simulate(path, built.folder, controllers=["lpv", "lpv"])
