"""SSP export: archive, schemas (SSP 1.0 and OMSimulator's annotation), ecos (applies the
parameter set), fmpy.ssp (does not)."""

from __future__ import annotations

import copy
import functools
import math
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from lxml import etree

import support as common
from importers import compare, ecos_spec, run_ecos
from maglev_lpv.cli import main
from maglev_lpv.cosim.scenario import CONTROLLER_FMUS, SCENARIO_DIR
from maglev_lpv.cosim.ssp import (
    NS,
    OMS_ANNOTATION,
    _decimal,
    export_ssp,
    fmpy_parameter_set,
    fmpy_ssp_trajectory,
    oms_step,
    osp_base_step,
    ssp_step,
)
from maglev_lpv.cosim.topology import CONNECTIONS, SSP_COMPONENTS
from maglev_lpv.cosim.topology import scenario_parameters as loop_parameters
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


SSP_SCHEMA = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
OMS_SCHEMA = Path(__file__).parent / "data" / "oms_annotations.xsd"
"""Our schema of the OMSimulator annotation (derived from OMSimulator's oms.xsd and reader)."""


@functools.cache
def schema(path: Path) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(path)))


def check_ssd(root: etree._Element) -> None:
    """Raise unless `root` is an SSP 1.0 SystemStructureDescription whose root system carries a
    valid OMSimulator annotation where OMSimulator reads it (the first of its annotations).

    The annotation's content is lax in SSP 1.0 (any element), so it is checked on its own."""
    schema(SSP_SCHEMA).assertValid(root)
    first = root.find("ssd:System/ssd:Annotations/ssc:Annotation", NS)
    if first is None or first.get("type") != OMS_ANNOTATION:
        raise AssertionError(f"the root system's first annotation is not {OMS_ANNOTATION}")
    (content,) = first
    schema(OMS_SCHEMA).assertValid(copy.deepcopy(content))


def ssd_of(ssp: Path) -> etree._Element:
    with zipfile.ZipFile(ssp) as zf:
        return etree.fromstring(zf.read("SystemStructure.ssd"))


def test_ssd_validates_against_ssp_and_omsimulator_schemas(ssp) -> None:
    check_ssd(ssd_of(ssp))
    assert oms_step(ssp) == common.scenario(NAME).step
    root = ssd_of(ssp)
    # OMSimulator's reader matches prefixed names: the document must use the oms: prefix
    assert root.nsmap["oms"] == NS["oms"]


def _drop(root, path: str) -> None:
    (el,) = root.findall(path, NS)
    el.getparent().remove(el)


def _before_oms(root) -> None:
    annotations = root.find("ssd:System/ssd:Annotations", NS)
    other = etree.Element(f"{{{NS['ssc']}}}Annotation", type="org.example")
    annotations.insert(0, other)


def _attribute(path: str, name: str, value: str | None):
    def change(root) -> None:
        (el,) = root.findall(path, NS)
        if value is None:
            del el.attrib[name]
        else:
            el.set(name, value)

    return change


def _annotations_first(root) -> None:
    system = root.find("ssd:System", NS)
    annotations = system.find("ssd:Annotations", NS)
    system.remove(annotations)
    system.insert(0, annotations)


MASTER = "ssd:System/ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/"
MASTER += "oms:FixedStepMaster"
BROKEN = {
    "no annotation": lambda root: _drop(root, "ssd:System/ssd:Annotations"),
    "another annotation first": _before_oms,
    "no FixedStepMaster": lambda root: _drop(root, MASTER),
    "no description": _attribute(MASTER, "description", None),
    "unknown master": _attribute(MASTER, "description", "fixed"),
    "no stepSize": _attribute(MASTER, "stepSize", None),
    "exponent in stepSize": _attribute(MASTER, "stepSize", "1e-05"),
    "no relativeTolerance": _attribute(MASTER, "relativeTolerance", None),
    "SSP element order": _annotations_first,
    "SSP unknown attribute": _attribute("ssd:System", "stepSize", "0.1"),
}


@pytest.mark.parametrize("broken", BROKEN)
def test_check_ssd_rejects(ssp, broken) -> None:
    """The schema check can fail: each of these changes to the exported SSD is rejected."""
    root = ssd_of(ssp)
    BROKEN[broken](root)
    with pytest.raises((etree.DocumentInvalid, AssertionError)):
        check_ssd(root)


def test_step_is_written_as_a_decimal() -> None:
    """oms.xsd types stepSize as xs:decimal, which has no exponent."""
    for step in (0.1, 0.125, 1e-5, 1 / 3, 600.0):
        text = _decimal(step)
        assert float(text) == step and "e" not in text.lower(), text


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
