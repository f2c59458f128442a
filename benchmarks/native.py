"""Native vs pythonfmu FMUs: the LPV ramp (600 s at a 10 ms step, 60 000 steps) through the fmpy
master with both kinds in the same run (ratio of the medians), a per-step split of the native
run, and the ecos command-line host on the native FMUs.

Per-step split of the native run (µs per communication step):
- FMI calls: the master's 8 calls per step (3 doStep, 2 setReal, 3 getReal) made with the
  master's bound functions (cosim.fmi.Slave.set_real / do_step / get_real) in a bare loop:
  no status checks, no bookkeeping;
- of which FMI call overhead: the ctypes cost of those 8 calls, measured on a bound call that
  does no work in the FMU (getReal of one parameter); FMU code = FMI calls − overhead;
- master: the master's µs per step − FMI calls (status checks, stop flag, bus kept per row,
  trajectory assembly), from the ratio of the master's run to the bare loop timed alternately
  with it in every repeat.
The ecos command line (`ecos simulate` on the exported SSP) is timed as a process at two stop
times, with and without its CSV of every variable (--noCsv): the difference divided by the
difference in steps is the marginal cost of a step, without process start and FMU loading;
stepping RTF = step / marginal cost. The short run is its start-up time.

`python -m benchmarks.native CONTROLLERS_DIR [--repeats N] [--stop S]` prints the results as
JSON; `python -m benchmarks --only native` puts them in the benchmark table.
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import json
import shutil
import stat
import subprocess
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any

from benchmarks.cosimulation import STEP_S, STOP_S, _per_step, ramp
from benchmarks.timing import Stat, paired

TARGET_RTF_FMPY = 2000.0
TARGET_RTF_ECOS = 20000.0
CALLS_PER_STEP = 8
ECOS_SHORT = 0.01
"""The short ecos run: this fraction of the long one's steps (start-up and FMU loading), at least
ECOS_MIN_STEPS."""
ECOS_MIN_STEPS = 10
"""The ecos command line dies with SIGFPE for fewer than 10 steps (measured: 9 steps rc 136)."""
ECOS_LONG_NO_CSV = 5.0
"""The long ecos run without CSV: this many times the ramp (300 000 steps at 600 s, 10 ms), so
the stepping is well above the start-up's noise."""


def _initialized(sim: Any, sc: Any, controller: str) -> tuple[Any, Any, Any]:
    """(reference, controller, plant) Slaves initialized as CoSimulation.run does."""
    from maglev_lpv.interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU

    models = (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
    ref, ctrl, plant = (sim.slave(m) for m in models)
    ref.initialize(sc.reference.fmu_parameters())
    plant.initialize(sc.plant_parameters())
    ctrl.initialize(sc.controller_fmu_parameters(controller), (ref.y[0], ref.y[1], plant.y[0]))
    return ref, ctrl, plant


def _bare_calls(sim: Any, sc: Any, controller: str) -> float:
    """Seconds for the FMI calls of the whole run without the master (see the module doc)."""
    ref, ctrl, plant = _initialized(sim, sc, controller)
    h, n = sc.step, sc.n_steps
    clock = sim.bus.time
    sim.bus.step.value = h
    c_set, c_step, c_get = ctrl.set_real, ctrl.do_step, ctrl.get_real
    p_set, p_step, p_get = plant.set_real, plant.do_step, plant.get_real
    r_step, r_get = ref.do_step, ref.get_real
    start = time.perf_counter()
    for k in range(n + 1):
        clock.value = k * h
        c_set(), c_step(), c_get(), p_set(), p_step(), p_get(), r_step(), r_get()
    return time.perf_counter() - start


def _call_overhead(sim: Any, n: int) -> float:
    """Seconds per bound ctypes FMI call that does no work in the FMU."""
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    plant = sim.slave("MagLevPlant")
    vr = (fmi2ValueReference * 1)(plant.variables["J"].valueReference)
    get = partial(
        plant.fmu.dll["fmi2GetReal"],
        ctypes.c_void_p(plant.fmu.component),
        vr,
        ctypes.c_size_t(1),
        (fmi2Real * 1)(),
    )
    start = time.perf_counter()
    for _ in range(n):
        get()
    return (time.perf_counter() - start) / n


def _ecos_cli(fmus: Path, sc: Any, root: Path, repeats: int) -> dict[str, Any]:
    """Start-up, marginal µs per step and stepping RTF of `ecos simulate`, with and without
    CSV (see the module doc); {"error": ...} if ecospy is not installed."""
    try:
        import ecospy
    except ImportError as exc:
        return {"error": f"ecospy is not installed: {exc}"}
    from maglev_lpv.cosim.ssp import export_ssp

    ssp = export_ssp(sc, fmus, root / "loop.ssp", "lpv")
    exe = root / "ecos"
    shutil.copyfile(Path(ecospy.__file__).parent / "binaries" / "ecos", exe)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)

    def run(stop_s: float, csv: bool) -> float:
        cmd = [str(exe), "simulate", "--path", str(ssp), "--stepSize", str(sc.step)]
        cmd += ["--stopTime", str(stop_s), "--parameterSet", sc.name]
        start = time.perf_counter()
        cmd += [] if csv else ["--noCsv"]
        subprocess.run(cmd, cwd=root, env={}, check=True, capture_output=True)
        return time.perf_counter() - start

    out: dict[str, Any] = {}
    for csv in (False, True):
        long = round(sc.n_steps * (1.0 if csv else ECOS_LONG_NO_CSV))
        steps = (max(ECOS_MIN_STEPS, round(long * ECOS_SHORT)), long)
        times = (Stat(), Stat())
        for _ in range(max(1, repeats)):
            for n, timing in zip(steps, times, strict=True):
                timing.add(run(n * sc.step, csv))
        marginal = (times[1].median - times[0].median) / (steps[1] - steps[0])
        out["csv" if csv else "no_csv"] = {
            "steps": list(steps),
            "seconds": [timing.to_dict() for timing in times],
            "startup_s": times[0].median,
            "us_per_step": 1e6 * marginal,
            "rtf_stepping": sc.step / marginal if marginal > 0 else None,
            "rtf_incl_start": steps[1] * sc.step / times[1].median,
        }
    return out


