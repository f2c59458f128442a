"""run_design and Design.write: controller files in the schema, summary.json keys, figures."""

import dataclasses
import functools
import json
import os
from pathlib import Path
from types import SimpleNamespace

import control as ct
import numpy as np
import pytest

import maglev_lpv
from maglev_lpv.design import figures
from maglev_lpv.design.analysis import feedback_poles
from maglev_lpv.design.artifacts import SCHEMA, read_controller
from maglev_lpv.design.background import can_fork
from maglev_lpv.design.pipeline import Design, run_design
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.design.settings import PAPER_DESIGN
from maglev_lpv.design.weights import paper_weights
from maglev_lpv.errors import ParameterError
from maglev_lpv.metadata import environment

GRID_POINTS = 3
NU_DEG_S = 0.1
WEIGHT_KEYS = {"rho", "M", "wB", "A", "wu", "h", "Reu", "Rdu"}
CONTROLLER_KEYS = {
    "gamma",
    "gamma_opt",
    "gamma_slycot",
    "min_pm_deg",
    "min_gm_db",
    "solve_time_s",
    "slycot_time_s",
}


@pytest.fixture(scope="module")
def design_run(tmp_path_factory):
    """One run_design without the LPV step on a 3-point frozen grid (tests/test_lpv.py covers
    the LPV step), written by Design.write."""
    out = tmp_path_factory.mktemp("design")
    settings = dataclasses.replace(PAPER_DESIGN, grid_points=GRID_POINTS)
    design = run_design(settings=settings, lpv=False)
    design.write(out)
    summary = json.loads((out / "design" / "summary.json").read_text())
    return out, summary, design


@pytest.mark.slow
def test_controller_files_in_schema(design_run):
    out, summary, _ = design_run
    assert summary["environment"] == json.loads(json.dumps(environment()))
    w = paper_weights()
    for name, rho in (("hinf_pointing", w.rho_p), ("hinf_slewing", w.rho_a)):
        path = out / "controllers" / f"{name}.json"
        raw = json.loads(path.read_text())
        assert raw["schema"] == SCHEMA
        table = read_controller(path)
        assert table.name == name
        assert table.rho.tolist() == [rho]
        assert table.gamma == summary["controllers"][name]["gamma"]
        n = table.A.shape[1]
        assert (table.A.shape, table.B.shape, table.C.shape, table.D.shape) == (
            (1, n, n),
            (1, n, 1),
            (1, 1, n),
            (1, 1, 1),
        )
        assert np.all(feedback_poles(NOMINAL_PLANT, table.at(0.0)).real < 0)


@pytest.mark.slow
def test_summary_keys(design_run):
    out, summary, _ = design_run
    on_disk = summary
    assert on_disk["plant"] == NOMINAL_PLANT.to_dict()
    for name in ("hinf_pointing", "hinf_slewing"):
        entry = on_disk["controllers"][name]
        assert CONTROLLER_KEYS <= set(entry)
        # slycot's γ is within 1e-5 of what its controller reaches; the LMI γ_opt 4.7e-5 …
        # 2.2e-4 above it (measured, tests/test_design_hinf.py): 1 %, the paper-level agreement
        assert entry["gamma_opt"] == pytest.approx(entry["gamma_slycot"], rel=0.01)
        assert entry["min_pm_deg"] > 0 and entry["min_gm_db"] > 0
    weights = on_disk["weights"]
    assert {"We", "Wu"} <= set(weights["form"])
    assert weights["interpolation"] == "normalized"
    assert weights["steepness_per_rad"] == 1.0
    assert len(weights["grid"]) == GRID_POINTS
    for row in weights["grid"]:
        assert set(row) == WEIGHT_KEYS
    np.testing.assert_allclose([r["rho"] for r in weights["grid"]], paper_weights().grid(3))
    check = weights["endpoint_check"]
    assert check["normalized"]["Reu_at_rho_p_ratio"] == pytest.approx(1.0, rel=1e-12)
    assert check["literal"]["Reu_at_rho_p_ratio"] > 1.3
    assert len(on_disk["frozen_grid"]) == GRID_POINTS
    for row in on_disk["frozen_grid"]:
        assert row["ratio"] == pytest.approx(1.0, abs=0.01)  # γ_opt/γ_slycot, as above


@pytest.mark.slow
def test_figures_written(design_run):
    out, summary, _ = design_run
    assert len(summary["figures"]) >= 4
    for rel in summary["figures"]:
        data = (out / rel).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 10_000, rel


