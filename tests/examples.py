"""Hand-made controller tables for the tests (not the paper's designs)."""

from __future__ import annotations

import numpy as np
from scipy.signal import tf2ss

from maglev_lpv.design.artifacts import ControllerTable


def lead_lag_pi(J: float, wc: float) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of K(s) = k (s + wc/3)/(s + 3 wc) · (s + wc/10)/s for 1/(J s²).

    Crossover near wc [rad/s], ~55° phase lead, integral action against the constant disturbance;
    k = 3 J wc² [N·m/rad] makes |K P(j wc)| ≈ 1. Controllable canonical form (same structure for
    any wc, so tables over wc interpolate smoothly).
    """
    k = 3 * J * wc**2
    num = k * np.polymul([1, wc / 3], [1, wc / 10])
    den = np.polymul([1, 3 * wc], [1, 0])
    return tf2ss(num, den)


def lead_lag_table(J: float = 0.006, wc: float = 0.2, name: str = "lead_lag") -> ControllerTable:
    """An LTI controller table (one ρ entry) from lead_lag_pi."""
    A, B, C, D = lead_lag_pi(J, wc)
    return ControllerTable(name, 1.0, [0.0], [A], [B], [C], [D])


def scheduled_table(
    J: float = 0.006,
    wc_pointing: float = 0.2,
    wc_slewing: float = 0.1,
    points: int = 5,
    rho_max: float = np.pi,
    name: str = "lpv",
) -> ControllerTable:
    """A ρ-scheduled table: lead_lag_pi with wc going linearly from wc_pointing at ρ = 0 to
    wc_slewing at ρ = rho_max [rad]."""
    rho = np.linspace(0.0, rho_max, points)
    mats = [lead_lag_pi(J, wc) for wc in np.linspace(wc_pointing, wc_slewing, points)]
    return ControllerTable(name, 1.0, rho, *(np.array(m) for m in zip(*mats, strict=True)))
