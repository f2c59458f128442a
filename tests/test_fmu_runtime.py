"""FMU runtime behaviour in one host process: all six together, instances, FMU state, reset,
bad input (never an exception into the host, fmi2Discard plus a logged message)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from support import ALL_FMUS, REFUSED_CALL, Fmu


@pytest.fixture(scope="session")
def fmus(built_kind):
    """{model name: .fmu path} of the session's six FMUs of each kind."""
    return built_kind.paths


DISCARD = 2
H = 0.1
CONTROLLERS = ALL_FMUS[1:5]


class Loop:
    """Reference → controller → plant (Gauss-Seidel, h = H); other controllers run alongside."""

    def __init__(
        self,
        fmus: dict[str, Path],
        open_fmu,
        active: str = "LpvController",
        others: tuple[str, ...] = (),
        tag: str = "",
    ) -> None:
        self.ref = open_fmu(fmus["SlewReference"], "ref" + tag).init(
            t_start=1.0, rate=0.002, theta_start=0.0, theta_end=0.05
        )
        self.plant = open_fmu(fmus["MagLevPlant"], "plant" + tag).init()
        self.ctrls = [open_fmu(fmus[n], n + tag) for n in (active, *others)]
        for c in self.ctrls:
            # switch to pointing once θ > 1 mrad (θ_final = 0.05 rad): early in every run
            extra = {"rho_switch": 0.049} if c.md.modelName == "SwitchingController" else {}
            c.init(**self.controller_inputs(), **extra)
        self.fmus = [self.ref, self.plant, *self.ctrls]
        self.t = 0.0

    def controller_inputs(self) -> dict[str, float]:
        return {
            "theta_ref": self.ref.get("theta_ref"),
            "theta_final": self.ref.get("theta_final"),
            "theta": self.plant.get("theta"),
        }

    def step(self) -> list[float]:
        """One communication step; returns the recorded signals at the new time."""
        self.plant.set(tau_cmd=self.ctrls[0].get("tau_cmd"))
        inputs = self.controller_inputs()
        for c in self.ctrls:
            c.set(**inputs)
        for f in self.fmus:
            assert f.step(self.t, H) == 0, f.messages
        self.t += H
        return [
            self.plant.get("theta"),
            self.plant.get("omega"),
            self.ref.get("theta_ref"),
            *(c.get("tau_cmd") for c in self.ctrls),
            *(c.get("rho") for c in self.ctrls),
        ]

    def run(self, n: int) -> np.ndarray:
        return np.array([self.step() for _ in range(n)])


def test_all_six_fmus_run_together_in_one_process(fmus: dict[str, Path], open_fmu) -> None:
    loop = Loop(
        fmus,
        open_fmu,
        "LpvController",
        ("HinfPointingController", "HinfSlewingController", "SwitchingController"),
    )
    traj = loop.run(600)
    assert np.all(np.isfinite(traj))
    assert traj[-1, 0] > 0.02  # the plant follows the reference towards 0.05 rad
    taus = traj[:, 3:7]
    assert len({tuple(np.round(col, 15)) for col in taus.T}) == 4  # four different controllers
    assert not any(f.errors() for f in loop.fmus)


def test_two_instances_of_one_fmu_are_independent(fmus: dict[str, Path], open_fmu) -> None:
    def solo(tau: float, theta0: float, name: str) -> list[float]:
        f = open_fmu(fmus["MagLevPlant"], name).init(theta0=theta0, tau_cmd=tau)
        thetas = []
        for k in range(50):
            assert f.step(k * H, H) == 0
            thetas.append(f.get("theta"))
        return thetas

    a = open_fmu(fmus["MagLevPlant"], "a").init(theta0=0.1, tau_cmd=1e-6)
    b = open_fmu(fmus["MagLevPlant"], "b").init(theta0=-0.2, tau_cmd=-3e-6)
    ta, tb = [], []
    for k in range(50):
        assert a.step(k * H, H) == 0 and b.step(k * H, H) == 0
        ta.append(a.get("theta"))
        tb.append(b.get("theta"))
    assert ta == solo(1e-6, 0.1, "solo_a") and tb == solo(-3e-6, -0.2, "solo_b")


