"""Building the FMUs: standard conformance of the model descriptions, resources, names."""

from __future__ import annotations

import json
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from lxml import etree

from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.errors import ParameterError
from maglev_lpv.fmu_src.build import build_fmus
from maglev_lpv.fmu_src.pythonfmu_build import build_fmu
from maglev_lpv.fmu_src.specs import fmu_specs
from support import ALL_FMUS, write_controllers


@pytest.fixture(scope="session")
def fmus(built_kind):
    """{model name: .fmu path} of the session's six FMUs of each kind."""
    return built_kind.paths


FMI2_XSD = Path(fmpy.__file__).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"


def test_all_six_fmus_are_built(fmus: dict[str, Path]) -> None:
    assert set(fmus) == set(ALL_FMUS)
    assert all(p.is_file() and p.name == f"{name}.fmu" for name, p in fmus.items())


@pytest.mark.parametrize("name", ALL_FMUS)
def test_validate_fmu_finds_no_problem(fmus: dict[str, Path], name: str) -> None:
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", ALL_FMUS)
def test_model_description_passes_fmi2_xsd(fmus: dict[str, Path], name: str) -> None:
    schema = etree.XMLSchema(file=str(FMI2_XSD))
    with zipfile.ZipFile(fmus[name]) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"))
    assert schema.validate(root), schema.error_log


@pytest.mark.parametrize("name", ALL_FMUS)
def test_model_description_content(fmus: dict[str, Path], name: str) -> None:
    md = read_model_description(str(fmus[name]))
    assert md.modelName == md.coSimulation.modelIdentifier == name
    assert md.generationTool.startswith("maglev-lpv")
    assert md.description and md.defaultExperiment.stepSize
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert not md.coSimulation.canBeInstantiatedOnlyOncePerProcess
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description
        assert v.variability is not None and v.causality in {"parameter", "input", "output"}
        if v.causality == "parameter":
            assert v.variability in {"fixed", "tunable"} and v.start is not None
        if v.type == "Real" and v.name not in ("disturbance_scale", "disturbance_sign"):
            assert v.unit in units
    assert len(md.initialUnknowns) == len(md.outputs) > 0


@pytest.mark.parametrize("name", ALL_FMUS)
def test_outputs_have_no_direct_feedthrough_except_tau_applied(
    fmus: dict[str, Path], name: str
) -> None:
    md = read_model_description(str(fmus[name]))
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    expected = {"tau_applied": ["tau_cmd"]} if name == "MagLevPlant" else {}
    assert deps == {out: expected.get(out, []) for out in deps}


def test_controller_io(fmus: dict[str, Path]) -> None:
    for name in ALL_FMUS[1:5]:
        md = read_model_description(str(fmus[name]))
        io = {v.name: v.causality for v in md.modelVariables if v.causality != "parameter"}
        outputs = {"tau_cmd", "rho"} | ({"mode"} if name == "SwitchingController" else set())
        assert io == {
            "theta_ref": "input",
            "theta_final": "input",
            "theta": "input",
            **dict.fromkeys(outputs, "output"),
        }


def test_resources_and_unique_module_names(built) -> None:
    modules, packages = set(), set()
    fmus = built.paths  # pythonfmu
    for name, path in fmus.items():
        with zipfile.ZipFile(path) as zf:
            files = set(zf.namelist())
            assert zf.read("resources/requirements.txt").decode().split() == ["numpy"]
            module = zf.read("resources/slavemodule.txt").decode().strip()
            assert f"resources/{module}.py" in files and module.startswith(name)
            package = {f.split("/")[1] for f in files if f.startswith("resources/maglev_rt_")}
        modules.add(module)
        packages |= package
        assert len(package) == 1
    assert len(modules) == len(packages) == len(fmus)


def test_plant_defaults_come_from_design_plant(fmus: dict[str, Path]) -> None:
    with zipfile.ZipFile(fmus["MagLevPlant"]) as zf:
        assert json.loads(zf.read("resources/parameters.json")) == NOMINAL_PLANT.to_dict()
    start = {
        v.name: v.start for v in read_model_description(str(fmus["MagLevPlant"])).modelVariables
    }
    for key, value in NOMINAL_PLANT.to_dict().items():
        assert float(start[key]) == pytest.approx(value, rel=1e-15)


