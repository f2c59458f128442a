"""PNG figures of the design in the style of the paper (Agg backend, 150 dpi, dotted grids).

plot_weights:      W_e⁻¹ and W_u⁻¹R_eu⁻¹ at the pointing and slewing points (paper Fig. 3)
plot_loop_shapes:  |S|, |SP|, |KS|, |KSP| against the weight bounds, 2×2 (paper Fig. 4)
plot_margins:      GM and PM of a few LTI controllers vs the 6 dB / 45° requirement
plot_gamma_grid:   frozen-grid γ, LMI vs slycot
margins_vs_rho:    GM and PM of an LPV controller vs the pointing error (paper Fig. 5)
plot_gamma_lpv:    frozen γ over ρ vs the LPV γ and its certificate
plot_schedule:     scheduled weight parameters vs ρ, normalized and literal interpolation
render:            draw a list of such figures, in two processes where fork is available
"""

from __future__ import annotations

import functools
import math
import multiprocessing
import threading
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import BLOCKS, four_block, weight_bounds  # noqa: E402
from .background import run_shared, shared_counter  # noqa: E402
from .plant import NOMINAL_PLANT, SS, MagLevPlant  # noqa: E402
from .weights import DesignPoint, ScheduledWeights  # noqa: E402

DPI = 150
GM_REQ_DB = 6.0  # aerospace requirement on |GM| [dB]
PM_REQ_DEG = 45.0  # aerospace requirement on PM [deg]
FREQ = np.logspace(-4, 3, 800)  # frequency grid of the figures [rad/s]
WEIGHT_FREQ = np.logspace(-6, 3, 900)  # down to the ε floor of W_e⁻¹ below ω_B·ε [rad/s]
CURVE_COLORS = ("#9ecae1", "#4292c6", "#08519c", "#2ca02c", "#d62728")
BOUND_COLORS = ("#f4a300", "#800080", "#8c564b", "#7f7f7f")
REQ_STYLE = {"color": "#e06666", "lw": 1.5}

BLOCK_UNITS = {"S": "", "SP": " [dB rad/(N·m)]", "KS": " [dB N·m/rad]", "KSP": " [dB]"}


def _db(x: np.ndarray) -> np.ndarray:
    return 20.0 * np.log10(np.abs(x))


def _style(ax: plt.Axes) -> None:
    ax.grid(True, which="major", linestyle=":", color="0.45")
    ax.grid(True, which="minor", linestyle=":", color="0.8", linewidth=0.5)


def _subplots(nrows: int, ncols: int, figsize: tuple[float, float]) -> tuple[plt.Figure, Any]:
    """A figure of nrows × ncols axes, figsize [in], at the DPI it is saved with: tight_layout
    then measures the texts at that resolution and savefig draws them from the same caches
    (at the default 100 dpi every text was laid out twice)."""
    return plt.subplots(nrows, ncols, figsize=figsize, dpi=DPI)


def _save(fig: plt.Figure, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})  # lossless, faster to encode
    plt.close(fig)
    return path


def plot_weights(weights: ScheduledWeights, path: Path, w: np.ndarray = WEIGHT_FREQ) -> Path:
    """|W_e⁻¹| and |W_u⁻¹ R_eu⁻¹| [dB] at ρ_p (pointing) and ρ_a (slewing)."""
    fig, axes = _subplots(1, 2, (10, 4))
    points = (("pointing (ρ_p)", weights.pointing), ("slewing (ρ_a)", weights.slewing))
    for (label, p), color in zip(points, BOUND_COLORS, strict=False):
        axes[0].semilogx(w, _db(1.0 / p.We(w)), color=color, lw=1.5, label=label)
        axes[1].semilogx(w, _db(1.0 / (p.Wu(w) * p.Reu)), color=color, lw=1.5, label=label)
    axes[0].set_title("$W_e^{-1}$")
    axes[0].set_ylabel("$|W_e^{-1}|$ [dB]")
    axes[1].set_title("$W_u^{-1} R_{eu}^{-1}$")
    axes[1].set_ylabel("$|W_u^{-1} R_{eu}^{-1}|$ [dB N·m/rad]")
    for ax in axes:
        ax.set_xlabel("ω [rad/s]")
        _style(ax)
        ax.legend()
    return _save(fig, path)


