"""MagLevPlant.fmu simulated alone with fmpy: analytic free fall, saturation, step independence."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from maglev_lpv.design.plant import NOMINAL_PLANT
from support import Fmu


@pytest.fixture(scope="session")
def fmus(built_kind):
    """{model name: .fmu path} of the session's six FMUs of each kind."""
    return built_kind.paths


TAU_MAX = NOMINAL_PLANT.tau_max


def run(plant: Fmu, steps: list[float], tau: float) -> dict[str, np.ndarray]:
    """Step the plant with a constant τ_cmd; outputs at every communication point."""
    names = ("theta", "omega", "tau_applied", "tau_dist")
    t, out = [0.0], {n: [plant.get(n)] for n in names}
    for h in steps:
        plant.set(tau_cmd=tau)
        assert plant.step(t[-1], h) == 0
        t.append(t[-1] + h)
        for n in names:
            out[n].append(plant.get(n))
    return {"t": np.array(t), **{n: np.array(v) for n, v in out.items()}}


@pytest.mark.parametrize("tau", [3e-6, -1e-6, 1.0, -1.0])
def test_free_fall_under_constant_torque_is_analytic(
    fmus: dict[str, Path], open_fmu, tau: float
) -> None:
    theta0, omega0, d0 = 0.3, 1e-3, NOMINAL_PLANT.tau_d0
    plant = open_fmu(fmus["MagLevPlant"]).init(tau_d1=0.0, theta0=theta0, omega0=omega0)
    r = run(plant, [0.1] * 100 + [0.37] * 10 + [2.0] * 3, tau)
    applied = min(max(tau, -TAU_MAX), TAU_MAX)
    acc = (applied + d0) / NOMINAL_PLANT.J
    t = r["t"]
    np.testing.assert_allclose(
        r["theta"], theta0 + omega0 * t + 0.5 * acc * t**2, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(r["omega"], omega0 + acc * t, rtol=0, atol=1e-13)
    assert np.all(r["tau_dist"] == d0)
    assert np.all(r["tau_applied"][1:] == applied)


def test_outputs_at_initialization(fmus: dict[str, Path], open_fmu) -> None:
    plant = open_fmu(fmus["MagLevPlant"]).init(theta0=0.5, omega0=-0.01, tau_cmd=1.0)
    assert plant.get("theta") == 0.5 and plant.get("omega") == -0.01
    assert plant.get("tau_applied") == TAU_MAX
    p = NOMINAL_PLANT
    assert plant.get("tau_dist") == pytest.approx(p.tau_d0 + p.tau_d1 * math.sin(0.5), rel=1e-15)


def test_disturbance_scale_is_tunable_during_the_run(fmus: dict[str, Path], open_fmu) -> None:
    plant = open_fmu(fmus["MagLevPlant"]).init()
    run(plant, [0.1] * 5, 0.0)
    before = plant.get("tau_dist")
    plant.set(disturbance_scale=1.6)
    assert plant.get("tau_dist") == pytest.approx(1.6 * before, rel=1e-15)
    assert plant.step(0.5, 0.1) == 0 and not plant.errors()


def test_result_does_not_depend_on_the_communication_step(fmus: dict[str, Path], open_fmu) -> None:
    """With the sin θ disturbance: same θ(T) for h from 10 ms to one step of T = 30 s."""
    p = {"tau_d1": 2e-5, "theta0": 1.0, "omega0": 0.02, "disturbance_scale": 1.6}
    tau, t_end = -1e-6, 30.0

    def rhs(t: float, x: np.ndarray) -> list[float]:
        s = p["disturbance_scale"]
        d = s * (NOMINAL_PLANT.tau_d0 + p["tau_d1"] * math.sin(x[0]))
        return [x[1], (tau + d) / NOMINAL_PLANT.J]

    ref = solve_ivp(
        rhs,
        (0.0, t_end),
        [p["theta0"], p["omega0"]],
        method="DOP853",
        rtol=1e-13,
        atol=1e-15,
        dense_output=True,
    )
    assert abs(ref.y[0, -1] - p["theta0"]) > 0.5  # the nonlinearity matters
    # measured against DOP853 at rtol 2.3e-14, atol 1e-18: this reference is within 6.1e-13 rad
    # (θ) and 2.4e-14 rad/s (ω), both FMU kinds within 2.5e-13 and 6.2e-15, for every h
    for h in (0.01, 0.03, 0.1, 0.7, 3.0, 30.0):
        plant = open_fmu(fmus["MagLevPlant"], f"h{h}").init(**p)
        r = run(plant, [h] * round(t_end / h), tau)
        np.testing.assert_allclose(r["theta"], ref.sol(r["t"])[0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(r["omega"], ref.sol(r["t"])[1], rtol=0, atol=1e-11)
