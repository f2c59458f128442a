"""Metrics on synthetic trajectories with known answers."""

import math

import numpy as np
import pytest

from maglev_lpv.cosim.metrics import (
    METRIC_KEYS,
    compute_metrics,
    first_reach_time,
    overshoot,
    saturation_intervals,
    settle_time,
)
from maglev_lpv.cosim.trajectory import Trajectory
from maglev_lpv.design.plant import LEVER_ARM_M

DEG = math.radians(1.0)


def synthetic(
    theta_deg: np.ndarray, time: np.ndarray, tau_cmd: np.ndarray | None = None, tau_max: float = 1.0
) -> Trajectory:
    """A trajectory with the given θ [deg] and τ_cmd (τ_applied = τ_cmd clipped)."""
    n = time.size
    tau_cmd = np.zeros(n) if tau_cmd is None else tau_cmd
    return Trajectory(
        time,
        np.zeros(n),
        np.radians(theta_deg),
        np.zeros(n),
        tau_cmd,
        np.clip(tau_cmd, -tau_max, tau_max),
        np.zeros(n),
        np.zeros(n),
    )


def test_first_reach_interpolates_the_crossing():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    theta = np.radians([0.0, 90.0, 170.0, 190.0])
    assert first_reach_time(t, theta, 0.0, math.pi) == pytest.approx(2.5)
    assert first_reach_time(t, -theta, 0.0, -math.pi) == pytest.approx(2.5)  # negative slew
    assert first_reach_time(t, theta, 0.0, 2 * math.pi) is None
    assert first_reach_time(t, theta, 0.0, 0.0) is None


def test_settle_time_is_the_last_exit_from_the_band():
    t = np.arange(6.0)
    e = np.radians([5.0, 3.0, 0.5, 2.0, 0.0, 0.5])  # leaves the 1° band last between t=3 and 4
    assert settle_time(t, e, DEG) == pytest.approx(3.5)
    assert settle_time(t, e, math.radians(10.0)) == 0.0
    assert settle_time(t[:3], np.radians([0.0, 0.0, 2.0]), DEG) is None


def test_overshoot_in_degrees_and_percent_of_the_slew():
    theta = np.radians([0.0, 100.0, 189.0, 180.0])
    deg, pct = overshoot(theta, 0.0, math.pi)
    assert deg == pytest.approx(9.0) and pct == pytest.approx(5.0)
    assert overshoot(np.radians([0.0, 170.0]), 0.0, math.pi) == (0.0, 0.0)
    deg, pct = overshoot(np.radians([0.5, -2.0, 1.0]), 0.0, 0.0)  # zero slew: peak deviation
    assert deg == pytest.approx(2.0) and pct is None


def test_compute_metrics_of_a_known_trajectory():
    h = 0.001
    t = np.arange(0.0, 10.0 + h / 2, h)
    s = np.maximum(t - 4.0, 0.0)
    # 45 °/s up to 180° at t = 4 s, then an overshoot 18e·s·e^-s peaking at 18° (10 %) at t = 5 s
    theta = np.where(t < 4.0, 45.0 * t, 180.0 + 18.0 * math.e * s * np.exp(-s))
    tau = np.where(t < 2.0, 3.0, 0.5)  # |τ_cmd| > τ_max = 1 on [0, 2)
    m = compute_metrics(synthetic(theta, t, tau), 0.0, math.pi, tau_max=1.0)
    assert tuple(m) == METRIC_KEYS
    assert m["t_first_reach_s"] == pytest.approx(4.0, abs=1e-9)
    assert m["overshoot_deg"] == pytest.approx(18.0) and m["overshoot_pct"] == pytest.approx(10.0)
    assert m["saturation_time_s"] == pytest.approx(2.0)
    # ∫|τ_applied| dt over [0, 10) with zero-order hold: 1·2 + 0.5·8
    assert m["impulse_Ns"] == pytest.approx(6.0 / LEVER_ARM_M)
    assert m["final_error_deg"] == pytest.approx(18.0 * math.e * 6.0 * math.exp(-6.0))
    # 18e·s·e^-s = 1 at s ≈ 5.6160 (the root beyond the peak)
    s1 = 5.61599
    assert 18.0 * math.e * s1 * math.exp(-s1) == pytest.approx(1.0, abs=1e-4)
    assert m["t_settle_1deg_s"] == pytest.approx(4.0 + s1, abs=1e-3)
    assert m["t_settle_0p1deg_s"] is None  # still 0.72° at t = 10 s


def test_saturation_intervals():
    t = np.arange(8.0)
    tau = np.array([2.0, 2.0, 0.0, -3.0, 0.5, 0.5, 5.0, 5.0])  # last row's hold is after the end
    tr = synthetic(np.zeros(8), t, tau)
    assert saturation_intervals(tr, 1.0) == [(0.0, 2.0), (3.0, 4.0), (6.0, 7.0)]
    assert compute_metrics(tr, 0.0, 1.0, 1.0)["saturation_time_s"] == pytest.approx(4.0)
