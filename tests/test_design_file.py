"""Design files: paper.toml as the source of the paper's values, the strict checks (one line per
bad value, before any solve), and the design travelling to summary.json, the FMUs and the runs."""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

import maglev_lpv
from maglev_lpv.cli import main
from maglev_lpv.cosim.inprocess import SampledController, simulate_inprocess
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.run import run_one
from maglev_lpv.cosim.scenario import resolve_scenario
from maglev_lpv.cosim.ssp import export_ssp
from maglev_lpv.design.designfile import (
    DESIGN_DIR,
    PAPER_FILE,
    TABLES,
    allowed_text,
    design_names,
    parse_design,
    read_design,
)
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.design.settings import BASES, PAPER_DESIGN, STRUCTURES
from maglev_lpv.design.spec import load_design
from maglev_lpv.design.weights import paper_weights
from maglev_lpv.errors import ParameterError, SynthesisError
from maglev_lpv.fmu_src.native.generate import c_double, model_data, native_model_description
from maglev_lpv.fmu_src.specs import fmu_specs
from maglev_lpv.interface import FMU_MODELS, PLANT_FMU
from maglev_lpv.paper.report import _design_file_section

PAPER = tomllib.loads(PAPER_FILE.read_text())
SOURCE = "lab.toml"


def changed(**tables: dict) -> dict:
    """paper.toml with the given keys replaced, per table (a value None removes the key)."""
    d = copy.deepcopy(PAPER)
    for table, values in tables.items():
        for key, value in values.items():
            if value is None:
                del d[table][key]
            else:
                d[table][key] = value
    return d


def refused(d: dict) -> str:
    with pytest.raises(ParameterError) as e:
        parse_design(d, SOURCE)
    return str(e.value)


