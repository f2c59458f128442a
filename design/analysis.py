"""Frozen-point loop analysis of L = P·K: four-block loop shapes, weight bounds, margins.

P(s) = 1/(J s²) from τ [N·m] to θ [rad]; K from e = r − θ [rad] to τ [N·m] (negative feedback
on θ, i.e. the positive-feedback LFT u = K y with y = e of design.genplant).

With e = S r − S P d and u = K S r − K S P d, r = R_eu w1, d = R_du w2, the weighted closed loop is

  F_l(G, K) = [[W_e S,          −W_e S P R_du/R_eu],
               [W_u K S R_eu,   −W_u K S P R_du   ]]          (paper eq. "mixedSens")

so ‖F_l‖∞ ≤ γ bounds every entry at every frequency:
  |S| ≤ γ/|W_e|,  |SP| ≤ γ R_eu/(R_du |W_e|),  |KS| ≤ γ/(R_eu |W_u|),  |KSP| ≤ γ/(R_du |W_u|).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import linalg
from scipy.optimize.elementwise import find_root

from .plant import SS, MagLevPlant
from .weights import DesignPoint

MARGIN_GRID = np.logspace(-5, 4, 2700)  # dense log grid for the margins [rad/s], 300/decade
BLOCKS = ("S", "SP", "KS", "KSP")


def freqresp(sys: SS, w: np.ndarray) -> np.ndarray:
    """Frequency response C (jωI − A)⁻¹ B + D of a state-space system, shape (len(w), ny, nu)."""
    A, B, C, D = (np.atleast_2d(np.asarray(x, dtype=float)) for x in sys)
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if A.size == 0:
        return np.broadcast_to(D.astype(complex), (w.size, *D.shape)).copy()
    sI = 1j * w[:, None, None] * np.eye(A.shape[0])
    return C @ np.linalg.solve(sI - A, np.broadcast_to(B, (w.size, *B.shape))) + D


def plant_response(plant: MagLevPlant, w: np.ndarray) -> np.ndarray:
    """P(jω) = 1/(J (jω)²) [rad/(N·m)], ω > 0 [rad/s]."""
    return 1.0 / (plant.J * (1j * np.asarray(w, dtype=float)) ** 2)


def controller_response(K: SS, w: np.ndarray) -> np.ndarray:
    """K(jω) [N·m/rad] of a SISO controller."""
    return freqresp(K, w)[:, 0, 0]


def loop_response(plant: MagLevPlant, K: SS, w: np.ndarray) -> np.ndarray:
    """Open loop L(jω) = P(jω) K(jω) (dimensionless)."""
    return plant_response(plant, w) * controller_response(K, w)


def four_block(plant: MagLevPlant, K: SS, w: np.ndarray) -> dict[str, np.ndarray]:
    """Complex responses S, SP [rad/(N·m)], KS [N·m/rad], KSP [-] at ω [rad/s]."""
    P, Kw = plant_response(plant, w), controller_response(K, w)
    S = 1.0 / (1.0 + P * Kw)
    return {"S": S, "SP": S * P, "KS": Kw * S, "KSP": Kw * S * P}


def weight_bounds(point: DesignPoint, gamma: float, w: np.ndarray) -> dict[str, np.ndarray]:
    """Upper bounds on |S|, |SP|, |KS|, |KSP| implied by ‖F_l(G, K)‖∞ ≤ γ (see module doc)."""
    We, Wu = np.abs(point.We(w)), np.abs(point.Wu(w))
    return {
        "S": gamma / We,
        "SP": gamma * point.Reu / (point.Rdu * We),
        "KS": gamma / (point.Reu * Wu),
        "KSP": gamma / (point.Rdu * Wu),
    }


def loop_shapes(
    plant: MagLevPlant, K: SS, point: DesignPoint, gamma: float, w: np.ndarray
) -> dict[str, np.ndarray]:
    """Magnitudes |S|, |SP|, |KS|, |KSP| and their bounds (keys 'S_bound', ...) at ω [rad/s]."""
    w = np.asarray(w, dtype=float)
    shapes = {"w": w}
    shapes.update({k: np.abs(v) for k, v in four_block(plant, K, w).items()})
    shapes.update({f"{k}_bound": v for k, v in weight_bounds(point, gamma, w).items()})
    return shapes


def feedback_poles(plant: MagLevPlant, K: SS) -> np.ndarray:
    """Poles of the loop θ = P τ, τ = K (r − θ) [1/s]."""
    Ap, Bp, Cp, _ = plant.linear_ss()
    AK, BK, CK, DK = K
    A = np.block([[Ap - Bp @ DK @ Cp, Bp @ CK], [-BK @ Cp, AK]])
    return np.linalg.eigvals(A)


@dataclass(frozen=True)
class SisoStack:
    """m SISO controllers K_i = (A_i, B_i, C_i, D_i) of one order n, for batched responses.

    sweep: every K_i at every ω at once, by back substitution in complex Schur coordinates of
    the balanced realization (fast; for locating crossings and peaks on a grid). at: K_i(jω) by
    solving with A_i itself, exactly as freqresp does (for the values that are reported).
    """

    A: np.ndarray  # (m, n, n)
    B: np.ndarray  # (m, n, 1)
    C: np.ndarray  # (m, 1, n)
    D: np.ndarray  # (m, 1, 1)
    T: np.ndarray  # (m, n, n) complex, upper triangular: A_i = S Z T_i Z* S⁻¹, S diagonal
    b: np.ndarray  # (m, n) complex: Z* S⁻¹ B_i
    c: np.ndarray  # (m, n) complex: C_i S Z

    @classmethod
    def of(cls, controllers: Sequence[SS]) -> SisoStack:
        """The stack of SISO controllers (A, B, C, D) of one order n (n = 0: static gains)."""
        A, B, C, D = (
            np.array([np.atleast_2d(np.asarray(K[i], dtype=float)) for K in controllers])
            for i in range(4)
        )
        m, n = len(controllers), A.shape[-1] if A.size else 0
        if n == 0:
            A, B, C = np.zeros((m, 0, 0)), np.zeros((m, 0, 1)), np.zeros((m, 1, 0))
            return cls(A, B, C, D, A.astype(complex), B[..., 0] + 0j, C[:, 0] + 0j)
        # balance [[A, B], [C, 0]] first (diagonal, powers of 2: exact): unbalanced, the Schur
        # form of a table entry was 8e-10 off in a phase crossing (LU on A: 5e-14)
        scale = np.array(
            [
                np.diag(linalg.matrix_balance(np.block([[a, b], [c, 0.0]]), permute=False)[1])
                for a, b, c in zip(A, B, C, strict=True)
            ]
        )[:, :n]
        Ab = A * scale[:, None, :] / scale[:, :, None]
        schur = [linalg.schur(a, output="complex") for a in Ab]
        T, Z = (np.array(f) for f in zip(*schur, strict=True))
        b = (np.conj(np.swapaxes(Z, 1, 2)) @ (B / scale[:, :, None]))[:, :, 0]
        c = ((C * scale[:, None, :]) @ Z)[:, 0, :]
        return cls(A, B, C, D, T, b, c)

    @property
    def size(self) -> int:
        return self.D.shape[0]

    def sweep(self, w: np.ndarray, chunk: int = 32) -> np.ndarray:
        """K_i(jω) [N·m/rad] of every controller at every ω [rad/s], shape (m, len(w)); `chunk`
        controllers at a time (400 at once: the temporaries alone took 0.2 s to page in)."""
        s = 1j * np.asarray(w, dtype=float)
        n = self.b.shape[-1]
        out = np.empty((self.size, s.size), dtype=complex)
        for start in range(0, self.size, chunk):
            rows = slice(start, start + chunk)
            T, b, c = self.T[rows, None], self.b[rows, None], self.c[rows, None]
            x: list[np.ndarray] = [np.empty(0)] * n
            for i in reversed(range(n)):
                acc = b[..., i]
                for j in range(i + 1, n):
                    acc = acc + T[..., i, j] * x[j]
                x[i] = acc / (s - T[..., i, i])
            out[rows] = self.D[rows, :, 0] + sum((c[..., i] * x[i] for i in range(n)), 0.0)
        return out

    def at(self, w: np.ndarray, index: np.ndarray) -> np.ndarray:
        """K_index[k](jω_k) [N·m/rad] for the equally long arrays w [rad/s] and index."""
        w, index = np.asarray(w, dtype=float), np.asarray(index, dtype=int)
        A, B, C, D = self.A[index], self.B[index], self.C[index], self.D[index]
        if A.shape[-1] == 0:
            return D[:, 0, 0] + 0j
        sI = 1j * w[:, None, None] * np.eye(A.shape[-1])
        return (C @ np.linalg.solve(sI - A, B) + D)[:, 0, 0]


def _refined(f: Callable[[np.ndarray, np.ndarray], np.ndarray], w: np.ndarray, cells) -> list:
    """Roots of f(ω, i) [rad/s] of controller i in the grid cells (i, k) = [w_k, w_k+1] where
    f changes sign, by Chandrupatla's bracketing method to full precision, all at once."""
    rows, cols = cells
    if rows.size == 0:
        return rows.astype(float)
    res = find_root(f, (w[cols], w[cols + 1]), args=(rows.astype(float),))
    if not np.all(res.success):
        raise ArithmeticError(f"margins: {np.sum(~res.success)} crossings did not converge")
    return res.x


