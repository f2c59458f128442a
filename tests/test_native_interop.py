"""The native FMUs in other hosts: the ecos command line started with an empty environment (no
Python anywhere), libcosim, and rebuilt from their sources/ by `fmpy compile` (CMake)."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import support as common
from importers import compare, importer_spec, read_ecos_csv, run_libcosim
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.ssp import export_ssp

RAMP = "paper_ramp_nominal"


@pytest.fixture(scope="module")
def native(built_native) -> Path:
    return built_native.folder


def ecos_binary(folder: Path) -> Path:
    """A runnable copy of the ecospy wheel's `ecos` program (the wheel may drop its run bit)."""
    import ecospy

    exe = folder / "ecos"
    shutil.copyfile(Path(ecospy.__file__).parent / "binaries" / "ecos", exe)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


@pytest.mark.slow
@common.needs_ecos
def test_ecos_command_line_runs_the_native_fmus_with_an_empty_environment(native, tmp_path) -> None:
    sc = common.scenario(RAMP)
    ssp = export_ssp(sc, native, tmp_path / "closed_loop.ssp", "lpv")
    exe = ecos_binary(tmp_path)
    command = [str(exe), "simulate", "--path", str(ssp), "--stepSize", "0.1", "--stopTime"]
    command += ["600", "--parameterSet", RAMP]
    start = time.perf_counter()
    run = subprocess.run(command, cwd=tmp_path, env={}, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    assert run.returncode == 0, run.stderr[-3000:]
    result = read_ecos_csv(tmp_path / "closed_loop.csv")
    reference = common.jacobi(native, RAMP, "lpv")
    assert result.time[-1] == pytest.approx(599.9)
    print({"ecos_cli_seconds_incl_start": seconds})
    common.assert_agree(
        compare(result, reference), reference, resolution=common.ECOS_CSV_RESOLUTION
    )


@pytest.mark.slow
@common.needs_libcosim
@pytest.mark.parametrize("controller", ["lpv", "switching"])
def test_libcosim_runs_the_native_fmus(native, controller: str) -> None:
    result = run_libcosim(importer_spec(common.scenario(RAMP), controller, fmus=native))
    reference = common.jacobi(native, RAMP, controller)
    common.assert_agree(compare(result, reference), reference, rel_tol=common.LIBCOSIM_REL_TOL)


def drop_binaries(fmu: Path, out: Path) -> Path:
    """A copy of `fmu` without its binaries/ (so that only a rebuild can make it run)."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    return out


@pytest.mark.slow
def test_fmpy_compile_rebuilds_every_native_fmu_from_its_sources(native, tmp_path) -> None:
    rebuilt = tmp_path / "fmus"
    rebuilt.mkdir()
    for fmu in sorted(native.glob("*.fmu")):
        copy = drop_binaries(fmu, rebuilt / fmu.name)
        run = subprocess.run(
            [sys.executable, "-m", "fmpy.cli", "compile", str(copy)],
            capture_output=True,
            text=True,
            env={**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"},
        )
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        with zipfile.ZipFile(copy) as zf:
            assert f"binaries/linux64/{fmu.stem}.so" in zf.namelist()
    sc = common.scenario("paper_ramp_1p6")
    with CoSimulation(rebuilt) as again, CoSimulation(native) as first:
        for controller in ("lpv", "switching"):
            a = again.run(sc, controller).as_array()
            b = first.run(sc, controller).as_array()
            np.testing.assert_array_equal(a, b)  # the same C code, the same doubles
