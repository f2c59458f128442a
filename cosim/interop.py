"""The closed loop in other FMI importers (ecos), in the Jacobi order, and the comparison.

Topology (shared by the SSP export, cosim.ssp): three components, named as in SSP_COMPONENTS,
    reference (SlewReference.fmu) ─ θ_ref, θ_final ─▶ controller ─ τ_cmd ─▶ plant (MagLevPlant.fmu)
    plant ─ θ ─▶ controller.

Execution order and the one-step delay. cosim.master runs Gauss-Seidel (controller, then plant):
at t_k the controller samples e_k = θ_ref(t_k) − θ(t_k) and the plant holds its new output
τ = C x_k+1 + D e_k on [t_k, t_k+1). ecos (its only algorithm, `fixed_step_algorithm`) is Jacobi:
at t_k every FMU gets the outputs of the others at t_k, all step (in parallel), then the
connections transfer. The plant therefore holds the controller's output at t_k,
C x_k + D e_k−1, computed from the sample at t_k−1: one communication step (h) more delay on the
whole controller output than the master. Other importers that step every FMU with the previous
outputs behave the same way (fmpy.ssp; expected of Simulink's FMU blocks, docs/simulink.md).
ecos has no Gauss-Seidel option, so the master runs the same FMUs through fmpy in the Jacobi order
(CoSimulation.run(..., order="jacobi")) and the importers are compared with that run.

Rows of a Jacobi trajectory: row k holds what every importer sees at the communication point
t_k = k·h: θ_ref, θ, ω, τ_dist at t_k, the controller outputs at t_k (τ_cmd, held by the plant on
[t_k, t_k+1), and ρ, the ρ sampled at t_k−1) and τ_applied = sat(τ_cmd).

The ecos runs happen in a child process
(`python -m maglev_lpv.cosim.interop SPEC.json OUT.csv`): the pythonfmu FMUs of one process
share one Python interpreter, and a fresh process keeps the importers apart.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU
from .scenario import Scenario
from .trajectory import COLUMNS, Trajectory

REFERENCE, CONTROLLER, PLANT = "reference", "controller", "plant"
SSP_COMPONENTS = (REFERENCE, CONTROLLER, PLANT)
"""Component (instance) names of the closed loop, in the Gauss-Seidel order of cosim.master."""

CONNECTIONS = (
    (REFERENCE, "theta_ref", CONTROLLER, "theta_ref"),
    (REFERENCE, "theta_final", CONTROLLER, "theta_final"),
    (PLANT, "theta", CONTROLLER, "theta"),
    (CONTROLLER, "tau_cmd", PLANT, "tau_cmd"),
)
"""(source component, output, sink component, input) of every connection."""

SIGNALS = {
    "theta_ref": (REFERENCE, "theta_ref"),
    "theta": (PLANT, "theta"),
    "omega": (PLANT, "omega"),
    "tau_cmd": (PLANT, "tau_cmd"),  # the plant's input: the torque it holds over the step
    "tau_applied": (PLANT, "tau_applied"),
    "tau_dist": (PLANT, "tau_dist"),
    "rho": (CONTROLLER, "rho"),
}
"""Trajectory column (after time) → (component, variable) that an importer records."""


def component_models(controller: str) -> dict[str, str]:
    """Component name → FMU model name for the closed loop of `controller` (e.g. "lpv")."""
    return {REFERENCE: REFERENCE_FMU, CONTROLLER: CONTROLLER_FMUS[controller], PLANT: PLANT_FMU}


def scenario_parameters(scenario: Scenario, controller: str) -> dict[str, dict[str, float | bool]]:
    """Component name → {FMU parameter: value [SI]} for `controller` in `scenario`."""
    return {
        REFERENCE: scenario.reference.fmu_parameters(),
        CONTROLLER: scenario.controller_fmu_parameters(controller),
        PLANT: scenario.plant_parameters(),
    }


# ---- ecos ---------------------------------------------------------------------------------------
def ecos_spec(
    scenario: Scenario, controller: str, fmus: Path | None = None, ssp: Path | None = None
) -> dict:
    """Job for the ecos child process: from the FMUs in `fmus` (an ecos structure with the
    connections and a parameter set built here) or from an SSP archive (its own connections and
    parameter set, named after the scenario)."""
    if (fmus is None) == (ssp is None):
        raise ValueError("give exactly one of fmus, ssp")
    spec = {"step": scenario.step, "n_steps": scenario.n_steps, "parameter_set": scenario.name}
    if ssp is not None:
        return {**spec, "ssp": str(Path(ssp).resolve())}
    models = {
        c: str((Path(fmus) / f"{m}.fmu").resolve()) for c, m in component_models(controller).items()
    }
    values = {
        f"{c}::{name}": value
        for c, p in scenario_parameters(scenario, controller).items()
        for name, value in p.items()
    }
    return {**spec, "models": models, "connections": CONNECTIONS, "parameters": values}


def _ecos_child(spec: dict, out: Path) -> None:
    """Run an ecos_spec job in this process and write the Jacobi trajectory to `out` (CSV)."""
    from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure

    h, n = spec["step"], spec["n_steps"]
    if "ssp" in spec:
        sim = EcosSimulation(step_size=h, ssp_path=spec["ssp"])
    else:
        structure = EcosSimulationStructure()
        for name, path in spec["models"].items():
            structure.add_model(name, path)
        for src, out_var, sink, in_var in spec["connections"]:
            structure.make_real_connection(f"{src}::{out_var}", f"{sink}::{in_var}")
        structure.add_parameter_set(spec["parameter_set"], spec["parameters"])
        sim = EcosSimulation(step_size=h, structure=structure)
    if not sim.init(parameter_set=spec["parameter_set"]):
        raise RuntimeError(f"ecos init failed: {EcosLib.get_last_error()}")
    ids = [f"{c}::{v}" for c, v in SIGNALS.values()]
    rows = np.empty((n + 1, len(COLUMNS)))
    for k in range(n + 1):
        if k:
            sim.step()
        rows[k] = k * h, *(sim.get_real(i) for i in ids)
    sim.terminate()
    sim.free()
    Trajectory(*rows.T.copy()).write_csv(out)


def run_ecos(spec: dict, timeout: float = 600.0) -> Trajectory:
    """Run an ecos_spec job with ecospy in a child Python process; the Jacobi trajectory."""
    with tempfile.TemporaryDirectory(prefix="maglev_ecos_") as tmp:
        job, out = Path(tmp) / "spec.json", Path(tmp) / "ecos.csv"
        job.write_text(json.dumps(spec))
        run = subprocess.run(
            [sys.executable, "-m", __name__, str(job), str(out)],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        if run.returncode != 0 or not out.is_file():
            raise RuntimeError(f"ecos child failed ({run.returncode}):\n{run.stderr[-3000:]}")
        return Trajectory.read_csv(out)


# ---- the ecos command line (a non-Python host, docs/scripting.md) -------------------------------
def read_ecos_csv(path: Path) -> Trajectory:
    """The Jacobi trajectory from a CSV written by the ecos command line (all variables logged).

    ecos writes "iterations, time, <instance>::<variable>[REAL], ..." with the values printed
    by std::to_string (6 decimals): a resolution of 1e-6 in SI units. Rows: t = 0 (after
    initialization) to one step before the stop time.
    """
    with open(path) as f:
        header = [h.strip() for h in f.readline().split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    col = {h: i for i, h in enumerate(header)}
    columns = [data[:, col["time"]]]
    columns += [data[:, col[f"{c}::{v}[REAL]"]] for c, v in SIGNALS.values()]
    return Trajectory(*columns)


# ---- comparison ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class SignalAgreement:
    """One signal of a result against the reference run [SI units of the signal]."""

    max_abs: float  # largest |y − y_ref| over the common communication points
    outliers: float  # fraction of samples outside fmpy's cross-check epsilon band (0..1)


def compare(result: Trajectory, reference: Trajectory) -> dict[str, SignalAgreement]:
    """Per signal: largest deviation from the reference row at the same time, and the fraction
    of samples outside fmpy's epsilon band.

    The band is fmpy.util.validate_signal, the FMI cross-check comparison (±10 % of the
    reference's range around it, widened by ±20 of 1000 resampled points in time). The times of
    `result` must be communication points of `reference` (a subset of its rows: ecos stops one
    step early, fmpy.ssp has no row for t = 0).
    """
    from fmpy.util import validate_signal

    h = reference.time[1] - reference.time[0]
    rows = np.rint((result.time - reference.time[0]) / h).astype(int)
    if (
        rows.min() < 0
        or rows.max() >= len(reference.time)
        or np.max(np.abs(reference.time[rows] - result.time)) > 1e-6 * h
    ):
        raise ValueError("the result's times are not communication points of the reference")
    out = {}
    for name in SIGNALS:
        y, y_ref = getattr(result, name), getattr(reference, name)
        *_, outliers = validate_signal(t=result.time, y=y, t_ref=reference.time.copy(), y_ref=y_ref)
        out[name] = SignalAgreement(
            float(np.max(np.abs(y - y_ref[rows]))), float(np.mean(outliers))
        )
    return out


def _main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(f"usage: python -m {__spec__.name} SPEC.json OUT.csv", file=sys.stderr)
        return 2
    _ecos_child(json.loads(Path(argv[0]).read_text()), Path(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
