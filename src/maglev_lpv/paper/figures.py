"""The report's figures: the paper's Fig. 6 layout (nominal top, 1.6× bottom) per disturbance
direction, and the anti-windup comparison."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from maglev_lpv.cosim.run import Run  # noqa: E402

from .numbers import (  # noqa: E402
    DIRECTIONS,
    FIG6_THETA_AXIS_DEG,
    FIG6_TIME_AXIS_S,
    HIGH,
    NAMES,
    NOMINAL,
    RAMPS,
)

FIGURE_CONTROLLERS = {  # paper Fig. 6: colour per controller (the slewing H∞ one dashed)
    "hinf_pointing": ("#E8A317", "-"),
    "lpv": ("#4169E1", "-"),
    "switching": ("#D11ACF", "-"),
    "hinf_slewing": ("#7f7f7f", "--"),
}
AW_CONTROLLERS = ("lpv", "hinf_pointing")
SIGNALS = {
    "theta": ("θ [deg]", np.degrees),
    "tau_applied": ("τ applied [µN·m]", lambda x: 1e6 * x),
    "rho": ("ρ = |θ − θ_final| [deg]", np.degrees),
}
DPI = 150


def _panel(
    ax: plt.Axes, runs: dict[tuple[str, str], Run], scenario: str, signal: str, title: str
) -> None:
    ylabel, scale = SIGNALS[signal]
    first = next((r for (s, _), r in runs.items() if s == scenario), None)
    if first is not None and signal == "theta":
        tr = first.trajectory
        ax.plot(tr.time, np.degrees(tr.theta_ref), color="black", lw=1.0, label="reference")
    if first is not None and signal == "tau_applied":
        tau_max = 1e6 * first.scenario.plant_model().tau_max
        for y in (tau_max, -tau_max):
            ax.axhline(y, color="red", lw=0.8, ls=":")
    for controller, (color, style) in FIGURE_CONTROLLERS.items():
        run = runs.get((scenario, controller))
        if run is not None:
            tr = run.trajectory
            ax.plot(
                tr.time,
                scale(getattr(tr, signal)),
                color=color,
                ls=style,
                lw=1.1,
                label=NAMES[controller],
            )
    if signal == "theta":
        ax.set_ylim(*FIG6_THETA_AXIS_DEG)
    ax.set_xlim(*FIG6_TIME_AXIS_S)
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    ax.grid(True, ls=":", color="#999999")
    ax.legend(loc="lower right", fontsize=8)


def fig6(runs: dict[tuple[str, str], Run], out: Path, direction: str, signal: str) -> Path:
    """One signal of the Fig. 6 ramps in `direction` (θ on the paper's axes: 0–500 s,
    −35…270°), nominal disturbance on top, 1.6× below; out/fig_<signal>_<direction>.png."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for ax, case, label in zip(
        axes, (NOMINAL, HIGH), ("Nominal disturbance", "High disturbance (1.6×)"), strict=True
    ):
        _panel(ax, runs, RAMPS[case, direction], signal, f"{label}, {DIRECTIONS[direction]}")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    path = out / f"fig_{signal}_{direction}.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def anti_windup_figure(
    runs: dict[tuple[str, str], Run], out: Path, scenarios: list[str], suffix: str
) -> Path:
    """θ of each scenario without (solid) and with anti-windup (dotted) for the LPV and the
    pointing H∞ controller, one panel per scenario (θ axis clipped to −0.6…2× the slew);
    out/fig_anti_windup.png."""
    fig, axes = plt.subplots(len(scenarios), 1, figsize=(8, 3.2 * len(scenarios)), sharex=False)
    for ax, scenario in zip(np.atleast_1d(axes), scenarios, strict=True):
        first = next((r for (s, _), r in runs.items() if s == scenario), None)
        if first is not None:
            tr = first.trajectory
            ax.plot(tr.time, np.degrees(tr.theta_ref), color="black", lw=1.0, label="reference")
        if first is not None:  # the runs that wind up leave any useful axis: clip them
            final = math.degrees(first.scenario.reference.final)
            ax.set_ylim(-0.6 * final, 2.0 * final)
        for controller in AW_CONTROLLERS:
            color = FIGURE_CONTROLLERS[controller][0]
            for name, style, tag in (
                (scenario, "-", ""),
                (scenario + suffix, ":", ", anti-windup"),
            ):
                run = runs.get((name, controller))
                if run is not None:
                    ax.plot(
                        run.trajectory.time,
                        np.degrees(run.trajectory.theta),
                        color=color,
                        ls=style,
                        lw=1.1,
                        label=NAMES[controller] + tag,
                    )
        ax.set_title(scenario)
        ax.set_ylabel("θ [deg]")
        ax.grid(True, ls=":", color="#999999")
        ax.legend(loc="best", fontsize=7, ncol=2)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.tight_layout()
    path = out / "fig_anti_windup.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def study_scale_figure(rows: list[dict], out: Path, stop_s: float = 600.0) -> Path:
    """Time inside 1° [s] over the disturbance scale of the scale study's runs (`rows`: its
    campaign rows), one line per controller; a run never inside 1° is a cross at `stop_s`;
    out/fig_study_scale.png."""
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for i, (controller, (color, style)) in enumerate(FIGURE_CONTROLLERS.items()):
        pts = sorted(
            (r["scale"], r["t_settle_1deg_s"])
            for r in rows
            if r["controller"] == controller and r["status"] == "ok"
        )
        if not pts:
            continue
        x = np.array([p[0] for p in pts])
        t = np.array([np.nan if p[1] is None else p[1] for p in pts])
        ax.plot(x, t, color=color, ls=style, marker="o", ms=4, lw=1.1, label=NAMES[controller])
        never = np.isnan(t)
        # crosses of different controllers apart, so that none hides another
        ax.plot(x[never], np.full(never.sum(), stop_s + 8 * i), color=color, marker="x", ls="none")
    ax.axhline(stop_s, color="#999999", lw=0.8, ls=":")
    for scale in (1.0, 1.6):  # the paper's nominal and high disturbance
        ax.axvline(scale, color="#999999", lw=0.8, ls="--")
    ax.set_xlabel("disturbance scale s (τ_d opposing the slew)")
    ax.set_ylabel(f"inside 1° after [s] (× : never by {stop_s:g} s)")
    ax.grid(True, ls=":", color="#999999")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    path = out / "fig_study_scale.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
