"""Controller and reference FMUs simulated alone with fmpy, against the continuous-time models."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg, signal

from support import LPV_RHO, Fmu, lead_lag, lead_lag_lag, lpv_systems, table


@pytest.fixture(scope="session")
def fmus(built_kind):
    """{model name: .fmu path} of the session's six FMUs of each kind."""
    return built_kind.paths


Inputs = Callable[[float], dict[str, float]]


def run(
    ctrl: Fmu, inputs: Inputs, steps: list[float], outputs=("tau_cmd", "rho"), **params: float
) -> dict[str, np.ndarray]:
    """Initialize with inputs(0), then set inputs(t) and step; outputs at every point."""
    ctrl.init(**params, **inputs(0.0))
    t, out = [0.0], {n: [ctrl.get(n)] for n in outputs}
    for h in steps:
        ctrl.set(**inputs(t[-1]))
        assert ctrl.step(t[-1], h) == 0, ctrl.messages
        t.append(t[-1] + h)
        for n in outputs:
            out[n].append(ctrl.get(n))
    return {"t": np.array(t), **{n: np.array(v) for n, v in out.items()}}


def lsim(
    sys: signal.StateSpace, e: Callable[[np.ndarray], np.ndarray], t: np.ndarray, fine: int = 1
) -> np.ndarray:
    """Continuous-time response to e(t) at the times t (input sampled `fine` times finer)."""
    tf = np.linspace(t[0], t[-1], (len(t) - 1) * fine + 1)
    _, y, _ = signal.lsim(sys, e(tf), tf)
    return np.interp(t, tf, y)


def step_response(sys: signal.StateSpace, e0: float, t: np.ndarray) -> np.ndarray:
    """Exact continuous-time response to e = e0 from x = 0: x(t) = ∫₀ᵗ e^{As} ds B e0."""
    n = sys.A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = sys.A, sys.B
    x = np.array([linalg.expm(aug * tk)[:n, n] * e0 for tk in t])
    return x @ sys.C[0] + sys.D[0, 0] * e0


def step_inputs(e0: float, theta: float = 0.0, theta_final: float = 0.0) -> Inputs:
    return lambda t: {"theta_ref": theta + e0, "theta": theta, "theta_final": theta_final}


VARIABLE_STEPS = [0.05] * 20 + [0.2] * 10 + [0.013] * 7 + [0.5] * 6


@pytest.mark.parametrize("steps", [[0.1] * 60, VARIABLE_STEPS], ids=["fixed", "variable"])
@pytest.mark.parametrize(
    ("name", "design"),
    [("HinfPointingController", lead_lag_lag), ("HinfSlewingController", lead_lag)],
)
def test_step_response_equals_continuous_controller(
    fmus: dict[str, Path], open_fmu, name: str, design, steps: list[float]
) -> None:
    """A step in e is held exactly by the ZOH: τ_cmd equals the continuous response."""
    e0 = 0.01
    r = run(open_fmu(fmus[name]), step_inputs(e0, theta=0.4, theta_final=0.3), steps)
    y = step_response(design(), e0, r["t"])
    # measured: both FMU kinds within 7.1e-15 of max|y| of this scipy-expm response, also for
    # the LPV table below: round-off only, the bar is far above it
    np.testing.assert_allclose(r["tau_cmd"], y, rtol=0, atol=1e-9 * np.max(np.abs(y)))
    np.testing.assert_allclose(r["rho"], 0.1, rtol=1e-12)  # LTI: ρ reported, not clipped


def l1_norm(sys: signal.StateSpace) -> float:
    """‖g‖₁ = |D| + ∫|C e^{At} B| dt: the peak gain from input to output (numerically)."""
    t = np.linspace(0.0, 200.0, 200_001)
    _, g = signal.impulse(signal.StateSpace(sys.A, sys.B, sys.C, 0 * sys.D), T=t)
    return abs(float(sys.D[0, 0])) + float(np.sum(np.abs(g)) * (t[1] - t[0]))


def test_sine_response_within_the_zoh_error(fmus: dict[str, Path], open_fmu) -> None:
    """Smooth e(t): the error is below the ZOH bound ‖g‖₁·h·max|ė| and shrinks like h."""
    a, w, t_end = 0.01, 0.3, 30.0
    sys = lead_lag_lag()
    errors = []
    for h in (0.2, 0.1, 0.05):
        r = run(
            open_fmu(fmus["HinfPointingController"], f"h{h}"),
            lambda t: {"theta_ref": a * math.sin(w * t), "theta": 0.0, "theta_final": 0.0},
            [h] * round(t_end / h),
        )
        y = lsim(sys, lambda t: a * np.sin(w * t), r["t"], fine=50)
        errors.append(np.max(np.abs(r["tau_cmd"] - y)))
        assert errors[-1] <= l1_norm(sys) * h * a * w
    assert 0.35 < errors[1] / errors[0] < 0.65 and 0.35 < errors[2] / errors[1] < 0.65


