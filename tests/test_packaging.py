"""The installed package: one maglev_lpv namespace, a wheel that holds every file the code reads
at run time and no test-only code (the layering between the stages: test_structure.py)."""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from collections.abc import Iterable
from pathlib import Path

import pytest

from maglev_lpv.campaign.spec import CAMPAIGN_DIR
from maglev_lpv.cosim.scenario import SCENARIO_DIR
from maglev_lpv.extras import EXTRAS
from maglev_lpv.fmu_src.native.generate import C_DIR
from maglev_lpv.fmu_src.pythonfmu_build import RUNTIME_DIR
from sources import ROOT, STAGES, import_graph, import_statements, imported_modules, reachable


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built as pip builds it for `pip install .`, from a copy of the checkout's files
    (a build in the checkout would leave build/ there, whose stale files end up in later
    wheels)."""
    out, src = tmp_path_factory.mktemp("wheel"), tmp_path_factory.mktemp("src") / "maglev-lpv"
    skip = shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "__pycache__", "out")
    shutil.copytree(ROOT, src, ignore=skip)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (path,) = out.glob("maglev_lpv-*.whl")
    return path


@pytest.mark.slow
def test_wheel_holds_everything_read_at_run_time(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert not [n for n in names if n.split("/")[0] in ("design", "cosim", "fmu_src", "tests")]
    for toml in SCENARIO_DIR.glob("*.toml"):
        assert f"maglev_lpv/cosim/scenarios/{toml.name}" in names
    assert CAMPAIGN_DIR.glob("*.toml")
    for toml in CAMPAIGN_DIR.glob("*.toml"):
        assert f"maglev_lpv/campaign/campaigns/{toml.name}" in names
    for src in RUNTIME_DIR.glob("*.py"):  # the builder copies these into every FMU
        assert f"maglev_lpv/fmu_src/runtime/{src.name}" in names
    c_sources = sorted(C_DIR.glob("*.[ch]"))  # the native builder copies these into every FMU
    assert len(c_sources) >= 10
    for src in c_sources:
        assert f"maglev_lpv/fmu_src/native/c/{src.name}" in names
    loop_sources = sorted((STAGES["cosim"] / "c").glob("*.c"))  # the master compiles these
    assert loop_sources
    for src in loop_sources:
        assert f"maglev_lpv/cosim/c/{src.name}" in names
    for stage, folder in STAGES.items():
        for src in folder.rglob("*.py"):
            rel = src.relative_to(folder).as_posix()
            prefix = "maglev_lpv" if stage == "top" else f"maglev_lpv/{stage}"
            assert f"{prefix}/{rel}" in names, rel
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "maglev-lpv = maglev_lpv.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def imports_of_test_only_code() -> set[str]:
    """Import names of the test extra's distributions that neither the dependencies nor another
    extra name (pytest, xdist, ruff, ecospy, libcosimpy, cmake), and of the tests' own modules."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

    def names(requirements: Iterable[str]) -> set[str]:
        return {re.split(r"[<>=!~\[ ;]", r, maxsplit=1)[0].lower() for r in requirements}

    extras = project["optional-dependencies"]
    shipped = names(project["dependencies"]).union(
        *(names(v) for k, v in extras.items() if k != "test")
    )
    dists = names(extras["test"]) - shipped - {"maglev-lpv"}
    imports = {
        module
        for module, of in importlib.metadata.packages_distributions().items()
        if {d.lower().replace("_", "-") for d in of} & dists
    }
    assert {"pytest", "xdist", "ecospy", "libcosimpy"} <= imports
    return imports | {p.stem for p in (ROOT / "tests").glob("*.py")}


@pytest.mark.slow
def test_wheel_holds_no_test_only_code(wheel):
    """No module in the wheel imports a test-only package or a tests/ module (also inside a
    function), and each is loaded by the API, the CLI, the FMU runtime (copied into every FMU)
    or the benchmarks: none is there only for the tests."""
    with zipfile.ZipFile(wheel) as z:
        sources = {
            n.removesuffix(".py").removesuffix("/__init__").replace("/", "."): z.read(n).decode()
            for n in z.namelist()
            if n.endswith(".py")
        }
    packages = {n.removesuffix("/__init__.py").replace("/", ".") for n in z.namelist()}
    banned = imports_of_test_only_code()
    for module, source in sources.items():
        imported = {name for name, _ in import_statements(source, module, module in packages)}
        bad = sorted(name for name in imported if name.split(".")[0] in banned)
        assert not bad, (module, bad)
    graph = import_graph(sources, packages, top_level=False)
    benchmarks = set()
    for path in (ROOT / "benchmarks").glob("*.py"):
        benchmarks |= imported_modules(path, f"benchmarks.{path.stem}")
    runtime = {m for m in sources if m.startswith("maglev_lpv.fmu_src.runtime.")}
    roots = {"maglev_lpv", "maglev_lpv.cli", *runtime, *(benchmarks & sources.keys())}
    assert len(sources) > 50 and "maglev_lpv.cosim.inprocess" in benchmarks
    assert sorted(sources.keys() - reachable(graph, roots)) == []


