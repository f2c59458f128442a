"""The fmpy master with the real FMUs (built once per session from hand-made controller tables)."""

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

import maglev_lpv
from maglev_lpv.cli import main
from maglev_lpv.cosim.fmi import parameter_starts
from maglev_lpv.cosim.inprocess import control_law, simulate_inprocess
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.metrics import METRIC_KEYS
from maglev_lpv.cosim.scenario import SCENARIO_DIR, load_scenario, parse_scenario
from maglev_lpv.cosim.trajectory import COLUMNS
from maglev_lpv.design.artifacts import read_controller
from maglev_lpv.errors import FmuError
from maglev_lpv.interface import CONTROLLER_FMUS
from maglev_lpv.metadata import environment


@pytest.fixture(scope="session")
def fmus(built) -> Path:
    """Folder with controllers/ (the test tables) and fmus/ (the session's six FMUs)."""
    return built.root


@pytest.fixture(scope="module")
def sim(fmus):
    with CoSimulation(fmus / "fmus") as s:
        yield s


def in_process_law(fmus: Path, scenario, controller: str):
    """The in-process counterpart of a controller FMU with the scenario's parameters (switching:
    the FMU's default thresholds)."""
    tables = {
        name: read_controller(fmus / "controllers" / f"{name}.json")
        for name in ("lpv", "hinf_pointing", "hinf_slewing")
    }
    params = {
        **parameter_starts(fmus / "fmus" / "SwitchingController.fmu"),
        **scenario.controller_fmu_parameters(controller),
    }
    return control_law(controller, tables, scenario.step, params)


def cosimulate(sim: CoSimulation, scenario, controller: str, **params):
    if params:
        scenario = dataclasses.replace(scenario, controller_parameters={controller: params})
    return sim.run(scenario, controller)


PAPER_RAMPS = ["paper_ramp_nominal", "paper_ramp_1p6"]


