"""The closed loop simulated without FMUs (scipy): the independent check of the co-simulation.

Plant: J θ̈ = sat(τ_cmd) + σ·s·(τ_d0 + τ_d1 sin θ), integrated with DOP853 at tight tolerances
over each communication step, the torque held constant over the step (zero-order hold).
Controller: the continuous-time controller of its JSON file, discretized exactly (ZOH) at the
communication step h, with the timing of the controller FMUs as the master uses them (see
cosim.master): sampled at t_k with e_k = θ_ref(t_k) − θ(t_k),
    x_k+1 = A_d x_k + B_d e_k,   τ_k = C x_k+1 + D e_k   (τ_k held on [t_k, t_k + h)),
for a scheduled table with (A, B, C, D) interpolated at ρ_k = |θ_k − θ_final| (wrapped to [0, π],
clipped to the table) before the discretization (ρ_k = |θ_ref(t_k) − θ_final| when scheduled on
the reference). SwitchedController mirrors the switching baseline of the controller FMUs.
Anti-windup as the controller FMUs document it: when |τ_k| > τ_max and the change of the slowest
real controller mode pushes τ_k further out, that change is dropped; the projector onto the mode
is computed here independently (scipy's left and right eigenvectors).
Sensor model of the controller FMUs (SensedLaw): the law sees θ_m(k) = θ(t_k−d) + bias + σ·n_k,
n_k from the same counter-based splitmix64/Box–Muller stream, computed here with numpy.
"""

from __future__ import annotations

import collections
import math
from typing import Protocol

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import eig, expm

from maglev_lpv.design.artifacts import ControllerTable, interpolate
from maglev_lpv.design.plant import MagLevPlant
from maglev_lpv.interface import SENSOR_PARAMETERS

from .scenario import Scenario
from .trajectory import Trajectory


def scheduling(theta: float, theta_final: float) -> float:
    """ρ = |θ − θ_final| wrapped to [0, π] [rad]."""
    d = (theta - theta_final) % (2 * math.pi)
    return min(d, 2 * math.pi - d)


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization (A_d, B_d) of ẋ = A x + B u at step h [s]."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


def slow_mode_projector(A: np.ndarray) -> np.ndarray:
    """Π = v wᴴ/(wᴴ v) for the eigenvalue of A with the largest real part (v right, w left
    eigenvector); zero if that eigenvalue is complex or repeated."""
    lam, left, right = eig(A, left=True, right=True)
    i = int(np.argmax(lam.real))
    size = max(abs(lam[i]), 1e-300)
    others = np.delete(lam, i)
    if abs(lam[i].imag) > 1e-9 * size or (
        others.size and np.min(abs(others - lam[i])) < 1e-6 * size
    ):
        return np.zeros_like(A)
    v, w = right[:, i], left[:, i].conj()
    return np.real(np.outer(v, w) / (w @ v))


class ControlLaw(Protocol):
    """A sampled controller with the controller FMUs' interface."""

    def reset(self) -> None:
        """Back to the initial (zero) state."""

    def step(self, theta_ref: float, theta_final: float, theta: float) -> tuple[float, float]:
        """Sample at t_k [rad]; return (τ_cmd held on [t_k, t_k + h) [N·m], ρ_k [rad])."""


