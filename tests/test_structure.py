"""The package's structure, checked on the source: no import cycle, the layering between the
stages, no API name that hides a module, absolute imports across stage folders and relative
ones inside one."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from sources import ROOT, STAGES, cycles, import_graph, imported_modules, source_modules


def graph(top_level: bool = True) -> dict[str, set[str]]:
    modules = source_modules()
    packages = {name for name, path in modules.items() if path.name == "__init__.py"}
    return import_graph({n: p.read_text() for n, p in modules.items()}, packages, top_level)


def test_no_import_cycle_between_modules():
    """No two modules import each other, directly or through others, at import time (imports
    inside functions and under `if TYPE_CHECKING:` do not run then and are not counted)."""
    g = graph()
    assert len(g) > 50 and g["maglev_lpv.cli"] >= {"maglev_lpv.errors", "maglev_lpv.outputs"}
    assert not cycles(g)


def test_the_cycle_check_sees_a_cycle():
    g = graph()
    g["maglev_lpv.errors"] = {"maglev_lpv.cli"}  # cli imports errors at the top
    assert any({"maglev_lpv.cli", "maglev_lpv.errors"} <= set(c) for c in cycles(g))


# In a fresh interpreter: every attribute of a package that has the name of one of its modules
# is that module, after importing the package alone and after importing every module (in the
# order given), so that `maglev_lpv.design` is always the subpackage and never a function.
SHADOWING = """
import importlib, json, sys
modules = json.loads(sys.argv[1])
def hidden():
    bad = []
    for name in modules:
        parent, _, child = name.rpartition(".")
        if parent in sys.modules and hasattr(sys.modules[parent], child):
            if getattr(sys.modules[parent], child) is not sys.modules.get(name):
                bad.append(name)
    return bad
importlib.import_module(sys.argv[2])
first = hidden()
for name in modules:
    importlib.import_module(name)
print(json.dumps(first + hidden()))
"""


def hidden_modules(package: str = "maglev_lpv") -> list[str]:
    run = subprocess.run(
        [sys.executable, "-c", SHADOWING, json.dumps(sorted(source_modules())), package],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT / "tests",  # not the checkout's root: the installed package
    )
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


@pytest.mark.slow
def test_no_api_name_hides_a_subpackage_or_module():
    import maglev_lpv

    subpackages = {name.split(".")[1] for name in source_modules() if name.count(".") == 1}
    assert {"design", "campaign", "cosim", "fmu_src", "paper", "api"} <= subpackages
    assert not subpackages & set(maglev_lpv.__all__)
    assert hidden_modules() == []


@pytest.mark.parametrize("src", sorted(STAGES["cosim"].rglob("*.py")), ids=lambda p: p.name)
def test_cosim_imports_neither_the_fmu_builder_nor_the_design_pipeline(src):
    """cosim runs scenarios on FMUs and reads controller files: the later stage imports no
    FMU code and runs no design."""
    banned = (
        "maglev_lpv.fmu_src",
        "maglev_lpv.design.pipeline",
        "maglev_lpv.design.lpv",
        "maglev_lpv.design.hinf",
        "maglev_lpv.design.lmi",
        "maglev_lpv.api",
        "maglev_lpv.paper",
        "maglev_lpv.cli",
    )
    bad = sorted(m for m in imported_modules(src) if m.startswith(banned))
    assert not bad, bad


@pytest.mark.parametrize("src", sorted(STAGES["design"].rglob("*.py")), ids=lambda p: p.name)
def test_design_imports_no_later_stage(src):
    bad = sorted(
        m
        for m in imported_modules(src)
        if m.startswith(
            (
                "maglev_lpv.cosim",
                "maglev_lpv.fmu_src",
                "maglev_lpv.api",
                "maglev_lpv.paper",
                "maglev_lpv.cli",
            )
        )
    )
    assert not bad, bad


def stage_folder(path: Path) -> Path:
    """The stage folder a source file lies in (design/, cosim/, fmu_src/ or src/maglev_lpv/)."""
    return next(folder for folder in STAGES.values() if path.is_relative_to(folder))


def test_imports_are_absolute_across_stage_folders_and_relative_inside_one():
    """Across the package-dir mapping a relative import (``from ..errors`` in design/) resolves
    to another folder with nothing on disk to show it: those are absolute; inside one stage
    folder they are relative. (The FMU runtime is copied into every FMU under another package
    name: it imports only itself, relatively.)"""
    modules = source_modules()
    folders = {name: stage_folder(path) for name, path in modules.items()}
    bad = []
    for module, path in modules.items():
        package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = package[: len(package) - node.level + 1] if node.level else []
            target = ".".join([*base, node.module] if node.module else base)
            if target not in modules:
                continue  # not one of ours
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            if node.level and folders[target] != folders[module]:
                bad.append(f"{where}: relative import of another folder's {target}")
            elif not node.level and folders[target] == folders[module]:
                bad.append(f"{where}: absolute import of {target} from its own folder")
    assert not bad, bad
