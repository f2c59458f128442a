"""SSP export: archive, schema, ecos (applies the parameter set), fmpy.ssp (does not)."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import pytest
import support as common
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from importers import compare, ecos_spec, run_ecos
from maglev_lpv.cosim.scenario import CONTROLLER_FMUS, SCENARIO_DIR
from maglev_lpv.cosim.ssp import (
    export_ssp,
    fmpy_parameter_set,
    fmpy_ssp_trajectory,
    osp_base_step,
    ssp_step,
)
from maglev_lpv.cosim.topology import CONNECTIONS, SSP_COMPONENTS
from maglev_lpv.cosim.topology import scenario_parameters as loop_parameters

from maglev_lpv.cli import main
from maglev_lpv.errors import FmuError, ParameterError


@pytest.fixture(scope="session")
def fmus(built):
    """the folder of the session's six FMUs."""
    return built.folder


NAME = "paper_ramp_1p6"  # not the FMU default (1.0): shows whether the parameter set is applied


@pytest.fixture(scope="module")
def ssp(fmus, tmp_path_factory) -> Path:
    """The LPV loop of paper_ramp_1p6 exported by the command line."""
    out = tmp_path_factory.mktemp("ssp") / "closed_loop.ssp"
    assert (
        main(
            [
                "export-ssp",
                str(SCENARIO_DIR / f"{NAME}.toml"),
                "--fmus",
                str(fmus),
                "--out",
                str(out),
                "--controller",
                "lpv",
            ]
        )
        == 0
    )
    return out


def test_archive_layout_schema_connectors_units(ssp, fmus) -> None:
    with zipfile.ZipFile(ssp) as zf:
        names = set(zf.namelist())
    assert names == {
        "SystemStructure.ssd",
        "resources/SlewReference.fmu",
        "resources/LpvController.fmu",
        "resources/MagLevPlant.fmu",
        "resources/reference.ssv",
        "resources/controller.ssv",
        "resources/plant.ssv",
    }
    ssd = read_ssd(str(ssp), validate=True)  # SSP 1.0 schema (fmpy ships the XSDs)
    assert ssd.version == "1.0"
    comps = {c.name: c for c in ssd.system.elements}
    assert tuple(comps) == SSP_COMPONENTS
    for name, comp in comps.items():
        md = read_model_description(str(fmus / Path(comp.source).name))
        io = {v.name: v.causality for v in md.modelVariables if v.causality in ("input", "output")}
        assert {c.name: c.kind for c in comp.connectors} == io, name
    pairs = {
        (c.startElement, c.startConnector, c.endElement, c.endConnector)
        for c in ssd.system.connections
    }
    assert pairs == set(CONNECTIONS)
    assert {u.name for u in ssd.units} == {"rad", "rad/s", "N.m"}
    assert next(u for u in ssd.units if u.name == "rad/s").s == -1
    assert ssp_step(ssp) == common.scenario(NAME).step
    # the OSP algorithm annotation (libcosim's step) passed the schema validation above
    assert osp_base_step(ssp) == common.scenario(NAME).step


def test_parameter_set_holds_the_scenario_values(ssp) -> None:
    sc = common.scenario(NAME)
    got = {p.name: p.value for p in fmpy_parameter_set(ssp).parameters}
    want = {
        f"{c}.{k}": float(v) for c, p in loop_parameters(sc, "lpv").items() for k, v in p.items()
    }
    assert got == want
    assert got["plant.disturbance_scale"] == 1.6 and got["reference.theta_end"] == math.pi
    assert got["reference.step"] == 0.0  # a ramp: Boolean false, as fmpy.ssp needs it
    ssd = read_ssd(str(ssp))
    sets = {
        ps.name
        for c in ssd.system.elements
        for b in c.parameterBindings
        for ps in b.parameterValues
    }
    assert sets == {NAME}


def test_export_errors(fmus, tmp_path) -> None:
    sc = common.scenario(NAME)
    with pytest.raises(ParameterError, match="allowed lpv, hinf_pointing"):
        export_ssp(sc, fmus, tmp_path / "x.ssp", controller="pid")
    with pytest.raises(FmuError, match="FMU not found"):
        export_ssp(sc, tmp_path, tmp_path / "x.ssp")


@pytest.mark.slow
@common.needs_ecos
def test_ecos_runs_the_ssp_with_its_parameter_set(fmus, ssp) -> None:
    result = run_ecos(ecos_spec(common.scenario(NAME), "lpv", ssp=ssp))
    reference = common.jacobi(fmus, NAME, "lpv")
    common.assert_agree(compare(result, reference), reference)


@pytest.mark.slow
def test_fmpy_ssp_with_the_parameter_set_passed_by_hand(fmus, ssp) -> None:
    from fmpy.ssp.simulation import simulate_ssp

    sc = common.scenario(NAME)
    result = fmpy_ssp_trajectory(
        simulate_ssp(
            str(ssp),
            stop_time=sc.stop_time,
            step_size=sc.step,
            parameter_set=fmpy_parameter_set(ssp),
        )
    )
    reference = common.jacobi(fmus, NAME, "lpv")
    assert result.time[0] == pytest.approx(sc.step) and len(result.time) == sc.n_steps - 1
    # fmpy.ssp does not initialize the loop: the controller's first step saw θ_final = 0
    rho0 = min(math.pi, common.LPV_RHO[-1])  # ρ_0 = π, clipped to the test table
    assert result.rho[0] == 0.0 and reference.rho[1] == pytest.approx(rho0)
    common.assert_agree(compare(common.rows(result, 1), reference), reference)


def test_fmpy_ssp_ignores_the_bindings(fmus, ssp) -> None:
    from fmpy.ssp.simulation import simulate_ssp

    result = simulate_ssp(str(ssp), stop_time=1.0, step_size=0.1)
    default = read_model_description(str(fmus / "MagLevPlant.fmu"))
    scale = next(v for v in default.modelVariables if v.name == "disturbance_scale")
    assert float(scale.start) == 1.0 != common.scenario(NAME).disturbance_scale
    theta = result["plant.theta"][-1]  # the FMU's default scale, not the scenario's 1.6
    assert result["plant.tau_dist"][-1] == pytest.approx(
        2.5e-6 + 1.6e-6 * math.sin(theta), rel=1e-9
    )


def test_requirements_where_pythonfmu_deploy_looks(fmus) -> None:
    from pythonfmu.deploy import ENVIRONMENT_FILES

    assert "requirements.txt" in ENVIRONMENT_FILES  # deploy reads resources/<that name>
    for model in [*CONTROLLER_FMUS.values(), "MagLevPlant", "SlewReference"]:
        with zipfile.ZipFile(fmus / f"{model}.fmu") as zf:
            lines = zf.read("resources/requirements.txt").decode().split()
        assert "numpy" in lines, model