def write_toml(path: Path, d: dict) -> Path:
    """A minimal TOML writer for design dicts (tables of numbers and strings)."""
    lines = [f"description = {json.dumps(d.get('description', ''))}"]
    for table, values in d.items():
        if isinstance(values, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_paper_file_gives_the_paper_s_numbers_bit_for_bit():
    """The values the package used before paper.toml existed, as the paper states them: τ_max
    of a 30 µN pair on 0.21 m, R_eu,p = 1°/(0.75 τ_max), R_eu,a = 10 R_eu,p, ν = 0.1 °/s."""
    deg = math.pi / 180.0
    w = paper_weights()
    assert NOMINAL_PLANT.tau_max == 30e-6 * 0.21
    assert w.pointing.Reu == deg / (0.75 * NOMINAL_PLANT.tau_max)
    assert w.slewing.Reu == 10.0 * w.pointing.Reu
    assert (w.rho_p, w.rho_a) == (0.01 * deg, 180.0 * deg)
    assert PAPER_DESIGN.nu == math.radians(0.1)
    paper = load_design()
    assert paper.plant == NOMINAL_PLANT
    assert paper.weights == w
    assert paper.settings == PAPER_DESIGN


def test_shipped_designs_are_valid_and_the_example_says_so():
    assert design_names() == ["6u_example", "paper"]
    example = read_design("6u_example")
    assert "EXAMPLE" in example.description
    assert example.plant["J"] > NOMINAL_PLANT.J


# one bad value per key: (table, key, value, allowed)
BAD = [
    ("plant", "J_kg_m2", 0.0, "a finite number > 0"),
    ("plant", "J_kg_m2", "0.006", "a finite number > 0"),
    ("plant", "thrust_N", -30e-6, "a finite number > 0"),
    ("plant", "lever_arm_m", math.inf, "a finite number > 0"),
    ("plant", "tau_d0_Nm", "2.5e-6", "a finite number"),
    ("plant", "tau_d1_Nm", math.nan, "a finite number"),
    ("plant", "disturbance_sign", 0.5, "+1 (as printed in the paper) or -1 (opposing the slew)"),
    ("plant", "disturbance_sign", True, "+1 (as printed in the paper) or -1 (opposing the slew)"),
    ("pointing", "M", 0.5, "a finite number ≥ 1"),
    ("pointing", "omega_B_rad_s", -0.05, "a finite number > 0"),
    ("pointing", "epsilon", 1.0, "a number in (0, 1)"),
    ("slewing", "epsilon", 0.0, "a number in (0, 1)"),
    ("pointing", "omega_u_rad_s", 0.0, "a finite number > 0"),
    ("pointing", "h", 1.0, "a finite number > 1"),
    ("pointing", "R_eu_deg_per_tau_max", 0.0, "a finite number > 0"),
    ("slewing", "R_du", -0.05, "a finite number > 0"),
    ("schedule", "interpolation", "cubic", "'normalized' or 'literal'"),
    ("schedule", "rho_p_deg", -1.0, "a number in [0, 180)"),
    ("schedule", "rho_a_deg", 270.0, "a number in (0, 180]"),
    ("schedule", "steepness_per_rad", 0.0, "a finite number > 0"),
    ("synthesis", "nu_deg_s", -0.1, "a finite number ≥ 0"),
    ("synthesis", "grid_points", 1, "an integer in [2, 200]"),
    ("synthesis", "grid_points", 20.0, "an integer in [2, 200]"),
    ("synthesis", "structure", "none", " or ".join(repr(s) for s in STRUCTURES)),
    ("synthesis", "basis", "cubic", " or ".join(repr(b) for b in BASES)),
    ("synthesis", "backoff", 0.99, "a number in [1, 10]"),
    ("synthesis", "lti_backoff", 11.0, "a number in [1, 10]"),
    ("synthesis", "representation", "spline", "'grid' or 'dense'"),
    ("checks", "min_pm_deg", -1.0, "a number in [0, 180)"),
    ("checks", "min_gm_db", -6.0, "a finite number ≥ 0"),
]


@pytest.mark.parametrize(("table", "key", "value", "allowed"), BAD)
def test_each_bad_value_is_refused_with_its_message(table, key, value, allowed):
    message = refused(changed(**{table: {key: value}}))
    assert message == f"{SOURCE}: [{table}] {key} = {value!r} is invalid: allowed {allowed}"


def test_the_table_of_bad_values_covers_every_key():
    covered = {(t, k) for t, k, _, _ in BAD}
    every = {(t, k) for t, keys in TABLES.items() for k in keys}
    # the design points share their keys: each key once in either point
    points = {(t, k) for t, k in every if t in ("pointing", "slewing")}
    assert every - points <= covered
    assert {k for _, k in points} <= {k for t, k in covered if t in ("pointing", "slewing")}


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        (
            {"pointing": {"omega_B_deg_s": 3.0}},
            "lab.toml: unknown key [pointing] 'omega_B_deg_s' (another unit than "
            "'omega_B_rad_s'?): allowed keys are M, omega_B_rad_s, epsilon, omega_u_rad_s, h, "
            "R_eu_deg_per_tau_max, R_du",
        ),
        (
            {"plant": {"mass_kg": 10.0}},
            "lab.toml: unknown key [plant] 'mass_kg': allowed keys are J_kg_m2, thrust_N, "
            "lever_arm_m, tau_d0_Nm, tau_d1_Nm, disturbance_sign",
        ),
        (
            {"plant": {"J_kg_m2": None}},
            "lab.toml: [plant] J_kg_m2 is missing: allowed a finite number > 0 (every key of a "
            "design file is required)",
        ),
        (
            {"pointing": {"epsilon": 0.2}},
            "lab.toml: [pointing] epsilon = 0.2 is invalid: allowed ≤ [slewing] epsilon = 0.1 "
            "(pointing is the tighter design point)",
        ),
        (
            {"slewing": {"omega_u_rad_s": 0.025}},
            "lab.toml: [slewing] omega_u_rad_s = 0.025 is invalid: allowed > [slewing] "
            "omega_B_rad_s = 0.025 (roll-off above bandwidth)",
        ),
        (
            {"schedule": {"rho_p_deg": 90.0, "rho_a_deg": 45.0}},
            "lab.toml: [schedule] rho_a_deg = 45.0 is invalid: allowed > [schedule] rho_p_deg = "
            "90.0 (slewing beyond pointing)",
        ),
    ],
)
def test_keys_units_and_the_design_point_order_are_checked(tables, message):
    assert refused(changed(**tables)) == message


def test_unknown_and_missing_tables():
    d = changed()
    d["weights"] = {}
    assert refused(d) == (
        "lab.toml: unknown table 'weights': allowed description, plant, pointing, slewing, "
        "schedule, synthesis, checks"
    )
    d = changed()
    del d["checks"]
    assert refused(d) == (
        "lab.toml: table [checks] is missing: allowed a table with the keys min_pm_deg, "
        "min_gm_db (every table of a design file is required)"
    )
    d = changed()
    d["checks"] = 45.0
    assert refused(d) == (
        "lab.toml: [checks] = 45.0 is invalid: allowed a table with the keys min_pm_deg, min_gm_db"
    )


