"""The certificate's proof step: what `brl_gain` accepts is a bound, what it refuses is not."""

from __future__ import annotations

import warnings
from fractions import Fraction

import numpy as np
import pytest

from maglev_lpv.design.certificate import (
    PiecewiseLinear,
    brl_gain,
    certainly_negative,
    certify,
    riccati_factor,
)
from maglev_lpv.design.genplant import generalized_plant
from maglev_lpv.design.hinf import closed_loop, design_scaling, hinf_norm, synthesize_lti
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.design.weights import paper_weights
from maglev_lpv.errors import SynthesisError

WEIGHTS = paper_weights()


@pytest.fixture(scope="module")
def loop():
    """The pointing H∞ design's weighted closed loop (scaled coordinates) and its H∞ norm."""
    sc = design_scaling(NOMINAL_PLANT, [WEIGHTS.pointing])
    lti = synthesize_lti(NOMINAL_PLANT, WEIGHTS.pointing, scaling=sc)
    g = generalized_plant(NOMINAL_PLANT, WEIGHTS.pointing).scaled(sc)
    cl = closed_loop(g, sc.scale_controller(*lti.K))
    return cl, hinf_norm(cl)


def test_equilibration_proves_a_badly_scaled_but_definite_matrix():
    M = np.diag([-1.0, -1e-20])  # negative definite, its norm 1e20 times its smallest eigenvalue
    assert certainly_negative(M, np.zeros((2, 2)))[0]


def test_a_matrix_within_rounding_of_singular_is_not_proved():
    M = np.array([[-1.0, 1.0], [1.0, -1.0 - 1e-17]])  # eigenvalue −5e-18, below rounding
    assert not certainly_negative(M, np.zeros((2, 2)))[0]
    # and an entry error bound the size of that margin refuses a clearly definite matrix too
    assert not certainly_negative(-np.eye(2), np.full((2, 2), 2.0))[0]


def one_point(loop_, P: np.ndarray) -> float:
    storage = PiecewiseLinear(np.array([0.0]))
    n = loop_[0].shape[0]
    return brl_gain([loop_], storage.cases(np.array([0.0])), storage, (0.0,), [P], [np.eye(n)])[0]


def test_riccati_factor_solves_the_bounded_real_riccati_equation(loop):
    cl, norm = loop
    A, B, C, D = cl
    g = 1.2 * norm
    T = riccati_factor(cl, g)
    X = T.T @ T
    R = g * np.eye(B.shape[1]) - D.T @ D / g
    L = X @ B + C.T @ D / g
    residual = A.T @ X + X @ A + C.T @ C / g + L @ np.linalg.solve(R, L.T)
    assert np.abs(residual).max() <= 1e-8 * np.abs(A.T @ X).max()
    # below the H∞ norm there is no stabilizing solution: the identity is returned instead
    np.testing.assert_array_equal(riccati_factor(cl, 0.5 * norm), np.eye(A.shape[0]))


def test_storage_that_is_not_positive_definite_or_not_dissipative_proves_nothing(loop):
    cl, norm = loop
    n = cl[0].shape[0]
    assert one_point(cl, -np.eye(n)) == np.inf
    # positive definite, but P A + A'P is not negative definite for this loop
    T = riccati_factor(cl, 1.2 * norm)
    P = T.T @ T
    P_bad = P + 1e3 * np.linalg.eigvalsh(P)[-1] * np.outer(np.eye(n)[0], np.eye(n)[0])
    assert one_point(cl, P_bad) == np.inf


def test_certificate_of_one_lti_loop_is_a_tight_proof(loop):
    cl, norm = loop
    cert = certify([cl], np.array([0.0]), 0.0)
    # measured: γ 4.4e-4 above the 50-digit norm, python-control's linfnorm 1.2e-7 below it
    assert norm <= cert.gamma <= 1.001 * norm
    assert cert.max_eig_lmi < 0 and cert.min_eig_P > 0


def test_unstable_loop_is_refused(loop):
    A, B, C, D = loop[0]
    with pytest.raises(SynthesisError, match="unstable at ρ = 0°"):
        certify([(A + 1e-3 * np.eye(A.shape[0]), B, C, D)], np.array([0.0]), 0.0)


def test_storage_nodes_must_be_grid_points(loop):
    with pytest.raises(ValueError, match="storage node"):
        certify([loop[0], loop[0]], np.array([0.0, 1.0]), 0.0, nodes=np.array([0.0, 0.5]))


# two-state loops with a pole near −1e-4 next to one near −100 (Riccati factor condition number
# about 1e5): their peak gain is at ω = 0, |D − C A⁻¹ B|, which `dc_gain` evaluates exactly
STIFF = (
    np.array([[630.1488534763063, -470.69900137260845], [850.932745419271, -635.6167931371625]]),
    np.array([[1.0310601652090412], [-1.7383210989009736]]),
    np.array([[-0.03926821095340596, 1.2143883468486907]]),
    np.array([[1.1148997621906016]]),
)
STIFF_D = (
    np.array([[11770.200567884864, 8812.802309657323], [-15856.116956177293, -11872.08521329442]]),
    np.array([[1.203258954116498], [0.6370732356261833]]),
    np.array([[0.5583399616951433, -3.772275156122734]]),
    np.array([[0.2606297490669398]]),
)


def dc_gain(cl) -> Fraction:
    """|D − C A⁻¹ B| of a two-state SISO loop, in exact rational arithmetic."""
    (a, b), (c, d) = ([Fraction(x) for x in row] for row in cl[0])
    b1, b2 = (Fraction(x) for x in cl[1][:, 0])
    c1, c2 = (Fraction(x) for x in cl[2][0])
    det = a * d - b * c
    x1, x2 = (d * b1 - b * b2) / det, (a * b2 - c * b1) / det
    return abs(Fraction(cl[3][0, 0]) - c1 * x1 - c2 * x2)


def test_certificate_of_a_stiff_loop_is_not_below_its_exact_norm():
    # the proof was about the loop rounded into the Riccati coordinates: it returned
    # 40008521.6 for this norm of 40008556.0 (caught only by the frozen-norm cross-check)
    gamma = certify([STIFF], np.array([0.0]), 0.0).gamma
    assert dc_gain(STIFF) <= Fraction(gamma) <= (1 + Fraction(1, 10**6)) * dc_gain(STIFF)


def test_storage_of_the_rounded_transformed_loop_proves_no_bound_below_the_norm():
    # storage in the Riccati coordinates F x: the stabilizing bounded-real solution of the loop
    # as rounded into them, at 1e-10 above its norm (7898223.3, 8.4e-7 below the true norm)
    F = np.array([[14.449896624569968, 10.726345067561756], [0.0, 9.526873488236503e-05]])
    Xt = np.array(
        [[1.863242204382436, 0.0006816988717275422], [0.0006816988717275422, 1.2000053282252348]]
    )
    storage = PiecewiseLinear(np.array([0.0]))
    gamma = brl_gain([STIFF_D], storage.cases(np.array([0.0])), storage, (0.0,), [Xt], [F])[0]
    # still a proof (it is within 1e-7 of the norm), but no longer a wrong one
    assert np.isfinite(gamma) and Fraction(gamma) >= dc_gain(STIFF_D)


def test_riccati_factor_of_a_loop_of_norm_zero_is_the_identity_without_warnings(loop):
    A, B, C, D = loop[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        T = riccati_factor((A, B, 0 * C, 0 * D), 0.0)
    np.testing.assert_array_equal(T, np.eye(A.shape[0]))
