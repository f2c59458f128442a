"""Synthesis benchmarks: LTI LMIs vs slycot hinfsyn, LPV over grids and rate bounds, and where
the time of the paper's design (20 points, ν = 0.1 °/s) and its certificate goes.

The split is measured by timing wrappers put around functions of cvxpy and design/ for the
duration of one measurement (nothing in design/ is changed):
  cvxpy canonicalization  cvxpy.Problem.get_problem_data
  Clarabel                CLARABEL.solve_via_data (Clarabel's own solve time also recorded)
  IPM                     design.ipm.solve (the certificate's first solver, without cvxpy)
  cvxpy unpack            cvxpy.Problem.unpack_results
  probing                 design.sdp.AffineSdp.nsd (each LMI's coefficients, by probing)
  verification            design.lmi.check_lmis, design.certificate.brl_gain
  problem build + other   the rest of each stage (plants, loops, Riccati factors, H∞ norms)
Stages: "plants" (generalized plants and scaling), "frozen" (frozen LTI optima, the lower bound),
"synthesis" (γ minimization and back-off SDPs), "table" (controller reconstruction by formula at
361 ρ), "certificate" (rate-bounded BRL of the closed loop with the table).
"""

from __future__ import annotations

import functools
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.timing import Stat, paired, timed

TARGET_DESIGN_S = 5.0  # the paper's 20-point design, certificate included
LAYERS = ("probing", "canonicalization", "clarabel", "ipm", "unpack", "verification")


class Instrument:
    """Timing wrappers around cvxpy and design functions while active (a context manager).

    times[stage][layer] accumulates seconds; the stage is set by the outermost design call.
    """

    def __init__(self) -> None:
        self.times: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
        self.stage = "other"
        self._saved: list[tuple[Any, str, Any]] = []

    def _wrap(self, owner: Any, name: str, layer: str | None = None, stage: Any = None) -> None:
        """Wrap owner.name: time it into `layer`, or (stage: callable of the call's args giving
        a stage name) run it inside that stage."""
        if not hasattr(owner, name):
            return
        orig = getattr(owner, name)
        inst = self

        @functools.wraps(orig)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if stage is not None:
                prev, inst.stage = inst.stage, stage(*args, **kwargs)
                try:
                    return orig(*args, **kwargs)
                finally:
                    inst.stage = prev
            t0 = time.perf_counter()
            try:
                result = orig(*args, **kwargs)
            finally:
                inst.times[inst.stage][layer] += time.perf_counter() - t0
            if layer == "clarabel" and hasattr(result, "solve_time"):
                inst.times[inst.stage]["clarabel_internal"] += float(result.solve_time)
            return result

        self._saved.append((owner, name, orig))
        setattr(owner, name, wrapper)

    def __enter__(self) -> Instrument:
        import cvxpy
        from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

        from maglev_lpv.design import certificate, hinf, ipm, lmi, lpv, sdp

        self._wrap(cvxpy.Problem, "get_problem_data", "canonicalization")
        self._wrap(cvxpy.Problem, "unpack_results", "unpack")
        self._wrap(CLARABEL, "solve_via_data", "clarabel")
        self._wrap(ipm, "solve", "ipm")
        self._wrap(sdp.AffineSdp, "nsd", "probing")
        self._wrap(lmi, "check_lmis", "verification")
        self._wrap(certificate, "brl_gain", "verification")
        self._wrap(lpv, "frozen_optima", stage=lambda *a, **k: "frozen")
        self._wrap(lpv, "lpv_lmis", stage=lambda *a, **k: "synthesis")
        self._wrap(lpv, "certify", stage=lambda *a, **k: "certificate")
        self._wrap(hinf, "synthesize_lti", stage=lambda *a, **k: "lti")
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, name, orig in reversed(self._saved):
            setattr(owner, name, orig)
        self._saved.clear()


def lti(repeats: int) -> dict[str, Any]:
    """synthesize_lti (two SDPs + verification) vs slycot_hinfsyn at both LTI design points."""
    from maglev_lpv.design.hinf import slycot_hinfsyn, synthesize_lti
    from maglev_lpv.design.plant import NOMINAL_PLANT
    from maglev_lpv.design.weights import paper_weights

    w = paper_weights()
    out = {}
    for name, point in (("pointing", w.pointing), ("slewing", w.slewing)):
        synthesize_lti(NOMINAL_PLANT, point, name)  # warm-up (imports, cvxpy caches)
        slycot_hinfsyn(NOMINAL_PLANT, point)
        sa, sb, sr, d, (g_ref, _k) = paired(
            lambda p=point, n=name: synthesize_lti(NOMINAL_PLANT, p, n),
            lambda p=point: slycot_hinfsyn(NOMINAL_PLANT, p),
            repeats,
        )
        out[name] = {
            "lmi_s": sa.to_dict(),
            "slycot_s": sb.to_dict(),
            "time_ratio_lmi_slycot": sr.to_dict(),
            "gamma_opt_lmi": d.gamma_opt,
            "gamma_slycot": g_ref,
            "gamma_ratio_lmi_slycot": d.gamma_opt / g_ref,
        }
    return out


