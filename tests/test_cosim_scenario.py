"""Scenario files: the shipped ones load, invalid ones name the key and the allowed values."""

import math

import pytest

from maglev_lpv.cosim.scenario import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)

VALID = {
    "controllers": ["lpv"],
    "stop_time_s": 100.0,
    "step_s": 0.1,
    "reference": {"profile": "ramp", "start_time_s": 20.0, "rate_deg_s": 1.0, "final_deg": 10.0},
}


def with_(path: str, value: object) -> dict:
    """VALID with the dotted key `path` set to `value`."""
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in VALID.items()}
    *head, last = path.split(".")
    node = d
    for key in head:
        node = node.setdefault(key, {})
    node[last] = value
    return d


def test_shipped_scenarios_load():
    names = {p.stem for p in shipped_scenarios()}
    assert {
        "paper_ramp_nominal",
        "paper_ramp_1p6",
        "step_slew",
        "small_slew_10deg",
        "pointing_disturbance",
    } <= names
    for path in shipped_scenarios():
        assert load_scenario(path).controllers
    paper = load_scenario(next(p for p in shipped_scenarios() if p.stem == "paper_ramp_1p6"))
    assert paper.disturbance_scale == 1.6 and paper.n_steps == 6000
    assert set(paper.controllers) == {"lpv", "hinf_pointing", "hinf_slewing", "switching"}


def test_reference_profiles():
    ramp = parse_scenario(VALID, "x").reference
    assert ramp.theta_ref(0.0) == 0.0
    assert ramp.theta_ref(25.0) == pytest.approx(math.radians(5.0))
    assert ramp.theta_ref(100.0) == pytest.approx(math.radians(10.0))
    step = parse_scenario(with_("reference.profile", "step"), "x").reference
    assert step.theta_ref(19.9) == 0.0 and step.theta_ref(20.0) == pytest.approx(math.radians(10))
    down = parse_scenario(with_("reference.final_deg", -10.0), "x").reference
    assert down.theta_ref(25.0) == pytest.approx(math.radians(-5.0))


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("reference.profile", "sine", "profile = 'sine' is invalid: allowed 'ramp' or 'step'"),
        ("controllers", ["pid"], "allowed a non-empty list of lpv, hinf_pointing, hinf_slewing"),
        ("controllers", [], "controllers = [] is invalid"),
        ("step_s", -0.1, "step_s = -0.1 is invalid: allowed a finite number > 0"),
        ("step_s", 0.3, "allowed a divisor of stop_time_s"),
        ("reference.rate_deg_s", 0.0, "reference.rate_deg_s = 0.0 is invalid"),
        ("reference.final_deg", "far", "reference.final_deg = 'far' is invalid"),
        ("stop_time", 10.0, "unknown key 'stop_time': allowed keys are description, controllers"),
        ("reference.rate", 1.0, "unknown key [reference] 'rate': allowed keys are profile"),
        ("plant.inertia", 1.0, "unknown key [plant] 'inertia': allowed keys are J, tau_max"),
        ("plant.J", -1.0, "plant.J = -1.0 is invalid: allowed a finite number > 0"),
        ("controller_parameters.pid", {}, "unknown key [controller_parameters] 'pid'"),
        (
            "controller_parameters.switching",
            {"rho_switch": "x"},
            "controller_parameters.switching.rho_switch = 'x' is invalid",
        ),
    ],
)
def test_invalid_scenarios_name_key_and_allowed_values(path, value, message):
    with pytest.raises(ScenarioError, match="^bad.toml: ") as err:
        parse_scenario(with_(path, value), "bad", "bad.toml")
    assert message in str(err.value)


def test_missing_reference_and_bad_toml(tmp_path):
    d = dict(VALID)
    del d["reference"]
    with pytest.raises(ScenarioError, match="reference = None is invalid: allowed a table"):
        parse_scenario(d, "x")
    bad = tmp_path / "broken.toml"
    bad.write_text("controllers = [")
    with pytest.raises(ScenarioError, match="broken.toml: not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="missing.toml: scenario file not found"):
        load_scenario(tmp_path / "missing.toml")


def test_cli_reports_bad_scenario_without_traceback(tmp_path, capsys):
    from maglev_lpv.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('controllers = ["lpv"]\nstop_time_s = -1\n[reference]\nfinal_deg = 10\n')
    assert main(["simulate", str(bad), "--fmus", str(tmp_path), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "stop_time_s = -1" in err and "allowed" in err and "Traceback" not in err
