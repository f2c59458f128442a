"""AffineSdp: what it compiles is the numpy LMI, and misuse of solve's scalar maps is refused."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_lpv.design.sdp import AffineSdp, InfeasibleSdp, block, scal, tr


def problem() -> tuple[AffineSdp, tuple]:
    """min t with X ≼ t I, X ≽ L'L, L₁₂ ≥ 1 (L added after the first LMI): t = 1."""
    sdp = AffineSdp()
    t, X = sdp.scalar(), sdp.sym(2)
    sdp.nsd(lambda t, X: X - scal(t) * np.eye(2), [t, X])
    L = sdp.full(1, 2)
    sdp.nsd(lambda X, L: block([[-X, tr(L)], [L, -np.ones((1, 1))]]), [X, L])
    sdp.nsd(lambda L: 1.0 - L[..., :, 1:2], [L])
    return sdp, (t, X, L)


def test_probed_coefficients_reproduce_the_numpy_lmi():
    sdp, (t, X, L) = problem()
    rng = np.random.default_rng(0)
    x = rng.standard_normal(sdp.size)
    F, f0, m = sdp.lmis[1]
    lmi = block([[-X.unpack(x), L.unpack(x).T], [L.unpack(x), -np.ones((1, 1))]])
    np.testing.assert_allclose((F @ x + f0).reshape(m, m), lmi, rtol=0, atol=1e-14)


def test_fixed_scalars_are_parameters_of_one_compiled_problem():
    sdp, (t, X, L) = problem()
    assert sdp.solve({t: 1.0})[t] == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(RuntimeError, match="no new variables"):
        sdp.scalar()
    for value in (2.0, 3.0):
        assert sdp.solve({}, fixed={t: value})[t] == value
    assert len(sdp._compiled) == 2
    with pytest.raises(InfeasibleSdp, match="infeasible") as exc:
        sdp.solve({}, fixed={t: 0.5})
    assert exc.value.infeasible


def test_solve_takes_only_scalars_and_fixed_values_within_their_bounds():
    sdp, (t, X, L) = problem()
    with pytest.raises(ValueError, match="fixed takes scalar variables only, got a 1×2"):
        sdp.solve({t: 1.0}, fixed={L: 0.0})  # was: only L₁₁ fixed, L₁₂ left free
    with pytest.raises(ValueError, match="cost takes scalar variables only, got a 2×2"):
        sdp.solve({X: 1.0})  # was: the cost of X₁₁ alone
    with pytest.raises(ValueError, match="fixed value 2.0 is above the scalar's upper bound"):
        sdp.solve({}, fixed={t: 2.0}, upper={t: 1.0})  # was: the bound ignored