def _lpv_once(grid: int, nu_deg_s: float) -> Any:
    from maglev_lpv.design.lpv import synthesize_lpv
    from maglev_lpv.design.plant import NOMINAL_PLANT
    from maglev_lpv.design.weights import DEG, paper_weights

    return synthesize_lpv(NOMINAL_PLANT, paper_weights(), grid, nu_deg_s * DEG)


def lpv_grid(
    grids: tuple[int, ...], nus: tuple[float, ...], repeats: int, caps: dict[int, int]
) -> list[dict[str, Any]]:
    """synthesize_lpv wall time per (grid, ν): median over min(repeats, caps[grid]) runs."""
    rows = []
    for nu in nus:
        for grid in grids:
            n = min(repeats, caps.get(grid, repeats))
            parts: dict[str, Stat] = defaultdict(Stat)
            total, d, error = Stat(), None, None
            try:
                for _ in range(n):
                    dt, d = timed(lambda g=grid, v=nu: _lpv_once(g, v))
                    total.add(dt)
                    for k, v in d.times.items():
                        parts[k].add(v)
            except Exception as exc:  # a failed synthesis is a result too
                error = f"{type(exc).__name__}: {exc}"
            row = {
                "grid_points": grid,
                "nu_deg_s": nu,
                "synthesis_s": total.to_dict(),
                "parts_s": {k: s.median for k, s in parts.items()},
                "error": error,
            }
            if d is not None:
                row.update(
                    gamma_opt=d.gamma_opt,
                    gamma=d.gamma,
                    gamma_lower_bound=d.gamma_lower_bound,
                    iterations=d.solution.info.get("solver_iterations"),
                )
            rows.append(row)
            print(
                f"    LPV grid {grid:3d}, ν = {nu:g} °/s: {total.median:7.2f} s "
                f"(n = {total.n})" + (f"  [{error}]" if error else ""),
                flush=True,
            )
    return rows


def paper_design_split(
    repeats: int, grid: int | None = None, nu_deg_s: float | None = None
) -> dict[str, Any]:
    """The paper's design + certificate, instrumented: stage × layer medians and the target."""
    from maglev_lpv.design.lpv import certify_design, frozen_norms, lpv_margins
    from maglev_lpv.design.plant import NOMINAL_PLANT
    from maglev_lpv.design.settings import PAPER_DESIGN
    from maglev_lpv.design.weights import paper_weights
    from maglev_lpv.errors import SynthesisError

    grid = PAPER_DESIGN.grid_points if grid is None else grid
    nu_deg_s = PAPER_DESIGN.nu_deg_s if nu_deg_s is None else nu_deg_s
    w = paper_weights()
    per: dict[str, Stat] = defaultdict(Stat)
    total, dense, cert_gamma = Stat(), Stat(), None
    for _ in range(max(1, repeats)):
        with Instrument() as ins:
            t0 = time.perf_counter()
            d = _lpv_once(grid, nu_deg_s)
            t1 = time.perf_counter()
            try:  # a failed certificate (tiny test grids) is a result too
                cert_gamma = certify_design(NOMINAL_PLANT, w, d).gamma
            except SynthesisError as exc:
                cert_gamma = f"{type(exc).__name__}: {exc}"
            t2 = time.perf_counter()
        total.add(t2 - t0)
        stage_wall = {
            "plants": d.times.get("build_s", 0.0),
            "frozen": d.times.get("frozen_s", 0.0),
            "synthesis": d.times.get("synthesis_s", 0.0),
            "table": d.times.get("table_s", 0.0),
            "certificate": t2 - t1,
        }
        for stage, wall in stage_wall.items():
            layers = ins.times.get(stage, {})
            per[f"{stage}/total"].add(wall)
            measured = 0.0
            for layer in LAYERS:
                per[f"{stage}/{layer}"].add(layers.get(layer, 0.0))
                measured += layers.get(layer, 0.0)
            per[f"{stage}/clarabel_internal"].add(layers.get("clarabel_internal", 0.0))
            per[f"{stage}/build_and_other"].add(max(0.0, wall - measured))
        rho = np.linspace(w.rho_p, w.rho_a, PAPER_DESIGN.check_points)
        dt, _ = timed(
            lambda r=rho, dd=d: (
                frozen_norms(NOMINAL_PLANT, w, dd.table, r),
                lpv_margins(NOMINAL_PLANT, dd.table, r),
            )
        )
        dense.add(dt)
    split = {k: s.median for k, s in per.items()}
    layer_totals = {
        layer: sum(v for k, v in split.items() if k.endswith("/" + layer))
        for layer in (*LAYERS, "clarabel_internal", "build_and_other")
    }
    return {
        "grid_points": grid,
        "nu_deg_s": nu_deg_s,
        "design_plus_certificate_s": total.to_dict(),
        "target_s": TARGET_DESIGN_S,
        "target_met": total.median < TARGET_DESIGN_S,
        "split_s": split,
        "layer_totals_s": layer_totals,
        "dense_checks_s": dense.to_dict(),
        "certificate_gamma": cert_gamma,
        "gamma": d.gamma,
        "gamma_opt": d.gamma_opt,
    }


