"""The attitude sensor of the controller FMUs: bias, delay and seeded noise (sensor_*)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_cosim_fmu import assert_cosimulation_matches_inprocess

from maglev_lpv import interface
from maglev_lpv.cosim.inprocess import sensor_noise
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.scenario import parse_scenario
from maglev_lpv.errors import ScenarioError
from maglev_lpv.fmu_src.runtime import controllers as runtime_controllers
from maglev_lpv.fmu_src.runtime.numerics import _GAMMA, _splitmix64, standard_normal

SENSOR = {"bias_deg": 0.2, "noise_deg": 0.01, "seed": 12345, "delay_steps": 3}


def test_the_noise_stream_is_splitmix64():
    """Published outputs of splitmix64 seeded with 0 (Vigna's reference implementation)."""
    assert _splitmix64(_GAMMA) == 0xE220A8397B1DCDAF
    assert _splitmix64((2 * _GAMMA) % 2**64) == 0x6E789E6AA1B965F4


@pytest.mark.parametrize("seed", [0, 1, 12345, interface.MAX_SENSOR_SEED])
def test_runtime_and_inprocess_noise_are_the_same_numbers(seed):
    """Two implementations (Python ints in the FMU runtime, numpy uint64 in cosim.inprocess);
    numpy's vectorized log and cos may differ from libm's in the last bit."""
    for first in (0, 4093, 10**7):
        fmu = np.array([standard_normal(seed, j) for j in range(first, first + 200)])
        # measured: identical here; 1e-14 is ~10 ulp of the largest |x| (~5) for other libms
        np.testing.assert_allclose(fmu, sensor_noise(seed, first, 200), rtol=0, atol=1e-14)


def test_the_noise_is_white_standard_normal():
    n = sensor_noise(7, 0, 40_000)
    tol = 4 / math.sqrt(n.size)  # 4 standard errors
    assert abs(n.mean()) < tol
    assert abs(n.std() - 1.0) < tol
    assert abs(np.corrcoef(n[:-1], n[1:])[0, 1]) < tol
    assert abs(np.mean(np.abs(n) < 1.0) - 0.6827) < tol  # P(|n| < 1) of N(0, 1)
    assert not np.array_equal(n[:100], sensor_noise(8, 0, 100))


def test_the_runtime_limits_are_the_interface_limits():
    assert runtime_controllers.MAX_SENSOR_DELAY == interface.MAX_SENSOR_DELAY
    assert runtime_controllers.MAX_SENSOR_SEED == interface.MAX_SENSOR_SEED
    names = [v.name for v in runtime_controllers.CONTROLLER_IO]
    assert [n for n in names if n.startswith("sensor_")] == list(interface.SENSOR_PARAMETERS)


def ramp(start_deg: float = 0.0, **sensor: float) -> object:
    """A 10° step at 1 s from θ = 0, 60 s, with the given [sensor] keys."""
    return parse_scenario(
        {
            "controllers": ["lpv", "hinf_pointing", "switching"],
            "stop_time_s": 60.0,
            "step_s": 0.1,
            "reference": {
                "profile": "step",
                "start_time_s": 1.0,
                "start_deg": start_deg,
                "final_deg": start_deg + 10.0,
            },
            "plant": {"theta0": 0.0},
            "sensor": sensor,
        },
        "sensed",
    )


@pytest.fixture(scope="module")
def sim(built):
    with CoSimulation(built.folder) as s:
        yield s


def test_a_sensor_at_zero_is_bit_identical_to_none(sim):
    for controller in ("lpv", "switching"):
        plain = sim.run(ramp(), controller).as_array()
        zero = ramp(bias_deg=0.0, noise_deg=0.0, seed=99, delay_steps=0)
        np.testing.assert_array_equal(sim.run(zero, controller).as_array(), plain)


def test_bias_delay_and_noise_change_the_loop_as_specified(sim):
    plain = sim.run(ramp(), "hinf_pointing")
    biased = sim.run(ramp(bias_deg=0.5), "hinf_pointing")
    # an LTI controller sees e = θ_ref − (θ + b): the same loop as a reference lower by b
    shifted = sim.run(ramp(start_deg=-0.5), "hinf_pointing")
    assert np.max(np.abs(biased.theta - plain.theta)) > math.radians(0.1)
    np.testing.assert_allclose(biased.theta, shifted.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(biased.tau_cmd, shifted.tau_cmd, rtol=0, atol=1e-15)
    noisy = sim.run(ramp(noise_deg=0.01, seed=1), "hinf_pointing")
    again = sim.run(ramp(noise_deg=0.01, seed=1), "hinf_pointing")
    other = sim.run(ramp(noise_deg=0.01, seed=2), "hinf_pointing")
    np.testing.assert_array_equal(noisy.as_array(), again.as_array())
    assert np.max(np.abs(noisy.tau_cmd - other.tau_cmd)) > 0


def drive(fmu, thetas: list[float], **params: float) -> list[float]:
    """Initialize with θ = thetas[0], then step 0.1 s with each θ of thetas; τ_cmd after each."""
    fmu.init(theta_ref=0.1, theta_final=0.1, theta=thetas[0], **params)
    out = []
    for k, theta in enumerate(thetas):
        fmu.set(theta=theta)
        assert fmu.step(0.1 * k, 0.1) == 0
        out.append(fmu.get("tau_cmd"))
    return out


def test_the_delay_shifts_the_samples_by_whole_steps(built, open_fmu):
    """sensor_delay = d: the controller sees the θ input of d steps earlier, the initial θ first."""
    thetas = [0.02 + 0.01 * math.sin(k) for k in range(40)]
    path = built.paths["HinfPointingController"]
    delayed = drive(open_fmu(path, "delayed"), thetas, sensor_delay=3)
    shifted = drive(open_fmu(path, "shifted"), thetas[:1] * 3 + thetas[:-3])
    assert delayed == shifted
    assert delayed != drive(open_fmu(path, "plain"), thetas)


def test_the_fmus_sensor_matches_the_inprocess_sensor(sim, built):
    """The independent check (scipy plant, numpy noise) with every sensor term on."""
    assert_cosimulation_matches_inprocess(
        sim, built.root, "small_slew_10deg", stop_time_s=120.0, sensor=SENSOR
    )


def test_the_sensor_survives_get_and_set_fmu_state(built, open_fmu):
    fmu = open_fmu(built.paths["LpvController"])
    inputs = {"theta_ref": 0.2, "theta_final": 0.2, "theta": 0.0}
    fmu.init(sensor_noise=1e-3, sensor_delay=4, sensor_seed=3, **inputs)
    t = 0.0
    for k in range(10):
        fmu.set(theta=0.01 * k)
        assert fmu.step(t, 0.1) == 0
        t += 0.1
    state = fmu.fmu.getFMUstate()
    serialized = fmu.fmu.serializeFMUstate(state)

    def rest() -> list[float]:
        out, time = [], t
        for k in range(10, 20):
            fmu.set(theta=0.01 * k)
            assert fmu.step(time, 0.1) == 0
            time += 0.1
            out.append(fmu.get("tau_cmd"))
        return out

    first = rest()
    fmu.fmu.setFMUstate(state)
    assert rest() == first
    fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(serialized))
    assert rest() == first
    fmu.fmu.freeFMUstate(state)


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("sensor_delay", 1001, "parameter sensor_delay = 1001 must be in [0, 1000]"),
        ("sensor_delay", -1, "parameter sensor_delay = -1 must be in [0, 1000]"),
        ("sensor_seed", -5, "parameter sensor_seed = -5 must be in [0, 2147483647]"),
        ("sensor_noise", -1e-3, "parameter sensor_noise = -0.001 must be >= 0"),
        ("sensor_bias", math.nan, "parameter sensor_bias = nan is not a finite number"),
    ],
)
def test_bad_sensor_parameters_discard_the_step_with_the_reason(
    built, open_fmu, name, value, message
):
    fmu = open_fmu(built.paths["HinfPointingController"])
    fmu.init(**{name: value})
    assert fmu.step(0.0, 0.1) == 2  # fmi2Discard
    assert any(message in m for m in fmu.errors()), fmu.errors()


