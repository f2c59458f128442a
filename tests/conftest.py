"""Session fixtures and marks of the test suite: one FMU set, built once per session.

Helpers (test controllers, the fmpy driver, interop limits) are in support.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

import maglev_lpv
import support
from maglev_lpv.fmu_src.build import build_fmus
from maglev_lpv.interface import FMU_KINDS


@dataclass(frozen=True)
class BuiltFmus:
    """An FMU set of the session: root/controllers (support.write_controllers), root/fmus."""

    root: Path
    paths: dict[str, Path]  # model name → .fmu
    kind: str = "pythonfmu"  # interface.FMU_KINDS

    @property
    def folder(self) -> Path:
        return self.root / "fmus"

    @property
    def controllers(self) -> Path:
        return self.root / "controllers"


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> BuiltFmus:
    """All six FMUs, built once per session from the hand-made test controllers."""
    root = tmp_path_factory.mktemp("fmus")
    controllers = support.write_controllers(root / "controllers")
    return BuiltFmus(root, build_fmus(controllers, root / "fmus"))


@pytest.fixture(scope="session")
def built_native(tmp_path_factory: pytest.TempPathFactory) -> BuiltFmus:
    """The six native FMUs (linux64 binaries) from the same test controllers, once per session."""
    root = tmp_path_factory.mktemp("native")
    controllers = support.write_controllers(root / "controllers")
    fmus = build_fmus(controllers, root / "fmus", kind="native", platforms=["linux64"])
    return BuiltFmus(root, fmus, "native")


@pytest.fixture(scope="session", params=FMU_KINDS)
def built_kind(request: pytest.FixtureRequest) -> BuiltFmus:
    """Each FMU set in turn: the tests that use it run for both kinds."""
    return request.getfixturevalue("built" if request.param == "pythonfmu" else "built_native")


@pytest.fixture(scope="session")
def designed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder with the real design (maglev_lpv.design_controllers(), the paper's settings:
    controllers/, design/) and its pythonfmu FMUs (fmus/)."""
    root = tmp_path_factory.mktemp("cosim_design")
    design = maglev_lpv.design_controllers()
    design.write(root)
    maglev_lpv.build_fmus(design, root / "fmus")
    return root


@pytest.fixture(scope="session")
def designed_native(designed: Path) -> Path:
    """The native FMUs (linux64) of the real design: designed/native/."""
    maglev_lpv.build_fmus(designed / "controllers", designed / "native", "native", ["linux64"])
    return designed / "native"


@pytest.fixture
def open_fmu():
    """Factory fixture: open_fmu(path, name) -> support.Fmu; every instance closed at teardown."""
    opened: list[support.Fmu] = []

    def factory(path: Path, instance_name: str = "instance") -> support.Fmu:
        opened.append(support.Fmu(path, instance_name))
        return opened[-1]

    yield factory
    for f in opened:
        f.close()
