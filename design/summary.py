"""The design summary (schema "maglev-lpv/design-summary/1"): what `Design.write` stores in
design/summary.json and what the report reads (γ, margins, certificate, checks, timings)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from maglev_lpv.metadata import environment

from .designfile import compare_with_paper, paper_file
from .weights import ScheduledWeights

if TYPE_CHECKING:
    from .lpv import CertifiedLpv
    from .pipeline import Design, LtiResult

SUMMARY_SCHEMA = "maglev-lpv/design-summary/1"
SUMMARY_FILE = "summary.json"

WEIGHT_FORM = {
    "We": "W_e(s) = (s/M + wB)/(s + wB*A)",
    "Wu": "W_u(s) = (s/wu + 1)/(s/(wu*h) + 1)",
    "z1": "z1 = W_e * Reu^-1 * e,  e = r - theta,  r = Reu * w1",
    "z2": "z2 = W_u * u,  u = tau_cmd",
    "d": "d = Rdu * w2 (input disturbance torque)",
    "schedule": "p(rho) = p_p + (p_a - p_p) * sigma(rho) for every weight parameter p",
    "sigma_literal": "sigma = (1 + tanh(k*(rho - beta)))/2,  beta = (rho_a - rho_p)/2 + rho_p",
    "sigma_normalized": "sigma = (tanh(k*(rho - beta)) - tanh(k*(rho_p - beta)))"
    " / (tanh(k*(rho_a - beta)) - tanh(k*(rho_p - beta)))",
}


def json_safe(x: object) -> object:
    """Plain JSON values: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple | np.ndarray):
        return [json_safe(v) for v in x]
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer | int):
        return int(x)
    if isinstance(x, np.floating | float):
        return float(x) if math.isfinite(x) else None
    return x


def endpoint_check(weights: ScheduledWeights) -> dict:
    """p(ρ_p)/p_p and p(ρ_a)/p_a of R_eu, ω_B, A for both interpolations (1 = exact)."""
    result = {}
    for kind in ("normalized", "literal"):
        sw = replace(weights, interpolation=kind)
        at_p, at_a = sw.at(sw.rho_p), sw.at(sw.rho_a)
        result[kind] = {
            f"{key}_at_rho_{end}_ratio": getattr(val, key) / getattr(ref, key)
            for key in ("Reu", "wB", "A")
            for end, val, ref in (("p", at_p, sw.pointing), ("a", at_a, sw.slewing))
        }
    return result


def weights_summary(weights: ScheduledWeights, rho: np.ndarray) -> dict:
    """Form, interpolation, steepness and the weights at every synthesis grid point (SI)."""
    return {
        "form": WEIGHT_FORM,
        "interpolation": weights.interpolation,
        "steepness_per_rad": weights.steepness,
        "rho_p": weights.rho_p,
        "rho_a": weights.rho_a,
        "pointing": weights.pointing.to_dict(),
        "slewing": weights.slewing.to_dict(),
        "grid": [{"rho": float(r), **weights.at(r).to_dict()} for r in rho],
        "endpoint_check": endpoint_check(weights),
    }


def lti_entry(r: LtiResult) -> dict:
    """summary.json entry of one LTI H∞ controller."""
    d, m = r.design, r.margins
    return {
        "file": f"controllers/{d.name}.json",
        "rho": [r.rho],
        "gamma": d.gamma,
        "gamma_opt": d.gamma_opt,
        "gamma_slycot": r.gamma_slycot,
        "gamma_ratio_lmi_slycot": d.gamma_opt / r.gamma_slycot,
        "closed_loop_hinf": d.closed_loop_hinf,
        "max_cl_pole_real": d.max_cl_pole_real,
        "min_pm_deg": m["pm_deg"],
        "min_gm_db": m["gm_db"],
        "gm_db_upper": m["gm_db_upper"],
        "gm_db_lower": m["gm_db_lower"],
        "wc_rad_s": m["wc_rad_s"],
        "w180_rad_s": m["w180_rad_s"],
        "s_peak_db": m["s_peak_db"],
        "solve_time_s": d.solve_time_s,
        "slycot_time_s": r.slycot_time_s,
        "sdp_status": d.lmi.status if d.lmi else None,
        "slycot_controller_margins": {
            "min_pm_deg": r.slycot_margins["pm_deg"],
            "min_gm_db": r.slycot_margins["gm_db"],
        },
    }


