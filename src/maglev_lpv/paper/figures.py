"""The report's figures in the layout of the paper's Fig. 6 (nominal top, 1.6× bottom)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..cosim.run import Run  # noqa: E402
from .numbers import HIGH, NOMINAL  # noqa: E402

FIGURE_CONTROLLERS = {  # paper Fig. 6: label and colour per controller
    "hinf_pointing": ("pointing H∞", "#E8A317"),
    "lpv": ("LPV", "#4169E1"),
    "switching": ("switching", "#D11ACF"),
}


def plot_figures(runs: dict[tuple[str, str], Run], out: Path) -> list[Path]:
    """PNG figures in the paper's Fig. 6 layout (nominal top, 1.6× bottom): θ, τ_applied, ρ."""
    signals = (
        ("theta", "θ [deg]", np.degrees, "fig_theta.png"),
        ("tau_applied", "τ applied [µN·m]", lambda x: 1e6 * x, "fig_torque.png"),
        ("rho", "ρ = |θ − θ_final| [deg]", np.degrees, "fig_rho.png"),
    )
    paths = []
    for signal, ylabel, scale, filename in signals:
        fig, axes = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        for ax, scenario, title in zip(
            axes, (NOMINAL, HIGH), ("Nominal disturbance", "High disturbance (1.6×)"), strict=True
        ):
            first = next((r for (s, _), r in runs.items() if s == scenario), None)
            if first is not None and signal == "theta":
                tr = first.trajectory
                ax.plot(tr.time, np.degrees(tr.theta_ref), color="black", lw=1.0, label="reference")
            if first is not None and signal == "tau_applied":
                tau_max = 1e6 * first.scenario.plant_model().tau_max
                for y in (tau_max, -tau_max):
                    ax.axhline(y, color="red", lw=0.8, ls=":")
            for controller, (label, color) in FIGURE_CONTROLLERS.items():
                run = runs.get((scenario, controller))
                if run is not None:
                    tr = run.trajectory
                    ax.plot(tr.time, scale(getattr(tr, signal)), color=color, lw=1.0, label=label)
            ax.set_title(title)
            ax.set_ylabel(ylabel)
            ax.grid(True, ls=":")
            ax.legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("time [s]")
        fig.tight_layout()
        path = out / filename
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths
