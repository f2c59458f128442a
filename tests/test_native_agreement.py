"""Native and pythonfmu FMUs give the same trajectories through the same master, both orders,
on every shipped scenario (the paper's nominal ramp in full, the others over a shorter span)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import support
from maglev_lpv.cosim.master import ORDERS, CoSimulation
from maglev_lpv.cosim.scenario import SCENARIO_DIR

REL_TOL = 1e-9
"""Allowed |native − pythonfmu| relative to the pythonfmu signal's range. The two kinds do the
same operations on the same doubles except the matrix products (numpy sums through BLAS, the C
code in index order) and the LU solve of the Padé step: round-off, measured ≤ 1e-12 of the
range on the paper ramps with the test controllers (the paper's design: see the xfail below)."""
SHORT_STOP = 120.0  # [s] the span of every scenario but the paper's nominal ramp (20 s slew start)
FULL = "paper_ramp_nominal"
SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
SENSOR = {"noise_deg": 0.01, "bias_deg": 0.05, "delay_steps": 3, "seed": 7}


def lean(name: str):
    sc = support.scenario(name)
    return sc if name == FULL else dataclasses.replace(sc, stop_time=min(sc.stop_time, SHORT_STOP))


def assert_same(native: np.ndarray, python: np.ndarray, what: str) -> None:
    span = np.ptp(python, axis=0)
    deviation = np.max(np.abs(native - python), axis=0)
    assert np.all(deviation <= REL_TOL * span), (what, deviation / np.where(span, span, 1.0))


@pytest.fixture(scope="module")
def sims(built, built_native):
    with CoSimulation(built.folder) as python, CoSimulation(built_native.folder) as native:
        yield python, native


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_native_and_pythonfmu_agree_on_every_scenario(sims, name: str) -> None:
    python, native = sims
    sc = lean(name)
    for controller in sc.controllers:
        for order in ORDERS:
            a = python.run(sc, controller, order=order).as_array()
            b = native.run(sc, controller, order=order).as_array()
            assert_same(b, a, (name, controller, order))


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lpv", "switching"])
def test_the_sensor_model_is_the_same_in_c(sims, controller: str) -> None:
    """Bias, delay and the seeded noise: the C splitmix64/Box–Muller gives the Python numbers."""
    python, native = sims
    sc = dataclasses.replace(lean("paper_ramp_1p6"), sensor=SENSOR)
    a = python.run(sc, controller).as_array()
    b = native.run(sc, controller).as_array()
    assert_same(b, a, controller)
    clean = python.run(dataclasses.replace(sc, sensor={}), controller).as_array()
    assert np.max(np.abs(clean - a)) > 0  # the sensor does act


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="with the paper's design (stiff controllers of order 4 to 10, poles from -4e-5 to "
    "-1e3 1/s, a new ZOH of the LPV table every step) the two kinds' round-off differences grow "
    "in the loop: measured at 600 s on the 1.6× opposing ramp, native vs pythonfmu deviates by "
    "2.1e-8 (LPV; 3.4e-8 with the previous SDP formulation's controllers, which gave 2.7e-8 "
    "pointing, 1.6e-8 switching, 2.2e-9 slewing) of the signals' range; per step the two ZOHs "
    "agree to 1.9e-12 (LPV) and 2.1e-14 (pointing), while both are "
    "up to 8e-12 and 4e-13 from scipy's more accurate expm "
    "(test_the_c_zoh_is_the_runtimes_on_every_table_entry). Bitwise-equal results would need "
    "numpy's BLAS summation order in C. Not loosened.",
)
def test_native_and_pythonfmu_agree_with_the_design(designed, designed_native) -> None:
    sc = support.scenario("paper_ramp_1p6_opposing")
    with CoSimulation(designed / "fmus") as python, CoSimulation(designed_native) as native:
        for controller in sc.controllers:
            a = python.run(sc, controller).as_array()
            b = native.run(sc, controller).as_array()
            assert_same(b, a, controller)