def test_files_that_are_no_design_files(tmp_path):
    with pytest.raises(ParameterError, match="design file not found"):
        read_design(tmp_path / "none.toml")
    with pytest.raises(ParameterError, match="no shipped design 'nasa': allowed 6u_example, paper"):
        read_design("nasa")
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\n")
    with pytest.raises(ParameterError, match="bad.toml: not valid TOML"):
        read_design(bad)
    with pytest.raises(ParameterError, match="design = 3 is invalid: allowed a design file path"):
        load_design(3)


@pytest.mark.parametrize("command", ["design", "paper"])
def test_cli_refuses_a_bad_file_in_one_line_before_anything_runs(tmp_path, capsys, command):
    path = write_toml(tmp_path / "lab.toml", changed(synthesis={"grid_points": 1}))
    out = tmp_path / "out"
    args = ["design", str(path)] if command == "design" else ["paper", "--design", str(path)]
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"maglev-lpv {command}: ParameterError: {path}: [synthesis] grid_points = 1 is invalid: "
        "allowed an integer in [2, 200]"
    )
    assert not out.exists()


def test_infeasible_weights_name_the_design_point_and_the_solver_status(tmp_path):
    path = write_toml(
        tmp_path / "lab.toml", changed(pointing={"h": 1e9}, synthesis={"grid_points": 2})
    )
    with pytest.raises(SynthesisError) as e:
        maglev_lpv.design_controllers(design=path, lpv=False)
    assert str(e.value).startswith(f"{path}: pointing design point: SDP status 'infeasible'")


def test_the_paper_design_carries_paper_toml(designed):
    """The session's real design: controllers/design.toml is paper.toml, summary.json names it,
    every value is the paper's, the margin requirements are a pass/fail table, and every FMU
    carries the file."""
    text = PAPER_FILE.read_bytes()
    assert (designed / "controllers" / "design.toml").read_bytes() == text
    summary = json.loads((designed / "design" / "summary.json").read_text())
    f = summary["design_file"]
    assert f["sha256"] == hashlib.sha256(text).hexdigest() == f["paper_sha256"]
    assert f["text"].encode() == text and f["name"] == "paper" and f["overrides"] == {}
    assert all(row["same"] for row in f["against_paper"])
    assert len(f["against_paper"]) == sum(map(len, TABLES.values()))
    rows = {r["controller"]: r for r in summary["margin_requirements"]}
    assert set(rows) == {"hinf_pointing", "hinf_slewing", "lpv"}
    assert rows["lpv"]["pm_deg"] == summary["lpv"]["dense_grid"]["min_pm_deg"]
    for r in rows.values():
        assert (r["min_pm_deg"], r["min_gm_db"]) == (45.0, 6.0)
        assert r["pm_pass"] == (r["pm_deg"] >= 45.0) and r["gm_pass"] == (r["gm_db"] >= 6.0)
    for model in FMU_MODELS:
        with zipfile.ZipFile(designed / "fmus" / f"{model}.fmu") as zf:
            assert zf.read("resources/design.toml") == text
    section = _design_file_section(summary)
    assert f"`{f['file']}`" in section[2] and section[2].endswith("Every value is the paper's.")
    lpv_row = next(line for line in section if line.startswith("| lpv |"))
    assert ("FAIL" in lpv_row.split("|")[2]) == (not rows["lpv"]["pm_pass"])


def heavier(tmp_path: Path, J: float) -> Path:
    """paper.toml with another J and a 2-point grid (a quick LTI design)."""
    return write_toml(
        tmp_path / f"J_{J:g}.toml",
        changed(plant={"J_kg_m2": J}, synthesis={"grid_points": 2}),
    )


