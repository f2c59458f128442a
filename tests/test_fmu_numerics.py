"""FMU runtime numerics against scipy and design.artifacts (imported in the host process)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg, signal

from maglev_lpv.fmu_src.runtime.numerics import ControllerData, attitude_error, expm, zoh
from support import LPV_RHO, lead_lag_lag, lpv_systems, table


@pytest.mark.parametrize("scale", [0.0, 1e-3, 0.4, 1.0, 7.0, 60.0])
@pytest.mark.parametrize("n", [1, 3, 6])
def test_expm_matches_scipy(n: int, scale: float) -> None:
    rng = np.random.default_rng(n)
    a = rng.standard_normal((n, n)) * scale
    ref = linalg.expm(a)
    # measured against mpmath's 40-digit expm on these matrices: scipy's expm is off by up to
    # 1.2e-12 of ‖e^A‖ (n = 6, scale 60), ours by 7.4e-14; 10× scipy's error
    assert np.linalg.norm(expm(a) - ref) <= 1.5e-11 * np.linalg.norm(ref)


def test_expm_stiff_and_nilpotent() -> None:
    stiff = np.diag([-1e3, -1.0, -1e-3])  # vs mpmath: scipy exact, ours 4.6e-14 relative
    np.testing.assert_allclose(expm(stiff * 0.1), linalg.expm(stiff * 0.1), rtol=1e-12, atol=1e-300)
    nil = np.array([[0.0, 1.0], [0.0, 0.0]])  # double integrator: e^{A t} = [[1, t], [0, 1]]
    np.testing.assert_allclose(expm(nil * 2.5), [[1.0, 2.5], [0.0, 1.0]], rtol=1e-15)


def test_expm_rejects_non_finite() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        expm(np.array([[math.nan]]))


@pytest.mark.parametrize("h", [1e-3, 0.1, 2.0])
def test_zoh_matches_scipy_cont2discrete(h: float) -> None:
    sys = lead_lag_lag()
    ad, bd, *_ = signal.cont2discrete((sys.A, sys.B, sys.C, sys.D), h, method="zoh")
    my_ad, my_bd = zoh(sys.A, sys.B, h)
    # measured against mpmath's 40-digit expm of [[A, B], [0, 0]] h: cont2discrete within
    # 3.7e-16 relative per entry, ours 1.5e-15 from cont2discrete
    np.testing.assert_allclose(my_ad, ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(my_bd, bd, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    ("theta", "theta_final", "rho"),
    [
        (0.3, 0.1, 0.2),
        (0.1, 0.3, 0.2),
        (2 * math.pi - 0.1, 0.0, 0.1),
        (0.0, 7 * math.pi, math.pi),
        (-3.0, 3.0, 2 * math.pi - 6.0),
        (1.0, 1.0, 0.0),
    ],
)
def test_attitude_error_wraps_to_0_pi(theta: float, theta_final: float, rho: float) -> None:
    assert attitude_error(theta, theta_final) == pytest.approx(rho, abs=1e-12)
    assert 0.0 <= attitude_error(theta, theta_final) <= math.pi


@pytest.mark.parametrize("rho", [-1.0, 0.0, 0.1, 0.25, 0.5, 0.77, 1.0, 3.0])
def test_interpolation_matches_controller_table(rho: float) -> None:
    ref = table("lpv", lpv_systems(), LPV_RHO)
    mine = ControllerData(ref.to_json())
    for a, b in zip(mine.at(rho), ref.at(rho), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-15)
    assert mine.clip(rho) == min(max(rho, 0.0), 1.0)


def test_lti_table_is_not_clipped_and_discrete_is_cached() -> None:
    data = ControllerData(table("k", [lead_lag_lag()], [0.0]).to_json())
    assert not data.scheduled and data.clip(2.0) == 2.0
    assert data.discrete(0.3, 0.1) is data.discrete(1.7, 0.1)  # LTI: one entry per step size
    assert data.discrete(0.3, 0.1) is not data.discrete(0.3, 0.2)


def test_controller_data_rejects_bad_files() -> None:
    good = table("k", [lead_lag_lag()], [0.0]).to_json()
    with pytest.raises(ValueError, match="schema"):
        ControllerData({**good, "schema": "other"})
    with pytest.raises(ValueError, match="non-finite"):
        ControllerData({**good, "A": [[[math.nan, 0.0], [0.0, 0.0]]]})
    with pytest.raises(ValueError, match="shapes"):
        ControllerData({**good, "B": [[[1.0], [0.0], [0.0]]]})
