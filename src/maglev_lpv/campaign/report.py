"""A campaign's summary: success rate per controller with a confidence interval, the robustness
map over the disturbance scale (per direction), metric distributions, success over every other
varied parameter, the failures; report.md and PNG figures in the paper figures' style."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
from scipy.stats import norm  # noqa: E402

from ..cosim.scenario import resolve_scenario  # noqa: E402
from ..interface import CONTROLLER_FMUS  # noqa: E402
from ..metadata import environment_line  # noqa: E402
from ..paper.figures import DPI, FIGURE_CONTROLLERS  # noqa: E402
from ..paper.numbers import HIGH, NAMES, PRINTED, RAMPS  # noqa: E402
from .results import BAND_KEY, FAILED  # noqa: E402
from .spec import Campaign  # noqa: E402

Z95 = float(norm.ppf(0.975))  # two-sided 95 % normal quantile
SCALE, SIGN = "plant.disturbance_scale", "plant.disturbance_sign"
MAX_LEVELS = 30  # a parameter with more distinct values (a random one) is binned ...
BINS = 10  # ... into this many equal bins
METRICS = {  # column → (label, unit)
    BAND_KEY: ("settling into the success band", "s"),
    "t_settle_0p1deg_s": ("settling into 0.1°", "s"),
    "overshoot_deg": ("overshoot", "deg"),
    "saturation_time_s": ("time saturated", "s"),
    "impulse_Ns": ("impulse", "N·s"),
}
DIRECTION_NAMES = {1.0: "τ_d as printed (+1)", -1.0: "τ_d opposing the slew (−1)"}
FAILURES_LISTED = 10


@functools.cache
def paper_high_scale() -> float:
    """The disturbance scale of the paper's high case: that of its shipped ramp scenario."""
    return resolve_scenario(RAMPS[(HIGH, PRINTED)]).disturbance_scale


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate k/n (95 % by default): (low, high)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _col(table: pa.Table, name: str) -> np.ndarray:
    """A column as a numpy array (None → nan for numbers)."""
    values = table.column(name).to_pylist()
    if pa.types.is_floating(table.schema.field(name).type):
        return np.array([np.nan if v is None else v for v in values], dtype=float)
    return np.array(values, dtype=object)


def _controllers(table: pa.Table) -> list[str]:
    """The controllers in the table, in the order of interface.CONTROLLER_FMUS."""
    present = set(table.column("controller").to_pylist())
    return [c for c in CONTROLLER_FMUS if c in present]


