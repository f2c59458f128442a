"""FMI Cross-Check package: `maglev-lpv export-crosscheck --fmus DIR --out DIR`.

Layout (FMI Cross-Check rules; <platform> = fmpy.platform, e.g. linux64):
    <out>/fmus/2.0/cs/<platform>/maglev-lpv/<version>/<Model>/
        <Model>.fmu       the FMU as built
        <Model>_in.csv    inputs at the communication points t_k = k·h (models with inputs)
        <Model>_ref.csv   reference outputs at t_k
        <Model>_ref.opt   StartTime, StopTime, StepSize (= h), RelTol
        ReadMe.txt        what the model is, how the files were made, how to compare
How the files are made: the inputs come from the scenario's closed loop (default
paper_ramp_nominal) run by the fmpy master (cosim.master, Gauss-Seidel); each controller gets the
signals of its own closed loop, the plant those of the scenario's first controller. The
reference outputs come from replaying each FMU alone with its default parameters (as a
cross-check importer runs it): initialize with the inputs at t_0 and record the outputs, then for
each k set the inputs of t_k, doStep(t_k, h) and record the outputs at t_k+1. An output with
direct feedthrough (the plant's tau_applied = sat(tau_cmd)) is recorded after doStep with the
step's input still set, so at t_k+1 it is sat(tau_cmd(t_k)).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from fmpy import platform, read_model_description
from fmpy.util import write_csv

from maglev_lpv.interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU
from maglev_lpv.metadata import package_version

from .fmi import Slave
from .master import CoSimulation
from .run import run_scenario
from .scenario import SCENARIO_DIR, Scenario, load_scenario
from .trajectory import Trajectory

TOOL = "maglev-lpv"
DEFAULT_SCENARIO = SCENARIO_DIR / "paper_ramp_nominal.toml"
REL_TOL = 1e-6  # written to _ref.opt (required field); the FMUs integrate with a fixed RK4 step

README = """{model}: FMI 2.0 co-simulation FMU exported by {tool} {version} (pythonfmu 0.7).
{description}