def run_design_split(repeats: int) -> dict[str, Any]:
    """The whole `run_design` with the paper's settings, instrumented: its step times
    (Design.times, the LPV steps from LpvDesign.times), Design.write (controllers, summary and
    figures; step "write"), the layer totals, and the ratios of the
    total to Clarabel's own solve time and of cvxpy's canonicalization to it, both measured in
    the same run (the solver is the floor that no compilation work removes). It runs with
    parallel=False: the wrappers see only this process (benchmarks.targets times the forked
    design)."""
    from maglev_lpv.design.pipeline import run_design

    steps: dict[str, Stat] = defaultdict(Stat)
    layers: dict[str, Stat] = defaultdict(Stat)
    ratios: dict[str, Stat] = defaultdict(Stat)
    for _ in range(max(1, repeats)):
        with Instrument() as ins:
            dt, d = timed(functools.partial(run_design, parallel=False))
        steps["run_design"].add(dt)
        with tempfile.TemporaryDirectory(prefix="maglev_bench_write_") as tmp:
            steps["write"].add(timed(functools.partial(d.write, Path(tmp)))[0])
        for key, value in d.times.items():
            steps[key].add(value)
        for key, value in d.lpv.design.times.items():
            steps[f"lpv/{key}"].add(value)
        total = {
            layer: sum(t.get(layer, 0.0) for t in ins.times.values())
            for layer in (*LAYERS, "clarabel_internal")
        }
        for layer, value in total.items():
            layers[layer].add(value)
        ratios["run_design/clarabel"].add(dt / total["clarabel_internal"])
        ratios["canonicalization/clarabel"].add(
            total["canonicalization"] / total["clarabel_internal"]
        )
    lpv = d.lpv
    out = {
        "steps_s": {k: s.to_dict() for k, s in steps.items()},
        "layer_totals_s": {k: s.median for k, s in layers.items()},
        "ratios": {k: s.to_dict() for k, s in ratios.items()},
        "target_s": TARGET_DESIGN_S,
        "gamma_opt": lpv.design.gamma_opt,
        "gamma": lpv.design.gamma,
        "certificate_gamma": lpv.certificate.gamma,
        "min_pm_deg": lpv.dense.min_pm_deg,
        "min_gm_db": lpv.dense.min_gm_db,
    }
    print(
        f"    run_design: {steps['run_design'].median:.2f} s, "
        f"{ratios['run_design/clarabel'].median:.2f}× Clarabel's solve time "
        f"({layers['clarabel_internal'].median:.2f} s), canonicalization "
        f"{ratios['canonicalization/clarabel'].median:.2f}× Clarabel; steps "
        + ", ".join(f"{k} {s.median:.2f} s" for k, s in steps.items() if k != "run_design"),
        flush=True,
    )
    return out


def run(
    quick: bool,
    grids: tuple[int, ...] = (5, 10, 20, 40, 80),
    nus: tuple[float, ...] = (0.1, 1.0),
    repeats: int | None = None,
) -> dict[str, Any]:
    """All synthesis benchmarks; `repeats` overrides the default repeat counts."""
    r = repeats or (2 if quick else 5)
    rl = repeats or (1 if quick else 3)
    caps = {40: 1 if quick else 2, 80: 1}
    print("  LTI LMI vs slycot …", flush=True)
    out = {"lti": lti(r)}
    print("  LPV grids …", flush=True)
    _lpv_once(min(grids), nus[0])  # warm-up
    out["lpv_grid"] = lpv_grid(grids, nus, rl, caps)
    print("  paper design + certificate, instrumented …", flush=True)
    from maglev_lpv.design.settings import PAPER_DESIGN

    paper_grid = PAPER_DESIGN.grid_points
    out["paper_design"] = paper_design_split(
        rl, grid=paper_grid if paper_grid in grids else max(grids)
    )
    if paper_grid in grids:  # the whole design step at the paper's settings
        print("  run_design (paper settings), instrumented …", flush=True)
        out["run_design"] = run_design_split(rl)
    return out