Curve = tuple[str, SS, DesignPoint]
Bound = tuple[str, DesignPoint, float]


def plot_loop_shapes(
    curves: Sequence[Curve],
    path: Path,
    bounds: Sequence[Bound] | None = None,
    plant: MagLevPlant = NOMINAL_PLANT,
    w: np.ndarray = FREQ,
) -> Path:
    """|S|, |SP|, |KS|, |KSP| [dB] of each (label, K, point) against the weight bounds.

    bounds: (label, point, γ) whose bounds γ/|W_e| … (design.analysis.weight_bounds) are drawn;
    default: one per distinct curve point with γ = 1 (the desired loop shape itself).
    """
    if bounds is None:
        distinct = list(dict.fromkeys(point for _, _, point in curves))
        bounds = [(f"bound {i + 1}", p, 1.0) for i, p in enumerate(distinct)]
    fig, axes = _subplots(2, 2, (10, 7.5))
    for (label, K, _point), color in zip(curves, CURVE_COLORS, strict=False):
        resp = four_block(plant, K, w)
        for ax, key in zip(axes.flat, BLOCKS, strict=True):
            ax.semilogx(w, _db(resp[key]), color=color, lw=1.5, label=label)
    for (label, point, gamma), color in zip(bounds, BOUND_COLORS, strict=False):
        bnd = weight_bounds(point, gamma, w)
        for ax, key in zip(axes.flat, BLOCKS, strict=True):
            ax.semilogx(w, _db(bnd[key]), color=color, lw=1.25, ls="--", label=label)
    for ax, key in zip(axes.flat, BLOCKS, strict=True):
        ax.set_title(f"${key}$")
        ax.set_xlabel("ω [rad/s]")
        ax.set_ylabel(f"$|{key}|${BLOCK_UNITS[key] or ' [dB]'}")
        _style(ax)
    axes[0, 0].legend(fontsize=8)
    return _save(fig, path)


def plot_margins(margins: dict[str, dict], path: Path) -> Path:
    """GM (upper and lower) and PM of named controllers (design.analysis.margins dicts)."""
    names = list(margins)
    x = np.arange(len(names))
    fig, axes = _subplots(1, 2, (10, 4))
    for key, marker, label in (
        ("gm_db_upper", "^", "upper GM"),
        ("gm_db_lower", "v", "lower GM"),
    ):
        vals = [v if math.isfinite(v) else np.nan for v in (margins[n][key] for n in names)]
        axes[0].plot(x, vals, marker, ms=9, label=label)
        for xi, v in zip(x, vals, strict=True):
            axes[0].annotate(f"{v:.1f} dB", (xi, v), xytext=(9, -4), textcoords="offset points")
    pm = [margins[n]["pm_deg"] for n in names]
    axes[1].bar(x, pm, width=0.5, color=CURVE_COLORS[1])
    for xi, v in zip(x, pm, strict=True):
        axes[1].annotate(
            f"{v:.1f}°", (xi, v), xytext=(0, 3), textcoords="offset points", ha="center"
        )
    axes[0].axhline(-GM_REQ_DB, **REQ_STYLE)
    axes[0].axhline(GM_REQ_DB, **REQ_STYLE, label=f"requirement ±{GM_REQ_DB:g} dB")
    axes[1].axhline(PM_REQ_DEG, **REQ_STYLE, label=f"requirement {PM_REQ_DEG:g}°")
    axes[0].set_title("Gain Margin")
    axes[0].set_ylabel("Gain margin [dB]")
    axes[1].set_title("Phase Margin")
    axes[1].set_ylabel("Phase margin [deg]")
    axes[1].set_ylim(0, max(PM_REQ_DEG, *pm) + 15.0)
    for ax, loc in zip(axes, ("center right", "lower right"), strict=True):
        ax.set_xticks(x, names)
        ax.set_xlim(-0.75, len(names) - 0.25)
        _style(ax)
        ax.legend(loc=loc, fontsize=8)
    return _save(fig, path)


