"""The closed loop in other FMI importers (ecos, libcosim), and the comparison with the master.

Test code (ecospy and libcosimpy are test extras), not installed with the package. The loop's
topology, the Jacobi order and the rows of a Jacobi trajectory: cosim.topology. ecos (its only
algorithm, `fixed_step_algorithm`) and libcosim are Jacobi; ecos has no Gauss-Seidel option, so
the importers are compared with the master's Jacobi run (CoSimulation.run(..., order="jacobi")).

libcosim (DNV's Open Simulation Platform library, Python `libcosimpy`) keeps time in integer
nanoseconds: t_k = k·h exactly (h a whole number of nanoseconds), converted to a double for every
fmi2DoStep, so the step sizes the FMUs get are t_k+1 − t_k in doubles, h within ~1e-13 s at
t = 600 s.

The ecos and libcosim runs happen in a child process (`python tests/importers.py SPEC.json
OUT.csv`, the job's "importer" picks the tool): the pythonfmu FMUs of one process share one
Python interpreter, and a fresh process keeps the importers apart (and a crash of the importer's
native code from the caller).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maglev_lpv.cosim.scenario import Scenario
from maglev_lpv.cosim.topology import CONNECTIONS, SIGNALS, component_models, scenario_parameters
from maglev_lpv.cosim.trajectory import COLUMNS, Trajectory


# ---- ecos ---------------------------------------------------------------------------------------
def importer_spec(
    scenario: Scenario, controller: str, fmus: Path | None = None, ssp: Path | None = None
) -> dict:
    """Job for an importer child process (run_ecos, run_libcosim): from the FMUs in `fmus` (a
    system with the connections and parameter values built in code) or from an SSP archive (its
    own connections, parameter set named after the scenario, and, for libcosim, step)."""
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


ecos_spec = importer_spec
"""The job of run_ecos (the same job as for run_libcosim)."""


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


def _run_child(spec: dict, importer: str, timeout: float) -> Trajectory:
    """Run an importer_spec job with `importer` in a child Python process."""
    with tempfile.TemporaryDirectory(prefix=f"maglev_{importer}_") as tmp:
        job, out = Path(tmp) / "spec.json", Path(tmp) / f"{importer}.csv"
        job.write_text(json.dumps({**spec, "importer": importer}))
        run = subprocess.run(
            [sys.executable, __file__, str(job), str(out)],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        if run.returncode != 0 or not out.is_file():
            how = f"signal {-run.returncode}" if run.returncode < 0 else run.returncode
            raise RuntimeError(f"{importer} child failed ({how}):\n{run.stderr[-3000:]}")
        return Trajectory.read_csv(out)


def run_ecos(spec: dict, timeout: float = 600.0) -> Trajectory:
    """Run an importer_spec job with ecospy in a child Python process; the Jacobi trajectory."""
    return _run_child(spec, "ecos", timeout)


# ---- libcosim -----------------------------------------------------------------------------------
NS_PER_S = 1_000_000_000
"""libcosim keeps time points and steps in integer nanoseconds."""


def to_nanoseconds(seconds: float) -> int:
    """`seconds` as libcosim's integer nanoseconds; refuses a value that is not a whole number of
    them (libcosim would truncate it, and its time grid would drift from k·h)."""
    ns = round(seconds * NS_PER_S)
    if ns <= 0 or ns / NS_PER_S != seconds:
        raise ValueError(f"{seconds!r} s is not a positive whole number of nanoseconds")
    return ns


LIBCOSIM_ONE_SAMPLE_LATE = ("tau_cmd", "tau_applied")
"""Signals that libcosim's observers show one communication point late. libcosim samples every
FMU right after its fmi2DoStep, before the connections pass the new outputs on: at t_k the
plant's input τ_cmd still holds the torque of [t_k−1, t_k), and its direct-feedthrough output
τ_applied = sat(τ_cmd) was computed from that input. The Jacobi row k (τ_cmd held on
[t_k, t_k+1)) is libcosim's sample k+1 of these two; the other signals are outputs computed in
the step to t_k, sample k."""


def _libcosim_samples(observer, slave: int, reference: int, n: int) -> tuple[list, list]:
    """(time points [ns], values) of a real variable at steps 0..n from a time-series observer.

    libcosimpy 0.0.6 trims the samples it returns by the number of step numbers equal to 0,
    which drops the last sample of a request that starts at step 0: step 0 is therefore read
    on its own, steps 1..n in a second request, and the step numbers are checked.
    """
    t0, s0, v0 = (x[:1] for x in observer.time_series_real_samples(slave, reference, 0, 2))
    t, s, v = observer.time_series_real_samples(slave, reference, 1, n)
    if [*s0, *s] != list(range(n + 1)):
        raise RuntimeError(f"libcosim recorded steps {s0 + s[:3]}...{s[-3:]}, not 0..{n}")
    return [*t0, *t], [*v0, *v]


def _libcosim_child(spec: dict, out: Path) -> None:
    """Run an importer_spec job with libcosim in this process, write the Jacobi trajectory
    (rows t = 0 after initialization .. n·h, on libcosim's time grid) to `out` (CSV). One step
    more is taken for the torques held on the last row (LIBCOSIM_ONE_SAMPLE_LATE).

    From an SSP: CosimExecution.from_ssp_file(path) without a step, i.e. libcosim's own fixed
    step from the archive's OSP annotation (and its first parameter set, the scenario's). From
    the FMUs: the system is built here (slaves, connections, initial values of the parameters).
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)  # its debug log would fill stdout
    n = spec["n_steps"]
    slaves = []  # the local slaves stay referenced while the execution runs
    if "ssp" in spec:
        from maglev_lpv.cosim.ssp import osp_base_step

        if osp_base_step(Path(spec["ssp"])) is None:  # libcosimpy 0.0.6 would segfault
            raise RuntimeError(f"{spec['ssp']} has no OSP FixedStepAlgorithm annotation")
        execution = CosimExecution.from_ssp_file(spec["ssp"])
    else:
        execution = CosimExecution.from_step_size(to_nanoseconds(spec["step"]))
        for name, path in spec["models"].items():
            slaves.append(CosimLocalSlave(fmu_path=path, instance_name=name))
            execution.add_local_slave(slaves[-1])
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    variables = {
        c: {v.name.decode(): v for v in execution.slave_variables(i)} for c, i in index.items()
    }
    if "ssp" not in spec:
        for src, out_var, sink, in_var in spec["connections"]:
            code = execution.connect_real_variables(
                index[src],
                variables[src][out_var].reference,
                index[sink],
                variables[sink][in_var].reference,
            )
            if code != 0:
                raise RuntimeError(f"libcosim cannot connect {src}.{out_var} -> {sink}.{in_var}")
        setters = {
            CosimVariableType.REAL: execution.real_initial_value,
            CosimVariableType.INTEGER: execution.integer_initial_value,
            CosimVariableType.BOOLEAN: execution.boolean_initial_value,
        }
        for key, value in spec["parameters"].items():
            c, name = key.split("::")
            v = variables[c][name]
            if not setters[CosimVariableType(v.type)](index[c], v.reference, value):
                raise RuntimeError(f"libcosim cannot set {c}.{name} = {value!r}")
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    ids = [(index[c], variables[c][v].reference) for c, v in SIGNALS.values()]
    for slave, reference in ids:
        observer.start_time_series(slave, reference, CosimVariableType.REAL)
    if not execution.step(n + 1):
        from libcosimpy._internal import get_last_error_message

        raise RuntimeError(f"libcosim step failed: {get_last_error_message()}")
    samples = [_libcosim_samples(observer, s, r, n + 1) for s, r in ids]
    if len({tuple(t) for t, _ in samples}) != 1:
        raise RuntimeError("libcosim recorded the signals at different time points")
    time = np.array(samples[0][0][: n + 1], dtype=np.int64) / NS_PER_S  # as libcosim converts
    columns = [
        np.array(v[1:] if name in LIBCOSIM_ONE_SAMPLE_LATE else v[:-1], dtype=float)
        for name, (_, v) in zip(SIGNALS, samples, strict=True)
    ]
    Trajectory(time, *columns).write_csv(out)
    del execution, slaves


def run_libcosim(spec: dict, timeout: float = 600.0) -> Trajectory:
    """Run an importer_spec job with libcosimpy in a child Python process; the Jacobi
    trajectory, rows k = 0..N on libcosim's time grid (k·h from integer nanoseconds)."""
    return _run_child(spec, "libcosim", timeout)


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
        print(f"usage: python {__file__} SPEC.json OUT.csv", file=sys.stderr)
        return 2
    spec = json.loads(Path(argv[0]).read_text())
    child = {"ecos": _ecos_child, "libcosim": _libcosim_child}[spec.get("importer", "ecos")]
    child(spec, Path(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
