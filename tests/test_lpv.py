"""LPV synthesis: SDP status, lower bound, certificate, dense checks, table, errors."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from maglev_lpv.design.artifacts import read_controller
from maglev_lpv.design.certificate import certify
from maglev_lpv.design.genplant import generalized_plant
from maglev_lpv.design.hinf import STORAGE_BOUND, closed_loop, design_scaling, synthesize_lti
from maglev_lpv.design.lmi import named_basis, solve_lmis
from maglev_lpv.design.lpv import (
    certified_lpv,
    check_failure,
    checked_lpv,
    frozen_norms,
    lpv_margins,
    synthesize_lpv,
)
from maglev_lpv.design.pipeline import lpv_figures
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.design.settings import BASES, PAPER_DESIGN
from maglev_lpv.design.summary import lpv_entry
from maglev_lpv.design.weights import DEG, paper_weights
from maglev_lpv.errors import ParameterError, SynthesisError

pytestmark = pytest.mark.slow

WEIGHTS = paper_weights()
GRID = 20


@pytest.fixture(scope="module")
def paper_lpv():
    """The paper's LPV design, its certificate and dense checks (certified_lpv with
    PAPER_DESIGN: grid 20, ν = 0.1°/s, structure "both"), computed once for the module."""
    assert (PAPER_DESIGN.grid_points, PAPER_DESIGN.nu_deg_s) == (GRID, 0.1)
    return certified_lpv(NOMINAL_PLANT, WEIGHTS, PAPER_DESIGN)


@pytest.fixture(scope="module")
def design(paper_lpv):
    """synthesize_lpv with the paper's settings, as certified_lpv ran it."""
    return paper_lpv.design


@pytest.fixture(scope="module")
def dense():
    return np.linspace(WEIGHTS.rho_p, WEIGHTS.rho_a, PAPER_DESIGN.check_points)


@pytest.fixture(scope="module")
def dense_norms(design, dense):
    return frozen_norms(NOMINAL_PLANT, WEIGHTS, design.table, dense)


def test_sdp_solutions_verify(design):
    sol = design.solution
    assert sol.status in ("optimal", "optimal_inaccurate")
    assert sol.max_eig_lmi <= 1e-6  # every LMI holds at the returned point
    assert sol.min_eig_coupling > 0  # back-off solution: strictly coupled, N = I − XY invertible
    assert np.isfinite(design.gamma_opt) and design.gamma == pytest.approx(
        design.backoff * design.gamma_opt
    )


def test_lpv_gamma_not_below_frozen_lower_bound(design):
    assert design.gamma_opt >= 0.99 * design.gamma_lower_bound
    # the lower bound itself is the frozen LTI optimum: pointing end ≈ the pointing design
    frozen_p = solve_lmis(
        [generalized_plant(NOMINAL_PLANT, WEIGHTS.pointing).scaled(design.scaling)],
        np.array([0.0]),
        bound=STORAGE_BOUND,
    ).gamma
    assert design.frozen_gamma[0] == pytest.approx(frozen_p, rel=1e-6)


def test_certificate_bounds_closed_loop(design, paper_lpv):
    cert = paper_lpv.certificate  # certify_design(plant, weights, design) on its default grid
    assert cert.max_eig_lmi <= 1e-8 and cert.min_eig_P > 0
    assert cert.grid_points == 2 * GRID - 1  # the synthesis grid and its midpoints
    # a true induced-L2 bound is no smaller than any frozen loop's H∞ norm
    assert cert.max_frozen_hinf <= cert.gamma <= 1.05 * design.gamma


def test_shipped_table_is_the_controller_at_the_synthesis_grid(design):
    assert design.table.extra["representation"] == PAPER_DESIGN.representation == "grid"
    np.testing.assert_array_equal(design.table.rho, design.rho_grid)
    assert design.table.extra["gamma_opt"] == design.gamma_opt


def test_dense_representation_is_the_formula_at_table_points():
    d = synthesize_lpv(
        NOMINAL_PLANT, WEIGHTS, 5, 0.1 * DEG, representation="dense", table_points=41
    )
    assert d.table.rho.size == 41 and d.table.extra["representation"] == "dense"
    with pytest.raises(ParameterError, match="representation"):
        synthesize_lpv(NOMINAL_PLANT, WEIGHTS, 5, 0.1 * DEG, representation="spline")


def pointing_loop():
    """The pointing H∞ design's weighted closed loop in the scaled coordinates, and its norm."""
    sc = design_scaling(NOMINAL_PLANT, [WEIGHTS.pointing])  # as certify_design scales
    lti = synthesize_lti(NOMINAL_PLANT, WEIGHTS.pointing, scaling=sc)
    g = generalized_plant(NOMINAL_PLANT, WEIGHTS.pointing).scaled(sc)
    return closed_loop(g, sc.scale_controller(*lti.K)), lti.closed_loop_hinf


