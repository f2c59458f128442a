"""The in-process (scipy) closed loop that the co-simulation is checked against."""

import math

import numpy as np
import pytest

from examples import lead_lag_table, scheduled_table
from maglev_lpv.cosim.inprocess import (
    SampledController,
    SwitchedController,
    plant_step,
    scheduling,
    simulate_inprocess,
    zoh,
)
from maglev_lpv.cosim.metrics import compute_metrics
from maglev_lpv.cosim.scenario import parse_scenario
from maglev_lpv.design.artifacts import ControllerTable
from maglev_lpv.design.plant import MagLevPlant


def small_slew(step: float = 0.1, stop: float = 400.0):
    return parse_scenario(
        {
            "controllers": ["lpv"],
            "stop_time_s": stop,
            "step_s": step,
            "reference": {
                "profile": "ramp",
                "start_time_s": 20.0,
                "rate_deg_s": 1.0,
                "final_deg": 10.0,
            },
        },
        "small",
    )


def test_plant_step_matches_constant_acceleration():
    plant = MagLevPlant(tau_d1=0.0)
    a = (5e-6 + plant.tau_d0) / plant.J
    theta, omega = plant_step(plant, 0.3, 0.01, 5e-6, 2.0)
    assert theta == pytest.approx(0.3 + 0.01 * 2.0 + 0.5 * a * 4.0, rel=1e-12)
    assert omega == pytest.approx(0.01 + a * 2.0, rel=1e-12)


def test_plant_step_conserves_energy_of_the_sin_disturbance():
    # J ω²/2 + s τ_d1 cos θ is conserved when τ = -s τ_d0 cancels the constant part
    plant = MagLevPlant()
    theta, omega = plant_step(plant, 1.0, 0.0, -plant.tau_d0, 500.0)
    energy = 0.5 * plant.J * omega**2 + plant.tau_d1 * math.cos(theta)
    assert energy == pytest.approx(plant.tau_d1 * math.cos(1.0), rel=1e-9)


def test_zoh_of_an_integrator_and_a_first_order_lag():
    Ad, Bd = zoh(np.array([[0.0]]), np.array([[2.0]]), 0.5)
    assert Ad[0, 0] == 1.0 and Bd[0, 0] == pytest.approx(1.0)
    Ad, Bd = zoh(np.array([[-3.0]]), np.array([[1.0]]), 0.5)
    assert Ad[0, 0] == pytest.approx(math.exp(-1.5))
    assert Bd[0, 0] == pytest.approx((1 - math.exp(-1.5)) / 3)


def test_scheduling_wraps_to_zero_pi():
    assert scheduling(0.1, 0.0) == pytest.approx(0.1)
    assert scheduling(-0.1, 0.0) == pytest.approx(0.1)
    assert scheduling(2 * math.pi - 0.1, 0.0) == pytest.approx(0.1)
    assert scheduling(math.radians(190.0), math.radians(0.0)) == pytest.approx(math.radians(170))


def pi_table(name: str = "pi", kp: float = 2.0) -> ControllerTable:
    """K(s) = 1/s + kp."""
    return ControllerTable(name, 1.0, [0.0], [[[0.0]]], [[[1.0]]], [[[1.0]]], [[[kp]]])


def test_sampled_controller_state_update_then_output():
    # K(s) = 1/s + 2 with the FMU timing: x_k+1 = x_k + h e_k, τ_k = x_k+1 + 2 e_k
    law = SampledController(pi_table(), 0.5)
    assert law.step(1.0, 0.0, 0.0) == (2.5, 0.0)
    assert law.step(1.0, 0.0, 0.0)[0] == pytest.approx(3.0)
    law.reset()
    assert law.step(0.0, 0.0, 0.0)[0] == 0.0


def test_switched_controller_modes_and_bumpless_transfer():
    law = SwitchedController(
        pi_table("slew", 2.0), pi_table("point", 10.0), 0.5, rho_switch=0.1, rho_hysteresis=0.05
    )
    law.reset()
    tau0, rho0 = law.step(1.0, 1.0, 0.5)  # ρ = 0.5: slewing, τ = 0.5·0.5 + 2·0.5
    assert (law.mode, rho0, tau0) == (0, 0.5, pytest.approx(1.25))
    tau1, _ = law.step(1.0, 1.0, 0.95)  # ρ = 0.05 < 0.1: pointing, x = τ0 − 10 e = 0.75
    assert law.mode == 1 and tau1 == pytest.approx(0.75 + 0.5 * 0.05 + 10 * 0.05)
    law.step(1.0, 1.0, 0.88)  # ρ = 0.12 inside the hysteresis: stays pointing
    assert law.mode == 1
    law.step(1.0, 1.0, 0.8)  # ρ = 0.2 > 0.15: back to slewing
    assert law.mode == 0
    law.reset()
    law.step(0.0, 0.0, 0.0)
    assert law.mode == 1  # starts pointing at ρ_0 = 0


def test_scheduled_controller_uses_the_matrices_at_rho():
    table = scheduled_table()
    rho = 1.3
    A, B, C, D = table.at(rho)
    lti = ControllerTable("at", 1.0, [0.0], [A], [B], [C], [D])
    law, ref = SampledController(table, 0.1), SampledController(lti, 0.1)
    for e in (0.1, 0.2, -0.05):  # θ = θ_final + ρ held, θ_ref varies
        assert law.step(rho + e, 0.0, rho)[0] == pytest.approx(ref.step(rho + e, 0.0, rho)[0])


def test_lead_lag_closed_loop_settles_on_a_small_slew():
    sc = small_slew()
    tr = simulate_inprocess(sc, SampledController(lead_lag_table(), sc.step))
    assert tr.time[-1] == pytest.approx(400.0) and tr.time.size == 4001
    assert tr.theta_ref[-1] == pytest.approx(math.radians(10.0))
    m = compute_metrics(tr, 0.0, math.radians(10.0), sc.plant_model().tau_max)
    assert m["t_settle_0p1deg_s"] is not None and abs(m["final_error_deg"]) < 0.05
    np.testing.assert_allclose(tr.tau_dist, sc.plant_model().disturbance(tr.theta))
    np.testing.assert_allclose(tr.tau_applied, np.clip(tr.tau_cmd, -6.3e-6, 6.3e-6))