@pytest.mark.parametrize(
    "active", ["SwitchingController", "LpvController", "HinfPointingController"]
)
def test_fmu_state_round_trip_reproduces_the_trajectory(
    fmus: dict[str, Path], open_fmu, active: str
) -> None:
    loop = Loop(fmus, open_fmu, active)
    loop.run(150)
    states = [f.fmu.getFMUstate() for f in loop.fmus]
    serialized = [f.fmu.serializeFMUstate(s) for f, s in zip(loop.fmus, states, strict=True)]
    t_saved = loop.t
    first = loop.run(150)

    for f, s in zip(loop.fmus, states, strict=True):  # rewind in place
        f.fmu.setFMUstate(s)
        f.fmu.freeFMUstate(s)
    loop.t = t_saved
    np.testing.assert_array_equal(loop.run(150), first)

    fresh = Loop(fmus, open_fmu, active, tag="_fresh")  # restore into new instances
    for f, data in zip(fresh.fmus, serialized, strict=True):
        state = f.fmu.deSerializeFMUstate(data)
        f.fmu.setFMUstate(state)
        f.fmu.freeFMUstate(state)
    fresh.t = t_saved
    np.testing.assert_array_equal(fresh.run(150), first)
    if active == "SwitchingController":
        assert fresh.ctrls[0].get("mode") == 1  # the internal mode travelled with the state


@pytest.mark.parametrize("name", ALL_FMUS)
def test_reset_gives_a_fresh_working_instance(fmus: dict[str, Path], open_fmu, name: str) -> None:
    f = open_fmu(fmus[name])

    def run() -> list[float]:
        f.init()
        outs = [v.name for v in f.md.modelVariables if v.causality == "output" and v.type == "Real"]
        inputs = [v.name for v in f.md.modelVariables if v.causality == "input"]
        rows = []
        for k in range(30):
            f.set(**{n: 1e-6 * k + 0.01 * i for i, n in enumerate(inputs)})
            assert f.step(k * H, H) == 0
            rows.append([f.get(n) for n in outs])
        return rows

    first = run()
    f.fmu.reset()
    assert run() == first
    f.set(**{n: math.nan for n in (v.name for v in f.md.modelVariables if v.causality == "input")})
    f.fmu.reset()
    assert run() == first


BAD_INPUTS = [
    ("MagLevPlant", "tau_cmd", math.nan),
    ("MagLevPlant", "tau_cmd", math.inf),
    ("HinfPointingController", "theta", math.nan),
    ("LpvController", "theta_final", -math.inf),
    ("HinfSlewingController", "theta_ref", math.inf),
    ("SwitchingController", "theta", math.nan),
]


@pytest.mark.parametrize(("name", "var", "value"), BAD_INPUTS)
def test_non_finite_input_is_discarded_with_a_message(
    fmus: dict[str, Path], open_fmu, name: str, var: str, value: float
) -> None:
    f = open_fmu(fmus[name]).init()
    assert f.step(0.0, H) == 0
    outputs = [v.name for v in f.md.modelVariables if v.causality == "output"]
    before = [f.get(n) for n in outputs]
    f.set(**{var: value})
    assert f.step(H, H) == DISCARD
    assert f.fmu.getRealStatus(2) == H  # fmi2LastSuccessfulTime: nothing of the step done
    assert any(var in m and "not a finite number" in m for m in f.errors())
    if name != "MagLevPlant":  # (the plant's tau_applied is sat(tau_cmd), live)
        assert [f.get(n) for n in outputs] == before
    f.set(**{var: 0.0})
    assert f.step(H, H) == 0


BAD_PARAMETERS = [
    ("MagLevPlant", {"J": 0.0}, "J"),
    ("MagLevPlant", {"J": -0.006}, "J"),
    ("MagLevPlant", {"J": math.nan}, "J"),
    ("MagLevPlant", {"tau_max": 0.0}, "tau_max"),
    ("MagLevPlant", {"tau_max": -1e-6}, "tau_max"),
    ("MagLevPlant", {"max_substep": 0.0}, "max_substep"),
    ("MagLevPlant", {"disturbance_scale": -1.0}, "disturbance_scale"),
    ("SwitchingController", {"rho_switch": -0.1}, "rho_switch"),
    ("SlewReference", {"rate": 0.0}, "rate"),
]


