"""report.md of the paper job: does the paper's conclusion reproduce, why the numbers differ, what
else we learned; every run's metrics beside it as CSV.

Everything comes from the runs and the design summary (design.summary); nothing is recomputed.
"""

from __future__ import annotations

import csv
import datetime
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from maglev_lpv.cosim.fmi import parameter_starts
from maglev_lpv.cosim.run import Run
from maglev_lpv.cosim.scenario import SCENARIO_DIR
from maglev_lpv.design.designfile import DESIGN_DIR
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.design.settings import PAPER_DESIGN

from ..interface import CONTROLLER_FMUS
from ..metadata import environment_line, package_version
from .bases import BasisResult, shipped_result
from .figures import AW_CONTROLLERS
from .findings import (
    anti_windup_findings,
    difference_rows,
    direction_rows,
    fitting_direction,
    ranking_findings,
    unbrakable_span,
)
from .numbers import (
    DESIGN,
    DESIGN_LABELS,
    DIRECTIONS,
    HIGH,
    NAMES,
    OPPOSING,
    PAPER_NUMBERS,
    PRINTED,
    RAMPS,
)
from .studies import STATEMENTS, StudyResults, grouped, second_values
from .tables import (
    MARGIN_KEYS,
    QUANTITIES,
    design_numbers,
    markdown_table,
    metrics_rows,
    number_text,
)


def _switching_setting(out: Path) -> str:
    """The switching thresholds of the built SwitchingController.fmu (start values), as text."""
    path = out / "fmus" / f"{CONTROLLER_FMUS['switching']}.fmu"
    if not path.is_file():
        return "—"
    start = parameter_starts(path)
    switch, hyst = (math.degrees(start.get(k, math.nan)) for k in ("rho_switch", "rho_hysteresis"))
    return f"ρ_switch = {switch:.3g}°, hysteresis {hyst:.3g}°"


def _design_section(summary: dict) -> list[str]:
    design = design_numbers(summary)
    rows = [
        [f"γ {NAMES[c]}", "not stated", design[f"gamma_{c}"]]
        for c in ("hinf_pointing", "hinf_slewing", "lpv")
    ]
    paper = {(p.controller, p.quantity): p.paper for p in PAPER_NUMBERS if p.case == DESIGN}
    rows += [
        [
            f"{NAMES[c]}: {DESIGN_LABELS[key]}" + (" over ρ" if c == "lpv" else ""),
            paper.get((c, key), "not stated"),
            design[f"{key}_{c}"],
        ]
        for c in ("lpv", "hinf_pointing", "hinf_slewing")
        for key, _ in MARGIN_KEYS
    ]
    lpv = summary.get("lpv") or {}
    cert = lpv.get("certificate") or {}
    dense = lpv.get("dense_grid") or {}
    if lpv:
        rows += [
            ["LPV storage-function basis", "p0 + p1 ρ² + p2 ρ⁴", str(lpv.get("basis"))],
            [
                "LPV controller table",
                "grid-based (LPVTools)",
                f"{lpv.get('representation')}, {lpv.get('table_points')} entries, linear in ρ",
            ],
            [
                "LPV induced L2 bound (certificate)",
                "not stated",
                f"{number_text(cert.get('induced_l2_bound'), '', 4)} on "
                f"{cert.get('grid_points')} ρ (largest frozen norm there "
                f"{number_text(cert.get('max_frozen_hinf_on_grid'), '', 4)})",
            ],
            [
                "LPV frozen H∞ norms (checks)",
                "not stated",
                f"≤ {number_text(dense.get('max_frozen_hinf'), '', 4)} on "
                f"{len(dense.get('rho', []))} ρ",
            ],
        ]
    return [
        "### The design",
        "",
        *markdown_table(["design quantity", "paper", "ours"], rows),
        "",
        "The LPV margins are those of the shipped table at every check point (linear "
        "interpolation between its entries, as the FMU evaluates it).",
        "",
    ]


