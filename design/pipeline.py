"""The whole design step as one object: `run_design(...) -> Design`, then `Design.write(out)`.

1. LTI H∞ controllers hinf_pointing and hinf_slewing by the LMIs (design.hinf.synthesize_lti),
   each checked against python-control/slycot hinfsyn, with margins (design.analysis).
2. Frozen-grid comparison LMI vs slycot γ at every synthesis grid point ρ_i.
3. The certified LPV controller (design.lpv.certified_lpv): synthesis, certificate, dense checks.
run_design does no file I/O; Design.write(out) writes out/controllers/*.json (design.artifacts
schema), out/controllers/design.toml (the design file, if the design has one), out/design/
summary.json (design.summary) and out/design/*.png.

An LTI controller table holds one ρ entry: its design point's ρ (ρ_p for pointing, ρ_a for
slewing). It is documentary only: a one-entry table is the same controller at every ρ.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np
from slycot.exceptions import SlycotError

from maglev_lpv.errors import SynthesisError

from . import figures
from .analysis import margins
from .artifacts import ControllerTable
from .background import Background
from .designfile import DESIGN_FILE_NAME, DesignFile
from .hinf import SS, LtiDesign, slycot_hinfsyn, synthesize_lti
from .lpv import CertifiedLpv, DenseChecks, LpvDesign, certified_lpv
from .plant import NOMINAL_PLANT, MagLevPlant, require
from .settings import BASES, PAPER_DESIGN, DesignSettings
from .summary import design_summary, write_summary
from .weights import DesignPoint, ScheduledWeights, paper_weights

log = logging.getLogger(__name__)


@dataclass
class LtiResult:
    """One LTI H∞ controller with its slycot reference and margins."""

    design: LtiDesign
    rho: float  # the design point's ρ [rad] (documentary)
    point: DesignPoint
    gamma_slycot: float
    slycot_time_s: float
    margins: dict  # design.analysis.margins of our controller
    slycot_margins: dict  # the same of slycot's controller

    @property
    def table(self) -> ControllerTable:
        """The controller as a one-entry table (design.artifacts schema)."""
        d = self.design
        return ControllerTable(
            d.name,
            d.gamma,
            [self.rho],
            *d.K,
            extra={
                "gamma_opt": d.gamma_opt,
                "design_point": self.point.to_dict(),
                "backoff": d.gamma / d.gamma_opt,
            },
        )


@dataclass
class Design:
    """Everything the design step produced: LTI and LPV controllers, checks, timings.

    controllers: {"hinf_pointing", "hinf_slewing", "lpv"} → ControllerTable (SI, e [rad] →
    τ_cmd [N·m]); statespace(name, rho) gives any of them as a control.StateSpace.
    """

    plant: MagLevPlant
    weights: ScheduledWeights
    settings: DesignSettings
    lti: dict[str, LtiResult]
    frozen_grid: list[dict]
    lpv: CertifiedLpv | None
    times: dict[str, float] = field(default_factory=dict)
    design_file: DesignFile | None = None  # the file plant, weights and settings came from
    overrides: dict[str, object] = field(default_factory=dict)  # settings not the file's
    # the figure inputs (`_figure_inputs`) for which lpv.drawn holds figures drawn beside the
    # certificate: a Design changed afterwards draws them again
    drawn_for: tuple[int, ...] = field(default=(), repr=False, compare=False)

    @property
    def controllers(self) -> dict[str, ControllerTable]:
        """Controller name → table, the LPV one only if it was designed."""
        tables = {name: r.table for name, r in self.lti.items()}
        if self.lpv is not None:
            tables["lpv"] = self.lpv.table
        return tables

    def statespace(self, name: str, rho: float | None = None) -> ct.StateSpace:
        """Controller `name` as a continuous-time control.StateSpace (e [rad] → τ_cmd [N·m]),
        the LPV controller frozen at ρ [rad] (default ρ_p); LTI controllers ignore ρ."""
        tables = self.controllers
        require(name in tables, "controller", name, f"one of {', '.join(tables)}")
        r = self.weights.rho_p if rho is None else rho
        require(math.isfinite(r), "rho", r, "a finite number [rad]")
        return ct.ss(*tables[name].at(r))

    def summary(self) -> dict:
        """The design summary (design.summary schema), JSON-safe."""
        return design_summary(self)

    def write(self, out: Path) -> Path:
        """Write controllers/*.json, design/summary.json and design/*.png under `out`;
        returns the summary path."""
        out = Path(out)
        for name, table in self.controllers.items():
            table.write(out / "controllers" / f"{name}.json")
        if self.design_file is not None:  # the FMU builder takes the plant from it
            (out / "controllers" / DESIGN_FILE_NAME).write_text(self.design_file.text)
        summary = self.summary()
        summary["figures"] = [str(p.relative_to(out)) for p in self.figures(out / "design")]
        path = write_summary(out / "design", summary)
        log.info("wrote %s", path)
        return path

    def figures(self, folder: Path) -> list[Path]:
        """The design figures (PNG) in `folder`: those drawn beside the certificate are written,
        the others drawn now."""
        folder = Path(folder)
        fresh = self.lpv is not None and self.drawn_for == self._figure_inputs()
        drawn = self.lpv.drawn if fresh else {}
        jobs = self.figure_jobs(folder)
        todo = [job for job in jobs if figures.job_path(job).name not in drawn]
        folder.mkdir(parents=True, exist_ok=True)
        for name, png in drawn.items():
            (folder / name).write_bytes(png)
        done = dict(zip(map(id, todo), figures.render(todo), strict=True))
        return [done.get(id(job), folder / figures.job_path(job).name) for job in jobs]

    def _figure_inputs(self) -> tuple[int, ...]:
        parts = (self.plant, self.weights, self.settings, self.lti, self.frozen_grid, self.lpv)
        return tuple(map(id, parts))

    def jobs_beside(
        self, d: LpvDesign, dense: DenseChecks | None, folder: Path
    ) -> list[figures.Job]:
        """The figure jobs of this design with the LPV design `d` before its certificate,
        writing into `folder`: with dense None those that need no dense checks either, else
        those that need them (checked_lpv draws them while this process certifies)."""

        def jobs(checks: DenseChecks | None) -> list[figures.Job]:
            lpv = CertifiedLpv(d, None, checks)  # type: ignore[arg-type]  (no certificate yet)
            return dataclasses.replace(self, lpv=lpv).figure_jobs(folder)

        if dense is None:
            return jobs(None)
        earlier = {figures.job_path(job).name for job in jobs(None)}
        return [job for job in jobs(dense) if figures.job_path(job).name not in earlier]

    def figure_jobs(self, folder: Path) -> list[figures.Job]:
        """One job per design figure in `folder` (figures.render draws them); without the
        LPV figures of what the LPV design has not yet (its certificate, its dense checks)."""
        w, lti, folder = self.weights, self.lti, Path(folder)
        lti_loops = [(n, r.design.K, r.point) for n, r in lti.items()]
        jobs = [
            functools.partial(figures.plot_weights, w, folder / "weights.png"),
            functools.partial(
                figures.plot_schedule, w, folder / "weight_schedule.png", self.settings.grid_points
            ),
            functools.partial(
                figures.plot_loop_shapes,
                lti_loops,
                folder / "loop_shapes_hinf.png",
                bounds=[
                    (f"bound {n} (γ = {r.design.gamma:.3f})", r.point, r.design.gamma)
                    for n, r in lti.items()
                ],
            ),
            functools.partial(
                figures.plot_margins,
                {n: r.margins for n, r in lti.items()},
                folder / "margins_hinf.png",
            ),
            functools.partial(
                figures.plot_gamma_grid,
                [row["rho_deg"] for row in self.frozen_grid],
                [row["gamma_lmi"] for row in self.frozen_grid],
                [row["gamma_slycot"] for row in self.frozen_grid],
                folder / "gamma_grid.png",
            ),
        ]
        if self.lpv is not None:
            jobs += lpv_figure_jobs(self.lpv, w, folder)
        # the 2×2 log-axes loop shapes take 3–5× as long as any other figure: first, so that
        # render's two processes finish together
        return sorted(jobs, key=lambda job: job.func is not figures.plot_loop_shapes)


def lpv_figures(lpv: CertifiedLpv, weights: ScheduledWeights, folder: Path) -> list[Path]:
    """Margins over ρ, loop shapes at three ρ and γ over ρ of the certified LPV controller."""
    return figures.render(lpv_figure_jobs(lpv, weights, folder))


def lpv_figure_jobs(
    lpv: CertifiedLpv, weights: ScheduledWeights, folder: Path
) -> list[figures.Job]:
    """The jobs of lpv_figures (figures.render draws them): only those whose inputs lpv has
    (the margins need its dense checks, γ over ρ also its certificate)."""
    d, dense, deg = lpv.design, lpv.dense, np.degrees
    pick = [weights.rho_p, 0.5 * np.pi, weights.rho_a]
    jobs = [
        functools.partial(
            figures.plot_loop_shapes,
            [(f"LPV ρ = {deg(r):.3g}°", d.table.at(r), weights.at(r)) for r in pick],
            folder / "lpv_loop_shapes.png",
            bounds=[
                (f"bound ρ = {deg(r):.3g}° (γ = {d.gamma:.3f})", weights.at(r), d.gamma)
                for r in (weights.rho_p, weights.rho_a)
            ],
        ),
    ]
    if dense is not None:
        jobs.append(
            functools.partial(
                figures.margins_vs_rho,
                deg(dense.rho),
                dense.margins["pm_deg"],
                np.c_[dense.margins["gm_db_upper"], dense.margins["gm_db_lower"]],
                folder / "lpv_margins.png",
            )
        )
    if lpv.certificate is not None and dense is not None:
        jobs.append(
            functools.partial(
                figures.plot_gamma_lpv,
                deg(d.rho_grid),
                d.frozen_gamma,
                deg(dense.rho),
                dense.frozen_hinf,
                d.gamma,
                lpv.certificate.gamma,
                folder / "lpv_gamma.png",
            )
        )
    return jobs


def _timed_slycot(plant: MagLevPlant, point: DesignPoint) -> tuple[float, SS, float]:
    """(γ, K, wall time [s]) of the slycot reference."""
    t0 = time.perf_counter()
    try:
        gamma, K = slycot_hinfsyn(plant, point)
    except SlycotError as e:  # e.g. weights so extreme that a matrix loses rank
        reason = str(e).strip().replace("\n", " ")
        raise SynthesisError(f"slycot hinfsyn (the reference) failed: {reason}") from e
    return gamma, K, time.perf_counter() - t0


def design_lti(
    plant: MagLevPlant,
    name: str,
    point: DesignPoint,
    rho: float,
    backoff: float = PAPER_DESIGN.lti_backoff,
) -> LtiResult:
    """Synthesize one LTI controller, check it against slycot and compute its margins."""
    d = synthesize_lti(plant, point, name, backoff=backoff)
    g_ref, K_ref, t_ref = _timed_slycot(plant, point)
    m, m_ref = margins(plant, d.K), margins(plant, K_ref)
    log.info(
        "%s: γ_opt = %.5f (LMI, %.2f s), slycot γ = %.5f (%.2f s), ratio %.5f; γ = %.5f, "
        "PM = %.2f°, |GM| = %.2f dB",
        name,
        d.gamma_opt,
        d.solve_time_s,
        g_ref,
        t_ref,
        d.gamma_opt / g_ref,
        d.gamma,
        m["pm_deg"],
        m["gm_db"],
    )
    return LtiResult(d, rho, point, g_ref, t_ref, m, m_ref)


def frozen_grid(
    plant: MagLevPlant,
    weights: ScheduledWeights,
    rho: np.ndarray,
    known: dict[DesignPoint, LtiResult] | None = None,
) -> list[dict]:
    """LMI γ_opt (full synthesis and verification) vs slycot γ at every frozen grid point.

    known: LTI results already computed for some design points (the pointing and slewing
    controllers at the grid's ends); those points are not solved again.
    """
    rows = []
    for i, r in enumerate(rho):
        point = weights.at(r)
        if known and point in known:
            k = known[point]
            d, g_ref, t_ref = k.design, k.gamma_slycot, k.slycot_time_s
        else:
            d = synthesize_lti(plant, point, f"frozen {i + 1}")
            g_ref, _K, t_ref = _timed_slycot(plant, point)
        rows.append(
            {
                "rho": float(r),
                "rho_deg": math.degrees(r),
                "gamma_lmi": d.gamma_opt,
                "gamma_slycot": g_ref,
                "ratio": d.gamma_opt / g_ref,
                "closed_loop_hinf": d.closed_loop_hinf,
                "lmi_time_s": d.solve_time_s,
                "slycot_time_s": t_ref,
            }
        )
        log.debug(
            "  ρ = %8.3f°: γ LMI %.5f (%.2f s), slycot %.5f (%.2f s), ratio %.5f",
            math.degrees(r),
            d.gamma_opt,
            d.solve_time_s,
            g_ref,
            t_ref,
            d.gamma_opt / g_ref,
        )
    return rows


def run_design(
    plant: MagLevPlant | None = None,
    weights: ScheduledWeights | None = None,
    settings: DesignSettings = PAPER_DESIGN,
    lpv: bool = True,
    design_file: DesignFile | None = None,
    overrides: dict[str, object] | None = None,
    parallel: bool = True,
) -> Design:
    """Run the design (no file I/O): LTI controllers, frozen grid, certified LPV controller.

    plant: default the nominal MagLev plant; weights: default the paper's weights for the
    plant's τ_max; settings: rate bound, grid, structure, back-off (default the paper's);
    lpv=False skips the LPV synthesis; design_file: the design file these came from (it
    travels with the design: summary.json, controllers/design.toml), overrides: the settings
    given instead of the file's (file keys → values, recorded); parallel: the frozen grid and
    the dense checks run in forked children beside the LPV synthesis and its certificate
    (design.background; the results are the same; False: one after the other in this
    process). Raises SynthesisError when an SDP fails (naming the design point and the solver
    status) or the LPV controller fails its certificate or checks.
    """
    plant = NOMINAL_PLANT if plant is None else plant
    weights = paper_weights(tau_max=plant.tau_max) if weights is None else weights
    require(isinstance(settings, DesignSettings), "settings", settings, "a DesignSettings")
    require(
        math.isfinite(settings.nu) and settings.nu >= 0,
        "nu",
        settings.nu,
        "a finite rate bound >= 0 [rad/s]",
    )
    require(settings.basis in BASES, "basis", settings.basis, " or ".join(BASES))
    t_start = time.perf_counter()
    times: dict[str, float] = {}

    def step(key: str, t0: float) -> None:
        times[key] = time.perf_counter() - t0
        log.info("== %s: %.2f s", key, times[key])

    t0 = time.perf_counter()
    log.info("== LTI H∞ controllers (LMI, slycot reference)")
    where = f"{design_file.source}: " if design_file else ""
    lti = {}
    for name, point, rho0 in (
        ("hinf_pointing", weights.pointing, weights.rho_p),
        ("hinf_slewing", weights.slewing, weights.rho_a),
    ):
        try:
            lti[name] = design_lti(plant, name, point, rho0, settings.lti_backoff)
        except SynthesisError as e:
            raise SynthesisError(f"{where}{name.split('_')[1]} design point: {e}") from e
    step("lti_synthesis", t0)

    rho = weights.grid(settings.grid_points)
    log.info("== frozen grid: LMI vs slycot γ at %d points", rho.size)
    known = {r.point: r for r in lti.values()}
    # the LPV synthesis needs the frozen optima only to report them: with `parallel`, the grid
    # is solved in a forked child meanwhile (design.background)
    grid_job = Background(lambda: frozen_grid(plant, weights, rho, known), fork=lpv and parallel)

    @functools.cache
    def grid() -> list[dict]:
        try:
            rows = grid_job.result()
        except SynthesisError as e:
            raise SynthesisError(f"{where}frozen grid between the design points: {e}") from e
        worst = max(rows, key=lambda row: abs(row["ratio"] - 1.0))
        log.info("   worst ratio %.5f at ρ = %.3f°", worst["ratio"], worst["rho_deg"])
        times["frozen_grid"] = grid_job.seconds
        beside = " (beside the LPV synthesis)" if grid_job.forked else ""
        log.info("== frozen_grid: %.2f s%s", grid_job.seconds, beside)
        return rows

    def provisional(rows: list[dict]) -> Design:
        """The design before its LPV result is known."""
        return Design(
            plant, weights, settings, lti, rows, None, times, design_file, dict(overrides or {})
        )

    certified = None
    if lpv:
        t0 = time.perf_counter()
        log.info(
            "== LPV synthesis (%s, ν = %g deg/s, %d grid points)",
            settings.structure,
            settings.nu_deg_s,
            settings.grid_points,
        )
        try:
            # the frozen grid is known by the time the figures are drawn (synthesize_lpv
            # takes the frozen optima before the certificate starts)
            certified = certified_lpv(
                plant,
                weights,
                settings,
                frozen_gamma=lambda: np.array([row["gamma_lmi"] for row in grid()]),
                parallel=parallel,
                draw=lambda d, dense, folder: provisional(grid()).jobs_beside(d, dense, folder),
            )
        except SynthesisError as e:
            raise SynthesisError(f"{where}LPV synthesis between the design points: {e}") from e
        step("lpv", t0)
    rows = grid()
    times["total"] = time.perf_counter() - t_start
    log.info("== design done in %.2f s", times["total"])
    design = dataclasses.replace(provisional(rows), lpv=certified, times=times)
    design.drawn_for = design._figure_inputs()
    return design
