"""Native vs pythonfmu FMUs: the LPV ramp (600 s at a 10 ms step, 60 000 steps) through the fmpy
master with both kinds in the same run (ratio of the medians), a per-step split of the native
run, and the ecos command-line host on the native FMUs.

Per-step split of the native run (µs per communication step):
- FMI calls: the same calls as the master makes per step (3 doStep, 2 setReal, 3 getReal),
  made directly in a loop with the master's preallocated ctypes arrays (no master code);
- of which FMI call overhead: the ctypes cost of those 8 calls, measured on a call that does
  no work in the FMU (getReal of one parameter); FMU code = FMI calls − overhead;
- master: the master's µs per step − FMI calls.
The ecos command line (`ecos simulate` on the exported SSP, CSV of every variable) is timed as a
process, start-up included: a lower bound of its real-time factor.

`python -m benchmarks.native CONTROLLERS_DIR [--repeats N]` prints the results as JSON.
"""

from __future__ import annotations

import argparse
import json
import shutil
import stat
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.cosimulation import STEP_S, _per_step, ramp
from benchmarks.timing import paired, repeat

TARGET_RTF_FMPY = 2000.0
TARGET_RTF_ECOS = 20000.0
CALLS_PER_STEP = 8


def _direct_calls(sim: Any, sc: Any, controller: str) -> float:
    """Seconds for the FMI calls of the whole run without the master (see the module doc)."""
    from maglev_lpv.interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU

    models = (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
    ref, ctrl, plant = (sim.slave(m) for m in models)
    ref.initialize(sc.reference.fmu_parameters())
    plant.initialize(sc.plant_parameters())
    ctrl.initialize(sc.controller_fmu_parameters(controller), (ref.y[0], ref.y[1], plant.y[0]))
    h, n = sc.step, sc.n_steps
    start = time.perf_counter()
    for k in range(n + 1):
        t = k * h
        ctrl.set()
        ctrl.step(t, h)
        plant.set()
        plant.step(t, h)
        ref.step(t, h)
    return time.perf_counter() - start


def _call_overhead(sim: Any, n: int) -> float:
    """Seconds per ctypes FMI call that does no work in the FMU."""
    from fmpy.fmi2 import fmi2Real, fmi2ValueReference

    plant = sim.slave("MagLevPlant")
    vr = (fmi2ValueReference * 1)(plant.variables["J"].valueReference)
    out = (fmi2Real * 1)()
    get, comp = plant.fmu.fmi2GetReal, plant.fmu.component
    start = time.perf_counter()
    for _ in range(n):
        get(comp, vr, 1, out)
    return (time.perf_counter() - start) / n


def _ecos_cli(fmus: Path, sc: Any, root: Path) -> dict[str, Any]:
    import ecospy
    from maglev_lpv.cosim.ssp import export_ssp

    ssp = export_ssp(sc, fmus, root / "loop.ssp", "lpv")
    exe = root / "ecos"
    shutil.copyfile(Path(ecospy.__file__).parent / "binaries" / "ecos", exe)
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    cmd = [str(exe), "simulate", "--path", str(ssp), "--stepSize", str(sc.step), "--stopTime"]
    cmd += [str(sc.stop_time), "--parameterSet", sc.name]
    start = time.perf_counter()
    subprocess.run(cmd, cwd=root, env={}, check=True, capture_output=True)
    seconds = time.perf_counter() - start
    return {"seconds_incl_start": seconds, "rtf_lower_bound": sc.stop_time / seconds}


def run(controllers: Path, repeats: int = 3) -> dict[str, Any]:
    from maglev_lpv.cosim.master import CoSimulation
    from maglev_lpv.fmu_src.build import build_fmus

    sc = ramp()
    out: dict[str, Any] = {"step_s": STEP_S, "stop_s": sc.stop_time, "n_steps": sc.n_steps}
    with tempfile.TemporaryDirectory(prefix="maglev_bench_native_") as tmp:
        root = Path(tmp)
        build_fmus(controllers, root / "py")
        build_fmus(controllers, root / "native", kind="native", platforms=["linux64"])
        with CoSimulation(root / "py") as py, CoSimulation(root / "native") as na:
            s_py, s_na, ratio, *_ = paired(
                lambda: py.run(sc, "lpv"), lambda: na.run(sc, "lpv"), repeats
            )
            out["pythonfmu"], out["native"] = _per_step(s_py, sc), _per_step(s_na, sc)
            out["ratio_pythonfmu_over_native"] = ratio.to_dict()
            direct, _ = repeat(lambda: _direct_calls(na, sc, "lpv"), repeats)
            overhead = _call_overhead(na, 200_000)
        us = 1e6 / sc.n_steps
        fmi = direct.median * us
        call = CALLS_PER_STEP * overhead * 1e6
        out["native_split_us_per_step"] = {
            "master": out["native"]["us_per_step"] - fmi,
            "fmi_call_overhead": call,
            "fmu_code": fmi - call,
        }
        out["ecos_cli"] = _ecos_cli(root / "native", sc, root)
    out["targets"] = {"rtf_fmpy": TARGET_RTF_FMPY, "rtf_ecos_cli": TARGET_RTF_ECOS}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.native")
    parser.add_argument("controllers", type=Path, help="folder with the controller JSON files")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps(run(args.controllers, args.repeats), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
