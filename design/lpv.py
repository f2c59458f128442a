"""Grid-based, rate-bounded LPV induced-L2 synthesis scheduled on ρ = |θ − θ_final| [rad].

Steps (the paper's section "Controller Synthesis"):
1. G(ρ) from the scheduled weights on an evenly spaced grid over [ρ_p, ρ_a], one scaling for all.
2. Frozen LTI optima at every grid point: max_i γ_i is a lower bound for the LPV γ.
3. Minimize γ over storage functions X(ρ), Y(ρ) in the basis (default {1, r², r⁴}, r = ρ/ρ_a)
   with |ρ̇| ≤ ν, then back off to γ = backoff·γ_opt and maximize the coupling margin.
4. Controller table: K(ρ) by the reconstruction formula at dense ρ (ρ̇-free: see `Structure`).
5. Certificate (design.certificate) of the closed loop with that table; frozen H∞ norms and
   margins on a grid 10× denser than the synthesis grid.
"""

from __future__ import annotations

import logging
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev_lpv.errors import SynthesisError

from .analysis import loop_margins
from .artifacts import ControllerTable
from .background import Background, can_fork, run_shared, shared_counter
from .certificate import Certificate, certify
from .genplant import GenPlant, Scaling, generalized_plant
from .hinf import STORAGE_BOUND, closed_loop, design_scaling, hinf_norm
from .lmi import Basis, LmiSolution, SynthesisSdp, named_basis, solve_lmis
from .plant import SS, MagLevPlant, require
from .settings import PAPER_DESIGN, REPRESENTATIONS, DesignSettings, Representation, Structure
from .weights import ScheduledWeights

log = logging.getLogger(__name__)

# Both storage functions vary with ρ; the controller is rebuilt at ρ̇ = 0 (it needs no ρ̇) and
# the closed loop that runs is proven by the certificate, which certified_lpv requires.
# Measured at ν = 0.1°/s, 20 points, the paper's basis {1, r², r⁴}, back-off 1.05 (γ_opt,
# certificate on grid + midpoints, max frozen norm and min PM / |GM| on 400 ρ):
#   grid table     1.809, 1.704, 1.457, 36.38° / 12.83 dB
#   361 formula    1.809, 1.822, 1.592, 35.22° / 11.80 dB (PM dip between grid points at 176°)
#   basis {1, r, r², r³, r⁴}, grid: 1.180, 1.692 (> 1.05 γ = 1.300: refused), 1.233,
#     41.24° / 13.79 dB, but in the time domain worse (τ_d opposing, 1.6×: overshoot 21 % vs 12 %)
#   the same, 361 formula: frozen loops are unstable between 4.75° and 33.2° (pole +9.9 1/s)
# X_const: γ 3.76 (certificate 1.64), PM 39.99°, misses the 0.1° pointing band. At ν = 1°/s
# 'both' fails its checks: use 'X_const' there.


@dataclass
class LpvDesign:
    """LPV synthesis result with its controller table and checks."""

    rho_grid: np.ndarray  # synthesis grid [rad]
    nu: float  # rate bound [rad/s]
    structure: Structure
    basis: Basis
    gamma_opt: float
    gamma: float  # γ used (after back-off)
    backoff: float
    frozen_gamma: np.ndarray  # frozen LTI optimum at each grid point
    table: ControllerTable
    solution: LmiSolution
    scaling: Scaling
    times: dict[str, float] = field(default_factory=dict)

    @property
    def gamma_lower_bound(self) -> float:
        """Largest frozen-point LTI optimum: no LPV controller does better."""
        return float(np.max(self.frozen_gamma))


def table_grid(rho_p: float, rho_a: float, n: int) -> np.ndarray:
    """Controller-table ρ values [rad]: n evenly spaced points over [ρ_p, ρ_a]."""
    return np.linspace(rho_p, rho_a, n)


