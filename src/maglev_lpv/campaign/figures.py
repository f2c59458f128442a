"""A campaign's figures in the paper figures' style: the robustness map over the disturbance scale
(per direction), success over every other varied parameter, the metric distributions."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402

from ..paper.figures import DPI, FIGURE_CONTROLLERS  # noqa: E402
from ..paper.numbers import NAMES  # noqa: E402
from .spec import Campaign  # noqa: E402
from .stats import (  # noqa: E402
    DIRECTION_NAMES,
    METRICS,
    SCALE,
    by_direction,
    col,
    curves,
    paper_high_scale,
    table_controllers,
)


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
    directions = by_direction(table, campaign)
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
    controller = col(table, "controller")
    names = table_controllers(table)
    fig, axes = plt.subplots(1, len(METRICS), figsize=(3.2 * len(METRICS), 3.8))
    for ax, (key, (label, unit)) in zip(axes, METRICS.items(), strict=True):
        values = col(table, key)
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