Experiment: {model}_ref.opt (start {start} s, stop {stop} s, communication step {step} s).
Inputs: {inputs}.
Outputs in {model}_ref.csv: {outputs}.
Inputs come from the closed loop of scenario "{scenario}" ({scenario_description}).
Reference: the FMU alone, default parameters, inputs of t_k set before doStep(t_k, h), outputs
recorded after it (at t_k + h); a direct-feedthrough output is recorded before the next input.
Requirements of the importer: a Python >= 3.11 with numpy (pythonfmu FMUs need a Python
interpreter, needsExecutionTool = true; see the project docs for LD_PRELOAD/PYTHONPATH/PYTHONHOME).
Compare with fmpy's cross-check band (fmpy.util.validate_result): the exporter's own check
(tests/test_interop_crosscheck.py) requires no sample outside the band.
"""


def model_dir(out: Path, model: str) -> Path:
    """<out>/fmus/2.0/cs/<platform>/maglev-lpv/<version>/<model>."""
    return Path(out) / "fmus" / "2.0" / "cs" / platform / TOOL / package_version() / model


def closed_loop_inputs(trajectory: Trajectory, scenario: Scenario) -> dict[str, dict]:
    """Inputs at the communication points for each model from a closed-loop trajectory."""
    controller = {
        "theta_ref": trajectory.theta_ref,
        "theta_final": np.full_like(trajectory.time, scenario.reference.final),
        "theta": trajectory.theta,
    }
    return {PLANT_FMU: {"tau_cmd": trajectory.tau_cmd}, "controller": controller}


def replay(path: Path, inputs: dict[str, np.ndarray], h: float) -> np.ndarray:
    """Outputs of the FMU alone with default parameters for `inputs` given at t_k = k·h.

    Returns a structured array (time and every output; Integer outputs as int) at t_0..t_N,
    N = len of the inputs − 1 (or of `inputs["time"]` for a model without inputs).
    """
    md = read_model_description(str(path))
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    real = [v.name for v in outputs if v.type == "Real"]
    ints = [v for v in outputs if v.type != "Real"]
    names = [n for n in inputs if n != "time"]
    n = len(next(iter(inputs.values()))) - 1
    slave = Slave(path, names, real)
    try:
        u = np.column_stack([inputs[k] for k in names]) if names else np.zeros((n + 1, 0))
        slave.initialize({}, tuple(u[0]))
        rows = []

        def record(t: float) -> None:
            values = [slave.fmu.getInteger([v.valueReference])[0] for v in ints]
            rows.append((t, *slave.y, *values))

        record(0.0)
        for k in range(n):
            if names:
                slave.u[:] = u[k]
                slave.set()
            slave.step(k * h, h)
            record((k + 1) * h)
    finally:
        slave.close()
    dtype = [("time", float), *((r, float) for r in real), *((v.name, int) for v in ints)]
    return np.array(rows, dtype=dtype)


def _write_model(
    out: Path, fmu: Path, inputs: dict[str, np.ndarray], scenario: Scenario, description: str
) -> Path:
    folder = model_dir(out, fmu.stem)
    folder.mkdir(parents=True, exist_ok=True)
    model = fmu.stem
    shutil.copy2(fmu, folder / f"{model}.fmu")
    t = np.arange(scenario.n_steps + 1) * scenario.step
    if inputs:
        data = np.array(
            list(zip(t, *inputs.values(), strict=True)),
            dtype=[("time", float), *((k, float) for k in inputs)],
        )
        write_csv(folder / f"{model}_in.csv", data)
    ref = replay(fmu, inputs or {"time": t}, scenario.step)
    write_csv(folder / f"{model}_ref.csv", ref)
    (folder / f"{model}_ref.opt").write_text(
        f"StartTime,0.0\nStopTime,{scenario.stop_time!r}\nStepSize,{scenario.step!r}\n"
        f"RelTol,{REL_TOL!r}\n"
    )
    (folder / "ReadMe.txt").write_text(
        README.format(
            model=model,
            tool=TOOL,
            version=package_version(),
            description=description,
            start=0.0,
            stop=scenario.stop_time,
            step=scenario.step,
            inputs=", ".join(inputs) or "none",
            outputs=", ".join(ref.dtype.names[1:]),
            scenario=scenario.name,
            scenario_description=scenario.description,
        )
    )
    return folder


def export_crosscheck(fmus: Path, out: Path, scenario_file: Path = DEFAULT_SCENARIO) -> list[Path]:
    """Write the cross-check package of every FMU in `fmus` under `out`; the model folders.

    The scenario should use the FMUs' default plant parameters (the reference replays use the
    defaults); controllers of the scenario whose FMU is missing are skipped.
    """
    scenario = load_scenario(scenario_file)
    fmus = Path(fmus)
    controllers = [
        c for c in scenario.controllers if (fmus / f"{CONTROLLER_FMUS[c]}.fmu").is_file()
    ]
    if not controllers or not (fmus / f"{PLANT_FMU}.fmu").is_file():
        raise FileNotFoundError(f"no plant or controller FMU of {scenario.name} in {fmus}")
    with CoSimulation(fmus) as sim:
        runs = {r.controller: r for r in run_scenario(scenario, sim, controllers)}
    folders = []
    for c in controllers:
        fmu = fmus / f"{CONTROLLER_FMUS[c]}.fmu"
        inputs = closed_loop_inputs(runs[c].trajectory, scenario)["controller"]
        folders.append(
            _write_model(out, fmu, inputs, scenario, read_model_description(str(fmu)).description)
        )
    for model, inputs in (
        (PLANT_FMU, closed_loop_inputs(runs[controllers[0]].trajectory, scenario)[PLANT_FMU]),
        (REFERENCE_FMU, {}),
    ):
        fmu = fmus / f"{model}.fmu"
        folders.append(
            _write_model(out, fmu, inputs, scenario, read_model_description(str(fmu)).description)
        )
    return folders
