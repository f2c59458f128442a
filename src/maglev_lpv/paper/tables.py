"""The report's quantities and tables: what a run's metric is as text, the design numbers from the
design summary, Markdown tables of runs."""

from __future__ import annotations

import math
from collections.abc import Callable

from maglev_lpv.cosim.metrics import saturation_intervals, settle_time
from maglev_lpv.cosim.run import Run

from .numbers import NAMES


def seconds_text(value: float | None) -> str:
    return "never" if value is None else f"{value:.1f} s"


def saturation_text(run: Run) -> str:
    spans = saturation_intervals(run.trajectory, run.scenario.plant_model().tau_max)
    if not spans:
        return "never saturated"
    total = sum(b - a for a, b in spans)
    first = f"{spans[0][0]:.1f}–{spans[0][1]:.1f} s"
    if len(spans) == 1:
        return f"{first} ({total:.1f} s)"
    return f"first {first}, {len(spans)} intervals up to {spans[-1][1]:.1f} s, total {total:.1f} s"


QUANTITIES: dict[str, tuple[str, Callable[[Run], str]]] = {
    "t_first_reach_s": (
        "first reaches θ_final",
        lambda r: seconds_text(r.metrics["t_first_reach_s"]),
    ),
    "t_settle_1deg_s": ("inside 1° after", lambda r: seconds_text(r.metrics["t_settle_1deg_s"])),
    "t_settle_0p2deg_s": (
        "inside 0.2° after",
        lambda r: seconds_text(
            settle_time(
                r.trajectory.time,
                r.trajectory.theta - r.scenario.reference.final,
                math.radians(0.2),
            )
        ),
    ),
    "t_settle_0p1deg_s": (
        "inside 0.1° after",
        lambda r: seconds_text(r.metrics["t_settle_0p1deg_s"]),
    ),
    "overshoot_pct": (
        "maximum overshoot",
        lambda r: f"{r.metrics['overshoot_pct']:.1f} % ({r.metrics['overshoot_deg']:.1f}°)",
    ),
    "saturation_time_s": (
        "time in saturation",
        lambda r: seconds_text(r.metrics["saturation_time_s"]),
    ),
    "saturation_intervals": ("in saturation", saturation_text),
}
"""Report quantity → (label, our value of a run as text)."""


MARGIN_KEYS = (("min_pm_deg", "°"), ("min_gm_db", " dB"))
"""Margin keys of out/design/summary.json (per controller, and in its "lpv" entry) and units."""


def number_text(value: object, unit: str, digits: int = 2) -> str:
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
        text = number_text(gamma, "", 4)
        if isinstance(opt, float) and text != "—":
            text += f" (γ_opt {opt:.4g})"
        numbers[f"gamma_{name}"] = text
        for key, unit in MARGIN_KEYS:
            numbers[f"{key}_{name}"] = number_text(entry.get(key), unit)
    return numbers


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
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


def metrics_rows(runs: list[Run]) -> tuple[list[str], list[list[str]]]:
    """(header, one row per run) of every run's scenario settings and metrics, as text."""
    rows = [
        [
            r.scenario.name,
            NAMES[r.controller],
            f"{r.scenario.step:g}",
            f"{r.scenario.disturbance_sign:+.0f}·{r.scenario.disturbance_scale:g}",
            "on" if r.scenario.anti_windup else "off",
            *(
                "never" if r.metrics[k] is None else f"{r.metrics[k]:.{d}f}"
                for _, k, d in METRIC_COLUMNS
            ),
        ]
        for r in runs
    ]
    header = ["scenario", "controller", "step [s]", "τ_d factor", "anti-windup"]
    return [*header, *(c for c, _, _ in METRIC_COLUMNS)], rows
