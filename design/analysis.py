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
from collections.abc import Callable

import control as ct
import numpy as np
from scipy.optimize import brentq

from .hinf import SS
from .plant import MagLevPlant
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


def _crossings(f: Callable[[float], float], w: np.ndarray, v: np.ndarray) -> list[float]:
    """Roots of the real f(ω) between the sign changes of its values v = f(w) on the grid w
    (brentq)."""
    idx = np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]
    return [brentq(f, w[i], w[i + 1], xtol=1e-14 * w[i], rtol=1e-12) for i in idx]


def margins(plant: MagLevPlant, K: SS, w: np.ndarray = MARGIN_GRID) -> dict:
    """Gain and phase margins of L = P K from all crossings on the log grid w [rad/s].

    Phase crossings: Im L = 0 with Re L < 0; each gives GM_i = −20 log10 |L| [dB] (> 0: the
    loop gain may rise by GM_i, < 0: a lower gain margin, the gain may drop by |GM_i|).
    Gain crossings: |L| = 1; PM_i = 180° + ∠L wrapped to (−180°, 180°].
    Returns pm_deg (min PM_i), gm_db (min |GM_i|), gm_db_upper (min positive GM_i, inf if none),
    gm_db_lower (max negative GM_i, −inf if none), wc_rad_s (crossover of pm_deg), all the
    crossings, the peak sensitivity s_peak_db, closed-loop stability, and python-control's
    stability_margins for comparison (control_gm_db: its GM closest to 0 dB, control_pm_deg).
    The ω → 0 limit (∠L → −180° for a double integrator with finite K(0)) is no crossing.
    """
    w = np.asarray(w, dtype=float)

    AK, BK, CK, DK = (np.atleast_2d(np.asarray(x, dtype=float)) for x in K)
    I_K = np.eye(AK.shape[0])

    def L(x: float) -> complex:
        """L(jx) at one frequency x [rad/s] (loop_response without its batch overhead)."""
        k = CK @ np.linalg.solve(1j * x * I_K - AK, BK) + DK if AK.size else DK
        return complex(plant_response(plant, x) * k[0, 0])

    def im_L(x: float) -> float:
        return L(x).imag

    def log_abs_L(x: float) -> float:
        return math.log(abs(L(x)))

    Lw = loop_response(plant, K, w)  # one sweep for the crossings and the peak sensitivity
    w180 = [x for x in _crossings(im_L, w, Lw.imag) if L(x).real < 0]
    gm = [-20.0 * math.log10(abs(L(x))) for x in w180]
    wc = _crossings(log_abs_L, w, np.log(np.abs(Lw)))
    pm = [(math.degrees(np.angle(L(x))) + 360.0) % 360.0 - 180.0 for x in wc]
    pm = [p + 360.0 if p <= -180.0 else p for p in pm]
    upper = [g for g in gm if g > 0]
    lower = [g for g in gm if g < 0]
    i_pm = int(np.argmin(pm)) if pm else None
    s_peak = np.max(np.abs(1.0 / (1.0 + Lw)))
    poles = feedback_poles(plant, K)
    c_gm, c_pm, _sm, _wg, _wp, _ws = ct.stability_margins(ct.ss(*plant.linear_ss()) * ct.ss(*K))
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
        "s_peak_db": float(20.0 * np.log10(s_peak)),
        "stable": bool(np.all(poles.real < 0)),
        "max_pole_real": float(np.max(poles.real)),
        "control_gm_db": float(20.0 * np.log10(c_gm)) if c_gm > 0 else -math.inf,
        "control_pm_deg": float(c_pm),
    }