def _sign_changes(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, k) of the grid cells where a row of v changes sign between columns k and k + 1."""
    return np.nonzero(np.sign(v[:, :-1]) * np.sign(v[:, 1:]) < 0)


def loop_margins(
    plant: MagLevPlant, controllers: Sequence[SS], w: np.ndarray = MARGIN_GRID
) -> list[dict]:
    """Crossing margins of each L_i = P K_i on the log grid w [rad/s], one sweep for all K_i.

    Phase crossings: Im L = 0 with Re L < 0; each gives GM_i = −20 log10 |L| [dB] (> 0: the
    loop gain may rise by GM_i, < 0: a lower gain margin, the gain may drop by |GM_i|).
    Gain crossings: |L| = 1; PM_i = 180° + ∠L wrapped to (−180°, 180°]. Every crossing between
    two grid frequencies is refined to full precision. Per controller: pm_deg (min PM_i), gm_db
    (min |GM_i|), gm_db_upper (min positive GM_i, inf if none), gm_db_lower (max negative GM_i,
    −inf if none), wc_rad_s (crossover of pm_deg), all the crossings in ascending ω and the peak
    sensitivity s_peak_db on the grid. The ω → 0 limit (∠L → −180° for a double integrator with
    finite K(0)) is no crossing.
    """
    w = np.asarray(w, dtype=float)
    stack = SisoStack.of(controllers)

    def L(x: np.ndarray, i: np.ndarray) -> np.ndarray:
        return plant_response(plant, x) * stack.at(x, i)

    Lw = plant_response(plant, w) * stack.sweep(w)  # the crossings and the peak sensitivity
    phase_cells, gain_cells = _sign_changes(Lw.imag), _sign_changes(np.log(np.abs(Lw)))
    x180 = _refined(lambda x, i: L(x, i).imag, w, phase_cells)
    xc = _refined(lambda x, i: np.log(np.abs(L(x, i))), w, gain_cells)
    L180, Lc = L(x180, phase_cells[0]), L(xc, gain_cells[0])
    keep = L180.real < 0
    gm = -20.0 * np.log10(np.abs(L180))
    pm = (np.degrees(np.angle(Lc)) + 360.0) % 360.0 - 180.0
    pm = np.where(pm <= -180.0, pm + 360.0, pm)
    # |S| at the sweep's peak and its neighbours, solved exactly
    k = np.clip(np.argmax(np.abs(1.0 / (1.0 + Lw)), axis=1)[:, None] + [-1, 0, 1], 0, w.size - 1)
    rows = np.repeat(np.arange(stack.size), 3)
    s_peak = np.max(np.abs(1.0 / (1.0 + L(w[k.ravel()], rows))).reshape(-1, 3), axis=1)
    out = []
    for i in range(stack.size):
        at180 = (phase_cells[0] == i) & keep
        atc = gain_cells[0] == i
        out.append(
            _summary(
                x180[at180].tolist(),
                gm[at180].tolist(),
                xc[atc].tolist(),
                pm[atc].tolist(),
                float(20.0 * np.log10(s_peak[i])),
            )
        )
    return out


def _summary(w180: list, gm: list, wc: list, pm: list, s_peak_db: float) -> dict:
    """The margins dict of loop_margins from one loop's crossings."""
    upper = [g for g in gm if g > 0]
    lower = [g for g in gm if g < 0]
    i_pm = int(np.argmin(pm)) if pm else None
    return {
        "pm_deg": pm[i_pm] if pm else math.inf,
        "wc_rad_s": wc[i_pm] if pm else math.nan,
        "gm_db": min((abs(g) for g in gm), default=math.inf),
        "gm_db_upper": min(upper, default=math.inf),
        "gm_db_lower": max(lower, default=-math.inf),
        "pm_all_deg": pm,
        "wc_all_rad_s": wc,
        "gm_all_db": gm,
        "w180_rad_s": w180,
        "s_peak_db": s_peak_db,
    }


def margins(plant: MagLevPlant, K: SS, w: np.ndarray = MARGIN_GRID) -> dict:
    """Gain and phase margins of L = P K from all crossings on the log grid w [rad/s]
    (loop_margins), closed-loop stability, and python-control's stability_margins for
    comparison (control_gm_db: its GM closest to 0 dB, control_pm_deg).
    """
    import control as ct  # here: the FMU builder imports this module for feedback_poles

    m = loop_margins(plant, [K], w)[0]
    poles = feedback_poles(plant, K)
    c_gm, c_pm, _sm, _wg, _wp, _ws = ct.stability_margins(ct.ss(*plant.linear_ss()) * ct.ss(*K))
    m.update(
        stable=bool(np.all(poles.real < 0)),
        max_pole_real=float(np.max(poles.real)),
        control_gm_db=float(20.0 * np.log10(c_gm)) if c_gm > 0 else -math.inf,
        control_pm_deg=float(c_pm),
    )
    return m