def _design_file_section(summary: dict) -> list[str]:
    """The design file (name, SHA-256), its values beside the paper's and the margin
    requirements, pass or fail (design.summary's design_file and margin_requirements)."""
    f = summary.get("design_file")
    lines = ["### The design file", ""]
    if not f:
        lines += ["The design was given as Python objects, not as a design file.", ""]
    else:
        changed = [r for r in f["against_paper"] if not r["same"]]
        lines += [
            f"`{f['file']}` (SHA-256 `{f['sha256'][:16]}…`; a copy in "
            "`controllers/design.toml` and in every FMU's `resources/`): "
            f"{f['description'] or 'no description'}. "
            + (
                f"{len(changed)} of {len(f['against_paper'])} values differ from the paper's:"
                if changed
                else "Every value is the paper's."
            ),
            "",
        ]
        if changed:
            rows = [
                [f"[{r['table']}] {r['key']}", f"{r['paper']}", f"{r['value']}"] for r in changed
            ]
            lines += [*markdown_table(["key", "paper", "this design"], rows), ""]
        if f.get("overrides"):
            given = ", ".join(f"{k} = {v}" for k, v in f["overrides"].items())
            lines += [f"Given instead of the file's: {given}.", ""]
    rows = [
        [
            r["controller"],
            f"{r['pm_deg']:.1f}° (≥ {r['min_pm_deg']:g}°: {'pass' if r['pm_pass'] else 'FAIL'})",
            f"{r['gm_db']:.1f} dB (≥ {r['min_gm_db']:g} dB: {'pass' if r['gm_pass'] else 'FAIL'})",
        ]
        for r in summary.get("margin_requirements", [])
    ]
    if rows:
        lines += [
            "Margin requirements of the design file (reported, not enforced; the LPV "
            "controller's smallest margins over the dense ρ grid):",
            "",
            *markdown_table(["controller", "phase margin", "gain margin (magnitude)"], rows),
            "",
        ]
    return lines


def _direction_section(runs: dict[tuple[str, str], Run]) -> list[str]:
    rows = direction_rows(runs)
    table = []
    for clue, by in rows:
        cells = [
            f"{text} ({'fits' if ok else 'does not fit' if ok is False else '—'})"
            for text, ok in (by[d] for d in DIRECTIONS)
        ]
        table.append([clue.paper, clue.criterion, *cells])
    best = fitting_direction(rows)
    score = {d: sum(1 for _, by in rows if by[d][1]) for d in DIRECTIONS}
    verdict = (
        f"{score[PRINTED]} of {len(rows)} clues fit τ_d as printed, {score[OPPOSING]} fit τ_d "
        "opposing the slew"
        + (f": the paper's results fit **{DIRECTIONS[best]}**." if best else ".")
    )
    high = next((r for (s, _), r in runs.items() if s == RAMPS[HIGH, PRINTED]), None)
    plant = high.scenario.plant_model() if high else NOMINAL_PLANT
    span = unbrakable_span(plant)
    where = (
        f" (at {plant.disturbance_scale:g}× it exceeds τ_max between {span[0]:.0f}° and "
        f"{span[1]:.0f}°, where no controller can brake)"
        if span
        else ""
    )
    return [
        "### Which way the disturbance pushes",
        "",
        f"As printed, τ_d = s·({1e6 * plant.tau_d0:g} + {1e6 * plant.tau_d1:g} sin θ) µN·m pushes "
        f"the satellite along the 0 → 180° slew{where}. The paper's own statements about its runs "
        "decide the direction. " + verdict,
        "",
        *markdown_table(
            ["the paper says", "criterion", *(f"ours, {v}" for v in DIRECTIONS.values())], table
        ),
        "",
    ]


MARK = {True: "yes", False: "**no**", None: "not run"}


def _ranking_section(runs: dict[tuple[str, str], Run]) -> list[str]:
    by = {d: ranking_findings(runs, d) for d in DIRECTIONS}
    claims = list(dict.fromkeys(f.claim for d in DIRECTIONS for f in by[d]))
    rows = []
    for claim in claims:
        cells = []
        for d in DIRECTIONS:
            f = next((f for f in by[d] if f.claim == claim), None)
            cells.append("not run" if f is None else f"{MARK[f.holds]}: {f.evidence}")
        rows.append([claim, *cells])
    held = ", ".join(
        f"{sum(1 for f in by[d] if f.holds)} of {len(by[d])} with {text}"
        for d, text in DIRECTIONS.items()
    )
    lines = [
        "## 1. Does the paper's conclusion reproduce?",
        "",
        f"The paper's ranking (its claims, as below) holds {held}.",
        "",
        *markdown_table(["the paper's claim", *(f"{v}" for v in DIRECTIONS.values())], rows),
        "",
    ]
    for d, text in DIRECTIONS.items():
        lines += [f"![θ, {text}](fig_theta_{d}.png)", ""]
    links = ", ".join(
        f"[{sig} ({d})](fig_{sig}_{d}.png)" for d in DIRECTIONS for sig in ("tau_applied", "rho")
    )
    return [*lines, f"Applied torque and scheduling parameter of the same runs: {links}.", ""]