def environment_with(wheel: Path, env: Path, without: Iterable[str] = ()) -> Path:
    """A fresh virtual environment at `env` with the wheel installed and this environment's
    other packages linked into its site-packages, except the distributions named in `without`
    (their import packages and dist-info folders are absent, as if never installed); returns
    its Python."""
    venv.create(env, with_pip=False)
    python = env / "bin" / "python"
    purelib = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    own = Path(
        subprocess.run(
            [str(python), "-c", purelib], capture_output=True, text=True, check=True
        ).stdout.strip()
    )
    skip = {"maglev_lpv", *(name.replace("-", "_").lower() for name in without)}
    ours = {Path(sysconfig.get_paths()["purelib"]), Path(sysconfig.get_paths()["platlib"])}
    for folder in ours:
        for entry in folder.iterdir():
            top = entry.name.split("-")[0].split(".")[0].lower()
            if top not in skip and not (own / entry.name).exists():
                (own / entry.name).symlink_to(entry)
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps"]
        + [str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return python


@pytest.mark.slow
def test_wheel_installs_one_namespace(wheel, tmp_path):
    """In a fresh environment (the dependencies linked in from this one): maglev_lpv imports
    from the installed wheel, `import design` fails, and the API lists the shipped scenarios."""
    python = environment_with(wheel, tmp_path / "venv")
    code = (
        "import maglev_lpv as m, pathlib; print(pathlib.Path(m.__file__).parent.parent,"
        " m.scenarios())"
    )
    run = subprocess.run(
        [str(python), "-I", "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith(str(tmp_path / "venv")) and "paper_ramp_nominal" in run.stdout
    for name in ("design", "cosim", "fmu_src"):
        run = subprocess.run(
            [str(python), "-I", "-c", f"import {name}"],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            timeout=60,
        )
        assert run.returncode != 0 and "ModuleNotFoundError" in run.stderr, name


@pytest.mark.slow
def test_commands_without_their_extra_exit_2_naming_it(wheel, tmp_path):
    """Installed without the extras: the campaign command and a named cross-build exit 2 with
    one line naming the extra, before any work (no output folder); the rest still works."""
    python = environment_with(wheel, tmp_path / "venv", without=[*EXTRAS["campaign"], "ziglang"])
    cli = str(tmp_path / "venv" / "bin" / "maglev-lpv")
    fmus, out = tmp_path / "fmus", tmp_path / "out"
    fmus.mkdir()
    cases = {
        "campaign": [cli, "campaign", "paper_robustness", "--fmus", str(fmus), "--out", str(out)],
        "native": [cli, "build-fmus", "--controllers", str(fmus), "--out", str(out)]
        + ["--kind", "native", "--platform", "win64"],
    }
    for extra, command in cases.items():
        run = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert run.returncode == 2, (extra, run.stderr)
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and f"pip install 'maglev-lpv[{extra}]'" in lines[0], run.stderr
        assert "Traceback" not in run.stderr and not out.exists()
    code = "import maglev_lpv as m; print(m.campaigns(), m.scenarios())"
    run = subprocess.run([str(python), "-I", "-c", code], capture_output=True, text=True)
    assert run.returncode == 0 and "paper_robustness" in run.stdout, run.stderr


def test_extras_match_the_package_metadata():
    """extras.EXTRAS names the modules of every optional-dependencies entry of pyproject.toml
    except the test extra."""
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    for extra, modules in EXTRAS.items():
        names = {re.split(r"[<>=!~\[ ;]", r, maxsplit=1)[0].lower() for r in extras[extra]}
        assert names == set(modules), extra
    assert set(extras) - {"test"} == set(EXTRAS)


def test_ci_runs_exactly_the_readme_test_command():
    readme = (ROOT / "README.md").read_text().split("```bash\n", 1)[1].split("```", 1)[0]
    main_job, tests = (line.split("#", 1)[0].strip() for line in readme.strip().splitlines())
    assert main_job.startswith("bash .ci/setup && ") and tests.startswith("bash .ci/setup && ")
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == tests
