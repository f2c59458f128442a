"""Plant and weight parameters: bad inputs rejected by name, end points of the tanh schedule."""

import math
import re
from dataclasses import replace

import pytest

from maglev_lpv.design.plant import MagLevPlant
from maglev_lpv.design.weights import (
    DEG,
    ScheduledWeights,
    paper_weights,
    pointing_point,
    slewing_point,
)
from maglev_lpv.errors import ParameterError

NAN = float("nan")


@pytest.mark.parametrize(
    ("field", "make"),
    [
        ("J", lambda: MagLevPlant(J=0.0)),
        ("J", lambda: MagLevPlant(J=-0.006)),
        ("J", lambda: MagLevPlant(J=NAN)),
        ("tau_max", lambda: MagLevPlant(tau_max=0.0)),
        ("disturbance_scale", lambda: MagLevPlant(disturbance_scale=-1.0)),
        ("A (epsilon)", lambda: replace(pointing_point(), A=1.0)),
        ("A (epsilon)", lambda: replace(pointing_point(), A=1.5)),
        ("A (epsilon)", lambda: replace(pointing_point(), A=0.0)),
        ("A (epsilon)", lambda: replace(pointing_point(), A=NAN)),
        ("h", lambda: pointing_point(h=1.0)),
        ("h", lambda: pointing_point(h=0.5)),
        ("M", lambda: replace(pointing_point(), M=NAN)),
        ("wB", lambda: replace(pointing_point(), wB=-0.05)),
        ("Reu", lambda: replace(slewing_point(), Reu=0.0)),
        ("rho_a", lambda: replace(paper_weights(), rho_p=1.0, rho_a=0.5)),
        ("rho_a", lambda: replace(paper_weights(), rho_a=paper_weights().rho_p)),
        ("rho_p", lambda: replace(paper_weights(), rho_p=NAN)),
        ("steepness", lambda: paper_weights(steepness=0.0)),
        ("interpolation", lambda: paper_weights(interpolation="cubic")),
        ("grid points", lambda: paper_weights().grid(0)),
    ],
)
def test_bad_input_names_the_field(field, make):
    with pytest.raises(ParameterError, match=rf"^{re.escape(field)} = .* allowed"):
        make()


def _literal_sigma_p(w: ScheduledWeights) -> float:
    """σ(ρ_p) of the paper's formula with ρ in rad: (1 + tanh(ρ_p − β))/2, β = mid-point."""
    return 0.5 * (1.0 + math.tanh(w.rho_p - (0.5 * (w.rho_a - w.rho_p) + w.rho_p)))


def test_literal_interpolation_misses_the_end_points():
    w = paper_weights(interpolation="literal")
    reu_p = w.at(w.rho_p).Reu / w.pointing.Reu
    expected = 1.0 + _literal_sigma_p(w) * (w.slewing.Reu / w.pointing.Reu - 1.0)
    assert reu_p == pytest.approx(expected, rel=1e-12)
    assert reu_p - 1.0 == pytest.approx(
        0.37, abs=0.01
    )  # the paper's formula taken literally: 37 % above R_eu,p
    assert w.at(w.rho_a).Reu < w.slewing.Reu * 0.99


def test_normalized_interpolation_hits_the_end_points():
    w = paper_weights()
    assert w.interpolation == "normalized"
    for key, value in w.pointing.to_dict().items():
        assert getattr(w.at(w.rho_p), key) == pytest.approx(value, rel=1e-12), key
    for key, value in w.slewing.to_dict().items():
        assert getattr(w.at(w.rho_a), key) == pytest.approx(value, rel=1e-12), key
    # outside [ρ_p, ρ_a] the weights stay at the end points (LTI behaviour)
    assert w.at(0.0) == w.at(w.rho_p) and w.at(2 * math.pi) == w.at(w.rho_a)


@pytest.mark.parametrize("steepness", [0.5, 1.0, 3.0])
def test_schedule_is_monotone_for_any_steepness(steepness):
    w = paper_weights(steepness=steepness)
    blends = [w.blend(r) for r in w.grid(50)]
    assert blends[0] == pytest.approx(0.0, abs=1e-12) and blends[-1] == pytest.approx(1.0)
    assert all(b1 > b0 for b0, b1 in zip(blends, blends[1:], strict=False))


def test_paper_design_points_in_si():
    p, a = pointing_point(), slewing_point()
    tau_max = MagLevPlant().tau_max
    assert p.Reu == pytest.approx(DEG / (0.75 * tau_max))
    assert a.Reu == pytest.approx(10 * p.Reu)
    assert (p.A, a.A, p.wB, a.wB) == (1e-3, 0.1, 0.05, 0.025)
