"""design.ipm against Clarabel on small LMI problems, and as the certificate's first solver."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from test_design_certificate import STIFF, dc_gain

from maglev_lpv.design import ipm
from maglev_lpv.design.certificate import certify
from maglev_lpv.design.sdp import AffineSdp, InfeasibleSdp, scal, tr


def random_symmetric(rng: np.random.Generator, m: int) -> np.ndarray:
    A = rng.standard_normal((m, m))
    return 0.5 * (A + A.T)


def chain(seed: int, nodes: int = 10, n: int = 3, m: int = 5):
    """A certificate-like SDP: node matrices P_k (n×n), and per interval one m×m LMI in
    (γ, P_k, P_k+1) that holds strictly at P = I, γ = 1; its cost is bounded (the multipliers
    X_k = I satisfy the dual equations, up to the cost on γ). Returns (sdp, γ, Ps, cost)."""
    rng = np.random.default_rng(seed)
    sdp = AffineSdp()
    gamma = sdp.scalar()
    Ps = [sdp.sym(n) for _ in range(nodes)]
    I_n = np.eye(n)
    for P in Ps:
        sdp.nsd(lambda P: 1e-3 * I_n - P, [P])
    for k in range(nodes - 1):
        E0, E1 = rng.standard_normal((2, m, n))
        M0 = random_symmetric(rng, m)
        M0 -= (np.linalg.eigvalsh(M0 + E0 @ E0.T + E1 @ E1.T)[-1] + 1.0) * np.eye(m)

        def lmi(g, P, Q, E0=E0, E1=E1, M0=M0):  # noqa: ANN001, ANN202
            M = M0 + E0 @ P @ tr(E0) + E1 @ Q @ tr(E1) + (1.0 - scal(g)) * np.eye(m)
            return 0.5 * (M + tr(M))

        sdp.nsd(lmi, [gamma, Ps[k], Ps[k + 1]])
    return sdp, gamma, Ps


def lmi_values(sdp: AffineSdp, x: np.ndarray) -> list[np.ndarray]:
    """Each LMI's matrix F x + f0 at x."""
    out = []
    for F, f0, m in sdp.lmis:
        out.append((F @ x[: F.shape[1]] + f0).reshape(m, m))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ipm_matches_clarabel_on_random_chains(seed):
    sdp, gamma, _ = chain(seed)
    cl = sdp.solve({gamma: 1.0}, solver="clarabel")
    res = sdp.solve({gamma: 1.0}, solver="ipm")
    assert res.status == "optimal" and res.raw_status == "ipm converged"
    assert abs(res[gamma] - cl[gamma]) <= 1e-6 * (1 + abs(cl[gamma]))
    for M in lmi_values(sdp, res.x):
        assert np.linalg.eigvalsh(0.5 * (M + M.T))[-1] <= 1e-7 * max(1.0, np.abs(M).max())


def test_fixed_scalars_and_upper_bounds_are_honoured():
    sdp, gamma, Ps = chain(3, nodes=4)
    t = sdp.scalar()  # a scalar in no LMI but a bound: maximize t ≤ 2.5
    cost, upper = {gamma: 1.0, t: -1.0}, {t: 2.5}
    cl = sdp.solve(cost, upper=upper, solver="clarabel")
    res = sdp.solve(cost, upper=upper, solver="ipm")
    assert res[t] == pytest.approx(2.5, abs=1e-6)
    assert res[gamma] == pytest.approx(cl[gamma], rel=1e-6)
    # γ fixed above its minimum: only t is optimized
    fixed = {gamma: cl[gamma] + 1.0}
    res = sdp.solve({t: -1.0}, fixed=fixed, upper=upper, solver="ipm")
    assert res[gamma] == fixed[gamma] and res[t] == pytest.approx(2.5, abs=1e-6)