@pytest.mark.parametrize(("name", "params", "var"), BAD_PARAMETERS)
def test_invalid_parameter_is_discarded_and_reset_recovers(
    fmus: dict[str, Path], open_fmu, name: str, params: dict, var: str
) -> None:
    f = open_fmu(fmus[name]).init(**params)
    assert any(var in m for m in f.errors())  # reported at the end of initialization
    for k in range(3):
        assert f.step(k * H, H) == DISCARD
    assert any(f"do_step(t={H!r} s" in m and var in m for m in f.errors())
    f.fmu.reset()
    f.init()
    assert f.step(0.0, H) == 0


@pytest.mark.parametrize("h", [0.0, -0.1, math.nan, math.inf])
@pytest.mark.parametrize("name", ALL_FMUS)
def test_bad_communication_step_is_discarded(
    fmus: dict[str, Path], open_fmu, name: str, h: float
) -> None:
    f = open_fmu(fmus[name]).init()
    assert f.step(0.0, h) == DISCARD
    assert any("communication step size" in m for m in f.errors())
    assert f.step(0.0, H) == 0


def test_misuse_is_logged_never_raised_into_the_host(built_kind, open_fmu) -> None:
    f: Fmu = open_fmu(built_kind.paths["LpvController"]).init()
    refused = REFUSED_CALL[built_kind.kind]
    status, values = f.get_real_status([999])  # unknown value reference
    assert status == refused and np.isnan(values[0])
    assert f.call("setReal", [f.vars["tau_cmd"].valueReference], [1.0]) == refused  # an output
    f.fmu.setReal([f.vars["theta"].valueReference], [0.2])
    if built_kind.kind == "native":  # the bytes are refused at once
        assert f.call("deSerializeFMUstate", b"not a state") == refused
    else:  # pythonfmu returns a state that setFMUstate refuses
        garbage = f.fmu.deSerializeFMUstate(b"not a state")
        f.fmu.setFMUstate(garbage)
        f.fmu.freeFMUstate(garbage)
    errors = " | ".join(f.errors())
    assert "getReal: value reference 999 is unknown" in errors
    assert "cannot set output 'tau_cmd'" in errors
    assert "not a state of this FMU" in errors
    assert f.step(0.0, H) == 0 and math.isfinite(f.get("tau_cmd"))


def test_fixed_parameter_cannot_change_after_initialization(built_kind, open_fmu) -> None:
    f = open_fmu(built_kind.paths["MagLevPlant"]).init()
    assert f.call("setReal", [f.vars["J"].valueReference], [1.0]) == REFUSED_CALL[built_kind.kind]
    assert any("cannot set fixed parameter 'J'" in m for m in f.errors())
    f.set(disturbance_scale=2.0)  # tunable
    assert f.get("disturbance_scale") == 2.0 and f.get("J") != 1.0


@pytest.mark.parametrize("name", ALL_FMUS)
def test_start_values_are_the_instance_values_exactly(
    fmus: dict[str, Path], open_fmu, name: str
) -> None:
    f = open_fmu(fmus[name])
    for v in f.md.modelVariables:
        if v.start is not None:
            start = {"Real": float, "Boolean": lambda s: s == "true", "Integer": int}[v.type]
            assert f.get(v.name) == start(v.start), v.name


def test_numerical_blow_up_is_discarded_not_committed(fmus: dict[str, Path], open_fmu) -> None:
    f = open_fmu(fmus["MagLevPlant"]).init(J=1e-310, tau_cmd=1.0)  # valid (> 0) but absurd
    assert f.step(0.0, H) == DISCARD
    assert any("non-finite" in m for m in f.errors())
    assert f.get("theta") == 0.0 and f.get("omega") == 0.0


@pytest.mark.parametrize("name", ALL_FMUS)
def test_fmpy_simulate_fmu_runs_each_fmu_alone(fmus: dict[str, Path], name: str) -> None:
    from fmpy import simulate_fmu

    result = simulate_fmu(str(fmus[name]), stop_time=30.0, output_interval=0.1, validate=True)
    assert len(result) == 301 and all(np.all(np.isfinite(result[n])) for n in result.dtype.names)
    if name == "SlewReference":  # defaults: the paper's ramp, 1 deg/s from t = 20 s
        assert result["theta_ref"][-1] == pytest.approx(math.radians(10.0), rel=1e-12)
        assert result["theta_final"][-1] == math.pi
