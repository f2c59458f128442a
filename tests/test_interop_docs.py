"""The user docs' instructions, executed: every code block marked `<!-- tested: NAME -->`.

Blocks run in a scratch folder laid out like the repository root after `maglev-lpv paper`
(out/fmus, cosim/scenarios, tests), each in its own process. The ecos command-line block runs
with an empty environment apart from PATH and HOME: exactly what the docs tell users to set.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from lxml import etree

import support as common
from importers import compare, read_ecos_csv
from maglev_lpv.cosim.fmi import parameter_starts
from maglev_lpv.cosim.scenario import SCENARIO_DIR
from maglev_lpv.cosim.ssp import NS


@pytest.fixture(scope="session")
def fmus(built):
    """the folder of the session's six FMUs."""
    return built.folder


DOCS = Path(__file__).resolve().parent.parent / "docs"
BLOCK = re.compile(r"<!-- tested: ([\w-]+) -->\n```(\w+)\n(.*?)\n```", re.S)


def doc_blocks() -> dict[str, tuple[str, str]]:
    """NAME → (language, code) of every tested block in docs/*.md."""
    blocks: dict[str, tuple[str, str]] = {}
    for page in sorted(DOCS.glob("*.md")):
        for name, lang, code in BLOCK.findall(page.read_text()):
            assert name not in blocks, f"{page.name}: block {name} twice"
            blocks[name] = (lang, code)
    return blocks


BLOCKS = doc_blocks()


def run_block(name: str, cwd: Path, env: dict[str, str] | None = None) -> str:
    """Run block `name` in `cwd`; its stdout (fails with its stderr)."""
    lang, code = BLOCKS[name]
    cmd = (
        ["bash", "-euo", "pipefail", "-c", code] if lang == "bash" else [sys.executable, "-c", code]
    )
    if env is None:
        env = {
            **os.environ,
            "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        }
    run = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, f"block {name} failed ({run.returncode}):\n{run.stderr[-3000:]}"
    return run.stdout


@pytest.fixture(scope="module")
def workspace(fmus, tmp_path_factory) -> Path:
    """A scratch 'repository root': out/fmus (copies), cosim/scenarios and tests."""
    root = tmp_path_factory.mktemp("docs")
    shutil.copytree(fmus, root / "out" / "fmus")
    (root / "cosim").mkdir()
    (root / "cosim" / "scenarios").symlink_to(SCENARIO_DIR)
    (root / "tests").symlink_to(Path(__file__).resolve().parent)
    return root


@pytest.fixture(scope="module")
def ssp(workspace) -> Path:
    run_block("export-ssp", workspace)
    return workspace / "closed_loop.ssp"


def test_every_page_names_its_blocks() -> None:
    assert set(BLOCKS) == {
        "deploy",
        "export-ssp",
        "fmpy-master",
        "fmpy-single",
        "fmpy-ssp",
        "ecospy",
        "ecos-cli",
        "libcosimpy",
        "libcosim-runner",
        "export-crosscheck",
        "crosscheck-validate",
    }


@pytest.mark.slow
@common.needs_ecos
def test_ecos_command_line_with_the_documented_environment(fmus, ssp, workspace) -> None:
    env = {
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}/usr/bin{os.pathsep}/bin",
        "HOME": str(workspace),
    }
    run_block("ecos-cli", workspace, env)
    result = read_ecos_csv(workspace / "closed_loop.csv")
    reference = common.jacobi(fmus, "paper_ramp_nominal", "lpv")
    assert result.time[0] == 0.0 and result.time[-1] == pytest.approx(599.9)
    agreement = compare(result, reference)
    print({k: a.max_abs for k, a in agreement.items()})
    common.assert_agree(agreement, reference, resolution=common.ECOS_CSV_RESOLUTION)


@pytest.mark.slow
@common.needs_ecos
def test_ecospy_block(fmus, ssp, workspace) -> None:
    t, theta = map(float, run_block("ecospy", workspace).split()[-2:])
    reference = common.jacobi(fmus, "paper_ramp_nominal", "lpv")
    k = round(t / 0.1)
    assert k == 5999  # the documented early stop
    assert theta == pytest.approx(reference.theta[k], abs=common.limit(reference, "theta"))


@pytest.mark.slow
@common.needs_libcosim
def test_libcosimpy_block(fmus, ssp, workspace) -> None:
    """from_ssp_file without a step size (the OSP annotation's) runs to the stop time."""
    t, theta = map(float, run_block("libcosimpy", workspace).split()[-2:])
    reference = common.jacobi(fmus, "paper_ramp_nominal", "lpv")
    assert t == 600.0
    allowed = common.limit(reference, "theta", rel_tol=common.LIBCOSIM_REL_TOL)
    assert theta == pytest.approx(reference.theta[-1], abs=allowed)


