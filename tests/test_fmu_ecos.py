"""All six FMUs in one ecos co-simulation (the second FMI importer), in a child process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from support import ecos_available


@pytest.fixture(scope="session")
def fmus(built):
    """{model name: .fmu path} of the session's six FMUs."""
    return built.paths


ECOS_RUN = """
import json, sys
from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure

fmus = json.loads(sys.argv[1])
ss = EcosSimulationStructure()
for name, path in fmus.items():
    ss.add_model(name.lower(), path)
for c in ("lpvcontroller", "hinfpointingcontroller", "hinfslewingcontroller",
          "switchingcontroller"):
    for signal in ("theta_ref", "theta_final"):
        ss.make_real_connection(f"slewreference::{signal}", f"{c}::{signal}")
    ss.make_real_connection("maglevplant::theta", f"{c}::theta")
ss.make_real_connection("lpvcontroller::tau_cmd", "maglevplant::tau_cmd")
# no disturbance: the test controllers have no integral action, the loop then settles on 0.05 rad
ss.add_parameter_set("p", {"slewreference::theta_end": 0.05, "slewreference::rate": 0.002,
                           "slewreference::t_start": 1.0, "switchingcontroller::rho_switch": 0.01,
                           "maglevplant::disturbance_scale": 0.0})
sim = EcosSimulation(structure=ss, step_size=0.1)
assert sim.init(parameter_set="p"), EcosLib.get_last_error()
sim.step_until(60.0)
print(json.dumps({"theta": sim.get_real("maglevplant::theta"),
                  "mode": sim.get_integer("switchingcontroller::mode"),
                  "theta_ref": sim.get_real("slewreference::theta_ref")}))
sim.terminate()
sim.free()
"""


@pytest.mark.skipif(not ecos_available(), reason="ecospy (or its libtbb12) not installed")
def test_all_six_fmus_in_one_ecos_simulation(fmus: dict[str, Path]) -> None:
    paths = json.dumps({name: str(path) for name, path in fmus.items()})
    run = subprocess.run(
        [sys.executable, "-c", ECOS_RUN, paths], capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["theta_ref"] == 0.05 and result["mode"] == 1
    assert abs(result["theta"] - 0.05) < 0.01
