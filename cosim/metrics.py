"""Per-run metrics as the paper reports them (times in s, angles in deg)."""

from __future__ import annotations

import math

import numpy as np

from maglev_lpv.design.plant import LEVER_ARM_M

from .trajectory import Trajectory

METRIC_KEYS = (
    "t_first_reach_s",
    "t_settle_1deg_s",
    "t_settle_0p1deg_s",
    "overshoot_deg",
    "overshoot_pct",
    "saturation_time_s",
    "impulse_Ns",
    "final_error_deg",
)


def first_reach_time(
    time: np.ndarray, theta: np.ndarray, theta_start: float, theta_final: float
) -> float | None:
    """First time [s] θ reaches θ_final coming from θ_start (linear between samples); None if never.

    None also for a zero slew (θ_start = θ_final), where "reaching" has no meaning.
    """
    if theta_final == theta_start:
        return None
    progress = (theta - theta_final) * math.copysign(1.0, theta_final - theta_start)
    hit = np.flatnonzero(progress >= 0)
    if hit.size == 0:
        return None
    i = int(hit[0])
    if i == 0:
        return float(time[0])
    p0, p1 = progress[i - 1], progress[i]
    return float(time[i - 1] + (time[i] - time[i - 1]) * (-p0) / (p1 - p0))


def settle_time(time: np.ndarray, error: np.ndarray, band: float) -> float | None:
    """Time [s] after which |error| stays ≤ band until the end (linear between samples).

    None if the last sample is outside the band; time[0] if it never leaves the band.
    """
    outside = np.flatnonzero(np.abs(error) > band)
    if outside.size == 0:
        return float(time[0])
    i = int(outside[-1])
    if i == time.size - 1:
        return None
    e0, e1 = abs(error[i]), abs(error[i + 1])
    return float(time[i] + (time[i + 1] - time[i]) * (e0 - band) / (e0 - e1))


def overshoot(
    theta: np.ndarray, theta_start: float, theta_final: float
) -> tuple[float, float | None]:
    """Maximum overshoot beyond θ_final: (deg, % of the slew).

    For a zero slew: (max |θ − θ_final| in deg, None).
    """
    slew = theta_final - theta_start
    if slew == 0:
        return math.degrees(float(np.max(np.abs(theta - theta_final)))), None
    beyond = max(0.0, float(np.max((theta - theta_final) * math.copysign(1.0, slew))))
    return math.degrees(beyond), 100.0 * beyond / abs(slew)


def compute_metrics(
    traj: Trajectory,
    theta_start: float,
    theta_final: float,
    tau_max: float,
    lever_arm: float = LEVER_ARM_M,
) -> dict[str, float | None]:
    """All metrics of one run (keys METRIC_KEYS).

    traj: the run; theta_start, theta_final: slew start and end [rad]; tau_max: thruster limit
    [N·m]; lever_arm: thruster lever arm [m]. Row k's torque is held over [t_k, t_k+1) (zero-order
    hold), so the integrals over [t_0, t_end] are sums over the rows but the last.
    Saturation: |τ_cmd| > τ_max. Impulse: ∫|τ_applied| dt / lever arm [N·s] (propellant proxy).
    Final error: θ − θ_final at the last sample [deg], signed.
    """
    dt = np.diff(traj.time)
    error = traj.theta - theta_final
    over_deg, over_pct = overshoot(traj.theta, theta_start, theta_final)
    return {
        "t_first_reach_s": first_reach_time(traj.time, traj.theta, theta_start, theta_final),
        "t_settle_1deg_s": settle_time(traj.time, error, math.radians(1.0)),
        "t_settle_0p1deg_s": settle_time(traj.time, error, math.radians(0.1)),
        "overshoot_deg": over_deg,
        "overshoot_pct": over_pct,
        "saturation_time_s": float(np.sum(dt[np.abs(traj.tau_cmd[:-1]) > tau_max])),
        "impulse_Ns": float(np.sum(np.abs(traj.tau_applied[:-1]) * dt)) / lever_arm,
        "final_error_deg": math.degrees(float(error[-1])),
    }


def saturation_intervals(traj: Trajectory, tau_max: float) -> list[tuple[float, float]]:
    """Intervals [start, end) [s] in which |τ_cmd| > τ_max (zero-order hold per row)."""
    sat = np.abs(traj.tau_cmd[:-1]) > tau_max
    edges = np.diff(np.concatenate(([0], sat.astype(int), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(traj.time[a]), float(traj.time[b])) for a, b in zip(starts, ends, strict=True)]
