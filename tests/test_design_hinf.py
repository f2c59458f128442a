"""LTI H∞ synthesis: LMI γ vs the slycot reference, stability, closed-loop H∞ ≤ γ, SDP failures."""

import math

import numpy as np
import pytest

from maglev_lpv.design.analysis import feedback_poles
from maglev_lpv.design.genplant import generalized_plant
from maglev_lpv.design.hinf import (
    STORAGE_BOUND,
    closed_loop,
    design_scaling,
    hinf_norm,
    slycot_hinfsyn,
    synthesize_lti,
    verify_controller,
)
from maglev_lpv.design.lmi import SynthesisSdp, check_lmis, solve_lmis
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.design.weights import paper_weights, pointing_point, slewing_point
from maglev_lpv.errors import SynthesisError

POINTS = {"pointing": pointing_point(), "slewing": slewing_point()}
GRID = paper_weights().grid(20)


@pytest.fixture(scope="module")
def designs():
    return {name: synthesize_lti(NOMINAL_PLANT, p, name) for name, p in POINTS.items()}


@pytest.mark.parametrize("name", POINTS)
def test_lmi_gamma_matches_slycot_at_design_points(designs, name):
    gamma_ref, _K = slycot_hinfsyn(NOMINAL_PLANT, POINTS[name])
    # slycot's γ (SB10AD, gtol √eps) is within 8e-9 of its gtol=1e-12 value and its controller
    # reaches ‖F_l‖∞ ≤ 1e-5 above it; the LMI γ_opt is 4.7e-5 … 2.2e-4 above slycot's on the
    # 20-point grid (the storage bound, measured): 1 % is the paper-level agreement asked for
    assert designs[name].gamma_opt == pytest.approx(gamma_ref, rel=0.01)


@pytest.mark.parametrize("rho", GRID, ids=[f"{math.degrees(r):.2f}deg" for r in GRID])
def test_lmi_gamma_matches_slycot_on_frozen_grid(rho):
    point = paper_weights().at(rho)
    gamma_ref, _K = slycot_hinfsyn(NOMINAL_PLANT, point)
    d = synthesize_lti(NOMINAL_PLANT, point)
    # slycot's γ (SB10AD, gtol √eps) is within 8e-9 of its gtol=1e-12 value and its controller
    # reaches ‖F_l‖∞ ≤ 1e-5 above it; the LMI γ_opt is 4.7e-5 … 2.2e-4 above slycot's on this
    # grid (the storage bound, measured): 1 % is the paper-level agreement asked for
    assert d.gamma_opt == pytest.approx(gamma_ref, rel=0.01)


@pytest.mark.parametrize("name", POINTS)
def test_controller_stabilizes_plant(designs, name):
    poles = feedback_poles(NOMINAL_PLANT, designs[name].K)
    assert poles.size == 2 + designs[name].K[0].shape[0]
    assert np.all(poles.real < 0)


@pytest.mark.parametrize("name", POINTS)
def test_closed_loop_hinf_below_gamma(designs, name):
    d = designs[name]
    norm = hinf_norm(closed_loop(generalized_plant(NOMINAL_PLANT, POINTS[name]), d.K))
    assert d.gamma_opt <= d.gamma
    assert norm <= d.gamma
    # the weighted loop cannot beat the optimum (small slack for the solver's accuracy; the
    # norm, python-control's linfnorm, is within 1.2e-7 of the 50-digit peak here, and the
    # back-off puts it 2.0e-2 above γ_opt: measured)
    assert norm >= d.gamma_opt * (1 - 1e-3)


def _scaled_pointing_plant():
    sc = design_scaling(NOMINAL_PLANT, [POINTS["pointing"]])
    return generalized_plant(NOMINAL_PLANT, POINTS["pointing"]).scaled(sc)


@pytest.mark.parametrize("fraction", [0.0, 0.5, 0.99])
def test_gamma_below_optimum_raises_with_status(fraction):
    """Below γ_opt the fixed-γ SDP only finds a negative coupling margin: it must say so."""
    g = _scaled_pointing_plant()
    sdp = SynthesisSdp([g], np.array([0.0]), bound=STORAGE_BOUND)
    gamma = fraction * sdp.minimize_gamma().gamma
    with pytest.raises(
        SynthesisError, match=r"no controller reaches γ = .* margin .* ≤ 0 \(Clarabel [A-Za-z]+\)"
    ):
        sdp.maximize_coupling(gamma)


def test_perturbed_lmi_solution_does_not_verify_and_names_status():
    g = _scaled_pointing_plant()
    sol = solve_lmis([g], np.array([0.0]), bound=STORAGE_BOUND)
    sol.gamma *= 0.5  # the stored variables no longer satisfy the LMI at this γ
    with pytest.raises(SynthesisError, match=rf"does not verify \(status {sol.status}\)"):
        check_lmis(sol, [g], nu=0.0)


def test_verify_controller_rejects_unstable_and_too_large_norm(designs):
    g = generalized_plant(NOMINAL_PLANT, POINTS["pointing"])
    zero = (np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    with pytest.raises(SynthesisError, match="does not stabilize"):
        verify_controller(g, zero, gamma=1.0)
    d = designs["pointing"]
    with pytest.raises(SynthesisError, match="exceeds"):
        verify_controller(g, d.K, gamma=0.5 * d.closed_loop_hinf)