class SampledController:
    """A controller table discretized by ZOH at step h [s]; ρ-scheduled if the table has a grid.

    tau_max [N·m]: the anti-windup's limit (None: no anti-windup); on_reference: ρ from θ_ref
    instead of the measured θ.
    """

    def __init__(
        self,
        table: ControllerTable,
        h: float,
        tau_max: float | None = None,
        on_reference: bool = False,
    ) -> None:
        self.table, self.h, self.tau_max, self.on_reference = table, h, tau_max, on_reference
        self.scheduled = table.rho.size > 1
        if not self.scheduled:
            self.Ad, self.Bd = zoh(table.A[0], table.B[0], h)
        self.P = np.array([slow_mode_projector(A) for A in table.A])
        self.x = np.zeros(table.A.shape[1])

    def clip(self, rho: float) -> float:
        """ρ clipped to the table's range [rad] (unchanged for an LTI table)."""
        return float(np.clip(rho, self.table.rho[0], self.table.rho[-1])) if self.scheduled else rho

    def reset(self) -> None:
        """Zero the controller state."""
        self.x[:] = 0.0

    def advance(self, e: float, rho: float) -> float:
        """x ← A_d x + B_d e, return τ = C x + D e (matrices at ρ) [N·m]."""
        if self.scheduled:
            A, B, C, D = self.table.at(rho)
            Ad, Bd = zoh(A, B, self.h)
        else:
            Ad, Bd, C, D = self.Ad, self.Bd, self.table.C[0], self.table.D[0]
        x = Ad @ self.x + Bd[:, 0] * e
        tau = float(C[0] @ x + D[0, 0] * e)
        if self.tau_max is not None and abs(tau) > self.tau_max:
            (P,) = interpolate(self.table.rho, (self.P,), rho)
            slow = P @ (x - self.x)
            if float(C[0] @ slow) * tau > 0:
                x = x - slow
                tau = float(C[0] @ x + D[0, 0] * e)
        self.x = x
        return tau

    def step(self, theta_ref: float, theta_final: float, theta: float) -> tuple[float, float]:
        """One sample at t_k: (τ_k, ρ_k) with the timing of the module docstring."""
        rho = scheduling(theta_ref if self.on_reference else theta, theta_final)
        return self.advance(theta_ref - theta, rho), self.clip(rho)


class SwitchedController:
    """The switching baseline: slewing controller, pointing controller when ρ < rho_switch.

    Back to slewing when ρ > rho_switch + rho_hysteresis; the initial mode is pointing if
    ρ_0 < rho_switch. Only the active controller's state evolves; at a switch the incoming state is
    the minimum-norm x with C x + D e = τ of the previous sample (bumpless) or zero. ρ unclipped.
    """

    def __init__(
        self,
        slewing: ControllerTable,
        pointing: ControllerTable,
        h: float,
        rho_switch: float,
        rho_hysteresis: float,
        bumpless: bool = True,
        tau_max: float | None = None,
    ) -> None:
        self.laws = (
            SampledController(slewing, h, tau_max),
            SampledController(pointing, h, tau_max),
        )
        self.rho_switch, self.rho_hysteresis, self.bumpless = rho_switch, rho_hysteresis, bumpless
        self.mode: int | None = None  # 0 slewing, 1 pointing; None before the first sample
        self.tau = 0.0

    def reset(self) -> None:
        """Zero both states; the mode is chosen again at the first sample."""
        for law in self.laws:
            law.reset()
        self.mode = None

    def step(self, theta_ref: float, theta_final: float, theta: float) -> tuple[float, float]:
        """One sample at t_k: switch on ρ_k, then (τ_k, ρ_k) of the active controller."""
        rho, e = scheduling(theta, theta_final), theta_ref - theta
        if self.mode is None:  # initialization: x = 0, τ = D e
            self.mode = 1 if rho < self.rho_switch else 0
            self.tau = float(self.laws[self.mode].table.at(rho)[3][0, 0] * e)
        mode = self.mode
        if mode == 0 and rho < self.rho_switch:
            mode = 1
        elif mode == 1 and rho > self.rho_switch + self.rho_hysteresis:
            mode = 0
        if mode != self.mode:
            law = self.laws[mode]
            _, _, C, D = law.table.at(rho)
            c = C[0]
            cc = float(c @ c)
            law.x = c * (self.tau - D[0, 0] * e) / cc if self.bumpless and cc > 0 else 0.0 * c
            self.mode = mode
        self.tau = self.laws[mode].advance(e, rho)
        return self.tau, rho


def sensor_noise(seed: int, first: int, count: int) -> np.ndarray:
    """Samples n_first … n_first+count−1 of the sensors' N(0, 1) noise from `seed`: Box–Muller on
    outputs 2k+1 and 2k+2 of the splitmix64 stream seeded with `seed` (uint64 wrap-around)."""
    m = np.arange(2 * first + 1, 2 * (first + count) + 1, dtype=np.uint64)
    z = np.uint64(seed) + m * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z ^= z >> np.uint64(31)
    u = ((z >> np.uint64(11)).astype(float) + 0.5) * 2.0**-53
    return np.sqrt(-2.0 * np.log(u[0::2])) * np.cos(2.0 * math.pi * u[1::2])


