"""Loop analysis: four-block = weighted closed loop, weight bounds, gain and phase margins."""

import math

import numpy as np
import pytest

from maglev_lpv.design.analysis import (
    BLOCKS,
    MARGIN_GRID,
    four_block,
    freqresp,
    loop_margins,
    loop_shapes,
    margins,
)
from maglev_lpv.design.genplant import generalized_plant
from maglev_lpv.design.hinf import closed_loop, slycot_hinfsyn, synthesize_lti
from maglev_lpv.design.plant import NOMINAL_PLANT, MagLevPlant
from maglev_lpv.design.weights import pointing_point, slewing_point

POINTS = {"pointing": pointing_point(), "slewing": slewing_point()}


@pytest.fixture(scope="module")
def designs():
    return {name: synthesize_lti(NOMINAL_PLANT, p, name) for name, p in POINTS.items()}


@pytest.mark.parametrize("name", POINTS)
def test_four_block_is_the_weighted_closed_loop(designs, name):
    """F_l(G, K) of design.genplant equals diag(W_e/R_eu, W_u)·[[S, −SP], [KS, −KSP]]·diag(R)."""
    p, K = POINTS[name], designs[name].K
    w = np.logspace(-5, 4, 400)
    F = freqresp(closed_loop(generalized_plant(NOMINAL_PLANT, p), K), w)
    b = four_block(NOMINAL_PLANT, K, w)
    We, Wu = p.We(w), p.Wu(w)
    expected = {
        (0, 0): We * b["S"],
        (0, 1): -We * b["SP"] * p.Rdu / p.Reu,
        (1, 0): Wu * b["KS"] * p.Reu,
        (1, 1): -Wu * b["KSP"] * p.Rdu,
    }
    for (i, j), value in expected.items():
        np.testing.assert_allclose(F[:, i, j], value, rtol=1e-6, atol=1e-9 * np.abs(value).max())


@pytest.mark.parametrize("name", POINTS)
def test_loop_shapes_below_weight_bounds(designs, name):
    d = designs[name]
    w = np.logspace(-6, 5, 4000)
    shapes = loop_shapes(NOMINAL_PLANT, d.K, POINTS[name], d.gamma, w)
    # ‖F_l‖∞ ≤ γ within verify_controller's 1e-3 tolerance (python-control's linfnorm on these
    # loops: within 1.2e-7 of the 50-digit peak of σ_max; 1.8e-5 on stiff loops), and every
    # entry is bounded by it
    for key in BLOCKS:
        assert np.all(shapes[key] <= shapes[f"{key}_bound"] * (1 + 1e-3)), key
    # the bounds are active: the design is not trivially inside them
    assert max(np.max(shapes[k] / shapes[f"{k}_bound"]) for k in BLOCKS) > 0.9


@pytest.mark.parametrize("source", ["lmi", "slycot"])
@pytest.mark.parametrize("name", POINTS)
def test_margins_of_hinf_controllers(designs, name, source):
    K = designs[name].K if source == "lmi" else slycot_hinfsyn(NOMINAL_PLANT, POINTS[name])[1]
    m = margins(NOMINAL_PLANT, K)
    assert m["stable"]
    for key in ("pm_deg", "gm_db", "gm_db_upper", "gm_db_lower", "wc_rad_s", "s_peak_db"):
        assert math.isfinite(m[key]), key
    assert 20.0 < m["pm_deg"] < 90.0
    assert m["gm_db_lower"] < 0.0 < m["gm_db_upper"]  # conditionally stable: a lower GM too
    assert m["gm_db"] == pytest.approx(min(m["gm_db_upper"], -m["gm_db_lower"]))
    assert MARGIN_GRID[0] < m["wc_rad_s"] < MARGIN_GRID[-1]
    # python-control's result on the same loop, to python-control's accuracy. Measured (control
    # 0.10.2, slycot 0.7.1, AMD EPYC) against the crossings refined in 50-digit mpmath from the
    # same A, B, C, D: ours are within 5e-10° / 5e-10 dB; stability_margins (ss → tf, polynomial
    # roots: "badly conditioned" numerators for the slycot controllers) is within 1e-9 for the
    # LMI controllers but off by 1.0e-4° / 1.7e-4 dB (pointing-slycot) and 1.2e-4° / 2.8e-4 dB
    # (slewing-slycot), and over 200 equivalent realizations of those loops (states scaled by
    # e^U(−1, 1)) by up to 1.5e-3° PM and 2.4e-3 dB GM: its accuracy. Tolerances 10× that.
    assert m["pm_deg"] == pytest.approx(m["control_pm_deg"], abs=1.5e-2)
    assert abs(m["control_gm_db"]) == pytest.approx(m["gm_db"], abs=2.5e-2)


