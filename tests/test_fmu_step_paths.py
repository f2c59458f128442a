"""The FMUs' per-step paths: do_step checks the parameters again after every change (a tunable
parameter, an FMU state), value references outside the fast get/set tables are still refused,
and the runtime's ZOH gives the numbers of the plain zoh of the interpolated matrices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglev_lpv.fmu_src.runtime.numerics import ControllerData, expm, zoh
from support import REFUSED_CALL, lead_lag_lag, lpv_systems, table

DISCARD = 2
H = 0.1

TUNABLE = [
    ("MagLevPlant", "disturbance_scale", -1.0, 1.0),
    ("MagLevPlant", "disturbance_sign", 0.5, -1.0),
    ("SwitchingController", "rho_switch", -0.1, 0.2),
    ("SwitchingController", "rho_hysteresis", math.nan, 0.0),
]


@pytest.mark.parametrize(("name", "var", "bad", "good"), TUNABLE)
def test_a_tunable_parameter_made_invalid_while_stepping_is_discarded(
    built_kind, open_fmu, name: str, var: str, bad: float, good: float
) -> None:
    f = open_fmu(built_kind.paths[name]).init()
    for k in range(3):  # valid steps first: the parameters were checked and found valid
        assert f.step(k * H, H) == 0
    f.set(**{var: bad})
    assert f.step(3 * H, H) == DISCARD
    assert any(var in m for m in f.errors())
    f.set(**{var: good})
    assert f.step(3 * H, H) == 0


def test_a_restored_fmu_state_has_its_parameters_checked(built, open_fmu) -> None:
    f = open_fmu(built.paths["MagLevPlant"]).init()
    f.set(disturbance_scale=-1.0)
    invalid = f.fmu.getFMUstate()
    f.set(disturbance_scale=1.0)
    assert f.step(0.0, H) == 0
    f.fmu.setFMUstate(invalid)
    f.fmu.freeFMUstate(invalid)
    assert f.step(0.0, H) == DISCARD
    assert any("disturbance_scale" in m for m in f.errors())


@pytest.mark.parametrize("vr", [1, 999])  # 1: the plant's output theta; 999: no variable
def test_set_real_outside_the_input_table_is_refused(built, open_fmu, vr: int) -> None:
    f = open_fmu(built.paths["MagLevPlant"]).init()
    assert f.step(0.0, H) == 0
    theta = f.get("theta")
    f.fmu.setReal([vr], [123.0])
    assert f.get("theta") == theta
    assert any("setReal" in m or "cannot set output" in m for m in f.errors()), f.errors()
    assert f.step(H, H) == 0


def test_get_real_of_an_unknown_value_reference_is_nan_and_logged(built, open_fmu) -> None:
    f = open_fmu(built.paths["SlewReference"]).init()
    status, values = f.get_real_status([0, 999])
    assert status == REFUSED_CALL["pythonfmu"]
    assert values[0] == f.get("theta_ref") and math.isnan(values[1])
    assert any("value reference 999" in m for m in f.errors())


def _plain_discrete(data: ControllerData, rho: float, h: float) -> tuple[np.ndarray, ...]:
    """zoh of at(ρ): the definition the cached, stacked discrete() must reproduce."""
    a, b, c, d = data.at(rho)
    return (*zoh(a, b, h), c, d)


def _tables() -> list[ControllerData]:
    """A 1-state 3-entry ρ table, a 2-state 3-entry one and an LTI one."""
    second = lead_lag_lag()
    two_state = [
        second,
        *(type(second)(second.A * f, second.B, second.C, second.D) for f in (3, 9)),
    ]
    return [
        ControllerData(t.to_json())
        for t in (
            table("lpv", lpv_systems(), [0.0, 0.5, 1.2]),
            table("lpv2", two_state, [0.0, 0.5, 1.2]),
            table("lti", [second], [0.0]),
        )
    ]


@pytest.mark.parametrize("h", [0.1, 0.02, 1e-3, 30.0])
def test_discrete_is_zoh_of_the_interpolated_matrices_bit_for_bit(h: float) -> None:
    for data in _tables():
        for rho in np.linspace(-0.3, 1.6, 41):
            pairs = zip(data.discrete(rho, h), _plain_discrete(data, rho, h), strict=True)
            for mine, plain in pairs:
                assert mine.shape == plain.shape and mine.tobytes() == plain.tobytes()


def test_expm_of_a_non_contiguous_matrix_is_that_of_its_copy() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((6, 6)) * 0.2  # norm below 1/2 after the slice: no squaring
    view = a[::2, ::2]
    assert expm(view).tobytes() == expm(view.copy()).tobytes()
    assert np.allclose(expm(view), expm(np.asfortranarray(view)), rtol=0, atol=0)
