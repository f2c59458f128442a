"""The paper job: report and figures (from in-process runs), and the whole chain with a stand-in
design stage."""

import dataclasses
import json
import math
import zipfile
from pathlib import Path

import pytest

from examples import lead_lag_table, scheduled_table
from maglev_lpv.cosim.inprocess import control_law, simulate_inprocess
from maglev_lpv.cosim.metrics import compute_metrics
from maglev_lpv.cosim.run import Run
from maglev_lpv.cosim.scenario import SCENARIO_DIR, load_scenario
from maglev_lpv.paper.bases import BasisResult
from maglev_lpv.paper.figures import SIGNALS, anti_windup_figure, fig6
from maglev_lpv.paper.findings import CLUES, direction_rows, fitting_direction, overlap
from maglev_lpv.paper.job import ANTI_WINDUP, AW_SUFFIX, run_paper
from maglev_lpv.paper.numbers import DIRECTIONS, HIGH, OPPOSING, PAPER_NUMBERS, PRINTED, RAMPS
from maglev_lpv.paper.report import write_report
from maglev_lpv.paper.studies import (
    SCALE,
    STATEMENTS,
    STUDIES,
    SW,
    Entry,
    StudyResults,
    grouped,
    study_rows,
)
from support import write_controllers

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
    """Stand-in for maglev_lpv.design_controllers(): example tables and a summary with margins."""

    def write(self, out: Path) -> None:
        for name, table in TABLES.items():
            table.write(Path(out) / "controllers" / f"{name}.json")

    def summary(self) -> dict:
        return SUMMARY


def short_runs(stop: float = 30.0) -> dict[tuple[str, str], Run]:
    """In-process runs of the four Fig. 6 ramps cut to `stop` seconds, and the 1.6× opposing
    one again with anti-windup."""
    runs = {}
    aw = RAMPS[HIGH, OPPOSING]
    for name in [*RAMPS.values(), aw + AW_SUFFIX]:
        scenario = load_scenario(SCENARIO_DIR / f"{name.removesuffix(AW_SUFFIX)}.toml")
        scenario = dataclasses.replace(
            scenario, stop_time=stop, name=name, anti_windup=name.endswith(AW_SUFFIX)
        )
        for c in scenario.controllers:
            params = {**SWITCHING, **scenario.controller_fmu_parameters(c)}
            tr = simulate_inprocess(scenario, control_law(c, TABLES, 0.1, params))
            m = compute_metrics(tr, 0.0, math.pi, scenario.plant_model().tau_max)
            runs[name, c] = Run(scenario, c, tr, m, 0.0)
    return runs


@pytest.fixture(scope="module")
def runs():
    return short_runs()


def test_figures_in_the_papers_layout(runs, tmp_path):
    paths = [fig6(runs, tmp_path, d, s) for d in DIRECTIONS for s in SIGNALS]
    paths.append(anti_windup_figure(runs, tmp_path, [RAMPS[HIGH, OPPOSING]], AW_SUFFIX))
    assert sorted(p.name for p in paths) == sorted(
        [f"fig_{s}_{d}.png" for d in DIRECTIONS for s in SIGNALS] + ["fig_anti_windup.png"]
    )
    assert all(p.stat().st_size > 10_000 for p in paths)


def fake_studies() -> StudyResults:
    """Every study judged on made-up campaign rows: the switching baseline never settles for
    ρ_switch ≤ 10°, every other run settles at 300 s (the scale study's at 300 s + 100 s·s)."""
    raw = {}
    for study in STUDIES:
        rows = []
        for campaign in study.campaigns():
            grids = [(k, v) for k, v in study.grids.items()]
            values = [{}]
            for k, vs in grids:
                values = [{**v, k: x} for v in values for x in vs]
            for v in values:
                for c in campaign.controllers:
                    switch = v.get(SW + "rho_switch", 1.0)
                    t = None if c == "switching" and switch <= math.radians(10.5) else 300.0
                    if SCALE in v:
                        t = 300.0 + 100.0 * v[SCALE]
                    scale = v.get(SCALE, campaign.base.disturbance_scale)
                    rows.append(
                        {**v, "controller": c, "status": "ok", "t_settle_1deg_s": t, "scale": scale}
                    )
        raw[study.name] = rows
    return StudyResults([r for st in STUDIES for r in study_rows(st, raw[st.name])], raw)


def fake_bases(runs) -> list[BasisResult]:
    """One other basis, not certified, with the short runs' LPV runs."""
    lpv = {key: runs[name, "lpv"] for key, name in RAMPS.items()}
    return [BasisResult("sigma", "{1, s, s^2}", 1.39, 1.46, 1.704, 1.533, 40.35, 13.95, "x", lpv)]


def table_rows(text: str) -> list[str]:
    """Every Markdown table row of a report (headers included, separators not)."""
    return [line for line in text.splitlines() if line.startswith("|") and "---|" not in line]