def _levels(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(level of each value, the levels, half their width): the distinct values (a grid;
    width 0), or BINS equal bins (levels = bin centres) for more than MAX_LEVELS."""
    distinct = np.unique(x)
    if distinct.size <= MAX_LEVELS:
        return x, distinct, 0.0
    edges = np.linspace(x.min(), x.max(), BINS + 1)
    index = np.clip(np.digitize(x, edges) - 1, 0, BINS - 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    return centres[index], centres, 0.5 * (edges[1] - edges[0])


def curves(table: pa.Table, x_name: str, where: np.ndarray | None = None) -> dict:
    """Per controller: (levels of x, success rate, median settling time into the band of the
    successful runs [s], runs) over the parameter `x_name`, for the rows in `where`."""
    x, levels, _ = _levels(_col(table, x_name).astype(float))
    ok = _col(table, "success").astype(bool)
    settle = _col(table, BAND_KEY)
    controller = _col(table, "controller")
    mask = np.ones(len(x), bool) if where is None else where
    out = {}
    for c in _controllers(table):
        rate, median, count = [], [], []
        for level in levels:
            sel = mask & (controller == c) & (x == level)
            count.append(int(sel.sum()))
            rate.append(ok[sel].mean() if sel.any() else np.nan)
            good = settle[sel & ok]
            median.append(float(np.median(good)) if good.size else np.nan)
        out[c] = (levels, np.array(rate), np.array(median), np.array(count))
    return out


def _directions(table: pa.Table, campaign: Campaign) -> dict[float, np.ndarray]:
    """Disturbance sign → rows with it (the base scenario's sign if it is not varied)."""
    if SIGN in table.column_names:
        sign = _col(table, SIGN).astype(float)
        return {s: sign == s for s in sorted(set(sign.tolist()), reverse=True)}
    return {campaign.base.disturbance_sign: np.ones(table.num_rows, bool)}


def _style(ax: plt.Axes) -> None:
    ax.grid(True, ls=":", color="#999999")
    ax.legend(loc="best", fontsize=8)


def _plot_curves(ax_rate: plt.Axes, ax_settle: plt.Axes | None, data: dict) -> None:
    for c, (levels, rate, median, _) in data.items():
        color, style = FIGURE_CONTROLLERS[c]
        ax_rate.plot(levels, 100 * rate, color=color, ls=style, lw=1.1, marker=".", label=NAMES[c])
        if ax_settle is not None:
            ax_settle.plot(
                levels, median, color=color, ls=style, lw=1.1, marker=".", label=NAMES[c]
            )
    ax_rate.set_ylim(-5, 105)
    ax_rate.set_ylabel("success [%]")


def robustness_map(table: pa.Table, campaign: Campaign, out: Path) -> Path:
    """Success rate and median settling time over the disturbance scale, per controller, one
    column per disturbance direction; out/fig_robustness_map.png."""
    directions = _directions(table, campaign)
    fig, axes = plt.subplots(
        2, len(directions), figsize=(6 * len(directions), 6.5), sharex=True, squeeze=False
    )
    for j, (sign, rows) in enumerate(directions.items()):
        _plot_curves(axes[0, j], axes[1, j], curves(table, SCALE, rows))
        axes[0, j].set_title(DIRECTION_NAMES.get(sign, f"sign {sign:g}"))
        axes[1, j].set_ylabel(f"settling into {campaign.success.band_deg:g}° [s] (median)")
        axes[1, j].set_xlabel("disturbance scale s")
        for ax in axes[:, j]:
            ax.axvline(paper_high_scale(), color="black", lw=0.8, ls=":")
            _style(ax)
    fig.tight_layout()
    path = out / "fig_robustness_map.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _varied(table: pa.Table, campaign: Campaign) -> list[str]:
    """The numeric parameters with more than one value, but the disturbance scale and sign."""
    names = []
    for p in campaign.parameters:
        if p.dtype in (float, int) and p.name not in (SCALE, SIGN):
            if np.unique(_col(table, p.name).astype(float)).size > 1:
                names.append(p.name)
    return names


def parameter_figure(table: pa.Table, names: list[str], out: Path) -> Path:
    """Success rate over each parameter in `names` (binned), per controller;
    out/fig_parameters.png."""
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.4 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        _plot_curves(ax, None, curves(table, name))
        ax.set_xlabel(name)
        _style(ax)
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    fig.tight_layout()
    path = out / "fig_parameters.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def metrics_figure(table: pa.Table, out: Path) -> Path:
    """Distribution of each metric per controller (box plots of the finished runs);
    out/fig_metrics.png."""
    controller = _col(table, "controller")
    names = _controllers(table)
    fig, axes = plt.subplots(1, len(METRICS), figsize=(3.2 * len(METRICS), 3.8))
    for ax, (key, (label, unit)) in zip(axes, METRICS.items(), strict=True):
        values = _col(table, key)
        data = [values[(controller == c) & np.isfinite(values)] for c in names]
        box = ax.boxplot(data, patch_artist=True, widths=0.6)
        for patch, c in zip(box["boxes"], names, strict=True):
            patch.set_facecolor(FIGURE_CONTROLLERS[c][0])
            patch.set_alpha(0.6)
        ax.set_xticks(range(1, len(names) + 1), [NAMES[c] for c in names], rotation=30)
        ax.set_title(f"{label} [{unit}]", fontsize=9)
        ax.grid(True, ls=":", color="#999999")
    fig.tight_layout()
    path = out / "fig_metrics.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _fmt(x: float, digits: int = 4) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def success_table(table: pa.Table) -> list[str]:
    """Markdown rows: runs, successes, rate with its 95 % Wilson interval, failures."""
    controller = _col(table, "controller")
    ok = _col(table, "success").astype(bool)
    failed = _col(table, "status") == FAILED
    lines = [
        "| controller | runs | succeeded | success rate | 95 % interval (Wilson) | failed runs |",
        "|---|---:|---:|---:|---|---:|",
    ]
    for c in _controllers(table):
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
    half = _levels(_col(table, SCALE).astype(float))[2]
    binned = f" (bins of ±{half:.3g}: their centres)" if half else ""
    lines = [
        f"| direction | controller | every run succeeds up to s ={binned} | first unsuccessful "
        f"at s = | success at s = {high:g} | settling at s = {high:g} [s] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for sign, rows in _directions(table, campaign).items():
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
    controller = _col(table, "controller")
    lines = [
        "| controller | metric | median | 5 % | 95 % | runs with a value |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for c in _controllers(table):
        for key, (label, unit) in METRICS.items():
            v = _col(table, key)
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
        f"{', '.join(sorted({k for k in _col(table, 'fmu_kind') if k})) or '—'}. "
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
    names = _varied(table, campaign)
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
    status = _col(table, "status")
    failed = np.flatnonzero(status == FAILED)
    if failed.size:
        sample, controller, error = (_col(table, k) for k in ("sample", "controller", "error"))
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