def test_controller_json_travels_in_the_resources(fmus: dict[str, Path]) -> None:
    expected = {
        "LpvController": ["lpv.json"],
        "SwitchingController": ["hinf_pointing.json", "hinf_slewing.json"],
    }
    for name in ALL_FMUS[1:5]:
        with zipfile.ZipFile(fmus[name]) as zf:
            jsons = sorted(
                Path(f).name for f in zf.namelist() if f.endswith(".json") and "parameters" not in f
            )
        assert jsons == expected.get(name, [f"hinf_{name[4:-10].lower()}.json"])


def test_missing_lpv_is_skipped_with_a_message(tmp_path: Path, caplog) -> None:
    with caplog.at_level("INFO", logger="maglev_lpv"):
        built = build_fmus(write_controllers(tmp_path / "c", lpv=False), tmp_path / "f")
    out = caplog.text
    assert "LpvController" not in built and len(built) == 5
    assert "skipping LpvController: lpv.json not found" in out
    assert out.count("built ") == 5


def test_missing_hinf_file_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "c").mkdir()
    with pytest.raises(ParameterError, match="hinf_pointing.json, hinf_slewing.json"):
        build_fmus(tmp_path / "c", tmp_path / "f")


def test_build_leaves_no_slave_modules_in_the_process(tmp_path: Path) -> None:
    controllers = write_controllers(tmp_path / "c")
    path = list(sys.path)
    for spec in fmu_specs(controllers):
        build_fmu(spec, controllers, tmp_path / "f")
    assert sys.path == path
    with zipfile.ZipFile(tmp_path / "f" / "MagLevPlant.fmu") as zf:
        module = zf.read("resources/slavemodule.txt").decode().strip()
    tag = module.rsplit("_", 1)[1]
    assert not [m for m in sys.modules if tag in m]


def test_rebuild_is_reproducible_in_module_names(tmp_path: Path, built) -> None:
    controllers = write_controllers(tmp_path / "c")
    spec = next(s for s in fmu_specs(controllers) if s.name == "MagLevPlant")
    again = build_fmu(spec, controllers, tmp_path / "f")
    with zipfile.ZipFile(again) as a, zipfile.ZipFile(built.paths["MagLevPlant"]) as b:
        assert a.read("resources/slavemodule.txt") == b.read("resources/slavemodule.txt")