def synthesize_lpv(
    plant: MagLevPlant,
    weights: ScheduledWeights,
    grid_points: int = PAPER_DESIGN.grid_points,
    nu: float = PAPER_DESIGN.nu,
    structure: Structure = PAPER_DESIGN.structure,
    basis: Basis | None = None,
    backoff: float = PAPER_DESIGN.backoff,
    table_points: int = PAPER_DESIGN.table_points,
    representation: Representation = PAPER_DESIGN.representation,
    frozen_gamma: np.ndarray | Callable[[], np.ndarray] | None = None,
) -> LpvDesign:
    """LPV controller K(ρ) for the scheduled weights; ν [rad/s] bounds |ρ̇|.

    structure "both" lets X and Y vary and builds the controller at ρ̇ = 0 (the certificate then
    proves what the table achieves); "Y_const"/"X_const" give a controller that is ρ̇-free
    within the synthesis LMIs themselves. basis: default the paper's {1, r², r⁴},
    r = ρ/ρ_a. representation "grid": the table holds the controller at the synthesis grid
    points; "dense": the reconstruction formula at table_points evenly spaced ρ.
    frozen_gamma: the frozen LTI optima at the grid points if already known (the design
    pipeline's frozen grid has them), or a function that returns them (called after the
    synthesis LMIs: the pipeline solves its frozen grid meanwhile in another process);
    otherwise they are computed here.
    """
    say = log.info
    require(isinstance(grid_points, int) and grid_points >= 2, "grid_points", grid_points, ">= 2")
    require(np.isfinite(nu) and nu >= 0, "nu", nu, "a finite rate bound >= 0 rad/s")
    require(1.0 <= backoff <= 2.0, "backoff", backoff, "1 <= backoff <= 2")
    require(table_points >= 2, "table_points", table_points, ">= 2")
    require(
        representation in REPRESENTATIONS,
        "representation",
        representation,
        " or ".join(REPRESENTATIONS),
    )
    basis = basis or named_basis(PAPER_DESIGN.basis, weights)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    rho = weights.grid(grid_points)
    points = [weights.at(r) for r in rho]
    sc = design_scaling(plant, points)
    gs = [generalized_plant(plant, w).scaled(sc) for w in points]
    times["build_s"] = time.perf_counter() - t0
    say(
        f"LPV: {grid_points} grid points over [{np.degrees(rho[0]):.3g}°, "
        f"{np.degrees(rho[-1]):.4g}°] assembled"
    )

    t2 = time.perf_counter()
    say(f"LPV: minimizing γ ({structure}, basis {basis.describe()}, ν = {np.degrees(nu):g}°/s)")
    opt, sol = lpv_lmis(gs, rho, basis, nu, structure, backoff)
    gamma = sol.gamma
    times["synthesis_s"] = time.perf_counter() - t2

    t1 = time.perf_counter()
    if frozen_gamma is None:
        frozen = frozen_optima(gs)
    else:
        frozen = np.asarray(frozen_gamma() if callable(frozen_gamma) else frozen_gamma, dtype=float)
        require(frozen.shape == rho.shape, "frozen_gamma", frozen.shape, f"shape {rho.shape}")
    times["frozen_s"] = time.perf_counter() - t1
    say(f"LPV: frozen LTI optima {frozen.min():.4g}…{frozen.max():.4g} ({times['frozen_s']:.1f} s)")

    t3 = time.perf_counter()
    table_rho = rho if representation == "grid" else table_grid(rho[0], rho[-1], table_points)
    table = build_table(plant, weights, sol, sc, table_rho, gamma)
    table.extra.update(
        representation=representation,
        gamma_opt=opt.gamma,
        basis=basis.describe(),
        rate_bound_rad_s=nu,
        structure=structure,
    )
    times["table_s"] = time.perf_counter() - t3
    say(
        f"LPV: {representation} controller table with {table_rho.size} entries "
        f"({times['table_s']:.2f} s)"
    )
    return LpvDesign(
        rho, nu, structure, basis, opt.gamma, gamma, backoff, frozen, table, sol, sc, times
    )