@pytest.mark.parametrize(
    ("theta", "theta_final", "rho"),
    [
        (0.25, 0.0, 0.25),
        (0.0, 0.7, 0.7),
        (2 * math.pi - 0.25, 0.0, 0.25),
        (2.0, 0.0, 1.0),
        (-0.1, 0.0, 0.1),
        (0.0, 0.0, 0.0),
    ],
)
def test_lpv_controller_interpolates_in_rho(
    fmus: dict[str, Path], open_fmu, theta: float, theta_final: float, rho: float
) -> None:
    """Frozen ρ: τ_cmd is the step response of the table interpolated at clipped ρ."""
    e0 = 0.02
    r = run(open_fmu(fmus["LpvController"]), step_inputs(e0, theta, theta_final), [0.1] * 50)
    np.testing.assert_allclose(r["rho"], rho, rtol=0, atol=1e-12)
    sys = signal.StateSpace(*table("lpv", lpv_systems(), LPV_RHO).at(rho))
    y = step_response(sys, e0, r["t"])
    np.testing.assert_allclose(r["tau_cmd"], y, rtol=0, atol=1e-9 * np.max(np.abs(y)))


def approach(theta_start: float, speed: float) -> Inputs:
    """θ moving towards θ_final = 0 at `speed` (ρ decreasing), θ_ref = 0."""
    return lambda t: {"theta_ref": 0.0, "theta_final": 0.0, "theta": theta_start - speed * t}


def test_switching_controller_switches_below_rho_switch(fmus: dict[str, Path], open_fmu) -> None:
    rho_switch, h, speed = 0.1025, 0.5, 0.01
    outs = ("tau_cmd", "rho", "mode")
    sw = run(
        open_fmu(fmus["SwitchingController"], "sw"),
        approach(0.2, speed),
        [h] * 30,
        outs,
        rho_switch=rho_switch,
    )
    slew = run(open_fmu(fmus["HinfSlewingController"], "slew"), approach(0.2, speed), [h] * 30)
    sampled_rho = 0.2 - speed * (sw["t"] - h)  # ρ(t_k) behind the outputs at t_k + h
    expected = (np.minimum.accumulate(sampled_rho) < rho_switch).astype(int)
    expected[0] = 0  # initial mode from ρ0 = 0.2
    np.testing.assert_array_equal(sw["mode"], expected)
    k = int(np.argmax(expected))  # first output of the pointing controller
    np.testing.assert_allclose(sw["tau_cmd"][:k], slew["tau_cmd"][:k], rtol=1e-14, atol=0)
    np.testing.assert_allclose(sw["rho"][1:], sampled_rho[1:], atol=1e-12)
    assert not np.allclose(sw["tau_cmd"][k + 2 :], slew["tau_cmd"][k + 2 :])


@pytest.mark.parametrize(
    ("hysteresis", "back_to_slewing"), [(math.radians(1.0), True), (4.0, False)]
)
def test_switching_hysteresis_and_latch(
    fmus: dict[str, Path], open_fmu, hysteresis: float, back_to_slewing: bool
) -> None:
    sw = open_fmu(fmus["SwitchingController"])
    sw.init(theta_ref=0.0, theta_final=0.0, theta=0.01, rho_switch=0.1, rho_hysteresis=hysteresis)
    assert sw.get("mode") == 1
    sw.set(theta=0.1 + 0.5 * math.radians(1.0))  # inside the hysteresis band: stay pointing
    assert sw.step(0.0, 0.1) == 0 and sw.get("mode") == 1
    sw.set(theta=0.5)  # a new target far away
    assert sw.step(0.1, 0.1) == 0 and sw.get("mode") == (0 if back_to_slewing else 1)


def test_switch_state_handling(fmus: dict[str, Path], open_fmu) -> None:
    """Bumpless transfer keeps τ_cmd nearly continuous at the switch; a zero state jumps."""
    jumps = {}
    for bumpless in (True, False):
        r = run(
            open_fmu(fmus["SwitchingController"], f"b{bumpless}"),
            approach(0.2, 0.01),
            [0.1] * 200,
            ("tau_cmd", "mode"),
            rho_switch=0.1025,
            bumpless=bumpless,
        )
        k = int(np.argmax(r["mode"]))
        jumps[bumpless] = abs(r["tau_cmd"][k] - r["tau_cmd"][k - 1])
    assert jumps[True] < jumps[False] / 20


@pytest.mark.parametrize("step", [False, True])
def test_slew_reference_profile(fmus: dict[str, Path], open_fmu, step: bool) -> None:
    ref = open_fmu(fmus["SlewReference"])
    p = {"t_start": 1.0, "rate": 0.1, "theta_start": 0.2, "theta_end": -0.3, "step": step}
    ref.init(**p)
    t = np.arange(0.0, 10.01, 0.25)
    got = [ref.get("theta_ref")]
    for tk in t[:-1]:
        assert ref.step(tk, 0.25) == 0 and ref.get("theta_final") == -0.3
        got.append(ref.get("theta_ref"))
    ramp = np.clip(0.2 - 0.1 * (t - 1.0), -0.3, 0.2)
    expected = np.where(t < 1.0, 0.2, -0.3 if step else ramp)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)
