"""report.md of the paper job: the paper's numbers beside ours, the figures, every run's metrics.

Everything comes from the runs and the design summary (design.summary); nothing is recomputed.
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from ..cosim.master import parameter_starts
from ..cosim.metrics import saturation_intervals, settle_time
from ..cosim.run import Run
from ..cosim.scenario import SCENARIO_DIR
from ..design.settings import PAPER_DESIGN
from ..interface import CONTROLLER_FMUS
from .numbers import DESIGN, DESIGN_LABELS, HIGH, NAMES, NOMINAL, PAPER_NUMBERS


def _s(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f} s"


def _intervals(run: Run) -> str:
    spans = saturation_intervals(run.trajectory, run.scenario.plant_model().tau_max)
    if not spans:
        return "never saturated"
    total = sum(b - a for a, b in spans)
    first = f"{spans[0][0]:.1f}–{spans[0][1]:.1f} s"
    if len(spans) == 1:
        return f"{first} ({total:.1f} s)"
    return f"first {first}, {len(spans)} intervals up to {spans[-1][1]:.1f} s, total {total:.1f} s"


QUANTITIES: dict[str, tuple[str, Callable[[Run], str]]] = {
    "t_first_reach_s": ("first reaches θ_final", lambda r: _s(r.metrics["t_first_reach_s"])),
    "t_settle_1deg_s": ("inside 1° after", lambda r: _s(r.metrics["t_settle_1deg_s"])),
    "t_settle_0p2deg_s": (
        "inside 0.2° after",
        lambda r: _s(
            settle_time(
                r.trajectory.time,
                r.trajectory.theta - r.scenario.reference.final,
                math.radians(0.2),
            )
        ),
    ),
    "t_settle_0p1deg_s": ("inside 0.1° after", lambda r: _s(r.metrics["t_settle_0p1deg_s"])),
    "overshoot_pct": (
        "maximum overshoot",
        lambda r: f"{r.metrics['overshoot_pct']:.1f} % ({r.metrics['overshoot_deg']:.1f}°)",
    ),
    "saturation_time_s": ("time in saturation", lambda r: _s(r.metrics["saturation_time_s"])),
    "saturation_intervals": ("in saturation", _intervals),
}
"""Report quantity → (label, our value of a run as text)."""


MARGIN_KEYS = (("min_pm_deg", "°"), ("min_gm_db", " dB"))
"""Margin keys of out/design/summary.json (per controller, and in its "lpv" entry) and units."""


def _number_text(value: object, unit: str, digits: int = 2) -> str:
    return f"{value:.{digits}f}{unit}" if isinstance(value, int | float) else "—"


def design_numbers(summary: dict) -> dict[str, str]:
    """Design numbers as text ('—' where missing) from the design summary (design.summary):
    γ (γ_opt) and margins per H∞ controller, γ and the margins over the dense ρ grid of the LPV
    controller (the frozen checks of the table that is shipped)."""
    entries = dict(summary.get("controllers") or {})
    lpv = summary.get("lpv") or {}
    if lpv:
        entries["lpv"] = {
            "gamma": lpv.get("gamma"),
            "gamma_opt": lpv.get("gamma_opt"),
            **{k: (lpv.get("dense_grid") or {}).get(k) for k, _ in MARGIN_KEYS},
        }
    numbers = {}
    for name in ("hinf_pointing", "hinf_slewing", "lpv"):
        entry = entries.get(name) or {}
        gamma, opt = entry.get("gamma"), entry.get("gamma_opt")
        text = _number_text(gamma, "", 4)
        if isinstance(opt, float) and text != "—":
            text += f" (γ_opt {opt:.4g})"
        numbers[f"gamma_{name}"] = text
        for key, unit in MARGIN_KEYS:
            numbers[f"{key}_{name}"] = _number_text(entry.get(key), unit)
    return numbers


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


METRIC_COLUMNS = (
    ("reach [s]", "t_first_reach_s", 1),
    ("1° band [s]", "t_settle_1deg_s", 1),
    ("0.1° band [s]", "t_settle_0p1deg_s", 1),
    ("overshoot [deg]", "overshoot_deg", 2),
    ("overshoot [%]", "overshoot_pct", 1),
    ("saturated [s]", "saturation_time_s", 1),
    ("impulse [N·s]", "impulse_Ns", 4),
    ("final error [deg]", "final_error_deg", 3),
)


def _metrics_table(runs: list[Run]) -> list[str]:
    rows = [
        [
            r.scenario.name,
            NAMES[r.controller],
            f"{r.scenario.step:g}",
            *(
                "never" if r.metrics[k] is None else f"{r.metrics[k]:.{d}f}"
                for _, k, d in METRIC_COLUMNS
            ),
        ]
        for r in runs
    ]
    return _table(["scenario", "controller", "step [s]", *(c for c, _, _ in METRIC_COLUMNS)], rows)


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
    paper = {(p.controller, p.quantity): p.paper for p in PAPER_NUMBERS if p.scenario == DESIGN}
    rows += [
        [
            f"{NAMES[c]}: {DESIGN_LABELS[key]}" + (" over ρ" if c == "lpv" else ""),
            paper.get((c, key), "not stated"),
            design[f"{key}_{c}"],
        ]
        for c in ("lpv", "hinf_pointing", "hinf_slewing")
        for key, _ in MARGIN_KEYS
    ]
    return ["## Design", "", *_table(["quantity", "paper", "ours"], rows), ""]


def _paper_section(runs: dict[tuple[str, str], Run]) -> list[str]:
    rows = []
    for p in (p for p in PAPER_NUMBERS if p.scenario != DESIGN):
        label, ours = QUANTITIES[p.quantity]
        run = runs.get((p.scenario, p.controller))
        rows.append(
            [
                "1.6×" if p.scenario == HIGH else "nominal",
                NAMES[p.controller],
                label,
                p.paper,
                ours(run) if run else "not run",
            ]
        )
    return [
        "## 180° ramp at 1 °/s from t = 20 s (paper Fig. 6)",
        "",
        "![θ](fig_theta.png)",
        "",
        *_table(["disturbance", "controller", "quantity", "paper", "ours"], rows),
        "",
        "Applied torque and scheduling parameter of the same runs:",
        "",
        "![τ](fig_torque.png)",
        "",
        "![ρ](fig_rho.png)",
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
) -> Path:
    """Write out/report.md: the paper's numbers beside ours, the figures, every run's metrics,
    and the paper runs again at a smaller communication step (`fine_runs`, if any)."""
    settings = summary.get("lpv_settings") or {}
    steps = sorted({f"{r.scenario.step:g} s" for r in runs.values()})
    step = ", ".join(steps) or "—"
    when = f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC"
    lines = [
        "# The paper's controller evaluation, reproduced",
        "",
        f"Generated by `maglev-lpv paper --out {out}` on {when} in "
        + ", ".join(f"{k} {v:.0f} s" for k, v in stages.items())
        + ".",
        "",
        f"LPV synthesis with |ρ̇| ≤ {settings.get('nu_deg_s', '—')} deg/s on "
        f"{settings.get('grid_points', '—')} grid points (the paper: "
        f"{PAPER_DESIGN.nu_deg_s:g} deg/s, {PAPER_DESIGN.grid_points}). Closed loop: the FMUs in "
        "`fmus/`, co-simulated with fmpy at a fixed "
        f"communication step of {step} (the controllers discretized exactly by zero-order hold "
        f"at that step); switching baseline: {_switching_setting(out)}; scenarios from "
        f"`cosim/{SCENARIO_DIR.name}/` (`{NOMINAL}.toml`, `{HIGH}.toml`).",
        "",
        *_design_section(summary),
        *_paper_section(runs),
        "## Every run",
        "",
        "`runs/metrics.json`, CSV files in `runs/<scenario>/<controller>.csv`; impulse = "
        "∫|τ| dt / lever arm (propellant proxy).",
        "",
        *_metrics_table(list(runs.values())),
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
            *_metrics_table([r for pair in zip(coarse, fine_runs, strict=True) for r in pair]),
            "",
        ]
    lines += ["## Why the numbers can differ from the paper", "", *NOTES, ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