def run(
    pythonfmu: Path, controllers: Path, repeats: int = 3, stop_s: float = STOP_S
) -> dict[str, Any]:
    """The native benchmarks on the LPV ramp to `stop_s` [s]: `pythonfmu` is the folder of the
    pythonfmu FMUs (the baseline), the native ones are built from `controllers` (linux64)."""
    from maglev_lpv.cosim.master import CoSimulation
    from maglev_lpv.fmu_src.build import build_fmus

    sc = ramp(stop_s)
    out: dict[str, Any] = {"step_s": STEP_S, "stop_s": sc.stop_time, "n_steps": sc.n_steps}
    with tempfile.TemporaryDirectory(prefix="maglev_bench_native_") as tmp:
        root = Path(tmp)
        native = root / "native"
        build_fmus(controllers, native, kind="native", platforms=["linux64"])
        with CoSimulation(pythonfmu) as py, CoSimulation(native) as na:
            warm = dataclasses.replace(sc, stop_time=min(sc.stop_time, 1.0))
            py.run(warm, "lpv"), na.run(warm, "lpv")  # instantiates the FMUs
            s_py, s_na, ratio, *_ = paired(
                lambda: py.run(sc, "lpv"), lambda: na.run(sc, "lpv"), repeats
            )
            out["pythonfmu"], out["native"] = _per_step(s_py, sc), _per_step(s_na, sc)
            out["ratio_pythonfmu_over_native"] = ratio.to_dict()
            # the bare calls timed alternately with the master's run: the split comes from the
            # per-repeat ratio (separately timed medians differ by more than the master's share)
            s_run, _, run_over_bare, *_ = paired(
                lambda: na.run(sc, "lpv"), lambda: _bare_calls(na, sc, "lpv"), repeats
            )
            overhead = _call_overhead(na, 200_000)
        total = 1e6 * s_run.median / sc.n_steps
        fmi = total / run_over_bare.median
        call = CALLS_PER_STEP * overhead * 1e6
        out["native_split_us_per_step"] = {
            "master": total - fmi,
            "fmi_call_overhead": call,
            "fmu_code": fmi - call,
        }
        out["ecos_cli"] = _ecos_cli(native, sc, root, repeats)
    ecos = out["ecos_cli"].get("no_csv") or {}
    out["targets"] = {
        "rtf_fmpy": {
            "value": out["native"]["rtf"],
            "target": TARGET_RTF_FMPY,
            "met": out["native"]["rtf"] >= TARGET_RTF_FMPY,
        },
        "rtf_ecos_cli": {
            "value": ecos.get("rtf_stepping"),
            "target": TARGET_RTF_ECOS,
            "met": bool(ecos.get("rtf_stepping")) and ecos["rtf_stepping"] >= TARGET_RTF_ECOS,
        },
    }
    return out


def main() -> int:
    from maglev_lpv.fmu_src.build import build_fmus

    parser = argparse.ArgumentParser(prog="python -m benchmarks.native")
    parser.add_argument("controllers", type=Path, help="folder with the controller JSON files")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--stop", type=float, default=STOP_S, help="simulated time [s]")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="maglev_bench_pythonfmu_") as tmp:
        build_fmus(args.controllers, Path(tmp))
        print(json.dumps(run(Path(tmp), args.controllers, args.repeats, args.stop), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