def test_margins_do_not_depend_on_the_grid(designs):
    K = designs["pointing"].K
    coarse, fine = margins(NOMINAL_PLANT, K), margins(NOMINAL_PLANT, K, np.logspace(-6, 5, 20000))
    for key in ("pm_deg", "gm_db_upper", "gm_db_lower", "wc_rad_s"):
        assert coarse[key] == pytest.approx(fine[key], rel=1e-9), key


def test_margins_on_loop_with_known_crossings():
    """L = k (s+1)²/(s³ (s+10)²): ∠L = −180° where atan ω − atan(ω/10) = 45°, ω = (9 ± √41)/2."""
    plant = MagLevPlant(J=1.0)
    wc = 3.0
    k = wc**3 * (wc**2 + 100.0) / (wc**2 + 1.0)  # |L(j wc)| = 1

    def mag(x):
        return k * (x**2 + 1.0) / (x**3 * (x**2 + 100.0))

    # K = k (s+1)²/(s (s+10)²), controllable canonical form
    den = np.array([1.0, 20.0, 100.0, 0.0])
    num = k * np.array([1.0, 2.0, 1.0])
    A = np.vstack([-den[1:], np.eye(3)[:2]])
    B = np.array([[1.0], [0.0], [0.0]])
    C = num[None, :]
    m = margins(plant, (A, B, C, np.zeros((1, 1))))
    w180 = sorted([(9 - math.sqrt(41)) / 2, (9 + math.sqrt(41)) / 2])
    np.testing.assert_allclose(sorted(m["w180_rad_s"]), w180, rtol=1e-8)
    assert m["gm_db_lower"] == pytest.approx(-20 * math.log10(mag(w180[0])), abs=1e-8)
    assert m["gm_db_upper"] == pytest.approx(-20 * math.log10(mag(w180[1])), abs=1e-8)
    assert m["wc_rad_s"] == pytest.approx(wc, rel=1e-8)
    pm = 2 * math.degrees(math.atan(wc) - math.atan(wc / 10)) - 90.0
    assert m["pm_deg"] == pytest.approx(pm, abs=1e-7)


def test_margins_without_phase_crossing():
    """Lead on a double integrator, crossover at the maximum lead: PM = asin(9/11), no GM limit."""
    plant = MagLevPlant(J=1.0)
    z, p = 1.0, 10.0
    wc = math.sqrt(z * p)
    k = wc**2 * math.sqrt(wc**2 + p**2) / math.sqrt(wc**2 + z**2)
    K = (np.array([[-p]]), np.array([[1.0]]), np.array([[k * (z - p)]]), np.array([[k]]))
    m = margins(plant, K)
    assert m["w180_rad_s"] == []
    assert m["gm_db"] == math.inf and m["gm_db_upper"] == math.inf
    assert m["gm_db_lower"] == -math.inf
    assert m["pm_deg"] == pytest.approx(math.degrees(math.asin((p - z) / (p + z))), abs=1e-7)
    assert m["stable"]


def test_loop_margins_of_many_controllers_are_those_of_each(designs):
    """One batched sweep for several controllers (of one order) gives each one's margins; a
    static gain (order 0) too."""
    Ks = [designs["pointing"].K, designs["slewing"].K, designs["pointing"].K]
    batch = loop_margins(NOMINAL_PLANT, Ks)
    for K, m in zip(Ks, batch, strict=True):
        one = margins(NOMINAL_PLANT, K)
        assert m == {k: one[k] for k in m}
    # K = 1/2: L = −1/(2ω²) crosses |L| = 1 at ω = √½ with ∠L = −180° (PM 0), Im L ≡ 0
    gain = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[0.5]]))
    (static,) = loop_margins(MagLevPlant(J=1.0), [gain])
    assert static["w180_rad_s"] == []
    assert static["wc_all_rad_s"] == [pytest.approx(math.sqrt(0.5), rel=1e-12)]
    assert static["pm_deg"] == pytest.approx(0.0, abs=1e-9)
