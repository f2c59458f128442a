"""Smoke test of the benchmark code at tiny sizes: it runs and writes its table.

Nothing here is timed against a target; the benchmarks themselves run with `python -m benchmarks`.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from maglev_lpv.metadata import environment, environment_line
from support import ecos_available, write_controllers


@pytest.mark.slow
def test_benchmarks_run_at_tiny_sizes(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from benchmarks.__main__ import main

    controllers = write_controllers(tmp_path / "controllers")
    out = tmp_path / "results.json"
    rc = main(
        [
            "--only",
            "synthesis,cosim,native",
            "--repeats",
            "1",
            "--grids",
            "2",
            "--nus",
            "0.1",
            "--stop",
            "0.3",
            "--inprocess-stop",
            "0.1",
            "--controllers",
            str(controllers),
            "--workdir",
            str(tmp_path / "work"),
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    res = json.loads(out.read_text())
    assert set(res["synthesis"]["lti"]) == {"pointing", "slewing"}
    assert res["synthesis"]["lpv_grid"][0]["error"] is None
    assert res["synthesis"]["paper_design"]["split_s"]["certificate/total"] > 0
    assert set(res["cosim"]["fmu_path"]) == {"lpv", "hinf_pointing", "hinf_slewing", "switching"}
    assert res["cosim"]["fmu_path"]["lpv"]["steps"] == 30
    for c, d in res["cosim"]["vs_inprocess"].items():  # same closed loop without FMI
        assert d["max_theta_difference_rad"] < 1e-9, c
    split = res["cosim"]["split"]["lpv"]["group_fractions"]
    assert abs(sum(split.values()) - 1.0) < 1e-9 and split["slave code"] > 0
    native = res["native"]
    assert native["n_steps"] == 30 and native["native"]["n"] == native["pythonfmu"]["n"] == 1
    assert set(native["native_split_us_per_step"]) == {"master", "fmi_call_overhead", "fmu_code"}
    assert native["native_split_us_per_step"]["fmi_call_overhead"] > 0
    if ecos_available():
        assert native["ecos_cli"]["no_csv"]["steps"] == [10, 150]
        assert native["ecos_cli"]["csv"]["startup_s"] > 0
    table = capsys.readouterr().out
    assert "| FMU path lpv |" in table and "RTF ≥ 500" in table and "design + certificate" in table
    assert "| fmpy master, native FMUs |" in table and "RTF ≥ 2000" in table
    assert res["table_markdown"] in table
    assert res["meta"]["environment"] == environment() and environment_line() in table


def test_main_job_stage_split() -> None:
    """benchmarks.mainjob records run_paper's stages from the job's stage log records."""
    from benchmarks import mainjob, report
    from maglev_lpv.paper.job import stage

    def fake_run_paper(out: Path) -> Path:
        times: dict[str, float] = {}
        for key in ("design", "FMUs"):
            with stage(key, key, times):
                pass
        return Path(out) / "report.md"

    res = mainjob.run(repeats=2, run_paper=fake_run_paper)
    assert res["total_s"]["n"] == 2
    assert set(res["stages_s"]) == {"design", "FMUs"}
    assert "main job" in report.markdown({"paper": res})


def test_unknown_area_is_refused() -> None:
    from benchmarks.__main__ import main

    assert main(["--only", "nothing"]) == 2


@pytest.mark.slow
def test_campaign_benchmark_runs_at_tiny_sizes(built, tmp_path: Path) -> None:
    from benchmarks import campaign, report

    res = campaign.run(built.folder, quick=True, repeats=1, stop_s=0.5)
    assert res["runs"] == 16 and res["steps"] == 5
    assert res["workers_1"]["runs_per_s"] > 0 and res["workers_2"]["runs_per_s"] > 0
    ratios = res["throughput_ratio_2_1"]
    assert ratios["n"] == 1 and ratios["median"] == pytest.approx(
        res["workers_2"]["runs_per_s"] / res["workers_1"]["runs_per_s"]
    )
    table = report.markdown({"campaign": res})
    assert "| campaign throughput |" in table and "| campaign Dask overhead |" in table


def test_simulate_target_splits_the_time_beyond_start(built_native, tmp_path: Path) -> None:
    """The native simulate target on a 1 s ramp: RTF from the process walls, every part of the
    split measured, and its row in the table names the target."""
    from benchmarks import report, targets

    res = targets.simulate(built_native.folder, 1, stop_s=1.0)
    assert res["steps"] == 100
    beyond = res["process_s"]["median"] - res["startup_s"]["median"]
    assert res["beyond_start_s"]["median"] == pytest.approx(beyond)
    assert res["rtf_beyond_start"] == pytest.approx(1.0 / beyond)
    assert res["results_identical"] is True  # the baseline (Python loop, np.savetxt) agrees
    assert res["speedup"]["n"] == 1 and res["baseline_beyond_start_s"]["median"] > 0
    parts = res["split_s"]
    assert set(parts) == {"FMU loading", "stepping", "metrics", "provenance", "CSV", "rest"}
    assert all(parts[k] > 0 for k in ("FMU loading", "stepping", "CSV"))
    (row,) = report.target_rows({"targets": {"simulate": res}})
    assert row[0] == "target: simulate (native)" and "RTF ≥ 2000" in row[5]


def test_the_design_baseline_poses_the_certificate_as_before() -> None:
    """certificate_before bounds every node's storage from the start and turns Clarabel's
    equilibration back on (more constraints), and restores the current SDP on exit."""
    import numpy as np

    from benchmarks.targets import certificate_before
    from maglev_lpv.design import certificate
    from maglev_lpv.design.certificate import PiecewiseLinear

    loop = (-np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)))
    storage = PiecewiseLinear(np.array([0.0]))
    args = ([loop], storage.cases(np.array([0.0])), storage, (0.0,), [np.eye(2)], None, 1e-9)
    now = len(certificate.BrlSdp(*args).sdp.lmis)
    with certificate_before():
        assert certificate.SOLVER_OPTIONS == {}
        before = len(certificate.BrlSdp(*args).sdp.lmis)
        assert certificate.certify([loop], np.array([0.0]), 0.0).gamma >= 2.0  # H∞ norm 2
    assert before == now + 1 and certificate.SOLVER_OPTIONS == {"equilibrate_enable": False}
