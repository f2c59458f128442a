"""The paper job: report and figures (from in-process runs), and the whole chain with a stand-in
design stage."""

import dataclasses
import json
import math
from pathlib import Path

import pytest
from maglev_lpv.cosim.examples import lead_lag_table, scheduled_table
from maglev_lpv.cosim.inprocess import control_law, simulate_inprocess
from maglev_lpv.cosim.metrics import compute_metrics
from maglev_lpv.cosim.run import Run
from maglev_lpv.cosim.scenario import SCENARIO_DIR, load_scenario

from maglev_lpv.paper.figures import plot_figures
from maglev_lpv.paper.job import run_paper
from maglev_lpv.paper.numbers import HIGH, NOMINAL, PAPER_NUMBERS
from maglev_lpv.paper.report import write_report

TABLES = {
    "hinf_pointing": lead_lag_table(wc=0.2, name="hinf_pointing"),
    "hinf_slewing": lead_lag_table(wc=0.1, name="hinf_slewing"),
    "lpv": scheduled_table(),
}


SWITCHING = {"rho_switch": math.radians(15.0), "rho_hysteresis": math.radians(1.0)}
SUMMARY = {
    "controllers": {
        "hinf_pointing": {"gamma": 0.98, "gamma_opt": 0.96, "min_pm_deg": 50.0, "min_gm_db": 20.0}
    },
    "lpv": {"gamma": 1.0, "dense_grid": {"min_pm_deg": 45.5, "min_gm_db": 14.25}},
    "lpv_settings": {"nu_deg_s": 0.1, "grid_points": 20},
}


class FakeDesign:
    """Stand-in for maglev_lpv.design(): example tables and a summary with margins."""

    def write(self, out: Path) -> None:
        for name, table in TABLES.items():
            table.write(Path(out) / "controllers" / f"{name}.json")

    def summary(self) -> dict:
        return SUMMARY


def short_runs(stop: float = 60.0) -> dict[tuple[str, str], Run]:
    """In-process runs of the two paper scenarios, cut to `stop` seconds."""
    runs = {}
    for name in (NOMINAL, HIGH):
        scenario = dataclasses.replace(load_scenario(SCENARIO_DIR / f"{name}.toml"), stop_time=stop)
        for c in scenario.controllers:
            tr = simulate_inprocess(scenario, control_law(c, TABLES, 0.1, SWITCHING))
            m = compute_metrics(tr, 0.0, math.pi, scenario.plant_model().tau_max)
            runs[name, c] = Run(scenario, c, tr, m, 0.0)
    return runs


def test_report_has_the_paper_numbers_beside_ours(tmp_path):
    runs = short_runs()
    figures = plot_figures(runs, tmp_path)
    assert [p.name for p in figures] == ["fig_theta.png", "fig_torque.png", "fig_rho.png"]
    assert all(p.stat().st_size > 10_000 for p in figures)
    text = write_report(tmp_path, runs, {"design": 1.0}, SUMMARY).read_text()
    assert "| LPV: smallest phase margin over ρ | 44.03° | 45.50° |" in text, text
    assert "| 13.15 dB | 14.25 dB |" in text
    assert "| pointing H∞: smallest phase margin | not stated | 50.00° |" in text
    assert "| slewing H∞: smallest phase margin | not stated | — |" in text
    assert "| γ LPV | not stated | 1.0000 |" in text
    assert "| γ pointing H∞ | not stated | 0.9800 (γ_opt 0.96) |" in text
    for p in PAPER_NUMBERS:
        assert p.paper in text
    assert "| nominal | LPV | first reaches θ_final | 225 s | never |" in text
    assert "![θ](fig_theta.png)" in text and text.count("| paper_ramp_1p6 |") == 4


def test_report_tolerates_missing_design_results(tmp_path):
    runs = short_runs(10.0)
    text = write_report(tmp_path, runs, {}, {}).read_text()
    assert "| γ LPV | not stated | — |" in text and "| 44.03° | — |" in text


@pytest.mark.slow
def test_run_paper_whole_chain(tmp_path, caplog):
    """design (stand-in) → FMUs → every shipped scenario → figures → report."""
    with caplog.at_level("INFO", logger="maglev_lpv"):
        report = run_paper(tmp_path, make_design=FakeDesign)
    assert "== FMUs: done in" in caplog.text and "[paper_ramp_1p6] switching:" in caplog.text
    entries = json.loads((tmp_path / "runs" / "metrics.json").read_text())
    shipped = sorted(SCENARIO_DIR.glob("*.toml"))
    assert len(entries) == sum(len(load_scenario(p).controllers) for p in shipped)
    assert all((tmp_path / "runs" / e["csv"]).is_file() for e in entries)
    text = report.read_text()
    assert "| nominal | LPV | first reaches θ_final | 225 s |" in text
    assert (tmp_path / "fig_theta.png").is_file()