def test_runtime_imports_only_numpy_and_the_standard_library() -> None:
    import ast

    allowed = set(sys.stdlib_module_names) | {"numpy", "pythonfmu"}  # pythonfmu: bundled
    for path in (Path(__file__).parents[1] / "fmu_src" / "runtime").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                roots = {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                roots = {node.module.split(".")[0]}
            else:
                continue
            assert roots <= allowed, (path.name, roots)


BLANKS_IGNORED = etree.XMLParser(remove_blank_text=True)


def _description(path: Path) -> etree._Element:
    """The modelDescription of an FMU without what differs by kind or build (the GUID, the
    generation tool and time, the execution tool and the source files)."""
    with zipfile.ZipFile(path) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"), BLANKS_IGNORED)
    for key in ("guid", "generationTool", "generationDateAndTime"):
        del root.attrib[key]
    cosim = root.find("CoSimulation")
    del cosim.attrib["needsExecutionTool"]
    for files in cosim.findall("SourceFiles"):
        cosim.remove(files)
    return root


@pytest.mark.parametrize("name", ALL_FMUS)
def test_native_model_description_is_the_pythonfmu_one(built, built_native, name: str) -> None:
    native, python = (_description(b.paths[name]) for b in (built_native, built))
    assert etree.tostring(native) == etree.tostring(python)
    md = read_model_description(str(built_native.paths[name]))
    assert not md.coSimulation.needsExecutionTool
    assert "(native C)" in md.generationTool


@pytest.mark.parametrize("name", ALL_FMUS)
def test_native_fmu_ships_its_sources_and_controller_data(built_native, name: str) -> None:
    md = read_model_description(str(built_native.paths[name]))
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    with zipfile.ZipFile(built_native.paths[name]) as zf:
        names = set(zf.namelist())
        header = zf.read("sources/model_data.h").decode()
    assert files and all(f"sources/{f}" in names for f in files)
    assert {"sources/fmi2Functions.h", f"binaries/linux64/{name}.so"} <= names
    assert f'MODEL_GUID "{md.guid}"' in header
    assert not any(n.startswith("resources/maglev_rt_") for n in names)  # no Python runtime


def test_build_fmus_command_builds_the_platforms_asked_for(built, tmp_path, capsys) -> None:
    from maglev_lpv.cli import main

    out = tmp_path / "fmus"
    args = ["build-fmus", "--controllers", str(built.controllers), "--out", str(out)]
    assert main([*args, "--kind", "native", "--platform", "linux64"]) == 0
    for fmu in out.glob("*.fmu"):
        with zipfile.ZipFile(fmu) as zf:
            binaries = [n for n in zf.namelist() if n.startswith("binaries/")]
        assert binaries == [f"binaries/linux64/{fmu.stem}.so"]
    assert len(list(out.glob("*.fmu"))) == 6
    capsys.readouterr()
    assert main([*args, "--platform", "win64"]) == 2  # pythonfmu has no platform choice
    assert "platforms are for kind 'native' only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*args, "--kind", "native", "--platform", "win32"])
    assert "invalid choice: 'win32'" in capsys.readouterr().err


def _native(controllers: Path, out: Path) -> dict[str, Path]:
    return build_fmus(controllers, out, kind="native", platforms=["linux64"])


def _guid_and_binary(fmu: Path) -> tuple[str, bytes]:
    with zipfile.ZipFile(fmu) as z:
        binary = z.read(f"binaries/linux64/{fmu.stem}.so")
    return read_model_description(str(fmu)).guid, binary


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux64 binaries")
def test_native_binaries_come_from_the_cache_when_the_sources_are_the_same(
    tmp_path: Path, monkeypatch
) -> None:
    """The GUID fingerprints the model description, so the same controllers give the same C
    sources and the cached binary; other controllers, or a damaged cache entry, are compiled."""
    from maglev_lpv.fmu_src.native import compiler

    monkeypatch.setenv("MAGLEV_LPV_CACHE", str(tmp_path / "cache"))
    controllers = write_controllers(tmp_path / "c")
    first = _native(controllers, tmp_path / "first")
    compiled = []
    real = compiler._compile
    monkeypatch.setattr(compiler, "_compile", lambda *a: compiled.append(a[3]) or real(*a))
    again = _native(controllers, tmp_path / "again")
    assert compiled == []
    for name in first:
        assert _guid_and_binary(again[name]) == _guid_and_binary(first[name])
    # a damaged entry (cut short) is not used
    for entry in (tmp_path / "cache" / "fmu-binaries").glob("*-LpvController.so"):
        entry.write_bytes(entry.read_bytes()[:100])
    _native(controllers, tmp_path / "damaged")
    assert compiled == ["LpvController"]
    # another LPV table, even one the runtime reads the same (only γ changed): another GUID,
    # so other sources, compiled (an importer that caches FMUs by GUID must not mix the two)
    other = write_controllers(tmp_path / "other")
    table = json.loads((other / "lpv.json").read_text())
    table["gamma"] *= 2
    (other / "lpv.json").write_text(json.dumps(table))
    changed = _native(other, tmp_path / "changed")
    assert compiled == ["LpvController", "LpvController"]
    guid, binary = _guid_and_binary(changed["LpvController"])
    assert guid != _guid_and_binary(first["LpvController"])[0]
    assert guid.encode() in binary  # what fmi2Instantiate compares
    # the cache keeps the most recently used CACHED_BINARIES binaries
    monkeypatch.setattr(compiler, "CACHED_BINARIES", 3)
    table["gamma"] *= 2
    (other / "lpv.json").write_text(json.dumps(table))
    _native(other, tmp_path / "pruned")
    kept = sorted((tmp_path / "cache" / "fmu-binaries").glob("*.so"))
    assert len(kept) == 3 and len(list(kept[0].parent.glob("*.sha256"))) == 3
    assert any(f.name.endswith("-LpvController.so") for f in kept)  # the one just built
