"""ecos (the second FMI importer) runs the paper's ramp scenario like the fmpy master.

ecos is Jacobi only (see cosim.topology): it is compared with the same FMUs run by fmpy in the
Jacobi order; the Gauss-Seidel master differs from that by one communication step of delay.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import support as common
from importers import compare, ecos_spec, run_ecos
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.run import run_scenario


@pytest.fixture(scope="session")
def fmus(built):
    """the folder of the session's six FMUs."""
    return built.folder


@pytest.mark.slow
@common.needs_ecos
@pytest.mark.parametrize("name", common.RAMPS)
@pytest.mark.parametrize("controller", ["lpv", "hinf_pointing"])
def test_ecos_agrees_with_fmpy(fmus, name: str, controller: str) -> None:
    sc = common.scenario(name)
    result = run_ecos(ecos_spec(sc, controller, fmus=fmus))
    reference = common.jacobi(fmus, name, controller)
    assert len(result.time) == sc.n_steps + 1
    agreement = compare(result, reference)
    print(
        json.dumps(
            {"ecos": [name, controller], "max_abs": {k: a.max_abs for k, a in agreement.items()}}
        )
    )
    common.assert_agree(agreement, reference)


@pytest.mark.slow
def test_gauss_seidel_master_is_one_step_ahead_of_jacobi(fmus) -> None:
    sc = common.scenario("paper_ramp_1p6")
    jac = common.jacobi(fmus, "paper_ramp_1p6", "lpv")
    with CoSimulation(fmus) as sim:
        gs = run_scenario(sc, sim, ["lpv"])[0].trajectory
    # The first torque from a non-zero error e_1: the master applies it on [t_1, t_2), the
    # Jacobi order one step later on [t_2, t_3).
    assert gs.tau_cmd[0] == jac.tau_cmd[0] == jac.tau_cmd[1] == 0.0
    assert gs.tau_cmd[1] != 0.0 and jac.tau_cmd[2] == gs.tau_cmd[1]
    # the difference is far outside the agreement limit (the comparison sees the order) ...
    agreement = compare(gs, jac)
    assert agreement["theta"].max_abs > 1e3 * common.limit(jac, "theta")
    # ... but inside fmpy's epsilon band: the band alone cannot tell the orders apart
    assert all(a.outliers == 0.0 for a in agreement.values())
    np.testing.assert_array_equal(gs.theta_ref, jac.theta_ref)


def test_compare_rejects_other_times(fmus) -> None:
    jac = common.jacobi(fmus, "paper_ramp_nominal", "hinf_pointing")
    shifted = common.rows(jac, 0)
    shifted.time = shifted.time + 0.05
    with pytest.raises(ValueError, match="communication points"):
        compare(shifted, jac)


def test_ecos_spec_needs_one_source(fmus) -> None:
    with pytest.raises(ValueError, match="exactly one"):
        ecos_spec(common.scenario("paper_ramp_nominal"), "lpv")