@pytest.mark.parametrize(
    ("sensor", "message"),
    [
        ({"seed": -1}, r"sensor.seed = -1 is invalid: allowed an integer in \[0, 2147483647\]"),
        ({"seed": 1.5}, r"sensor.seed = 1.5 is invalid: allowed an integer"),
        ({"delay_steps": 1001}, r"sensor.delay_steps = 1001 is invalid: allowed an integer in"),
        ({"delay_steps": True}, r"sensor.delay_steps = True is invalid"),
        ({"noise_deg": -0.1}, r"sensor.noise_deg = -0.1 is invalid: allowed a finite number ≥ 0"),
        ({"bias_deg": "1"}, r"sensor.bias_deg = '1' is invalid: allowed a finite number"),
        ({"noise": 0.1}, r"unknown key \[sensor\] 'noise': allowed keys are bias_deg, noise_deg"),
    ],
)
def test_bad_sensor_tables_are_refused_naming_the_key(sensor, message):
    with pytest.raises(ScenarioError, match=message):
        ramp(**sensor)


def test_the_sensor_table_reaches_every_controller_in_si():
    scenario = ramp(**SENSOR)
    for controller in scenario.controllers:
        p = scenario.controller_fmu_parameters(controller)
        assert p["sensor_bias"] == pytest.approx(math.radians(0.2))
        assert p["sensor_noise"] == pytest.approx(math.radians(0.01))
        assert (p["sensor_seed"], p["sensor_delay"]) == (12345, 3)
    again = parse_scenario(scenario.to_toml(), "sensed")
    assert again == scenario
    assert scenario.with_overrides(sensor={"seed": 2}).sensor == {**SENSOR, "seed": 2}
