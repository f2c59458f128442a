"""report.md of the paper job: the paper's numbers beside ours, the figures, every run's metrics.

Everything comes from the runs and the design summary (design.summary); nothing is recomputed.
"""

from __future__ import annotations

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
from .findings import (
    Finding,
    anti_windup_findings,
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
from .tables import (
    MARGIN_KEYS,
    QUANTITIES,
    design_numbers,
    markdown_table,
    metrics_table,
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
        "## Design",
        "",
        *markdown_table(["quantity", "paper", "ours"], rows),
        "",
        "The margins are those of the shipped table at every check point (linear "
        "interpolation between its entries, as the FMU evaluates it).",
        "",
    ]


def _design_file_section(summary: dict) -> list[str]:
    """The design file (name, SHA-256), its values beside the paper's and the margin
    requirements, pass or fail (design.summary's design_file and margin_requirements)."""
    f = summary.get("design_file")
    lines = ["## The design file", ""]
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
        "## Which way the disturbance pushes",
        "",
        f"As printed, τ_d = s·({1e6 * plant.tau_d0:g} + {1e6 * plant.tau_d1:g} sin θ) µN·m pushes "
        f"the satellite along the 0 → 180° slew{where}. The paper's own statements about its runs "
        "decide the direction; our runs of both:",
        "",
        *markdown_table(
            ["the paper says", "criterion", *(f"ours, {v}" for v in DIRECTIONS.values())], table
        ),
        "",
        verdict,
        "",
    ]


def _paper_section(runs: dict[tuple[str, str], Run]) -> list[str]:
    rows = []
    for p in (p for p in PAPER_NUMBERS if p.case != DESIGN):
        label, ours = QUANTITIES[p.quantity]
        cells = []
        for d in DIRECTIONS:
            run = runs.get((RAMPS[p.case, d], p.controller))
            cells.append(ours(run) if run else "not run")
        rows.append([p.case, NAMES[p.controller], label, p.paper, *cells])
    lines = ["## 180° ramp at 1 °/s from t = 20 s (paper Fig. 6)", ""]
    for d, text in DIRECTIONS.items():
        lines += [f"![θ, {text}](fig_theta_{d}.png)", ""]
    lines += [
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
        "Applied torque and scheduling parameter of the same runs:",
        "",
    ]
    for d, text in DIRECTIONS.items():
        lines += [
            f"![τ, {text}](fig_tau_applied_{d}.png)",
            "",
            f"![ρ, {text}](fig_rho_{d}.png)",
            "",
        ]
    return lines


def _finding_rows(findings: list[Finding]) -> list[list[str]]:
    mark = {True: "yes", False: "**no**", None: "not run"}
    return [[f.claim, mark[f.holds], f.evidence] for f in findings]


def _findings_section(
    runs: dict[tuple[str, str], Run], summary: dict, step: str, suffix: str
) -> list[str]:
    dense = (summary.get("lpv") or {}).get("dense_grid") or {}
    pm, gm = dense.get("min_pm_deg"), dense.get("min_gm_db")
    margins = []
    if isinstance(pm, float) and isinstance(gm, float):
        margins = [
            Finding(
                "the LPV table has PM ≥ 40° and a gain margin ≥ 6 dB over ρ "
                "(paper: 44.03°, 13.15 dB)",
                pm >= 40.0 and gm >= 6.0,
                f"min PM {pm:.2f}°, min gain margin {gm:.2f} dB on {len(dense.get('rho', []))} ρ",
            )
        ]
    lines = ["## What reproduces the paper and what does not", ""]
    for d, text in DIRECTIONS.items():
        lines += [
            f"The paper's ranking with {text}:",
            "",
            *markdown_table(["claim", "holds", "ours"], _finding_rows(ranking_findings(runs, d))),
            "",
        ]
    lines += [
        "Design and anti-windup (the latter not in the paper, which names it future work):",
        "",
        *markdown_table(
            ["claim", "holds", "ours"],
            _finding_rows(margins + anti_windup_findings(runs, step, suffix)),
        ),
        "",
    ]
    return lines


def _anti_windup_section(runs: dict[tuple[str, str], Run], suffix: str) -> list[str]:
    pairs = [
        (runs[s.removesuffix(suffix), c], r)
        for (s, c), r in runs.items()
        if s.endswith(suffix) and (s.removesuffix(suffix), c) in runs
    ]
    return [
        "## Anti-windup",
        "",
        "Every controller FMU has an `anti_windup` parameter (off by default: the paper's "
        "controllers are the paper's). On, it freezes the controller's slowest real mode (its "
        "near-integrator, the W_e pole) in a step where the torque would exceed τ_max and that "
        "mode pushes it further; it needs only A, C and τ_max. Each run without and with it:",
        "",
        "![anti-windup](fig_anti_windup.png)",
        "",
        *metrics_table([r for pair in pairs for r in pair]),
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
    "- The paper simulates in Simulink with the continuous-time controllers; here every "
    "controller is sampled at the communication step (exact zero-order hold); the table of the "
    "step sensitivity above shows how much of the difference that explains.",
    "- Our controllers are our own syntheses (the paper's weights, but our LMI solver, "
    "storage-function basis and numerical tolerances), so γ and the closed loops differ from the "
    "paper's LPVTools designs.",
    "- The paper does not define its switching scheme beyond a reference; ours is the one "
    "documented in the SwitchingController FMU (a threshold on ρ with hysteresis, bumpless).",
    "- The paper's times and percentages are read off its simulation and rounded where it says "
    '"approximately".',
    "- With a 6.3 µN·m thruster limit the slew is saturation-dominated: small differences in the "
    "controller's gain at large ρ shift the saturated intervals and with them every later time.",
]


def write_report(
    out: Path,
    runs: dict[tuple[str, str], Run],
    stages: dict[str, float],
    summary: dict,
    fine_runs: Sequence[Run] = (),
    anti_windup: tuple[str, str] = ("step_slew_opposing", "_aw"),
    label: str | None = None,
) -> Path:
    """Write out/report.md: the design, the disturbance direction the paper fits, the paper's
    numbers beside ours for both directions, what reproduces and what does not, the anti-windup
    runs (scenario name + anti_windup[1]; anti_windup[0]: the step whose settling is checked),
    every run's metrics and the paper runs again at a smaller step (`fine_runs`, if any)."""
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
        *_design_section(summary),
        *_design_file_section(summary),
        *_direction_section(runs),
        *_paper_section(runs),
        *_findings_section(runs, summary, step_scenario, suffix),
        *_anti_windup_section(runs, suffix),
        "## Every run",
        "",
        "`runs/metrics.json`, CSV files in `runs/<scenario>/<controller>.csv`; τ_d factor = "
        "sign·scale of the disturbance; impulse = ∫|τ| dt / lever arm (propellant proxy).",
        "",
        *metrics_table(list(runs.values())),
        "",
    ]
    if fine_runs:
        coarse = [runs[r.scenario.name, r.controller] for r in fine_runs]
        lines += [
            "## Sensitivity to the communication step",
            "",
            "The paper runs again with a smaller step (controller sampling): differences here are "
            "the sampling effect, not the design.",
            "",
            *metrics_table([r for pair in zip(coarse, fine_runs, strict=True) for r in pair]),
            "",
        ]
    lines += ["## Why the numbers can differ from the paper", "", *NOTES, ""]
    lines += _provenance_section(runs)
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