def plot_gamma_grid(
    rho_deg: Sequence[float], gamma_lmi: Sequence[float], gamma_ref: Sequence[float], path: Path
) -> Path:
    """Frozen-grid γ of the LMI synthesis and the slycot reference vs ρ [deg], and their ratio."""
    rho, g, ref = (np.asarray(x, dtype=float) for x in (rho_deg, gamma_lmi, gamma_ref))
    fig, axes = _subplots(1, 2, (10, 4))
    axes[0].plot(rho, ref, "o", mfc="none", color=BOUND_COLORS[1], label="slycot hinfsyn")
    axes[0].plot(rho, g, "x", color=CURVE_COLORS[2], label="LMI (cvxpy + Clarabel)")
    axes[0].set_ylabel("γ [-]")
    axes[0].set_title("Frozen-point optimal γ")
    axes[0].legend()
    axes[1].plot(rho, 100.0 * (g / ref - 1.0), "x", color=CURVE_COLORS[2])
    axes[1].set_ylabel("γ LMI / γ slycot − 1 [%]")
    axes[1].set_title("Relative difference")
    for ax in axes:
        ax.set_xlabel("ρ [deg]")
        _style(ax)
    return _save(fig, path)


def margins_vs_rho(
    rho_deg: Sequence[float], pm: Sequence[float], gm: np.ndarray | Sequence, path: Path
) -> Path:
    """GM [dB] and PM [deg] vs pointing error ρ [deg] (paper Fig. "Robustness margins").

    gm: shape (n,) or (n, k), e.g. columns (upper, lower); non-finite values are not drawn.
    """
    rho = np.asarray(rho_deg, dtype=float)
    gm = np.asarray(gm, dtype=float).reshape(rho.size, -1)
    gm = np.where(np.isfinite(gm), gm, np.nan)
    ms = 6 if rho.size <= 50 else 3
    fig, axes = _subplots(1, 2, (10, 4))
    for col in gm.T:
        axes[0].plot(rho, col, "x", ms=ms, color=CURVE_COLORS[2])
    axes[1].plot(rho, pm, "x", ms=ms, color=CURVE_COLORS[2], label="frozen-ρ margin")
    axes[0].axhline(GM_REQ_DB, **REQ_STYLE, label=f"requirement ±{GM_REQ_DB:g} dB")
    axes[0].axhline(-GM_REQ_DB, **REQ_STYLE)
    axes[1].axhline(PM_REQ_DEG, **REQ_STYLE, label=f"requirement {PM_REQ_DEG:g}°")
    axes[0].set_title("Gain Margin")
    axes[0].set_ylabel("Gain margin [dB]")
    axes[1].set_title("Phase Margin")
    axes[1].set_ylabel("Phase margin [deg]")
    axes[1].set_ylim(0, max(60.0, float(np.nanmax(pm)) + 5.0))
    for ax, loc in zip(axes, ("center right", "lower right"), strict=True):
        ax.set_xlabel("Pointing error ρ [deg]")
        ax.set_xlim(0, 180)
        _style(ax)
        ax.legend(loc=loc, fontsize=8)
    return _save(fig, path)


def _params(weights: ScheduledWeights, key: str | None, rho: np.ndarray) -> np.ndarray:
    """Weight parameter `key` at each ρ [rad] (SI), as ScheduledWeights.at blends it, or the
    blend factor σ(ρ) for key None."""
    sigma = np.array([weights.blend(r) for r in rho])
    if key is None:
        return sigma
    p, a = getattr(weights.pointing, key), getattr(weights.slewing, key)
    return p + sigma * (a - p)