@pytest.mark.slow
def test_design_object_without_lpv(design_run):
    out, summary, design = design_run
    assert "lpv" not in summary and not (out / "controllers" / "lpv.json").exists()
    assert set(design.controllers) == {"hinf_pointing", "hinf_slewing"}
    K = design.statespace("hinf_pointing")
    assert isinstance(K, ct.StateSpace) and K.ninputs == K.noutputs == 1
    np.testing.assert_array_equal(K.A, design.controllers["hinf_pointing"].A[0])
    with pytest.raises(ParameterError, match="controller = 'lpv' is invalid"):
        design.statespace("lpv")


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"nu": float("nan")}, "nu"),
        ({"nu": -0.1}, "nu"),
        ({"grid": 0}, "grid"),
        ({"backoff": 0.9}, "backoff"),
    ],
)
def test_bad_arguments_rejected(kwargs, field):
    with pytest.raises(ParameterError, match=field):
        maglev_lpv.design_controllers(**kwargs)


def _write_pid(path):
    """A figure job stand-in: writes the drawing process's id."""
    path.write_text(str(os.getpid()))
    return path


def _fail():
    raise ValueError("job failed")


def test_render_keeps_the_order_of_the_jobs(tmp_path):
    jobs = [functools.partial(_write_pid, tmp_path / f"{i}.txt") for i in range(7)]
    assert figures.render(jobs) == [tmp_path / f"{i}.txt" for i in range(7)]
    assert all(p.read_text().isdigit() for p in tmp_path.iterdir())


@pytest.mark.parametrize("where", [0, 1, 2])
def test_render_raises_the_error_of_a_job(tmp_path, where):
    jobs = [functools.partial(_write_pid, tmp_path / f"{i}.txt") for i in range(3)]
    jobs[where] = _fail
    with pytest.raises(ValueError, match="job failed"):
        figures.render(jobs)


def _without_times(x):
    """A summary without its wall times (keys ending in _s or named times_s)."""
    if isinstance(x, dict):
        return {k: _without_times(v) for k, v in x.items() if not k.endswith("_s")}
    if isinstance(x, list):
        return [_without_times(v) for v in x]
    return x


@pytest.mark.slow
def test_forked_steps_give_the_one_process_design(tmp_path):
    """run_design with the frozen grid, the dense checks and the figures that need no
    certificate in forked children (parallel, the default) writes the controllers, figures and
    summary of the one-process run, bit for bit."""
    settings = dataclasses.replace(PAPER_DESIGN, check_points=40)
    outs, drawn = {}, {}
    for parallel in (True, False):
        design = run_design(settings=settings, parallel=parallel)
        drawn[parallel] = sorted(design.lpv.drawn)
        outs[parallel] = tmp_path / str(parallel)
        design.write(outs[parallel])
    if can_fork():  # every figure but γ over ρ (it shows the certificate), in two children
        pngs = {p.name for p in (outs[True] / "design").glob("*.png")}
        assert "lpv_margins.png" in pngs and "weights.png" in pngs
        assert drawn[True] == sorted(pngs - {"lpv_gamma.png"})
    assert drawn[False] == []
    files, other = (
        sorted(p.relative_to(outs[k]) for p in outs[k].rglob("*") if p.is_file())
        for k in (True, False)
    )
    assert files == other
    assert sum(f.suffix == ".png" for f in files) == 8
    for f in files:
        if f.name == "summary.json":
            a, b = (_without_times(json.loads((outs[p] / f).read_text())) for p in (True, False))
            assert a == b
        else:
            assert (outs[True] / f).read_bytes() == (outs[False] / f).read_bytes(), f


def _png(path: Path) -> Path:
    path.write_bytes(b"drawn now")
    return path


def test_figures_drawn_beside_the_certificate_are_used_only_for_their_design(tmp_path, monkeypatch):
    def jobs(self, folder):
        return [functools.partial(_png, Path(folder) / f"{n}.png") for n in ("a", "b")]

    monkeypatch.setattr(Design, "figure_jobs", jobs)
    lpv = SimpleNamespace(drawn={"a.png": b"drawn beside"})
    design = Design(NOMINAL_PLANT, paper_weights(), PAPER_DESIGN, {}, [], lpv)
    design.drawn_for = design._figure_inputs()
    paths = design.figures(tmp_path / "same")
    assert paths == [tmp_path / "same" / "a.png", tmp_path / "same" / "b.png"]
    assert [p.read_bytes() for p in paths] == [b"drawn beside", b"drawn now"]
    changed = dataclasses.replace(design, lti={"other": None})
    for drawn_for in ((), design.drawn_for):  # never recorded, or recorded for `design`
        changed.drawn_for = drawn_for
        paths = changed.figures(tmp_path / str(len(drawn_for)))
        assert [p.read_bytes() for p in paths] == [b"drawn now"] * 2
