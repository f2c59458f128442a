"""The environment every output records: the numeric stack's versions, the BLAS, CPU, Python."""

from __future__ import annotations

import platform
from importlib.metadata import version

import numpy as np

from maglev_lpv.metadata import NUMERIC_STACK, environment, environment_line


def test_environment_names_the_installed_numeric_stack():
    env = environment()
    assert list(env["packages"]) == list(NUMERIC_STACK)
    for name in ("numpy", "scipy", "cvxpy", "clarabel", "control", "slycot", "fmpy", "pythonfmu"):
        assert env["packages"][name] == version(name), name  # all core dependencies
    assert env["packages"]["numpy"] == np.__version__
    assert env["python"].endswith(platform.python_version())
    assert env["cores"] >= 1 and env["cpu"] and env["cpu"] != "unknown"


def test_blas_is_the_library_numpy_loaded():
    blas = environment()["blas"]
    built = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    # numpy's wheels link scipy-openblas: the runtime name is "openblas" with the same version
    assert built["version"] in blas and "threads" in blas, (blas, built)


def test_environment_line_holds_every_version():
    line = environment_line()
    assert "\n" not in line
    for name, v in environment()["packages"].items():
        if v:
            assert f"{name} {v}" in line
    assert environment()["blas"] in line and environment()["cpu"] in line
    assert environment_line({}) != line  # another environment (e.g. a report's own) is shown