def frozen_optima(plants: list[GenPlant]) -> np.ndarray:
    """The LTI optimum γ of each (scaled) frozen plant: no LPV controller does better."""
    return np.array([solve_lmis([g], np.array([0.0]), bound=STORAGE_BOUND).gamma for g in plants])


def lpv_lmis(
    plants: list[GenPlant],
    rho: np.ndarray,
    basis: Basis,
    nu: float,
    structure: Structure,
    backoff: float,
) -> tuple[LmiSolution, LmiSolution]:
    """(γ-minimizing solution, back-off solution) of the LPV synthesis LMIs: γ_opt first, then
    at backoff·γ_opt the coupling margin is maximized, on the same compiled SDP."""
    sdp = SynthesisSdp(plants, rho, basis, nu, structure, bound=STORAGE_BOUND)
    opt, sol = sdp.back_off(backoff)
    log.info(f"LPV: back-off to γ = {sol.gamma:.5g} ({backoff:g} × γ_opt)")
    return opt, sol


def controller_at(
    plant: MagLevPlant, weights: ScheduledWeights, sol: LmiSolution, sc: Scaling, rho: float
) -> SS:
    """SI controller K(ρ) [rad → N·m] by the reconstruction formula at ρ [rad] (ρ̇ = 0)."""
    g = generalized_plant(plant, weights.at(rho)).scaled(sc)
    return sc.unscale_controller(*sol.controller(g, rho, drop_rate_term=True))


def build_table(
    plant: MagLevPlant,
    weights: ScheduledWeights,
    sol: LmiSolution,
    sc: Scaling,
    rho: np.ndarray,
    gamma: float,
) -> ControllerTable:
    """Controller table in the schema of design.artifacts, evaluated by formula at each ρ."""
    Ks = [controller_at(plant, weights, sol, sc, r) for r in rho]
    mats = [np.array([K[i] for K in Ks]) for i in range(4)]
    for i, name in enumerate("ABCD"):
        if not np.all(np.isfinite(mats[i])):
            raise SynthesisError(f"controller reconstruction produced non-finite {name}_K")
    return ControllerTable("lpv", gamma, rho, *mats)


def weighted_loop_si(plant: MagLevPlant, weights: ScheduledWeights, K: SS, rho: float) -> SS:
    """Weighted closed loop F_l(G(ρ), K) in SI units."""
    return closed_loop(generalized_plant(plant, weights.at(rho)), K)