def test_certificate_of_one_lti_loop_bounds_its_hinf_norm():
    loop, norm = pointing_loop()
    cert = certify([loop], np.array([0.0]), 0.0)
    # python-control's linfnorm twice, in SI and in scaled coordinates: measured 8.5e-8 and
    # 1.2e-7 below the 50-digit peak of σ_max (3.5e-8 apart); 10× the worst, for each of two
    assert cert.max_frozen_hinf == pytest.approx(norm, rel=2.5e-6)
    # the proved bound is 4.4e-4 above the norm, linfnorm's error 1.2e-7 (measured)
    assert cert.gamma >= norm and cert.max_eig_lmi <= 1e-6 and cert.min_eig_P > 0


def test_certificate_of_one_lti_loop_is_tight():
    loop, norm = pointing_loop()
    cert = certify([loop], np.array([0.0]), 0.0)
    assert cert.gamma <= 1.03 * norm


def test_certificate_refuses_an_unstable_loop():
    sc = design_scaling(NOMINAL_PLANT, [WEIGHTS.pointing])
    A, B, C, D = sc.scale_controller(*synthesize_lti(NOMINAL_PLANT, WEIGHTS.pointing).K)
    g = generalized_plant(NOMINAL_PLANT, WEIGHTS.pointing).scaled(sc)
    loop = closed_loop(g, (A, B, -C, -D))
    with pytest.raises(SynthesisError, match="unstable at ρ = 0°"):
        certify([loop], np.array([0.0]), 0.0)


def test_frozen_norms_on_dense_grid(design, dense_norms):
    norms, poles = dense_norms
    assert np.all(poles < 0)  # stable at every frozen ρ
    assert np.all(norms <= 1.05 * design.gamma)


def test_table_interpolation_costs_nothing(design, dense):
    """Between table entries the interpolated controller is as good as the formula."""
    rho_mid = 0.5 * (design.table.rho[:-1] + design.table.rho[1:])[::9]
    interp, _ = frozen_norms(NOMINAL_PLANT, WEIGHTS, design.table, rho_mid)
    assert np.all(interp <= 1.05 * design.gamma)


def test_table_clips_outside_range(design):
    t = design.table
    for below, edge in ((0.0, t.rho[0]), (4.0, t.rho[-1])):
        for a, b in zip(t.at(below), t.at(edge), strict=True):
            np.testing.assert_array_equal(a, b)


def test_gain_margin_on_dense_grid(design, dense):
    m = lpv_margins(NOMINAL_PLANT, design.table, dense)
    assert np.all(np.isfinite(m["gm_db"]))
    assert m["gm_db"].min() >= 6.0


@pytest.mark.xfail(
    strict=True,
    reason="target PM >= 40° not reached with the paper's weights and storage basis: min PM "
    "36.38° (grid table; 35.22° with the 361-entry formula table, 39.99° with X constant at "
    "γ 3.76). The basis {1, r, r², r³, r⁴} reaches 41.24° but its certificate (1.692) exceeds "
    "1.05 γ = 1.300 and it loses in the time domain (1.6×, τ_d opposing: overshoot 21 % vs "
    "12 %); every frozen LTI optimum has PM ≥ 44.7°, the paper's LPVTools design 44.03°. "
    "Not loosened.",
)
def test_phase_margin_on_dense_grid(design, dense):
    m = lpv_margins(NOMINAL_PLANT, design.table, dense)
    assert m["pm_deg"].min() >= 40.0


def test_rate_dependent_structure_refuses_rho_dot_free_controller(design):
    sol = design.solution
    sol_both = type(sol)(**{**sol.__dict__, "structure": "both"})
    g = generalized_plant(NOMINAL_PLANT, WEIGHTS.at(1.0)).scaled(design.scaling)
    with pytest.raises(SynthesisError, match="needs ρ̇"):
        sol_both.controller(g, 1.0)


def test_infeasible_gamma_is_reported(design):
    gs = [
        generalized_plant(NOMINAL_PLANT, WEIGHTS.at(r)).scaled(design.scaling)
        for r in design.rho_grid
    ]
    with pytest.raises(SynthesisError, match="no controller reaches γ"):
        solve_lmis(
            gs,
            design.rho_grid,
            design.basis,
            design.nu,
            design.structure,
            gamma_fixed=0.5 * design.gamma_lower_bound,
            bound=STORAGE_BOUND,
        )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"grid_points": 1}, "grid_points"), ({"nu": -1.0}, "nu"), ({"backoff": 0.9}, "backoff")],
)
def test_bad_settings_name_the_field(kwargs, field):
    args = {"grid_points": GRID, "nu": 0.1 * DEG, **kwargs}
    with pytest.raises(ParameterError, match=field):
        synthesize_lpv(NOMINAL_PLANT, WEIGHTS, args.pop("grid_points"), **args)