def lpv_entry(c: CertifiedLpv) -> dict:
    """summary.json entry of the certified LPV controller."""
    d, cert, dense = c.design, c.certificate, c.dense
    return {
        "controller": "controllers/lpv.json",
        "structure": d.structure,
        "controller_needs_rho_dot": False,
        "synthesis_lmis_cover_controller": d.structure != "both",
        "basis": d.basis.describe(),
        "basis_terms": [t.label for t in d.basis.terms],
        "rate_bound_deg_s": math.degrees(d.nu),
        "rate_bound_rad_s": d.nu,
        "grid_rho": d.rho_grid.tolist(),
        "gamma_opt": d.gamma_opt,
        "backoff": d.backoff,
        "gamma": d.gamma,
        "gamma_lower_bound_frozen": d.gamma_lower_bound,
        "frozen_gamma_grid": d.frozen_gamma.tolist(),
        "table_points": int(d.table.rho.size),
        "representation": d.table.extra.get("representation"),
        "certificate": {
            "induced_l2_bound": cert.gamma,
            "grid_points": cert.grid_points,
            "rate_bound_rad_s": cert.nu,
            "max_relative_lmi_eig": cert.max_eig_lmi,
            "max_frozen_hinf_on_grid": cert.max_frozen_hinf,
            "solver_status": cert.status,
            "solver_gamma": cert.solver_gamma,
            "storage": "piecewise linear between the synthesis grid points",
        },
        "dense_grid": {
            "rho": dense.rho.tolist(),
            "frozen_hinf": dense.frozen_hinf.tolist(),
            "max_frozen_hinf": float(dense.frozen_hinf.max()),
            "max_pole_real": float(dense.max_pole_real.max()),
            "pm_deg": dense.margins["pm_deg"].tolist(),
            "gm_db": dense.margins["gm_db"].tolist(),
            "min_pm_deg": dense.min_pm_deg,
            "min_gm_db": dense.min_gm_db,
        },
        "solver": d.solution.info,
        "times_s": d.times,
    }


def margin_checks(design: Design, requirements: dict[str, float]) -> list[dict]:
    """Per controller: its smallest phase margin [deg] and |gain margin| [dB] (the LPV one's
    over the dense ρ grid) against the requirements (min_pm_deg, min_gm_db), pass or fail."""
    found = {name: (r.margins["pm_deg"], r.margins["gm_db"]) for name, r in design.lti.items()}
    if design.lpv is not None:
        found["lpv"] = (design.lpv.dense.min_pm_deg, design.lpv.dense.min_gm_db)
    rows = []
    for name, (pm, gm) in found.items():
        pm_ok = bool(pm >= requirements["min_pm_deg"])
        gm_ok = bool(gm >= requirements["min_gm_db"])
        rows.append(
            {
                "controller": name,
                "pm_deg": pm,
                "min_pm_deg": requirements["min_pm_deg"],
                "pm_pass": pm_ok,
                "gm_db": gm,
                "min_gm_db": requirements["min_gm_db"],
                "gm_pass": gm_ok,
                "pass": pm_ok and gm_ok,
            }
        )
    return rows


def design_file_entry(design: Design) -> dict | None:
    """The design file (name, SHA-256, text), the settings given instead of its own, its values
    beside the paper's (file units) and the margin requirements as pass/fail; None if the
    design was given as Python objects."""
    f = design.design_file
    if f is None:
        return None
    return {
        **f.record(),
        "description": f.description,
        "overrides": design.overrides,
        "against_paper": compare_with_paper(f),
        "paper_sha256": paper_file().sha256,
    }


def design_summary(design: Design) -> dict:
    """The whole summary of a design (JSON-safe)."""
    rho = design.weights.grid(design.settings.grid_points)
    worst = max(design.frozen_grid, key=lambda row: abs(row["ratio"] - 1.0))
    summary = {
        "schema": SUMMARY_SCHEMA,
        "units": {"angle": "rad", "torque": "N.m", "frequency": "rad/s", "time": "s"},
        "plant": design.plant.to_dict(),
        "controllers": {name: lti_entry(r) for name, r in design.lti.items()},
        "weights": weights_summary(design.weights, rho),
        "frozen_grid": design.frozen_grid,
        "frozen_grid_worst_ratio": worst["ratio"],
        "lpv_settings": {
            "nu_deg_s": design.settings.nu_deg_s,
            "grid_points": design.settings.grid_points,
            "structure": design.settings.structure,
            "basis": design.settings.basis,
            "backoff": design.settings.backoff,
        },
        "times_s": design.times,
        "environment": environment(),
        "design_file": design_file_entry(design),
        "margin_requirements": margin_checks(design, (design.design_file or paper_file()).checks),
    }
    if design.lpv is not None:
        summary["lpv"] = lpv_entry(design.lpv)
    return json_safe(summary)


def write_summary(folder: Path, summary: dict) -> Path:
    """folder/summary.json (non-finite numbers as null)."""
    path = Path(folder) / SUMMARY_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(summary), indent=1, ensure_ascii=False))
    return path


def read_summary(folder: Path) -> dict:
    """folder/summary.json as written by write_summary ({} if there is none)."""
    path = Path(folder) / SUMMARY_FILE
    return json.loads(path.read_text()) if path.is_file() else {}