def frozen_norms(
    plant: MagLevPlant, weights: ScheduledWeights, table: ControllerTable, rho: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """H∞ norm of the frozen weighted closed loop with the (interpolated) table at each ρ, and
    the largest closed-loop pole real part [1/s]."""
    norms, poles = [], []
    for r in rho:
        cl = weighted_loop_si(plant, weights, table.at(r), r)
        poles.append(float(np.max(np.linalg.eigvals(cl[0]).real)))
        norms.append(hinf_norm(cl))
    return np.array(norms), np.array(poles)


def certificate_grid(rho: np.ndarray) -> np.ndarray:
    """The synthesis grid and its interval midpoints [rad]: where the shipped table is certified
    (between grid points a grid table is a blend that the synthesis LMIs never saw)."""
    return np.sort(np.r_[rho, 0.5 * (rho[1:] + rho[:-1])])


def certify_design(
    plant: MagLevPlant,
    weights: ScheduledWeights,
    design: LpvDesign,
    nu: float | None = None,
    rho: np.ndarray | None = None,
) -> Certificate:
    """Rate-bounded BRL certificate of the closed loop with the shipped table (interpolated as
    it is shipped), on `rho` (default certificate_grid of the synthesis grid)."""
    nu = design.nu if nu is None else nu
    rho = certificate_grid(design.rho_grid) if rho is None else rho
    sc = design.scaling
    loops = []
    for r in rho:
        g: GenPlant = generalized_plant(plant, weights.at(r)).scaled(sc)
        loops.append(closed_loop(g, sc.scale_controller(*design.table.at(r))))
    return certify(loops, rho, nu, nodes=design.rho_grid)


def lpv_margins(plant: MagLevPlant, table: ControllerTable, rho: np.ndarray) -> dict:
    """Margins of L(ρ) = P·K(ρ) at each ρ [rad] (design.analysis.loop_margins, one sweep)."""
    ms = loop_margins(plant, [table.at(r) for r in rho])
    return {
        "pm_deg": np.array([m["pm_deg"] for m in ms]),
        "gm_db": np.array([m["gm_db"] for m in ms]),
        "gm_db_upper": np.array([m["gm_db_upper"] for m in ms]),
        "gm_db_lower": np.array([m["gm_db_lower"] for m in ms]),
    }


@dataclass
class DenseChecks:
    """Frozen checks of the controller table on a grid denser than the synthesis grid."""

    rho: np.ndarray  # [rad]
    frozen_hinf: np.ndarray  # H∞ norm of the weighted closed loop at each ρ
    max_pole_real: np.ndarray  # largest closed-loop pole real part at each ρ [1/s]
    margins: dict[str, np.ndarray]  # lpv_margins at each ρ

    @property
    def min_pm_deg(self) -> float:
        return float(self.margins["pm_deg"].min())

    @property
    def min_gm_db(self) -> float:
        return float(self.margins["gm_db"].min())


@dataclass
class CertifiedLpv:
    """An LPV design whose controller table passed the certificate and the dense checks."""

    design: LpvDesign
    certificate: Certificate
    dense: DenseChecks
    drawn: dict[str, bytes] = field(default_factory=dict, repr=False)  # see checked_lpv

    @property
    def table(self) -> ControllerTable:
        return self.design.table


def dense_checks(
    plant: MagLevPlant, weights: ScheduledWeights, table: ControllerTable, rho: np.ndarray
) -> DenseChecks:
    """Frozen H∞ norms, closed-loop poles and margins of the table at every ρ [rad]."""
    norms, poles = frozen_norms(plant, weights, table, rho)
    return DenseChecks(rho, norms, poles, lpv_margins(plant, table, rho))


FigureJobs = Callable[[LpvDesign, DenseChecks | None, Path], list[Callable[[], Path]]]
"""Figure jobs (each draws one PNG into the folder given and returns its path) of an LPV design
before its certificate: with its dense checks those that need them, with None the others."""


def checked_lpv(
    plant: MagLevPlant,
    weights: ScheduledWeights,
    settings: DesignSettings = PAPER_DESIGN,
    frozen_gamma: np.ndarray | Callable[[], np.ndarray] | None = None,
    parallel: bool = True,
    draw: FigureJobs | None = None,
) -> CertifiedLpv:
    """LPV synthesis with settings.basis, its certificate and dense checks, whether or not they
    pass (`check_failure` says; certified_lpv refuses). frozen_gamma: the frozen LTI optima on
    the synthesis grid, if known (or a function that returns them: synthesize_lpv). parallel:
    the dense checks run in a forked child while this process certifies (design.background;
    the results are the same). draw: the figures that need no certificate, as jobs writing into
    the folder given: draw(design, checks, folder) those that need the dense checks,
    draw(design, None, folder) the others. The child draws the first after its checks, then it
    and this process (after the certificate) share the others; kept as `drawn` (file name →
    PNG bytes; only when the child is forked)."""
    d = synthesize_lpv(
        plant,
        weights,
        settings.grid_points,
        settings.nu,
        settings.structure,
        basis=named_basis(settings.basis, weights),
        backoff=settings.backoff,
        table_points=settings.table_points,
        representation=settings.representation,
        frozen_gamma=frozen_gamma,
    )
    dense = np.linspace(weights.rho_p, weights.rho_a, settings.check_points)
    draw = draw if parallel and can_fork() else None
    with tempfile.TemporaryDirectory(prefix="maglev_figures_") as tmp:
        folder = Path(tmp)
        shared = draw(d, None, folder) if draw else []
        counter = shared_counter() if draw else None

        def checks_and_figures() -> tuple[DenseChecks, float]:
            t0 = time.perf_counter()
            checks = dense_checks(plant, weights, d.table, dense)
            seconds = time.perf_counter() - t0
            if draw:  # then the figures that need the checks, then its share of the others
                for job in draw(d, checks, folder):
                    job()
                run_shared(shared, counter)
            return checks, seconds

        beside = Background(checks_and_figures, fork=parallel)
        t1 = time.perf_counter()
        cert_rho = certificate_grid(d.rho_grid)
        cert = certify_design(plant, weights, d, rho=cert_rho)
        d.times["certificate_s"] = time.perf_counter() - t1
        log.info(
            "LPV: certificate on %d ρ: induced L2 gain ≤ %.5g (largest frozen norm there %.5g; "
            "%s, %.1f s)",
            cert_rho.size,
            cert.gamma,
            cert.max_frozen_hinf,
            cert.status,
            d.times["certificate_s"],
        )
        if draw and beside.forked:  # the figures take longer than the checks: draw a share
            run_shared(shared, counter)
        checks, d.times["dense_checks_s"] = beside.result()
        drawn = {path.name: path.read_bytes() for path in sorted(folder.glob("*.png"))}
    log.info(
        "LPV: dense grid (%d points): max frozen ‖F_l‖∞ = %.4g, min PM = %.2f°, "
        "min |GM| = %.2f dB (%.1f s%s)",
        dense.size,
        checks.frozen_hinf.max(),
        checks.min_pm_deg,
        checks.min_gm_db,
        d.times["dense_checks_s"],
        ", beside the certificate" if beside.forked else "",
    )
    return CertifiedLpv(d, cert, checks, drawn)


def check_failure(c: CertifiedLpv, settings: DesignSettings = PAPER_DESIGN) -> str | None:
    """Why the controller table of `c` may not be shipped (None: certificate and every frozen
    H∞ norm ≤ settings.check_tolerance·γ, every frozen closed loop stable)."""
    norms, poles = c.dense.frozen_hinf, c.dense.max_pole_real
    limit = settings.check_tolerance * c.design.gamma
    if c.certificate.gamma <= limit and norms.max() <= limit and poles.max() < 0:
        return None
    return (
        f"LPV controller table (basis {settings.basis!r}) fails its checks: certificate "
        f"{c.certificate.gamma:.4g}, largest frozen H∞ norm {norms.max():.4g} (both must be ≤ "
        f"{settings.check_tolerance:g}·γ = {limit:.4g}), largest frozen pole real part "
        f"{poles.max():.3g} (must be < 0); try another representation or basis, a denser grid "
        "or a smaller rate bound"
    )


def certified_lpv(
    plant: MagLevPlant,
    weights: ScheduledWeights,
    settings: DesignSettings = PAPER_DESIGN,
    frozen_gamma: np.ndarray | Callable[[], np.ndarray] | None = None,
    parallel: bool = True,
    draw: FigureJobs | None = None,
) -> CertifiedLpv:
    """LPV synthesis, certificate and dense checks; raises SynthesisError unless all pass.

    A controller table is returned only if the rate-bounded certificate (on the synthesis grid
    and its midpoints, of the table as shipped) and every frozen H∞ norm on
    settings.check_points evenly spaced ρ stay within settings.check_tolerance·γ and every frozen
    closed loop is stable. frozen_gamma, parallel, draw: as in checked_lpv.
    """
    c = checked_lpv(plant, weights, settings, frozen_gamma, parallel, draw)
    failure = check_failure(c, settings)
    if failure:
        raise SynthesisError(failure)
    return c