@pytest.mark.slow
@common.needs_libcosim
def test_libcosim_runner_block(workspace, ssp) -> None:
    n, t, diff = run_block("libcosim-runner", workspace).split()[-3:]
    assert (int(n), float(t), float(diff)) == (6001, 600.0, 0.0)


@pytest.mark.slow
def test_fmpy_ssp_block(fmus, ssp, workspace) -> None:
    theta = float(run_block("fmpy-ssp", workspace).split()[-1])
    reference = common.jacobi(fmus, "paper_ramp_nominal", "lpv")
    assert theta == pytest.approx(reference.theta[-2], abs=common.limit(reference, "theta"))


@pytest.mark.slow
def test_fmpy_master_block(workspace) -> None:
    run_block("fmpy-master", workspace)
    runs = workspace / "out" / "runs"
    assert (runs / "metrics.json").is_file()
    assert {p.name for p in (runs / "paper_ramp_nominal").iterdir()} == {
        "lpv.csv",
        "hinf_pointing.csv",
    }


def test_fmpy_single_block(workspace) -> None:
    assert float(run_block("fmpy-single", workspace).split()[-1]) == 0.5


@pytest.mark.slow
def test_crosscheck_blocks(workspace) -> None:
    run_block("export-crosscheck", workspace)
    lines = run_block("crosscheck-validate", workspace).splitlines()
    assert len(lines) == 6 and all(line.endswith("outside the band: 0.0") for line in lines)


def test_deploy_block(workspace) -> None:
    """pythonfmu deploy finds resources/requirements.txt (numpy is already installed)."""
    out = run_block("deploy", workspace)
    assert re.search(r"[Rr]equirement already satisfied: numpy", out), out[-2000:]


def test_angles_in_docs_are_si(fmus) -> None:
    """The Simulink page's reference defaults are the paper's ramp, which the SlewReference FMU
    starts with, in SI units."""
    sc = common.scenario("paper_ramp_nominal")
    starts = parameter_starts(fmus / "SlewReference.fmu")
    assert starts["t_start"] == sc.reference.start_time == 20.0
    assert starts["theta_end"] == sc.reference.final == math.pi
    assert starts["rate"] == sc.reference.rate == math.radians(1.0)
    page = (DOCS / "simulink.md").read_text()
    assert "0 → 180° (π rad) at 1 °/s from t = 20 s" in page


def test_install_page_error_example(fmus) -> None:
    """install.md: tau_max = 0 makes the first doStep return fmi2Discard with a log message."""
    from support import Fmu

    assert "parameter tau_max = 0.0 must be > 0" in (DOCS / "install.md").read_text()
    plant = Fmu(fmus / "MagLevPlant.fmu")
    try:
        plant.init(tau_max=0.0)
        assert plant.step(0.0, 0.1) == 2  # fmi2Discard
        assert any("parameter tau_max = 0.0 must be > 0" in m for m in plant.errors())
    finally:
        plant.close()


def test_the_variable_table_lists_every_fmu_parameter(built) -> None:
    page = (DOCS / "README.md").read_text()
    for model, path in built.paths.items():
        names = parameter_starts(path)
        missing = [n for n in names if f"`{n}`" not in page]
        assert not missing, (model, missing)


def test_omsimulator_section_matches_the_export(ssp) -> None:
    """ssp.md's OMSimulator annotation is the exported one, and its command lines run the
    exported ramp to the scenario's stop time (OMSimulator itself is not run here)."""
    page = (DOCS / "ssp.md").read_text()
    (xml,) = re.findall(r"```xml\n(.*?)\n```", page, re.S)
    declarations = " ".join(f'xmlns:{p}="{NS[p]}"' for p in ("ssd", "ssc", "oms"))
    parser = etree.XMLParser(remove_blank_text=True)
    (documented,) = etree.fromstring(f"<doc {declarations}>{xml}</doc>", parser)
    with zipfile.ZipFile(ssp) as zf:
        exported = etree.fromstring(zf.read("SystemStructure.ssd")).find(
            "ssd:System/ssd:Annotations", NS
        )

    def canonical(el) -> bytes:
        return etree.tostring(el, method="c14n", exclusive=True)

    assert canonical(documented) == canonical(exported)
    commands = re.findall(r"^OMSimulator --.*$", page, re.M)
    stop = common.scenario("paper_ramp_nominal").stop_time
    assert len(commands) == 2 and all(f"--stopTime={stop:g} " in c for c in commands), commands
