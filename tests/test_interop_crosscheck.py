"""The FMI Cross-Check package: layout valid for fmpy's validator, references reproducible."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.cross_check.validate_vendor_repo import validate_repo, validate_test_fmu
from fmpy.util import read_csv, read_ref_opt_file, validate_result

import support as common
from maglev_lpv.cli import main
from maglev_lpv.cosim.crosscheck import model_dir
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.run import run_scenario


@pytest.fixture(scope="session")
def fmus(built):
    """the folder of the session's six FMUs."""
    return built.folder


MODELS = (
    "HinfPointingController",
    "HinfSlewingController",
    "LpvController",
    "MagLevPlant",
    "SlewReference",
    "SwitchingController",
)


@pytest.fixture(scope="module")
def package(fmus, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("crosscheck")
    assert main(["export-crosscheck", "--fmus", str(fmus), "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_layout_passes_fmpy_validator(package) -> None:
    fmu_count, result_count, problems = validate_repo(str(package))
    assert (fmu_count, result_count, problems) == (6, 0, [])
    for model in MODELS:
        folder = model_dir(package, model)
        assert validate_test_fmu(str(folder)) == []
        md = read_model_description(str(folder / f"{model}.fmu"))
        has_inputs = any(v.causality == "input" for v in md.modelVariables)
        want = {f"{model}.fmu", f"{model}_ref.csv", f"{model}_ref.opt", "ReadMe.txt"}
        if has_inputs:
            want.add(f"{model}_in.csv")
        assert {p.name for p in folder.iterdir()} == want
        opt = read_ref_opt_file(folder / f"{model}_ref.opt")
        assert (opt["StartTime"], opt["StopTime"], opt["StepSize"]) == (0.0, 600.0, 0.1)
        outputs = [v.name for v in md.modelVariables if v.causality == "output"]
        assert list(read_csv(folder / f"{model}_ref.csv").dtype.names) == ["time", *outputs]


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_reproduces_the_reference(package, model: str) -> None:
    """An importer (fmpy.simulate_fmu) following the package's ReadMe gets the reference."""
    folder = model_dir(package, model)
    opt = read_ref_opt_file(folder / f"{model}_ref.opt")
    ref = read_csv(folder / f"{model}_ref.csv")
    inputs = folder / f"{model}_in.csv"
    result = simulate_fmu(
        folder / f"{model}.fmu",
        stop_time=opt["StopTime"],
        step_size=opt["StepSize"],
        output_interval=opt["StepSize"],
        input=read_csv(inputs) if inputs.is_file() else None,
        output=list(ref.dtype.names[1:]),
    )
    assert validate_result(result, ref) == 0.0  # no sample outside the epsilon band
    # measured: fmpy's times equal the reference's exactly, its signals within 2.5e-14 of their
    # range (τ_dist of MagLevPlant; the controllers ≤ 1.0e-14): the CSV's round trip
    np.testing.assert_allclose(result["time"], ref["time"], rtol=0, atol=1e-9)
    for name in ref.dtype.names[1:]:
        err = np.max(np.abs(result[name] - ref[name]))
        assert err <= common.REL_TOL * max(np.ptp(ref[name]), 1e-300), (name, err)


@pytest.mark.slow
def test_references_are_the_paper_closed_loop(package, fmus) -> None:
    """The controller replay gives the master's torques one row later (τ(t_k+1) from e_k), the
    plant replay the master's attitude: the package is the closed loop, not something else."""
    sc = common.scenario("paper_ramp_nominal")
    with CoSimulation(fmus) as sim:
        loop = run_scenario(sc, sim, ["lpv"])[0].trajectory
    ctrl = read_csv(model_dir(package, "LpvController") / "LpvController_ref.csv")
    plant = read_csv(model_dir(package, "MagLevPlant") / "MagLevPlant_ref.csv")
    np.testing.assert_allclose(ctrl["tau_cmd"][1:], loop.tau_cmd[:-1], rtol=1e-15, atol=1e-21)
    np.testing.assert_allclose(plant["theta"], loop.theta, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(
        plant["tau_applied"][1:], loop.tau_applied[:-1], rtol=1e-15, atol=1e-21
    )