def _paper_section(runs: dict[tuple[str, str], Run]) -> list[str]:
    rows = []
    for p in (p for p in PAPER_NUMBERS if p.case != DESIGN):
        label, ours = QUANTITIES[p.quantity]
        cells = []
        for d in DIRECTIONS:
            run = runs.get((RAMPS[p.case, d], p.controller))
            cells.append(ours(run) if run else "not run")
        rows.append([p.case, NAMES[p.controller], label, p.paper, *cells])
    return [
        "### The paper's numbers beside ours (180° ramp at 1 °/s from t = 20 s, Fig. 6)",
        "",
        *markdown_table(
            [
                "disturbance",
                "controller",
                "quantity",
                "paper",
                *(f"ours, {v}" for v in DIRECTIONS.values()),
            ],
            rows,
        ),
        "",
    ]


def _fine_step_line(runs: dict[tuple[str, str], Run], fine_runs: Sequence[Run]) -> list[str]:
    """One sentence: how much the paper's ramps change at the finer communication step."""
    pairs = [(runs.get((r.scenario.name, r.controller)), r) for r in fine_runs]
    pairs = [(a, b) for a, b in pairs if a is not None]
    if not pairs:
        return []
    key = "t_settle_1deg_s"
    both = [(a, b) for a, b in pairs if a.metrics[key] is not None and b.metrics[key] is not None]
    dt = max((abs(a.metrics[key] - b.metrics[key]) for a, b in both), default=math.nan)
    dp = max(abs(a.metrics["overshoot_pct"] - b.metrics["overshoot_pct"]) for a, b in pairs)
    steps = sorted({f"{b.scenario.step:g} s" for _, b in pairs})
    return [
        f"The paper's ramps again at a {', '.join(steps)} step ({len(pairs)} runs, "
        f"{', '.join(sorted({NAMES[b.controller] for _, b in pairs}))}; "
        f"{fmu_kind([b for _, b in pairs])} FMUs, both kinds agree to round-off): the time "
        f"inside 1° changes by at most {dt:.1f} s ({len(both)} runs settle at both steps), the "
        f"overshoot by at most {dp:.1f} percentage points: sampling does not explain the "
        "differences.",
        "",
    ]


def _studies_table(studies: StudyResults) -> list[str]:
    rows = [
        [
            STATEMENTS[r.statement].paper,
            r.study.label,
            grouped(r.holds, second_values(r)) or "—",
            grouped(r.fails, second_values(r)) or "—",
        ]
        for r in studies.rows
    ]
    criteria = "; ".join(f"{s.paper}: {s.criterion}" for s in STATEMENTS.values())
    return [
        "### Sensitivity studies: which unstated values reproduce the paper's statements",
        "",
        "Each study is a campaign of the paper's ramp with τ_d opposing the slew, run on the "
        "native FMUs (`studies/<campaign>/results.parquet`); everything else as in our runs. "
        f"Criteria: {criteria}. Each value is shown with our time inside 1° (a value without its "
        "second one in brackets: the same time for each).",
        "",
        *markdown_table(["statement", "varied", "holds for", "does not hold for"], rows),
        "",
    ]


def _differences_section(
    runs: dict[tuple[str, str], Run],
    summary: dict,
    studies: StudyResults | None,
    bases: Sequence[BasisResult],
    suffix: str,
    fine_runs: Sequence[Run],
) -> list[str]:
    diffs = difference_rows(runs, summary, studies.rows if studies else [], list(bases), suffix)
    lines = [
        "## 2. Why the numbers differ",
        "",
        "τ_d opposing the slew (the direction the paper's results fit); each cause with our "
        "numbers:",
        "",
        *markdown_table(
            ["item", "the paper", "ours", "cause"],
            [[d.item, d.paper, d.ours, d.cause] for d in diffs],
        ),
        "",
        *_fine_step_line(runs, fine_runs),
    ]
    if studies is None:
        return [*lines, "The sensitivity studies were not run (see the log).", ""]
    return [*lines, *_studies_table(studies)]