def test_report_answers_the_three_questions(runs, tmp_path):
    text = write_report(
        tmp_path,
        runs,
        {"design": 1.0},
        SUMMARY,
        anti_windup=(RAMPS[HIGH, OPPOSING], AW_SUFFIX),
        studies=fake_studies(),
        bases=fake_bases(runs),
    ).read_text()
    assert "| LPV: smallest phase margin over ρ | 44.03° | 45.50° |" in text, text
    assert "| 13.15 dB | 14.25 dB |" in text
    assert "| pointing H∞: smallest phase margin | not stated | 50.00° |" in text
    assert "| slewing H∞: smallest phase margin | not stated | — |" in text
    assert "| γ LPV | not stated | 1.0000 |" in text
    assert "| γ pointing H∞ | not stated | 0.9800 (γ_opt 0.96) |" in text
    for p in PAPER_NUMBERS:
        assert p.paper in text
    for clue in CLUES:
        assert f"| {clue.paper} | {clue.criterion} |" in text
    assert "| nominal | LPV | first reaches θ_final | 225 s | never | never |" in text
    for d in DIRECTIONS:
        assert f"![θ, {DIRECTIONS[d]}](fig_theta_{d}.png)" in text
    questions = [
        "## 1. Does the paper's conclusion reproduce?",
        "## 2. Why the numbers differ",
        "## 3. What else we learned",
    ]
    assert [text.index(q) for q in questions] == sorted(text.index(q) for q in questions)
    for item in ("1. pointing H∞ at 1.6×", "2. LPV, nominal", "3. switching at 1.6×", "4. ", "5. "):
        assert f"| {item}" in text
    # the made-up studies: the switching statement holds for ρ_switch ≤ 10° and no other
    assert (
        "| switching: fails to acquire the attitude (1.6×) | ρ_switch (switching; hysteresis 1° "
        "and a latch) | 2°: never, 5°: never, 10°: never | 15°: 300 s, 20°: 300 s," in text
    )
    assert (
        "studies: holds for ρ_switch (switching; hysteresis 1° and a latch) 2°, 5°, 10° |" in text
    )
    assert "none of the 32 studied values reproduces it (nearest: " in text  # LPV: 300 s
    assert "| sigma: {1, s, s^2} | 1.3900 | 1.4600 | 1.7040 (≤ 1.5330): **not certified** |" in text
    csv_rows = (tmp_path / "runs" / "metrics.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + len(runs)
    assert f"| {RAMPS[HIGH, OPPOSING]} | LPV |" in text  # the anti-windup table, once
    rows = table_rows(text)
    assert len(rows) == len(set(rows)), [r for r in rows if rows.count(r) > 1]


def test_study_rows_judge_every_value_once():
    studies = fake_studies()
    for row in studies.rows:
        n = {"switching": 18, "scale": 13}.get(
            row.study.name, len(next(iter(row.study.grids.values())))
        )
        assert len(row.holds) + len(row.fails) == n
    scale = {r.statement: r for r in studies.rows if r.study.name == "scale"}
    # 300 s + 100 s·s: 225 s ± 10 % never, 490 s ± 10 % for s = 1.5, 1.6, 1.7, 1.8, 1.9, 2.0
    assert [e.main for e in scale["pointing"].holds] == [
        "1.5×",
        "1.6×",
        "1.7×",
        "1.8×",
        "1.9×",
        "2×",
    ]
    assert not scale["lpv"].holds and scale["lpv"].nearest(225.0).main == "0.8×"


def test_report_tolerates_missing_design_results(runs, tmp_path):
    text = write_report(tmp_path, runs, {}, {}).read_text()
    assert "| γ LPV | not stated | — |" in text and "| 44.03° | — |" in text


def test_direction_verdict_follows_the_clues(runs):
    rows = direction_rows(runs)
    assert [c for c, _ in rows] == list(CLUES) and all(set(by) == set(DIRECTIONS) for _, by in rows)
    score = {d: sum(1 for _, by in rows if by[d][1]) for d in DIRECTIONS}
    best = fitting_direction(rows)
    assert best is None if score[PRINTED] == score[OPPOSING] else score[best] == max(score.values())
    assert overlap((0.0, 10.0), (5.0, 15.0)) == pytest.approx(1 / 3)
    assert overlap((0.0, 1.0), (2.0, 3.0)) == 0.0


@pytest.mark.slow
def test_run_paper_whole_chain(tmp_path, caplog):
    """design (stand-in) → FMUs → every shipped scenario → figures → report. With the native
    FMUs: the chain is the same for both kinds, and the pythonfmu FMUs' 68 runs took about
    170 s on 2 busy cores; test_native_agreement runs every shipped scenario through both."""
    with caplog.at_level("INFO", logger="maglev_lpv"):
        # linux64 only: the Zig cross-builds are test_native_cross's (about 20 s quiet here,
        # minutes when the suite loads both cores)
        report = run_paper(
            tmp_path, make_design=FakeDesign, kind="native", bases=(), platforms=["linux64"]
        )
    assert "== FMUs: done in" in caplog.text and "[paper_ramp_1p6] switching:" in caplog.text
    entries = json.loads((tmp_path / "runs" / "metrics.json").read_text())
    shipped = sorted(SCENARIO_DIR.glob("*.toml"))
    aw = sum(len(load_scenario(SCENARIO_DIR / f"{n}.toml").controllers) for n in ANTI_WINDUP)
    assert len(entries) == sum(len(load_scenario(p).controllers) for p in shipped) + aw
    assert all((tmp_path / "runs" / e["csv"]).is_file() for e in entries)
    assert {e["anti_windup"] for e in entries} == {True, False}
    assert {e["disturbance_sign"] for e in entries} == {1.0, -1.0}
    text = report.read_text()
    assert "| nominal | LPV | first reaches θ_final | 225 s |" in text
    assert {e["provenance"]["fmu_kind"] for e in entries} == {"native"}
    assert (tmp_path / "fig_theta_opposing.png").is_file()
    assert (tmp_path / "fig_anti_windup.png").is_file()
    # the studies ran on the campaign engine: one row per statement and study, every row once
    assert "== sensitivity studies (native FMUs, campaigns): done in" in caplog.text
    assert (tmp_path / "fig_study_scale.png").is_file()
    n = sum(len(s.statements) for s in STUDIES)
    assert (
        sum(
            1
            for r in table_rows(text)
            if r.startswith(tuple(f"| {s.paper} |" for s in STATEMENTS.values()))
        )
        == n
    )
    rows = table_rows(text)
    assert len(rows) == len(set(rows))


def test_unbrakable_span_is_where_the_disturbance_exceeds_tau_max():
    from maglev_lpv.design.plant import MagLevPlant
    from maglev_lpv.paper.findings import unbrakable_span

    plant = MagLevPlant(disturbance_scale=1.6)
    low, high = unbrakable_span(plant)
    for edge in (low, high):
        assert plant.disturbance(math.radians(edge)) == pytest.approx(plant.tau_max, rel=1e-12)
    assert plant.disturbance(math.radians(90.0)) > plant.tau_max
    assert unbrakable_span(MagLevPlant()) is None  # nominal: always below τ_max


def test_every_study_is_a_valid_campaign_with_only_the_runs_a_statement_reads():
    runs = 0
    for study in STUDIES:
        for campaign in study.campaigns():
            samples = campaign.check()  # every sample's scenario validated like a file
            assert campaign.base.disturbance_sign == -1.0  # τ_d opposing the slew
            scales = {sc.disturbance_scale for _, sc in samples}
            stated = {
                STATEMENTS[k].controller for k in study.statements if STATEMENTS[k].scale in scales
            }
            assert set(campaign.controllers) == stated or SCALE in study.grids
            runs += campaign.n_runs
    assert runs == 18 + 12 + 15 + 15 + 15 + 39


def test_grouped_names_a_second_value_only_where_it_matters():
    entries = [Entry("15°", "1°", 568.0), Entry("15°", "latch", 568.0), Entry("20°", "1°", 506.0)]
    entries.append(Entry("20°", "latch", None))
    assert grouped(entries, ["1°", "latch"]) == "15°: 568 s, 20° (1°): 506 s, 20° (latch): never"
    assert grouped([Entry("0.1 s", "", 298.0)]) == "0.1 s: 298 s"


@pytest.mark.slow
def test_a_basis_is_designed_and_run_in_a_child_beside_the_caller(tmp_path, caplog):
    """start_bases forks the basis design (synthesis, certificate, checks, its native LPV FMU,
    the four ramps) and returns at once; finish_bases gives its result, logged by the parent
    only (the child's own steps would interleave with the parent's log)."""
    from maglev_lpv.api import build_fmus
    from maglev_lpv.design.background import can_fork
    from maglev_lpv.paper.bases import LPV_FMU, finish_bases, start_bases

    controllers = write_controllers(tmp_path / "controllers")
    fmus = tmp_path / "fmus"
    build_fmus(controllers, fmus, kind="native", platforms=["linux64"])
    with caplog.at_level("INFO", logger="maglev_lpv"):
        pending = start_bases(tmp_path / "bases", controllers, fmus, None, ("quartic",))
        assert pending["quartic"].forked == can_fork()
        (r,) = finish_bases(pending)
    assert r.basis == "quartic" and set(r.runs) == set(RAMPS)
    assert all(run.controller == "lpv" and run.metrics for run in r.runs.values())
    assert 0 < r.gamma_opt <= r.gamma <= r.certificate
    assert r.failure is None if r.certified else "basis 'quartic'" in r.failure
    folder = tmp_path / "bases" / "quartic"
    table = (folder / "controllers" / "lpv.json").read_bytes()
    assert json.loads(table)["basis"] == r.describe  # {1, r, r², r³, r⁴}
    with zipfile.ZipFile(folder / "fmus" / f"{LPV_FMU}.fmu") as z:  # the runs' FMU has it
        assert z.read("resources/lpv.json") == table
    assert "basis quartic: γ_opt" in caplog.text
    assert "LPV: certificate" not in caplog.text  # the child's steps, not logged