class SensedLaw:
    """A control law behind the controller FMUs' attitude sensor: sample k gets
    θ_m = θ(t_k−delay) + bias + noise·n_k [rad] (θ(t_i) for i < 0: the first sample's θ)."""

    CHUNK = 4096  # noise samples computed at a time

    def __init__(self, law: ControlLaw, bias: float, noise: float, seed: int, delay: int) -> None:
        self.law, self.bias, self.noise, self.seed, self.delay = law, bias, noise, seed, delay
        self.reset()

    def reset(self) -> None:
        """Reset the law; empty the delay line; back to noise sample 0."""
        self.law.reset()
        self.line: collections.deque[float] | None = None
        self.k = 0
        self.samples = np.zeros(0)

    def measure(self, theta: float) -> float:
        """θ_m [rad] of this sample from the true θ [rad]."""
        if self.line is None:
            self.line = collections.deque([theta] * (self.delay + 1), maxlen=self.delay + 1)
        self.line.append(theta)
        theta_m = self.line[0] + self.bias
        if self.noise != 0.0:
            if self.k % self.CHUNK == 0:
                self.samples = sensor_noise(self.seed, self.k, self.CHUNK)
            theta_m += self.noise * float(self.samples[self.k % self.CHUNK])
        self.k += 1
        return theta_m

    def step(self, theta_ref: float, theta_final: float, theta: float) -> tuple[float, float]:
        """The law's (τ_k, ρ_k) from the measured attitude."""
        return self.law.step(theta_ref, theta_final, self.measure(theta))


def plant_step(
    plant: MagLevPlant, theta: float, omega: float, tau: float, h: float
) -> tuple[float, float]:
    """Integrate the plant over one step h [s] with the applied torque τ [N·m] held constant."""

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        return [y[1], (tau + plant.disturbance(y[0])) / plant.J]

    sol = solve_ivp(rhs, (0.0, h), [theta, omega], method="DOP853", rtol=1e-12, atol=1e-15)
    return float(sol.y[0, -1]), float(sol.y[1, -1])


def simulate_inprocess(scenario: Scenario, law: ControlLaw) -> Trajectory:
    """Simulate the scenario's closed loop with `law` (reset first); rows at t_k = k·h, k = 0..N."""
    plant, h, ref = scenario.plant_model(), scenario.step, scenario.reference
    n = scenario.n_steps + 1
    tr = Trajectory.empty(n)
    tr.time[:] = np.arange(n) * h
    tr.theta_ref[:] = ref.theta_ref(tr.time)
    theta, omega = scenario.theta0, scenario.omega0
    law.reset()
    for k in range(n):
        tau_cmd, rho = law.step(tr.theta_ref[k], ref.final, theta)
        tau = float(plant.saturate(tau_cmd))
        tr.theta[k], tr.omega[k], tr.rho[k] = theta, omega, rho
        tr.tau_cmd[k], tr.tau_applied[k] = tau_cmd, tau
        tr.tau_dist[k] = plant.disturbance(theta)
        if k < n - 1:
            theta, omega = plant_step(plant, theta, omega, tau, h)
    return tr


def control_law(
    controller: str,
    tables: dict[str, ControllerTable],
    h: float,
    parameters: dict[str, float | bool] | None = None,
) -> ControlLaw:
    """The in-process law of a scenario controller name ("lpv", "hinf_pointing", "hinf_slewing",
    "switching") from the tables by name, with the controller FMU's parameters: anti_windup and
    tau_max [N·m], schedule (LPV: 0 measured θ, 1 reference), rho_switch, rho_hysteresis [rad]
    and bumpless (switching, then required), and the sensor (sensor_bias, sensor_noise [rad],
    sensor_seed, sensor_delay [steps]; the law behind a SensedLaw if any is given)."""
    p = parameters or {}
    tau_max = float(p["tau_max"]) if p.get("anti_windup") else None
    law: ControlLaw
    if controller != "switching":
        law = SampledController(tables[controller], h, tau_max, int(p.get("schedule", 0)) == 1)
    else:
        law = SwitchedController(
            tables["hinf_slewing"],
            tables["hinf_pointing"],
            h,
            float(p["rho_switch"]),
            float(p["rho_hysteresis"]),
            bool(p.get("bumpless", True)),
            tau_max,
        )
    sensor = {k: p[k] for k in SENSOR_PARAMETERS if k in p}
    if not sensor:
        return law
    return SensedLaw(
        law,
        float(sensor.get("sensor_bias", 0.0)),
        float(sensor.get("sensor_noise", 0.0)),
        int(sensor.get("sensor_seed", 0)),
        int(sensor.get("sensor_delay", 0)),
    )