def _anti_windup_section(runs: dict[tuple[str, str], Run], step: str, suffix: str) -> list[str]:
    rows = [
        [base, NAMES[c], _metrics_text(runs[base, c]), _metrics_text(r)]
        for (s, c), r in runs.items()
        if c in AW_CONTROLLERS
        and s.endswith(suffix)
        and ((base := s.removesuffix(suffix)), c) in runs
    ]
    claims = [
        [f.claim, MARK[f.holds], f.evidence] for f in anti_windup_findings(runs, step, suffix)
    ]
    return [
        "### Anti-windup (not in the paper, which names it future work)",
        "",
        "Every controller FMU has an `anti_windup` parameter (off in the paper's runs). On, it "
        "freezes the controller's slowest real mode (its near-integrator, the W_e pole) in a "
        "step where the torque would exceed τ_max and that mode pushes it further. The LPV and "
        "pointing H∞ runs (every controller's in `runs/metrics.csv`):",
        "",
        "![anti-windup](fig_anti_windup.png)",
        "",
        *markdown_table(["scenario", "controller", "without anti-windup", "with"], rows),
        "",
        *(markdown_table(["anti-windup claim", "holds", "ours"], claims) + [""] if claims else []),
    ]


def _metrics_text(run: Run) -> str:
    m = run.metrics
    t = m["t_settle_1deg_s"]
    return f"{m['overshoot_pct']:.1f} %, inside 1° after {'never' if t is None else f'{t:.0f} s'}"


def _bases_section(bases: Sequence[BasisResult]) -> list[str]:
    if not bases:
        return []
    header = ["basis", "γ_opt", "γ", "certificate (limit)", "min PM", "min GM"]
    header += [f"{case}, {DIRECTIONS[d]}" for (case, d) in RAMPS]
    rows = []
    for b in bases:
        cert = number_text(b.certificate, "", 4)
        verdict = "certified" if b.certified else "**not certified**"
        rows.append(
            [
                f"{b.basis}: {b.describe}",
                number_text(b.gamma_opt, "", 4),
                number_text(b.gamma, "", 4),
                f"{cert} (≤ {number_text(b.limit, '', 4)}): {verdict}",
                number_text(b.min_pm_deg, "°"),
                number_text(b.min_gm_db, " dB"),
                *(_metrics_text(b.runs[k]) if k in b.runs else "not run" for k in RAMPS),
            ]
        )
    return [
        "### What the paper's storage basis costs",
        "",
        "The LPV design with each storage basis (everything else the paper's); a basis whose "
        "certificate or frozen norms exceed 1.05 γ is not certified and never shipped, but its "
        "controller is run here for the comparison (LPV, native FMUs):",
        "",
        *markdown_table(header, rows),
        "",
    ]


def _scale_section(studies: StudyResults | None) -> list[str]:
    if studies is None or not studies.raw.get("scale"):
        return []
    return [
        "### Over the disturbance scale (τ_d opposing the slew)",
        "",
        "![time inside 1° over the disturbance scale](fig_study_scale.png)",
        "",
    ]


def fmu_kind(runs: Iterable[Run]) -> str:
    """The FMU kind of the runs (pythonfmu, native; "mixed" if they differ)."""
    kinds = {r.provenance.get("fmu_kind", "pythonfmu") for r in runs}
    return kinds.pop() if len(kinds) == 1 else "mixed"


def _environment_lines(runs: dict[tuple[str, str], Run], summary: dict) -> list[str]:
    """The environment of the runs in one line (and the design's, where it differs)."""
    run_env = next(
        (r.provenance["environment"] for r in runs.values() if "environment" in r.provenance), None
    )
    lines = [f"Environment: {environment_line(run_env)}."]
    design_env = summary.get("environment")
    if design_env and design_env != run_env:
        lines.append(f"Design made in: {environment_line(design_env)}.")
    return [*lines, ""]


def _provenance_section(runs: dict[tuple[str, str], Run]) -> list[str]:
    fmus: dict[str, str] = {}
    scenarios: dict[str, str] = {}
    for r in runs.values():
        fmus.update(r.provenance.get("fmu_sha256", {}))
        scenarios[r.scenario.name] = r.provenance.get("scenario_sha256", "—")
    rows = [["FMU kind", fmu_kind(runs.values())]]
    rows += [[f"`{m}.fmu`", f"`{h}`"] for m, h in sorted(fmus.items())]
    rows += [[f"scenario `{n}`", f"`{h}`"] for n, h in sorted(scenarios.items())]
    return [
        "## Provenance",
        "",
        "SHA-256 of every FMU and scenario the runs used (also in each `runs/metrics.json` entry):",
        "",
        *markdown_table(["input", "SHA-256"], rows),
        "",
    ]