def plot_schedule(weights: ScheduledWeights, path: Path, grid_points: int = 20) -> Path:
    """σ(ρ), R_eu, ω_B and A = ε vs ρ [deg] for the normalized and the literal interpolation."""
    rho = np.linspace(weights.rho_p, weights.rho_a, 500)
    grid = weights.grid(grid_points)
    variants = [replace(weights, interpolation=k) for k in ("normalized", "literal")]
    panels = (
        ("σ(ρ)", None, "blend factor σ [-]"),
        ("$R_{eu}$", "Reu", "$R_{eu}$ [rad/(N·m)]"),
        ("$ω_B$", "wB", "$ω_B$ [rad/s]"),
        ("$A = ε$", "A", "A = ε [-]"),
    )
    fig, axes = _subplots(2, 2, (10, 7))
    for ax, (title, key, ylabel) in zip(axes.flat, panels, strict=True):
        for sw, ls, color in zip(variants, ("-", "--"), CURVE_COLORS[1:3], strict=True):
            label = f"{sw.interpolation} (k = {sw.steepness:g}/rad)"
            ax.plot(np.degrees(rho), _params(sw, key, rho), ls, color=color, lw=1.5, label=label)
            ax.plot(np.degrees(grid), _params(sw, key, grid), ".", color=color, ms=5)
        ends = (
            (0.0, 1.0)
            if key is None
            else (getattr(weights.pointing, key), getattr(weights.slewing, key))
        )
        for end in ends:
            ax.axhline(end, color="0.3", lw=0.8, ls=":")
        ax.plot(
            np.degrees([weights.rho_p, weights.rho_a]),
            ends,
            "ko",
            mfc="none",
            ms=8,
            label="design points",
        )
        if key == "A":
            ax.set_yscale("log")  # ε spans two decades; the literal miss at ρ_p is a factor ~5
        ax.set_title(title)
        ax.set_xlabel("ρ [deg]")
        ax.set_ylabel(ylabel)
        _style(ax)
    axes[0, 0].legend(fontsize=8)
    return _save(fig, path)


def plot_gamma_lpv(
    rho_deg: Sequence[float],
    frozen_opt: Sequence[float],
    dense_rho_deg: Sequence[float],
    dense_norm: Sequence[float],
    gamma_lpv: float,
    certificate: float | None,
    path: Path,
) -> Path:
    """γ over ρ: frozen LTI optima (lower bound), frozen norms with the LPV table, LPV γ."""
    fig, ax = _subplots(1, 1, (7, 4))
    ax.plot(rho_deg, frozen_opt, "o", mfc="none", color=BOUND_COLORS[1], label="frozen LTI optimum")
    ax.plot(dense_rho_deg, dense_norm, "-", color=CURVE_COLORS[2], label="frozen ‖F_l(G,K_LPV)‖∞")
    ax.axhline(gamma_lpv, color=CURVE_COLORS[4], ls="--", label=f"LPV γ = {gamma_lpv:.3f}")
    if certificate is not None:
        ax.axhline(
            certificate, color=BOUND_COLORS[0], ls=":", label=f"certificate {certificate:.3f}"
        )
    ax.set_xlabel("Pointing error ρ [deg]")
    ax.set_ylabel("γ [-]")
    ax.set_xlim(0, 180)
    ax.set_title("Performance level over the scheduling domain")
    ax.legend(fontsize=8)
    _style(ax)
    return _save(fig, path)


Job = Callable[[], Path]  # one figure: draws, saves and returns its PNG path


def job_path(job: functools.partial) -> Path:
    """The PNG path a figure job (a functools.partial of a plot function) writes."""
    paths = [a for a in (*job.args, *job.keywords.values()) if isinstance(a, Path)]
    if len(paths) != 1:
        raise ValueError(f"figure job {job.func.__name__}: expected one Path argument")
    return paths[0]


def _child(jobs: Sequence[Job], counter: Any, conn: Any) -> None:
    """Forked helper of render: its share of the jobs, the paths (or the exception) sent back."""
    try:
        conn.send(run_shared(jobs, counter))
    except BaseException as exc:  # noqa: BLE001  (re-raised in the parent)
        conn.send(exc)
    finally:
        conn.close()


def render(jobs: Sequence[Job]) -> list[Path]:
    """Draw the independent figure `jobs`; their paths in the order of `jobs`.

    Matplotlib keeps one core busy per figure: with fork available and no other thread running
    (forking a threaded process may deadlock the child), a forked child and this process each
    take the next job in list order until none is left (put the slow ones first); otherwise
    this process draws them one after the other.
    """
    if (
        len(jobs) < 2
        or "fork" not in multiprocessing.get_all_start_methods()
        or threading.active_count() > 1
    ):
        return [job() for job in jobs]
    ctx = multiprocessing.get_context("fork")
    counter = shared_counter()
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(jobs, counter, send), daemon=True)
    child.start()
    send.close()
    try:
        done = run_shared(jobs, counter)
        theirs = receive.recv()
    finally:
        receive.close()
        child.join()
    if isinstance(theirs, BaseException):
        raise theirs
    done.update(theirs)
    return [done[k] for k in range(len(jobs))]