def certified_summary(tmp_path, nu_deg_s: float, structure: str = "both", certified=None) -> dict:
    """certified_lpv (or `certified`, its result), its table written to
    tmp_path/controllers/lpv.json, its summary entry."""
    if certified is None:
        settings = dataclasses.replace(PAPER_DESIGN, nu=nu_deg_s * DEG, structure=structure)
        certified = certified_lpv(NOMINAL_PLANT, WEIGHTS, settings)
    certified.table.write(tmp_path / "controllers" / "lpv.json")
    summary = lpv_entry(certified)
    figures = lpv_figures(certified, WEIGHTS, tmp_path / "design")
    summary["figures"] = [str(p.relative_to(tmp_path)) for p in figures]
    return summary


@pytest.fixture(scope="module")
def paper_summary(paper_lpv, tmp_path_factory):
    """The paper design's summary entry, its table and figures written to a folder."""
    folder = tmp_path_factory.mktemp("paper_lpv")
    return folder, certified_summary(folder, 0.1, certified=paper_lpv)


def test_certified_lpv_table_and_summary(paper_summary):
    tmp_path, summary = paper_summary
    table = read_controller(tmp_path / "controllers" / "lpv.json")
    assert table.name == "lpv" and table.rho[0] == pytest.approx(WEIGHTS.rho_p)
    assert np.all(np.diff(table.rho) > 0) and table.rho[-1] == pytest.approx(WEIGHTS.rho_a)
    for key in (
        "basis",
        "rate_bound_deg_s",
        "structure",
        "gamma_opt",
        "gamma",
        "gamma_lower_bound_frozen",
        "certificate",
    ):
        assert key in summary
    assert summary["controller_needs_rho_dot"] is False
    json.dumps(summary)  # JSON-ready
    for fig in summary["figures"]:
        assert (tmp_path / fig).stat().st_size > 10_000


@pytest.mark.parametrize("nu_deg_s", [0.1, 1.0])
def test_rate_dropping_structure_is_written_only_when_certified(tmp_path, nu_deg_s, request):
    """'both' builds the controller at ρ̇ = 0, outside the synthesis LMIs: certified_lpv must
    either certify the table it returns or refuse with the numbers (ν = 0.1°/s with "both" is
    the paper's design: the module's one)."""
    try:
        if nu_deg_s == PAPER_DESIGN.nu_deg_s and PAPER_DESIGN.structure == "both":
            summary = request.getfixturevalue("paper_summary")[1]
        else:
            summary = certified_summary(tmp_path, nu_deg_s, "both")
    except SynthesisError as exc:
        assert "fails its checks" in str(exc)
        assert not (tmp_path / "controllers" / "lpv.json").exists()
        return
    assert summary["synthesis_lmis_cover_controller"] is False
    assert summary["certificate"]["induced_l2_bound"] <= 1.05 * summary["gamma"]
    assert summary["dense_grid"]["max_frozen_hinf"] <= 1.05 * summary["gamma"]
    assert summary["dense_grid"]["max_pole_real"] < 0


def test_constant_x_structure_passes_its_checks_at_the_ramp_rate(tmp_path):
    """X constant: ρ̇-free inside the LMIs; certified also at ν = 1°/s, the ramp's actual rate."""
    summary = certified_summary(tmp_path, 1.0, "X_const")
    assert summary["synthesis_lmis_cover_controller"] is True
    assert summary["gamma_opt"] >= 0.99 * summary["gamma_lower_bound_frozen"]
    assert summary["certificate"]["induced_l2_bound"] <= 1.05 * summary["gamma"]
    assert summary["dense_grid"]["max_frozen_hinf"] <= 1.05 * summary["gamma"]


@pytest.mark.parametrize("basis", [b for b in BASES if b != PAPER_DESIGN.basis])
def test_every_basis_is_certified_or_refused_with_its_numbers(basis):
    """Another storage basis: its SDP solution verifies, γ_opt respects the frozen lower bound,
    and check_failure (certified_lpv raises its message) either passes it or names the basis,
    its certificate and the limit, as measured."""
    settings = dataclasses.replace(PAPER_DESIGN, basis=basis)
    checked = checked_lpv(NOMINAL_PLANT, WEIGHTS, settings)
    d, cert = checked.design, checked.certificate
    assert d.basis.describe() == named_basis(basis, WEIGHTS).describe()
    assert d.solution.max_eig_lmi <= 1e-6 and d.gamma_opt >= 0.99 * d.gamma_lower_bound
    assert cert.gamma >= (1 - 1e-4) * cert.max_frozen_hinf
    failure = check_failure(checked, settings)
    limit = settings.check_tolerance * d.gamma
    if cert.gamma <= limit and checked.dense.frozen_hinf.max() <= limit:
        assert failure is None
    else:
        assert f"basis '{basis}'" in failure and f"certificate {cert.gamma:.4g}" in failure
