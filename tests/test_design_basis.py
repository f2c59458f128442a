"""The storage functions' bases: values and ρ-derivatives of each named basis, the weights'
blend slope, the names the CLI accepts, and that a basis that fails its certificate is refused
with the numbers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from maglev_lpv.cli import build_parser
from maglev_lpv.design.lmi import Basis, Power, named_basis, power_basis
from maglev_lpv.design.lpv import check_failure
from maglev_lpv.design.settings import BASES, PAPER_DESIGN
from maglev_lpv.design.weights import paper_weights
from maglev_lpv.errors import ParameterError

WEIGHTS = paper_weights()
RHO = np.linspace(WEIGHTS.rho_p, WEIGHTS.rho_a, 37)


def test_paper_basis_is_the_former_power_formula_bit_for_bit():
    """The paper's basis gives the same floating-point numbers as the powers-only Basis did
    (r^p and p r^(p-1)/ρ_a), so its design and lpv.json do not change."""
    b = named_basis("paper", WEIGHTS)
    for rho in RHO:
        r = rho / WEIGHTS.rho_a
        np.testing.assert_array_equal(b.f(rho), [r**p for p in (0, 2, 4)])
        np.testing.assert_array_equal(
            b.df(rho), [p * r ** (p - 1) / WEIGHTS.rho_a if p > 0 else 0.0 for p in (0, 2, 4)]
        )
    assert b.describe() == "{1, r^2, r^4}, r = rho/3.14159 rad"


@pytest.mark.parametrize("name", list(BASES))
@pytest.mark.parametrize("interpolation", ["normalized", "literal"])
def test_every_basis_derivative_matches_finite_differences(name, interpolation):
    weights = dataclasses.replace(WEIGHTS, interpolation=interpolation, steepness=2.0)
    b = named_basis(name, weights)
    assert len(b) == len(BASES[name][1])
    h = 1e-6
    for rho in RHO[1:-1]:
        fd = (b.f(rho + h) - b.f(rho - h)) / (2 * h)
        np.testing.assert_allclose(b.df(rho), fd, rtol=1e-6, atol=1e-8)
    assert b.f(RHO[0])[0] == 1.0 and b.df(RHO[0])[0] == 0.0


def test_sigma_basis_runs_from_0_to_1_over_the_domain():
    b = named_basis("sigma", WEIGHTS)
    np.testing.assert_allclose(b.f(WEIGHTS.rho_p), [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(b.f(WEIGHTS.rho_a), [1.0, 1.0, 1.0], rtol=1e-15)
    # σ is clipped outside [ρ_p, ρ_a]: its slope there is 0, inside it is positive
    assert WEIGHTS.blend_slope(WEIGHTS.rho_p / 2) == 0.0 and WEIGHTS.blend_slope(4.0) == 0.0
    assert all(WEIGHTS.blend_slope(r) > 0 for r in RHO)


def test_unknown_basis_names_the_field_and_the_allowed_names():
    with pytest.raises(ParameterError, match="basis = 'cubic' is invalid: allowed paper, "):
        named_basis("cubic", WEIGHTS)
    with pytest.raises(ValueError, match="must start with 0"):
        power_basis((1, 2))
    with pytest.raises(ValueError, match="must start with the constant 1"):
        Basis((Power(2),), "r")


def test_cli_offers_every_basis():
    parser = build_parser()
    for name in BASES:
        assert parser.parse_args(["design", "--basis", name, "--out", "o"]).basis == name
    with pytest.raises(SystemExit):
        parser.parse_args(["design", "--basis", "cubic", "--out", "o"])


class _Checked:
    """The parts of a CertifiedLpv that check_failure reads."""

    def __init__(self, gamma: float, certificate: float, norms: list[float]) -> None:
        self.design = type("D", (), {"gamma": gamma})()
        self.certificate = type("C", (), {"gamma": certificate})()
        self.dense = type(
            "K", (), {"frozen_hinf": np.array(norms), "max_pole_real": np.array([-5e-5])}
        )()


def test_a_certificate_above_the_tolerance_is_refused_with_its_numbers():
    settings = dataclasses.replace(PAPER_DESIGN, basis="sigma")
    assert check_failure(_Checked(1.46, 1.50, [1.3]), settings) is None
    why = check_failure(_Checked(1.46, 1.704, [1.345]), settings)
    assert why is not None
    assert "basis 'sigma'" in why and "certificate 1.704" in why and "1.05·γ = 1.533" in why
    assert check_failure(_Checked(1.46, float("nan"), [1.3]), settings) is not None
