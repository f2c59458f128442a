"""A campaign's report.md: success rate per controller with a confidence interval, where each
controller stops succeeding over the disturbance scale, metric distributions, success over every
other varied parameter, the failures; with the figures of campaign.figures."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa

from ..metadata import environment_line
from ..paper.numbers import NAMES
from .figures import metrics_figure, parameter_figure, robustness_map
from .results import FAILED
from .spec import Campaign
from .stats import (
    BINS,
    DIRECTION_NAMES,
    MAX_LEVELS,
    METRICS,
    SCALE,
    binned,
    by_direction,
    col,
    curves,
    paper_high_scale,
    table_controllers,
    varied_parameters,
    wilson,
)

FAILURES_LISTED = 10


def _fmt(x: float, digits: int = 4) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def success_table(table: pa.Table) -> list[str]:
    """Markdown rows: runs, successes, rate with its 95 % Wilson interval, failures."""
    controller = col(table, "controller")
    ok = col(table, "success").astype(bool)
    failed = col(table, "status") == FAILED
    lines = [
        "| controller | runs | succeeded | success rate | 95 % interval (Wilson) | failed runs |",
        "|---|---:|---:|---:|---|---:|",
    ]
    for c in table_controllers(table):
        sel = controller == c
        n, k = int(sel.sum()), int(ok[sel].sum())
        lo, hi = wilson(k, n)
        lines.append(
            f"| {NAMES[c]} | {n} | {k} | {100 * k / n:.1f} % | {100 * lo:.1f}–{100 * hi:.1f} % "
            f"| {int(failed[sel].sum())} |"
        )
    return lines


def limit_table(table: pa.Table, campaign: Campaign) -> list[str]:
    """Markdown rows per direction and controller: the largest disturbance scale up to which
    every run succeeded, the smallest at which one did not, success and settling time at the
    paper's high disturbance scale."""
    high = paper_high_scale()
    half = binned(col(table, SCALE).astype(float))[2]
    bins = f" (bins of ±{half:.3g}: their centres)" if half else ""
    lines = [
        f"| direction | controller | every run succeeds up to s ={bins} | first unsuccessful "
        f"at s = | success at s = {high:g} | settling at s = {high:g} [s] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for sign, rows in by_direction(table, campaign).items():
        for c, (levels, rate, median, count) in curves(table, SCALE, rows).items():
            bad = np.flatnonzero((rate < 1.0) & (count > 0))
            first = levels[bad[0]] if bad.size else None
            good = levels[: bad[0]] if bad.size else levels
            up_to = f"{good[-1]:.3g}" if good.size else "— (fails at the smallest)"
            at = np.flatnonzero(np.abs(levels - high) <= half + 1e-9)
            rate_hi = f"{100 * rate[at[0]]:.0f} %" if at.size else "not sampled"
            settle_hi = _fmt(median[at[0]]) if at.size else "—"
            lines.append(
                f"| {DIRECTION_NAMES.get(sign, sign)} | {NAMES[c]} | {up_to} | "
                f"{'never' if first is None else f'{first:.3g}'} | {rate_hi} | {settle_hi} |"
            )
    return lines


def metric_table(table: pa.Table) -> list[str]:
    """Markdown rows: median and 5–95 % range of each metric per controller."""
    controller = col(table, "controller")
    lines = [
        "| controller | metric | median | 5 % | 95 % | runs with a value |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for c in table_controllers(table):
        for key, (label, unit) in METRICS.items():
            v = col(table, key)
            v = v[(controller == c) & np.isfinite(v)]
            q = np.percentile(v, [50, 5, 95]) if v.size else [np.nan] * 3
            lines.append(
                f"| {NAMES[c]} | {label} [{unit}] | {_fmt(q[0])} | {_fmt(q[1])} | "
                f"{_fmt(q[2])} | {v.size} |"
            )
    return lines


def _distribution(p: object) -> str:
    if p.kind == "grid":
        v = p.values
        shown = ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v[:6])
        return f"grid of {len(v)}: {shown}{', …' if len(v) > 6 else ''}"
    if p.kind == "choice":
        return "choice of " + ", ".join(str(x) for x in p.values)
    a, b = p.values
    bounds = f" on [{p.low:g}, {p.high:g}]" if math.isfinite(p.low) or math.isfinite(p.high) else ""
    return {
        "uniform": f"uniform on [{a:g}, {b:g}]",
        "log_uniform": f"log-uniform on [{a:g}, {b:g}]",
        "normal": f"normal, mean {a:g}, std {b:g}{bounds}",
    }[p.kind]


def write_report(out: Path, campaign: Campaign, table: pa.Table, manifest: dict) -> Path:
    """out/report.md and its figures."""
    out = Path(out)
    base = campaign.base
    lines = [
        f"# Campaign {campaign.name}",
        "",
        campaign.description,
        "",
        f"Base scenario `{base.name}` ({base.stop_time:g} s at a {base.step:g} s step), "
        f"controllers {', '.join(NAMES[c] for c in campaign.controllers)}; "
        f"{campaign.n_samples} samples × {len(campaign.controllers)} controllers = "
        f"{campaign.n_runs} runs, seed {campaign.seed}. Success: {campaign.success.describe()}.",
        f"Runs in this table: {table.num_rows} of {campaign.n_runs}, FMU kind "
        f"{', '.join(sorted({k for k in col(table, 'fmu_kind') if k})) or '—'}. "
        f"maglev-lpv {manifest.get('maglev_lpv')}, campaign file SHA-256 "
        f"`{campaign.sha256[:12]}`, FMUs "
        + ", ".join(f"{m} `{h[:12]}`" for m, h in manifest.get("fmu_sha256", {}).items())
        + ".",
        "",
        "Environment (the campaign's client): "
        f"{environment_line(manifest.get('environment', {}))}.",
        "",
        "| parameter | varied as |",
        "|---|---|",
        *(f"| `{p.name}` | {_distribution(p)} |" for p in campaign.parameters),
        "",
        "## Success per controller",
        "",
        *success_table(table),
        "",
    ]
    if SCALE in table.column_names:
        robustness_map(table, campaign, out)
        lines += [
            "## Where each controller stops succeeding",
            "",
            "Success rate and median settling time (of the successful runs) over the "
            f"disturbance scale; the dotted line is the paper's {paper_high_scale():g}× case.",
            "",
            *limit_table(table, campaign),
            "",
            "![robustness map](fig_robustness_map.png)",
            "",
        ]
    metrics_figure(table, out)
    lines += [
        "## Metric distributions",
        "",
        *metric_table(table),
        "",
        "![metrics](fig_metrics.png)",
        "",
    ]
    names = varied_parameters(table, campaign)
    if names:
        parameter_figure(table, names, out)
        lines += [
            "## Success over the other parameters",
            "",
            f"Success rate per controller over each varied parameter ({BINS} equal bins "
            f"where it has more than {MAX_LEVELS} distinct values).",
            "",
            "![parameters](fig_parameters.png)",
            "",
        ]
    status = col(table, "status")
    failed = np.flatnonzero(status == FAILED)
    if failed.size:
        sample, controller, error = (col(table, k) for k in ("sample", "controller", "error"))
        lines += ["## Failed runs", "", "| sample | controller | error |", "|---:|---|---|"]
        lines += [
            f"| {sample[i]} | {NAMES[controller[i]]} | {str(error[i]).replace('|', '/')} |"
            for i in failed[:FAILURES_LISTED]
        ]
        if failed.size > FAILURES_LISTED:
            lines.append(f"\n… and {failed.size - FAILURES_LISTED} more (results.parquet).")
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path
