"""Session fixtures and marks of the test suite: one FMU set, built once per session.

Helpers (test controllers, the fmpy driver, interop limits) are in support.py.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Callable

# One BLAS thread per test process, set before numpy and scipy load their OpenBLAS (each reads
# it once, at load) and inherited by every subprocess a test starts: pytest-xdist already runs
# one worker per core, and OpenBLAS's own threads then oversubscribe the cores. Measured on 2
# cores with the other one busy: scipy's expm of a 5×5 LPV-table ZOH matrix 1.2–7.7 ms with
# OpenBLAS's 2 threads, 42 µs with 1; the in-process reference loop of the LPV design on the
# 600 s 1.6× ramp 45.9 s → 4.1 s. (threadpoolctl's limit at run time reaches only the
# libraries already loaded.)
os.environ["OPENBLAS_NUM_THREADS"] = "1"

from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

import maglev_lpv  # noqa: E402
import support  # noqa: E402
from maglev_lpv.fmu_src.build import build_fmus  # noqa: E402
from maglev_lpv.interface import FMU_KINDS  # noqa: E402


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


def shared(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable[[Path], object]):
    """The folder `name`, filled by make(folder) once per test run: under pytest-xdist the first
    worker that asks makes it (under a file lock) and the others wait for it and reuse it, so
    an expensive fixture (the real design: about 20 s) is not computed once per worker. The
    tests treat these folders as read-only, as they did with one copy per worker."""
    base = tmp_path_factory.getbasetemp()
    if "PYTEST_XDIST_WORKER" in os.environ:
        base = base.parent  # the run's temporary root, which its workers share
    root = base / f"shared-{name}"
    with open(base / f"shared-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / ".complete").exists():
            shutil.rmtree(root, ignore_errors=True)
            root.mkdir()
            make(root)
            (root / ".complete").touch()
    return root


def fmu_paths(folder: Path) -> dict[str, Path]:
    """Model name → .fmu of an FMU folder."""
    return {p.stem: p for p in sorted(folder.glob("*.fmu"))}


def _build_test_fmus(root: Path, **options) -> None:
    build_fmus(support.write_controllers(root / "controllers"), root / "fmus", **options)


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> BuiltFmus:
    """All six FMUs, built once per run from the hand-made test controllers."""
    root = shared(tmp_path_factory, "fmus", _build_test_fmus)
    return BuiltFmus(root, fmu_paths(root / "fmus"))


@pytest.fixture(scope="session")
def built_native(tmp_path_factory: pytest.TempPathFactory) -> BuiltFmus:
    """The six native FMUs (linux64 binaries) from the same test controllers, once per run."""
    root = shared(
        tmp_path_factory,
        "native",
        lambda r: _build_test_fmus(r, kind="native", platforms=["linux64"]),
    )
    return BuiltFmus(root, fmu_paths(root / "fmus"), "native")


@pytest.fixture(scope="session", params=FMU_KINDS)
def built_kind(request: pytest.FixtureRequest) -> BuiltFmus:
    """Each FMU set in turn: the tests that use it run for both kinds."""
    return request.getfixturevalue("built" if request.param == "pythonfmu" else "built_native")


def _design_and_build(root: Path) -> None:
    design = maglev_lpv.design_controllers()
    design.write(root)
    maglev_lpv.build_fmus(design, root / "fmus")


@pytest.fixture(scope="session")
def designed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder with the real design (maglev_lpv.design_controllers(), the paper's settings:
    controllers/, design/) and its pythonfmu FMUs (fmus/), once per run."""
    return shared(tmp_path_factory, "design", _design_and_build)


@pytest.fixture(scope="session")
def designed_native(tmp_path_factory: pytest.TempPathFactory, designed: Path) -> Path:
    """The native FMUs (linux64) of the real design, once per run."""
    controllers = designed / "controllers"
    return (
        shared(
            tmp_path_factory,
            "design-native",
            lambda r: maglev_lpv.build_fmus(controllers, r / "fmus", "native", ["linux64"]),
        )
        / "fmus"
    )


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
