"""libcosim (DNV's Open Simulation Platform, Python libcosimpy) runs the paper's two ramps from
the FMUs and from the exported SSP, and agrees with the fmpy master in the Jacobi order.

libcosim's fixed-step algorithm is Jacobi like ecos (cosim.topology); the comparison is on
libcosim's own time grid (integer nanoseconds) and within round-off (support.LIBCOSIM_REL_TOL).
The SSP runs use CosimExecution.from_ssp_file(path) without a step: the step comes from the
archive's OSP annotation.
"""

from __future__ import annotations

import functools
import json
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

import support as common
from importers import compare, importer_spec, run_libcosim, to_nanoseconds
from maglev_lpv.cosim.ssp import NS, OSP_ANNOTATION, export_ssp, osp_base_step
from maglev_lpv.cosim.trajectory import Trajectory

CONTROLLER = "lpv"


@pytest.fixture(scope="session")
def fmus(built):
    """the folder of the session's six FMUs."""
    return built.folder


@pytest.fixture(scope="module")
def ssp_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("libcosim_ssp")


@functools.cache
def libcosim_run(fmus: Path, ssp_dir: Path, name: str, source: str) -> Trajectory:
    """libcosim's run of the LPV loop in scenario `name` from "fmus" or "ssp" (cached)."""
    sc = common.scenario(name)
    if source == "fmus":
        return run_libcosim(importer_spec(sc, CONTROLLER, fmus=fmus))
    ssp = export_ssp(sc, fmus, ssp_dir / f"{name}.ssp", controller=CONTROLLER)
    assert osp_base_step(ssp) == sc.step
    return run_libcosim(importer_spec(sc, CONTROLLER, ssp=ssp))


@pytest.mark.slow
@common.needs_libcosim
@pytest.mark.parametrize("source", ["fmus", "ssp"])
@pytest.mark.parametrize("name", common.RAMPS)
def test_libcosim_agrees_with_fmpy_jacobi(fmus, ssp_dir, name: str, source: str) -> None:
    sc = common.scenario(name)
    result = libcosim_run(fmus, ssp_dir, name, source)
    reference = common.jacobi(fmus, name, CONTROLLER)
    # libcosim's grid: t_k = k·h in integer nanoseconds, t = 0 (after initialization) .. stop
    assert len(result.time) == sc.n_steps + 1
    h_ns = to_nanoseconds(sc.step)
    np.testing.assert_array_equal(result.time, np.arange(sc.n_steps + 1) * h_ns / 1e9)
    assert result.time[-1] == sc.stop_time
    agreement = compare(result, reference)  # rows matched by libcosim's times
    print(
        json.dumps(
            {
                "libcosim": [name, source],
                "max_abs": {k: a.max_abs for k, a in agreement.items()},
            }
        )
    )
    common.assert_agree(agreement, reference, rel_tol=common.LIBCOSIM_REL_TOL)


@pytest.mark.slow
@common.needs_libcosim
@pytest.mark.parametrize("name", common.RAMPS)
def test_libcosim_ssp_and_fmus_are_the_same_run(fmus, ssp_dir, name: str) -> None:
    """The SSP's connections, parameter set and OSP step build the system built in code."""
    from_ssp = libcosim_run(fmus, ssp_dir, name, "ssp")
    from_fmus = libcosim_run(fmus, ssp_dir, name, "fmus")
    np.testing.assert_array_equal(from_ssp.as_array(), from_fmus.as_array())


@pytest.mark.slow
@common.needs_libcosim
def test_torques_are_read_one_sample_late(fmus, ssp_dir) -> None:
    """Without the shift of LIBCOSIM_ONE_SAMPLE_LATE the torques would be one step off: the
    first non-zero torque is on the Jacobi row 2 (as in the fmpy run), not row 3."""
    result = libcosim_run(fmus, ssp_dir, "paper_ramp_1p6", "fmus")
    reference = common.jacobi(fmus, "paper_ramp_1p6", CONTROLLER)
    assert result.tau_cmd[1] == reference.tau_cmd[1] == 0.0
    assert result.tau_cmd[2] != 0.0
    assert result.tau_cmd[2] == pytest.approx(reference.tau_cmd[2], rel=1e-12)


def _without_osp_annotation(ssp: Path, out: Path) -> Path:
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "SystemStructure.ssd":
                root = ET.fromstring(data)
                annotations = root.find("ssd:DefaultExperiment/ssd:Annotations", NS)
                for a in annotations.findall("ssc:Annotation", NS):
                    if a.get("type") == OSP_ANNOTATION:
                        annotations.remove(a)
                data = ET.tostring(root, xml_declaration=True, encoding="UTF-8")
            zout.writestr(item, data)
    return out


@common.needs_libcosim
def test_an_ssp_without_the_osp_step_is_refused_not_crashed(fmus, tmp_path) -> None:
    """libcosimpy 0.0.6 segfaults on from_ssp_file(path) without a step when the archive has no
    OSP algorithm: the child refuses such an archive with a message instead."""
    sc = common.scenario("paper_ramp_nominal")
    ssp = export_ssp(sc, fmus, tmp_path / "full.ssp", controller=CONTROLLER)
    bare = _without_osp_annotation(ssp, tmp_path / "bare.ssp")
    assert osp_base_step(bare) is None
    with pytest.raises(RuntimeError, match="no OSP FixedStepAlgorithm annotation"):
        run_libcosim(importer_spec(sc, CONTROLLER, ssp=bare))


def test_nanoseconds() -> None:
    assert to_nanoseconds(0.1) == 100_000_000 and to_nanoseconds(600.0) == 600 * 10**9
    for bad in (0.0, -0.1, 1e-10, 0.1 + 1e-12):
        with pytest.raises(ValueError, match="nanoseconds"):
            to_nanoseconds(bad)