def assert_cosimulation_matches_inprocess(
    sim: CoSimulation, root: Path, scenario_name: str, **overrides
):
    """The independent check on one scenario, every controller: FMUs + fmpy master vs scipy."""
    scenario = load_scenario(SCENARIO_DIR / f"{scenario_name}.toml")
    scenario = scenario.with_overrides(**overrides) if overrides else scenario
    for controller in scenario.controllers:
        co = cosimulate(sim, scenario, controller)
        ref = simulate_inprocess(scenario, in_process_law(root, scenario, controller))
        assert co.time.size == ref.time.size == scenario.n_steps + 1
        # same sampled loop, different integrators (RK4 sub-steps vs DOP853) and expm codes:
        # ~1e-12° with the example tables, ~1e-6° with the real designs; the bar: well below 0.01°
        # (measured, example tables, both paper ramps, every controller: θ 4.2e-12°, ρ 7.4e-14 rad,
        # τ_cmd and τ_applied 2.3e-17 N·m, τ_dist 1.9e-19 N·m, θ_ref 8.9e-16 rad)
        assert np.degrees(np.max(np.abs(co.theta - ref.theta))) < 1e-4, controller
        np.testing.assert_allclose(co.theta_ref, ref.theta_ref, atol=1e-12)
        np.testing.assert_allclose(co.rho, ref.rho, rtol=0, atol=math.radians(1e-4))  # as θ
        np.testing.assert_allclose(co.tau_cmd, ref.tau_cmd, rtol=0, atol=1e-9)  # τ_max 6.3e-6
        np.testing.assert_allclose(co.tau_applied, ref.tau_applied, rtol=0, atol=1e-9)
        np.testing.assert_allclose(co.tau_dist, ref.tau_dist, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("scenario_name", PAPER_RAMPS)
def test_cosimulation_matches_the_inprocess_simulation(sim, fmus, scenario_name):
    """The independent check with the example tables, the paper's 600 s ramps."""
    assert_cosimulation_matches_inprocess(sim, fmus, scenario_name)


@pytest.mark.slow
def test_cosimulation_matches_the_inprocess_simulation_with_the_design(designed):
    """The independent check with the controllers of `maglev-lpv design`, 1.6× ramp (the one
    with most saturation; the example tables cover both ramps)."""
    if not (designed / "fmus" / "LpvController.fmu").is_file():
        pytest.skip("the design wrote no lpv.json")
    with CoSimulation(designed / "fmus") as sim:
        assert_cosimulation_matches_inprocess(sim, designed, "paper_ramp_1p6")
        # the direction the paper fits, with every controller's anti-windup on
        assert_cosimulation_matches_inprocess(
            sim, designed, "paper_ramp_1p6_opposing", anti_windup=True
        )


def short(
    stop: float = 30.0, controllers: tuple[str, ...] = ("lpv", "switching"), name="short", **plant
) -> object:
    """The 20° ramp at 1°/s from 5 s, 0.1 s step, until `stop` [s]; plant keys as given."""
    return parse_scenario(
        {
            "controllers": list(controllers),
            "stop_time_s": stop,
            "step_s": 0.1,
            "reference": {
                "profile": "ramp",
                "start_time_s": 5.0,
                "rate_deg_s": 1.0,
                "final_deg": 20,
            },
            "plant": plant,
        },
        name,
    )


def test_reused_instances_reproduce_a_run_exactly(sim):
    first = cosimulate(sim, short(), "lpv")
    cosimulate(sim, short(disturbance_scale=1.6), "lpv")  # another run in between
    again = cosimulate(sim, short(), "lpv")
    np.testing.assert_array_equal(first.as_array(), again.as_array())


def test_parameters_reach_the_fmus(sim):
    scaled = cosimulate(sim, short(disturbance_scale=1.6, theta0=0.1), "hinf_pointing")
    assert scaled.theta[0] == 0.1
    assert scaled.tau_dist[0] == pytest.approx(1.6 * (2.5e-6 + 1.6e-6 * math.sin(0.1)))
    late = cosimulate(sim, short(), "switching", rho_switch=math.radians(5.0))
    early = cosimulate(sim, short(), "switching")
    assert np.max(np.abs(late.tau_cmd - early.tau_cmd)) > 0


def test_unknown_parameter_and_missing_fmu_fail_clearly(sim, tmp_path):
    with pytest.raises(
        FmuError,
        match="parameter 'nope' does not exist in SwitchingController.fmu: allowed .*rho_switch",
    ):
        cosimulate(sim, short(), "switching", nope=1.0)
    with pytest.raises(FmuError, match="FMU not found: .*MagLevPlant.fmu"):
        CoSimulation(tmp_path).slave("MagLevPlant")


def test_a_failing_fmu_stops_the_run_clearly_and_the_instance_recovers(sim):
    scenario = short()
    with pytest.raises(FmuError, match=r"SwitchingController: doStep\(t = 0 s, h = 0.1 s\) failed"):
        cosimulate(sim, scenario, "switching", rho_switch=-1.0)
    assert np.all(np.isfinite(cosimulate(sim, scenario, "switching").theta))


def test_a_failing_run_reports_the_fmus_own_reason(sim):
    """The master logs with loggingOn and quotes the FMU's messages in the FmuError."""
    with pytest.raises(FmuError) as failed:
        cosimulate(sim, short(), "switching", rho_switch=-1.0)
    text = str(failed.value)
    assert "fmi2DoStep failed with status 2 (discard)" in text
    assert "parameter rho_switch = -1.0 must be >= 0" in text
    assert "log message is above" not in text
    with pytest.raises(FmuError, match="parameter schedule = 2 must be 0 or 1"):
        cosimulate(sim, short(), "lpv", schedule=2)
    ok = sim.slave("MagLevPlant")
    cosimulate(sim, short(), "lpv")
    assert not ok.messages  # fmi2OK messages are not kept; a good run logs nothing worse


def test_simulate_command_writes_csv_and_metrics(fmus, tmp_path, capsys):
    path = tmp_path / "quick.toml"
    path.write_text(
        'controllers = ["lpv", "hinf_pointing"]\nstop_time_s = 20.0\nstep_s = 0.1\n'
        '[reference]\nprofile = "step"\nstart_time_s = 1.0\nfinal_deg = 5.0\n'
        "[plant]\ndisturbance_scale = 1.6\n"
    )
    out = tmp_path / "runs"
    assert main(["simulate", str(path), "--fmus", str(fmus / "fmus"), "--out", str(out)]) == 0
    assert "[quick] lpv: 200 steps" in capsys.readouterr().err
    entries = json.loads((out / "metrics.json").read_text())
    assert [(e["scenario"], e["controller"]) for e in entries] == [
        ("quick", "lpv"),
        ("quick", "hinf_pointing"),
    ]
    for e in entries:
        assert list(e) == [
            "scenario",
            "controller",
            "csv",
            "step_s",
            "disturbance_scale",
            "disturbance_sign",
            "anti_windup",
            "controller_parameters",
            "table_representation",
            "table_entries",
            *METRIC_KEYS,
            "provenance",
        ]
        prov = e["provenance"]
        assert set(prov) == {
            "scenario_sha256",
            "design_sha256",
            "fmu_sha256",
            "fmu_kind",
            "maglev_lpv",
            "utc",
            "environment",
        }
        assert prov["environment"] == environment()
        assert prov["fmu_kind"] == "pythonfmu"
        assert prov["design_sha256"] is None  # the test controllers come without a design file
        assert prov["scenario_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
        assert set(prov["fmu_sha256"]) == {
            "SlewReference",
            "MagLevPlant",
            CONTROLLER_FMUS[e["controller"]],
        }
        assert e["disturbance_scale"] == 1.6 and e["disturbance_sign"] == 1.0
        assert e["anti_windup"] is False and e["controller_parameters"] == {}
    assert [e["table_entries"] for e in entries] == [[3], [1]]
    assert [e["table_representation"] for e in entries] == ["", "lti"]
    for e in entries:
        lines = (out / e["csv"]).read_text().splitlines()
        assert lines[0] == ",".join(COLUMNS) and len(lines) == 202
    assert main(["simulate", str(path), "--fmus", str(fmus / "fmus"), "--out", str(out)]) == 0
    # again: entries replaced, not duplicated
    assert len(json.loads((out / "metrics.json").read_text())) == 2


def test_simulate_checks_and_records_the_fmu_kind(built, built_native, tmp_path, capsys):
    (run,) = maglev_lpv.simulate(short(), built_native.folder, ["lpv"], kind="native")
    assert run.provenance["fmu_kind"] == "native"
    with pytest.raises(FmuError, match="the FMUs of lpv are pythonfmu, not native"):
        maglev_lpv.simulate(short(), built.folder, ["lpv"], kind="native")
    args = ["simulate", "step_slew", "--fmus", str(built_native.folder), "--kind", "pythonfmu"]
    assert main([*args, "--out", str(tmp_path / "runs")]) != 0
    assert "are native, not pythonfmu" in capsys.readouterr().err
