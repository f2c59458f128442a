"""LTI H∞ design of the pointing and slewing controllers, and the closed-loop checks.

Two routes that must agree on γ: `synthesize_lti` (our LMIs, design.lmi, the code path the LPV
synthesis extends) and `slycot_hinfsyn` (python-control / SLICOT SB10AD, the reference).
Controllers map e = θ_ref − θ [rad] to τ_cmd [N·m] (continuous time, SI).
"""

from __future__ import annotations

import ctypes
import functools
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np

from maglev_lpv.errors import SynthesisError

from .genplant import (
    GenPlant,
    Scaling,
    generalized_plant,
    osborne_state_scaling,
    signal_scaling,
)
from .lmi import LmiSolution, SynthesisSdp
from .plant import SS, MagLevPlant
from .settings import PAPER_DESIGN
from .weights import DesignPoint

log = logging.getLogger(__name__)

STORAGE_BOUND = 1e4  # bound on the storage matrices in scaled coordinates (see design_scaling)


def design_scaling(plant: MagLevPlant, points: list[DesignPoint]) -> Scaling:
    """One scaling for all `points`: physical signal units, then Osborne state balancing.

    The signal units come from the first point (the pointing point for the LPV design).
    """
    gs = [generalized_plant(plant, w) for w in points]
    sc = signal_scaling(plant, points[0], gs[0].n)
    t = osborne_state_scaling([g.scaled(sc) for g in gs])
    return sc.with_states(t)


def closed_loop(g: GenPlant, K: SS) -> SS:
    """Weighted closed loop F_l(G, K) from w to z (D22 = 0), positive feedback u = K y."""
    AK, BK, CK, DK = K
    A = np.block([[g.A + g.B2 @ DK @ g.C2, g.B2 @ CK], [BK @ g.C2, AK]])
    B = np.vstack([g.B1 + g.B2 @ DK @ g.D21, BK @ g.D21])
    C = np.hstack([g.C1 + g.D12 @ DK @ g.C2, g.D12 @ CK])
    D = g.D11 + g.D12 @ DK @ g.D21
    return A, B, C, D


def hinf_norm(sys: SS) -> float:
    """H∞ norm of a stable continuous-time system (inf if unstable)."""
    A = sys[0]
    if A.size and np.max(np.linalg.eigvals(A).real) >= 0:
        return float("inf")
    return float(ct.linfnorm(ct.ss(*sys), tol=1e-8)[0])


@dataclass
class LtiDesign:
    """An LTI H∞ controller and its checks."""

    name: str
    gamma_opt: float  # optimal γ of the LMIs
    gamma: float  # γ the controller is built for (back-off)
    K: SS  # SI controller e [rad] → τ_cmd [N·m]
    closed_loop_hinf: float  # H∞ norm of the weighted closed loop with K
    max_cl_pole_real: float  # largest real part of the closed-loop poles [1/s]
    solve_time_s: float
    lmi: LmiSolution | None = None
    info: dict = field(default_factory=dict)


def verify_controller(
    g_si: GenPlant, K: SS, gamma: float, rtol: float = 1e-3
) -> tuple[float, float]:
    """Check that K stabilizes G and ‖F_l(G, K)‖∞ ≤ γ (1 + rtol); return (norm, max pole real).

    The weight states are stable and uncontrollable by K, so the closed loop keeps the slowest
    weight pole (−ω_B A); every pole must still have a negative real part.
    """
    cl = closed_loop(g_si, K)
    poles = np.linalg.eigvals(cl[0])
    worst = float(np.max(poles.real))
    if worst >= 0:
        raise SynthesisError(f"controller does not stabilize the plant: pole at {worst:.3g} 1/s")
    norm = hinf_norm(cl)
    if norm > gamma * (1 + rtol):
        raise SynthesisError(
            f"closed-loop H∞ norm {norm:.6g} exceeds γ = {gamma:.6g}: "
            "the LMI solution is inaccurate"
        )
    return norm, worst


def synthesize_lti(
    plant: MagLevPlant,
    point: DesignPoint,
    name: str = "hinf",
    backoff: float = PAPER_DESIGN.lti_backoff,
    scaling: Scaling | None = None,
) -> LtiDesign:
    """H∞ controller for the design point by the LMIs: minimize γ, back off, rebuild, verify.

    backoff: γ = backoff·γ_opt; the controller is built from the back-off solution.
    """
    say = log.debug
    t0 = time.perf_counter()
    g_si = generalized_plant(plant, point)
    sc = scaling or design_scaling(plant, [point])
    g = g_si.scaled(sc)
    rho = np.array([0.0])
    say(f"{name}: minimizing γ, then back-off ({backoff:g} × γ_opt) maximizing the coupling margin")
    opt, sol = SynthesisSdp([g], rho, bound=STORAGE_BOUND).back_off(backoff)
    gamma = sol.gamma
    K = sc.unscale_controller(*sol.controller(g, 0.0))
    norm, worst = verify_controller(g_si, K, gamma)
    t = time.perf_counter() - t0
    say(f"{name}: γ_opt = {opt.gamma:.5g}, ‖F_l(G,K)‖∞ = {norm:.5g}, {t:.2f} s")
    return LtiDesign(name, opt.gamma, gamma, K, norm, worst, t, sol)


@functools.cache
def slycot_blas_single_thread() -> bool:
    """Run the OpenBLAS bundled with the slycot wheel single-threaded; True if it was found.

    SB10AD works on 8×8 matrices; with OpenBLAS threads on a busy 2-core machine one call took
    0.05 … 10 s (20 frozen-grid calls 20.5 s), single-threaded 0.73 s for all 20. Only slycot's
    private copy of the library is touched (numpy's is a different one).
    """
    import slycot

    libs = Path(slycot.__file__).parent.parent / "slycot.libs"
    for lib in sorted(libs.glob("libscipy_openblas*.so")):
        try:
            ctypes.CDLL(str(lib)).scipy_openblas_set_num_threads(1)
            return True
        except (OSError, AttributeError):
            continue
    return False


def slycot_hinfsyn(plant: MagLevPlant, point: DesignPoint) -> tuple[float, SS]:
    """Reference: python-control hinfsyn (SLICOT SB10AD) on the same generalized plant.

    python-control closes the loop as feedback(G, K, sign=+1), the convention used here too.
    """
    slycot_blas_single_thread()
    g = generalized_plant(plant, point)
    K, _cl, gam, _rcond = ct.hinfsyn(ct.ss(*g.ss()), 1, 1)
    return float(gam), (K.A, K.B, K.C, K.D)