@pytest.mark.parametrize("definite", [True, False])
def test_banded_normal_equations_solve_the_dense_system(definite):
    sdp, gamma, _ = chain(4, nodes=12)
    groups, free_idx, _ = sdp._compile_ipm((), ())
    blocks = [ipm.Blocks(idx, F, f0) for idx, F, f0, _ in groups]
    n = free_idx.size
    normal = ipm._Normal(blocks, n)
    assert normal.banded and normal.k == 1  # γ is the border, the node values a band
    rng = np.random.default_rng(0)
    schur, dense = [], np.zeros((n, n))
    for b in blocks:
        G, p = b.idx.shape
        V = rng.standard_normal((G, p, p + 2))
        # not definite: Cholesky fails and the dense LU of the same M is used
        schur.append(V @ np.swapaxes(V, -1, -2) - (0.0 if definite else 3.0) * np.eye(p))
        for g in range(G):
            dense[np.ix_(b.idx[g], b.idx[g])] += schur[-1][g]
    normal.factor(schur, np.zeros(n, dtype=bool))
    assert (normal.lu is None) == definite
    r = rng.standard_normal(n)
    np.testing.assert_allclose(normal.solve(r), np.linalg.solve(dense, r), rtol=1e-8, atol=1e-10)


def test_infeasible_lmis_get_a_clear_status():
    sdp = AffineSdp()
    P = sdp.sym(2)
    x = sdp.scalar()
    I2 = np.eye(2)
    sdp.nsd(lambda P: I2 - P, [P])  # P ⪰ I
    sdp.nsd(lambda P, x: P + scal(x) * I2, [P, x])  # P ⪯ −x I
    sdp.nsd(lambda x: -scal(x)[..., :1, :1], [x])  # x ≥ 0: so P ⪯ 0, contradiction
    with pytest.raises(InfeasibleSdp) as clarabel:
        sdp.solve({x: 1.0}, solver="clarabel")
    with pytest.raises(InfeasibleSdp, match="ipm infeasible") as exc:
        sdp.solve({x: 1.0}, solver="ipm")
    assert exc.value.infeasible and clarabel.value.infeasible


def test_an_lmi_in_fixed_scalars_only_is_checked_as_a_constant():
    sdp = AffineSdp()
    g, x = sdp.scalar(), sdp.scalar()
    I2 = np.eye(2)
    sdp.nsd(lambda g: -scal(g) * I2, [g])  # g ≥ 0: a constant once g is fixed
    sdp.nsd(lambda x, g: scal(g - x) * I2, [x, g])  # x ≥ g
    assert sdp.solve({x: 1.0}, fixed={g: 0.5}, solver="ipm")[x] == pytest.approx(0.5, abs=1e-7)
    with pytest.raises(InfeasibleSdp, match="ipm infeasible"):
        sdp.solve({x: 1.0}, fixed={g: -0.5}, solver="ipm")


def test_unknown_solver_is_refused():
    sdp, gamma, _ = chain(0, nodes=2)
    with pytest.raises(ValueError, match="solver 'mosek' is not one of 'clarabel', 'ipm'"):
        sdp.solve({gamma: 1.0}, solver="mosek")


def test_ipm_proves_the_stiff_loop_as_tightly():
    # γ 4e7 next to P̃ ≈ I: posed in units of the frozen norm, the IPM proposes the storage
    cert = certify([STIFF], np.array([0.0]), 0.0)
    assert cert.status == "ipm converged"
    assert float(dc_gain(STIFF)) <= cert.gamma <= (1 + 1e-6) * float(dc_gain(STIFF))


def test_certificate_falls_back_to_clarabel_when_the_ipm_fails(monkeypatch, caplog):
    def failing(c, groups, **kw):  # noqa: ANN001, ANN202
        return ipm.Result(np.zeros(c.size), "numerical_failure", 3, 0.0, 1.0, 1.0, 1.0)

    monkeypatch.setattr(ipm, "solve", failing)
    with caplog.at_level(logging.INFO, logger="maglev_lpv.design.certificate"):
        cert = certify([STIFF], np.array([0.0]), 0.0)
    assert cert.status.startswith("clarabel ")
    assert "ipm proposed no storage that proves a bound" in caplog.text
    assert "ipm numerical_failure" in caplog.text


def test_an_ipm_that_runs_out_of_iterations_raises_its_status():
    sdp, gamma, _ = chain(0)
    with pytest.raises(InfeasibleSdp, match=r"'solver_error' \(ipm max_iterations\)") as exc:
        sdp.solve({gamma: 1.0}, solver="ipm", options={"max_iterations": 3})
    assert not exc.value.infeasible