def test_a_changed_J_changes_the_controller_and_the_plant_fmu(tmp_path):
    """J ×2 in the design file: other controllers; the plant FMUs of both kinds start at the
    new J, and a run on the pythonfmu FMUs follows the in-process loop with the new J (the
    scenario sets no J), far from the one with the paper's."""
    J = 2 * NOMINAL_PLANT.J
    paper = maglev_lpv.design_controllers(design=heavier(tmp_path, NOMINAL_PLANT.J), lpv=False)
    d = maglev_lpv.design_controllers(design=heavier(tmp_path, J), lpv=False)
    assert d.plant.J == J and d.summary()["plant"]["J"] == J
    for name in ("hinf_pointing", "hinf_slewing"):
        assert not np.allclose(d.controllers[name].C, paper.controllers[name].C, rtol=1e-3)
    d.write(tmp_path / "d")
    controllers = tmp_path / "d" / "controllers"
    plant_spec = next(s for s in fmu_specs(controllers) if s.name == PLANT_FMU)
    assert plant_spec.parameters["J"] == J
    limits = {s.name: s.parameters["tau_max"] for s in fmu_specs(controllers) if s.controller_files}
    assert set(limits.values()) == {d.plant.tau_max}
    xml = native_model_description(plant_spec, controllers)
    start = next(
        line
        for line in model_data(plant_spec, controllers, xml)["model_data.c"].splitlines()
        if line.startswith("const double START_REAL")
    )
    assert c_double(J) in start and c_double(NOMINAL_PLANT.J) not in start

    fmus = maglev_lpv.build_fmus(d, tmp_path / "fmus")
    with zipfile.ZipFile(fmus[PLANT_FMU]) as zf:
        assert json.loads(zf.read("resources/parameters.json"))["J"] == J
    scenario = resolve_scenario("pointing_disturbance").with_overrides(stop_time_s=30.0)
    assert "J" not in scenario.plant
    with CoSimulation(tmp_path / "fmus") as sim:
        run = run_one(scenario, sim, "hinf_pointing")
    assert run.scenario.plant_model().J == J
    assert run.provenance["design_sha256"] == d.design_file.sha256
    table = d.controllers["hinf_pointing"]
    ours = simulate_inprocess(run.scenario, SampledController(table, scenario.step))
    theirs = simulate_inprocess(scenario, SampledController(table, scenario.step))
    gap = np.max(np.abs(run.trajectory.theta - ours.theta))
    assert gap < 1e-3 * np.max(np.abs(ours.theta - theirs.theta))

    # the SSP of the same FMUs sets the designed plant's J, not the paper's
    ssp = export_ssp(scenario, tmp_path / "fmus", tmp_path / "loop.ssp", "hinf_pointing")
    with zipfile.ZipFile(ssp) as zf:
        ssv = ElementTree.fromstring(zf.read("resources/plant.ssv"))
    values = {
        p.get("name"): float(p[0].get("value"))
        for p in ssv.iter("{http://ssp-standard.org/SSP1/SystemStructureParameterValues}Parameter")
    }
    assert values["J"] == J


def test_a_scenario_on_a_designed_plant_keeps_its_own_keys_and_fingerprint():
    """The plant constants a scenario does not set come from the FMUs' design, those it sets
    (scale, sign) stay; the controllers' anti-windup limit follows the designed τ_max."""
    example = read_design("6u_example").plant
    sc = resolve_scenario("paper_ramp_1p6_opposing").with_overrides(stop_time_s=60.0)
    on = sc.on_plant({**example, "disturbance_scale": 1.0, "disturbance_sign": 1.0})
    p = on.plant_model()
    assert (p.J, p.tau_max, p.tau_d0) == (example["J"], example["tau_max"], example["tau_d0"])
    assert (p.disturbance_scale, p.disturbance_sign) == (1.6, -1.0)
    assert on.fingerprint == sc.fingerprint
    assert on.controller_fmu_parameters("lpv")["tau_max"] == example["tau_max"]


@pytest.mark.slow
def test_the_6u_example_designs_certifies_and_runs_the_paper_scenarios(tmp_path):
    """The second shipped design: a certified LPV controller, its own plant in the FMUs, the
    paper's ramp scenarios run on it, and the report section names it with the values that
    differ from the paper's."""
    from maglev_lpv.paper.numbers import RAMPS

    d = maglev_lpv.design_controllers(design="6u_example")
    example = read_design("6u_example")
    assert d.lpv is not None and d.lpv.certificate.gamma <= 1.05 * d.lpv.design.gamma
    assert d.plant.J == example.plant["J"] and d.plant.tau_max == example.plant["tau_max"]
    summary = d.summary()
    d.write(tmp_path)
    fmus = maglev_lpv.build_fmus(tmp_path / "controllers", tmp_path / "fmus", "native", ["linux64"])
    with zipfile.ZipFile(fmus[PLANT_FMU]) as zf:
        assert zf.read("resources/design.toml").decode() == example.text
    with CoSimulation(tmp_path / "fmus") as sim:
        for name in RAMPS.values():
            run = run_one(resolve_scenario(name), sim, "lpv")
            plant = run.scenario.plant_model()
            assert (plant.J, plant.tau_max) == (example.plant["J"], example.plant["tau_max"])
            assert run.provenance["design_sha256"] == example.sha256
            assert run.metrics["t_settle_1deg_s"] is not None, name
    section = "\n".join(_design_file_section(summary))
    assert str(DESIGN_DIR / "6u_example.toml") in section
    assert "| [plant] J_kg_m2 | 0.006 | 0.05 |" in section
    assert allowed_text("pos") == "a finite number > 0"
