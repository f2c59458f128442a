"""Generalized plant of the four-block mixed-sensitivity problem, and its scaling.

Inputs  w1 (reference, r = R_eu w1), w2 (input disturbance, d = R_du w2), u = τ_cmd [N·m]
Outputs z1 = W_e R_eu⁻¹ e, z2 = W_u u, measurement y = e = r − θ [rad]
States  θ [rad], ω [rad/s], x_e (W_e state) [N·m], x_u (W_u state) [N·m·s]

w and z are torque-like, so γ is dimensionless. The SI realization spans 1e-7 … 1e4 and no SDP
solver copes with it; `Scaling` maps it to well-conditioned coordinates that leave γ unchanged:
x = T x̃ (T diagonal, one T for every grid point so the controller states stay consistent),
u = s_u ũ, y = s_y ỹ, and w = s_w w̃, z = s_w z̃ (one common factor keeps the z/w gain).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plant import MagLevPlant
from .weights import DesignPoint


@dataclass(frozen=True)
class GenPlant:
    """ẋ = A x + B1 w + B2 u,  z = C1 x + D11 w + D12 u,  y = C2 x + D21 w  (D22 = 0)."""

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    def ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Packed (A, [B1 B2], [C1; C2], [[D11 D12]; [D21 0]])."""
        B = np.hstack([self.B1, self.B2])
        C = np.vstack([self.C1, self.C2])
        D22 = np.zeros((self.C2.shape[0], self.B2.shape[1]))
        D = np.block([[self.D11, self.D12], [self.D21, D22]])
        return self.A, B, C, D

    def scaled(self, sc: Scaling) -> GenPlant:
        """The plant in the scaled coordinates of `sc` (same γ for every controller)."""
        t = sc.t
        return GenPlant(
            A=self.A * t[None, :] / t[:, None],
            B1=self.B1 * sc.s_w / t[:, None],
            B2=self.B2 * sc.s_u / t[:, None],
            C1=self.C1 * t[None, :] / sc.s_w,
            C2=self.C2 * t[None, :] / sc.s_y,
            D11=self.D11.copy(),
            D12=self.D12 * sc.s_u / sc.s_w,
            D21=self.D21 * sc.s_w / sc.s_y,
        )


@dataclass(frozen=True)
class Scaling:
    """x = diag(t) x̃, u = s_u ũ, y = s_y ỹ, w = s_w w̃, z = s_w z̃."""

    t: np.ndarray
    s_u: float
    s_y: float
    s_w: float

    def with_states(self, t: np.ndarray) -> Scaling:
        """Same signal scalings, new state scaling t."""
        return Scaling(np.asarray(t, dtype=float), self.s_u, self.s_y, self.s_w)

    def unscale_controller(
        self, AK: np.ndarray, BK: np.ndarray, CK: np.ndarray, DK: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Controller ũ = K̃ ỹ of the scaled plant → controller u = K y in SI units."""
        return AK, BK / self.s_y, CK * self.s_u, DK * self.s_u / self.s_y

    def scale_controller(
        self, AK: np.ndarray, BK: np.ndarray, CK: np.ndarray, DK: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Inverse of `unscale_controller`: SI controller → controller of the scaled plant."""
        return AK, BK * self.s_y, CK / self.s_u, DK * self.s_y / self.s_u


def generalized_plant(plant: MagLevPlant, w: DesignPoint) -> GenPlant:
    """SI realization of the weighted four-block plant G for the weights `w`."""
    Ae, Be, Ce, De = w.We_ss()
    Au, Bu, Cu, Du = w.Wu_ss()
    J = plant.J
    # states θ, ω, x_e, x_u. The W_e state is the low-frequency part of z1 itself (torque
    # units): ẋ_e = −ω_B A x_e + k e, z1 = x_e + e/(M R_eu), k = ω_B (1 − A/M)/R_eu.
    # (Of the realizations tried, this one lets the scaled SDP reproduce slycot's γ best.)
    k = Ce[0, 0] * Be[0, 0] / w.Reu
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
            [-k, 0.0, Ae[0, 0], 0.0],
            [0.0, 0.0, 0.0, Au[0, 0]],
        ]
    )
    B1 = np.array([[0.0, 0.0], [0.0, w.Rdu / J], [k * w.Reu, 0.0], [0.0, 0.0]])
    B2 = np.array([[0.0], [1.0 / J], [0.0], [Bu[0, 0]]])
    C1 = np.array([[-De[0, 0] / w.Reu, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, Cu[0, 0]]])
    D11 = np.array([[De[0, 0], 0.0], [0.0, 0.0]])
    D12 = np.array([[0.0], [Du[0, 0]]])
    C2 = np.array([[-1.0, 0.0, 0.0, 0.0]])
    D21 = np.array([[w.Reu, 0.0]])
    return GenPlant(A, B1, B2, C1, C2, D11, D12, D21)


def signal_scaling(plant: MagLevPlant, w: DesignPoint, n: int) -> Scaling:
    """Physical units: torques in τ_max, the measured error in R_eu·τ_max (both O(1))."""
    return Scaling(np.ones(n), s_u=plant.tau_max, s_y=w.Reu * plant.tau_max, s_w=plant.tau_max)


def osborne(
    systems: list[tuple[np.ndarray, np.ndarray, np.ndarray]], iterations: int = 100
) -> np.ndarray:
    """One diagonal state scaling t (x = diag(t) x̃) for all systems (A, B, C).

    Osborne iteration on the stacked matrices [[A, B], [C, ·]]: state i is scaled until the norms
    of its row (A, B) and its column (A, C), summed over all systems, agree. Inputs and outputs
    keep their units.
    """
    n = systems[0][0].shape[0]
    t = np.ones(n)
    for _ in range(iterations):
        worst = 0.0
        for i in range(n):
            row = col = 0.0
            for A, B, C in systems:
                a_row = np.delete(A[i, :] * t / t[i], i)
                a_col = np.delete(A[:, i] * t[i] / t, i)
                row += a_row @ a_row + (B[i, :] / t[i]) @ (B[i, :] / t[i])
                col += a_col @ a_col + (C[:, i] * t[i]) @ (C[:, i] * t[i])
            if row > 0 and col > 0:
                f = (row / col) ** 0.25
                t[i] *= f
                worst = max(worst, abs(np.log(f)))
        if worst < 1e-4:
            break
    return t


def osborne_state_scaling(plants: list[GenPlant], iterations: int = 100) -> np.ndarray:
    """One diagonal state scaling t for all (signal-scaled) generalized plants, by `osborne`."""
    return osborne([g.ss()[:3] for g in plants], iterations)