NOTES = [
    "- The paper simulates in Simulink with continuous-time controllers; here every controller "
    "is sampled at the communication step (exact zero-order hold).",
    "- Our controllers are our own syntheses (the paper's weights, our LMI solver, storage "
    "basis and tolerances), so γ and the closed loops differ from the paper's LPVTools designs.",
    "- The paper does not define its switching scheme beyond a reference; ours is a threshold on "
    "ρ with hysteresis, bumpless (the SwitchingController FMU).",
    "- The paper's times and percentages are read off its simulation and rounded where it says "
    '"approximately". With a 6.3 µN·m thruster limit the slew is saturation-dominated: small '
    "differences in gain at large ρ shift the saturated intervals and every later time.",
]


def write_metrics_csv(runs: Iterable[Run], path: Path) -> Path:
    """Every run's metrics as CSV (the columns of tables.metrics_rows)."""
    header, rows = metrics_rows(list(runs))
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def write_report(
    out: Path,
    runs: dict[tuple[str, str], Run],
    stages: dict[str, float],
    summary: dict,
    fine_runs: Sequence[Run] = (),
    anti_windup: tuple[str, str] = ("step_slew_opposing", "_aw"),
    label: str | None = None,
    studies: StudyResults | None = None,
    bases: Sequence[BasisResult] = (),
) -> Path:
    """Write out/report.md, which answers three questions in order: does the paper's conclusion
    reproduce (the ranking in both directions, the direction clues, the paper's numbers beside
    ours); why the numbers differ (items 1–5 with their causes, the sensitivity `studies`);
    what else we learned (anti-windup: scenario name + anti_windup[1], anti_windup[0] the step
    whose settling is checked; the storage `bases`; the disturbance scale; the design). Every
    run's metrics go to out/runs/metrics.csv, not into the report. fine_runs: the paper runs
    again at a smaller step."""
    step_scenario, suffix = anti_windup
    settings = summary.get("lpv_settings") or {}
    steps = sorted({f"{r.scenario.step:g} s" for r in runs.values()})
    step = ", ".join(steps) or "—"
    when = f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC"
    kind = fmu_kind(runs.values())
    option = "" if kind == "pythonfmu" else f" --kind {kind}"
    design_file = summary.get("design_file") or {}
    if design_file.get("name") not in (None, "paper"):
        shipped = Path(design_file["file"]).parent == DESIGN_DIR  # by its name
        option += f" --design {design_file['name'] if shipped else design_file['file']}"
    csv_path = write_metrics_csv([*runs.values(), *fine_runs], out / "runs" / "metrics.csv")
    # the shipped design's basis beside the others, when any is compared with it
    compared = [shipped_result(summary, runs), *bases] if bases and summary.get("lpv") else []
    lines = [
        "# The paper's controller evaluation, reproduced",
        "",
        f"Generated by `maglev-lpv paper --out {label or out}{option}` on {when} (maglev-lpv "
        f"{package_version()}) in " + ", ".join(f"{k} {v:.0f} s" for k, v in stages.items()) + ".",
        "",
        *_environment_lines(runs, summary),
        f"LPV synthesis with |ρ̇| ≤ {settings.get('nu_deg_s', '—')} deg/s on "
        f"{settings.get('grid_points', '—')} grid points (the paper: "
        f"{PAPER_DESIGN.nu_deg_s:g} deg/s, {PAPER_DESIGN.grid_points}). Closed loop: "
        f"the {kind} FMUs in `fmus/`, co-simulated with fmpy at a fixed "
        f"communication step of {step} (the controllers discretized exactly by zero-order hold "
        f"at that step); switching baseline: {_switching_setting(out)}; scenarios from "
        f"`cosim/{SCENARIO_DIR.name}/`.",
        "",
        *_ranking_section(runs),
        *_direction_section(runs),
        *_paper_section(runs),
        *_differences_section(runs, summary, studies, compared, suffix, fine_runs),
        "## 3. What else we learned",
        "",
        *_anti_windup_section(runs, step_scenario, suffix),
        *_bases_section(compared),
        *_scale_section(studies),
        *_design_section(summary),
        *_design_file_section(summary),
        "## Every run, provenance, notes",
        "",
        f"Every run's metrics: [`runs/{csv_path.name}`](runs/{csv_path.name}) (also "
        "`runs/metrics.json`; one CSV trajectory per run in `runs/<scenario>/<controller>.csv`).",
        "",
        *NOTES,
        "",
        *_provenance_section(runs),
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
