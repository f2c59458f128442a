"""Co-simulation benchmarks: the 600 s paper ramp at a 10 ms step (60 000 steps) per controller.

- FMU path: cosim.master.CoSimulation (fmpy + the pythonfmu FMUs), instances reused as in
  `maglev-lpv paper`; wall time, µs per step, real-time factor RTF = simulated / wall time.
- In-process: cosim.inprocess.simulate_inprocess (scipy DOP853 plant, ZOH controller, no FMI) on
  the same ramp (the first `inprocess_stop_s` of it if given; --quick: 60 s), paired with the FMU
  path on the same horizon.
- fmpy's own simulate_fmu on one FMU alone (plant; LPV controller fed a ramp), paired with the
  same FMU stepped by cosim.fmi.Slave; fmpy.ssp.simulate_ssp on the exported closed loop
  (Jacobi order, cosim.ssp) paired with the master on the same horizon.
- Per-step split (cProfile of one FMU run over the first 60 s, fractions scaled to the
  unprofiled time per step of the full run):
  master (cosim/master.py loop), FMI calls (ctypes + pythonfmu's C wrapper, fmpy's and
  pythonfmu's Python layers), slave code (fmu_src/runtime inside the FMUs, with the numpy and
  math calls it makes).
"""

from __future__ import annotations

import cProfile
import dataclasses
import pstats
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.timing import Stat, paired, repeat

STEP_S, STOP_S = 0.01, 600.0
TARGET_RTF = 500.0  # LPV ramp through the FMUs
TARGET_FMU_VS_INPROCESS = 3.0  # FMU path wall time / in-process wall time
CONTROLLERS = ("lpv", "hinf_pointing", "hinf_slewing", "switching")


def ramp(stop_s: float = STOP_S, step_s: float = STEP_S):  # noqa: ANN201 (cosim.Scenario)
    """The paper's nominal ramp (cosim/scenarios/paper_ramp_nominal.toml) at step_s, to stop_s."""
    from maglev_lpv.cosim.scenario import SCENARIO_DIR, load_scenario

    sc = load_scenario(SCENARIO_DIR / "paper_ramp_nominal.toml")
    return dataclasses.replace(sc, step=step_s, stop_time=stop_s)


def _fmu_run(sim: Any, sc: Any, controller: str) -> Any:
    return sim.run(sc, controller)


def _per_step(stat: Stat, sc: Any) -> dict[str, Any]:
    d = stat.to_dict()
    d["us_per_step"] = 1e6 * stat.median / sc.n_steps
    d["rtf"] = sc.stop_time / stat.median
    d["rtf_min"] = sc.stop_time / stat.hi
    d["rtf_max"] = sc.stop_time / stat.lo
    return d


def _laws(controllers_dir: Path, fmus: Path, sc: Any, controller: str) -> Any:
    from maglev_lpv.cosim.fmi import parameter_starts
    from maglev_lpv.cosim.inprocess import control_law
    from maglev_lpv.design.artifacts import read_controller

    tables = {
        n: read_controller(Path(controllers_dir) / f"{n}.json")
        for n in ("lpv", "hinf_pointing", "hinf_slewing")
        if (Path(controllers_dir) / f"{n}.json").is_file()
    }
    switching = None
    if controller == "switching":  # the FMU's start values, overridden by the scenario
        fmu = Path(fmus) / "SwitchingController.fmu"
        switching = {**parameter_starts(fmu), **sc.controller_parameters.get("switching", {})}
    return control_law(controller, tables, sc.step, switching)


def fmu_path(
    fmus: Path, controllers: tuple[str, ...], repeats: int, stop_s: float = STOP_S
) -> dict[str, Any]:
    """Wall time of the ramp through the FMUs per controller (after a short warm-up run)."""
    from maglev_lpv.cosim.master import CoSimulation

    sc, warm = ramp(stop_s), ramp(1.0)
    out = {}
    with CoSimulation(fmus) as sim:
        for c in controllers:
            _fmu_run(sim, warm, c)  # instantiates the FMUs
        for c in controllers:
            stat, _ = repeat(lambda c=c: _fmu_run(sim, sc, c), repeats)
            out[c] = {**_per_step(stat, sc), "steps": sc.n_steps, "stop_s": sc.stop_time}
            rtf = sc.stop_time / stat.median
            print(
                f"    FMU path {c:14s} {stat.median:7.2f} s  RTF {rtf:6.1f} (n = {stat.n})",
                flush=True,
            )
    return out


def vs_inprocess(
    fmus: Path, controllers_dir: Path, controllers: tuple[str, ...], repeats: int, stop_s: float
) -> dict[str, Any]:
    """FMU path vs cosim.inprocess on the same horizon, paired; ratio = FMU / in-process."""
    from maglev_lpv.cosim.inprocess import simulate_inprocess
    from maglev_lpv.cosim.master import CoSimulation

    sc = ramp(stop_s)
    out = {}
    with CoSimulation(fmus) as sim:
        for c in controllers:
            _fmu_run(sim, ramp(1.0), c)
            law = _laws(controllers_dir, fmus, sc, c)
            sa, sb, sr, tr_fmu, tr_in = paired(
                lambda c=c: _fmu_run(sim, sc, c),
                lambda law=law: simulate_inprocess(sc, law),
                repeats,
            )
            dev = float(np.max(np.abs(tr_fmu.theta - tr_in.theta)))
            out[c] = {
                "fmu": _per_step(sa, sc),
                "inprocess": _per_step(sb, sc),
                "ratio_fmu_inprocess": sr.to_dict(),
                "stop_s": sc.stop_time,
                "steps": sc.n_steps,
                "max_theta_difference_rad": dev,
            }
            print(
                f"    {c:14s} FMU {sa.median:6.2f} s, in-process {sb.median:6.2f} s, ratio "
                f"{sr.median:.3f}",
                flush=True,
            )
    return out


def _slave_loop(
    path: Path,
    inputs: tuple[str, ...],
    outputs: tuple[str, ...],
    params: dict,
    u: np.ndarray | None,
    n: int,
    h: float,
) -> None:
    """One FMU alone stepped by cosim.fmi.Slave (instantiation and cleanup included)."""
    from maglev_lpv.cosim.fmi import Slave

    s = Slave(path, inputs, outputs)
    try:
        s.initialize(params, tuple(u[0]) if u is not None else ())
        for k in range(n):
            if u is not None:
                s.u[:] = u[k]
                s.set()
            s.step(k * h, h)
    finally:
        s.close()


def vs_simulate_fmu(fmus: Path, repeats: int, stop_s: float = STOP_S) -> dict[str, Any]:
    """fmpy.simulate_fmu on one FMU alone vs the same stepping with cosim.fmi.Slave."""
    from fmpy import simulate_fmu

    sc = ramp(stop_s)
    n, h = sc.n_steps, sc.step
    t = np.arange(n + 1) * h
    theta_ref = np.asarray(sc.reference.theta_ref(t))
    u = np.c_[theta_ref, np.full_like(t, sc.reference.final), theta_ref - 0.01]
    signals = np.array(
        list(zip(t, *u.T, strict=True)),
        dtype=[("time", float), ("theta_ref", float), ("theta_final", float), ("theta", float)],
    )
    cases = {
        "MagLevPlant": (("tau_cmd",), ("theta", "omega", "tau_applied", "tau_dist"), None, None),
        "LpvController": (("theta_ref", "theta_final", "theta"), ("tau_cmd", "rho"), u, signals),
    }
    out = {}
    for model, (ins, outs, uu, sig) in cases.items():
        path = Path(fmus) / f"{model}.fmu"
        if not path.is_file():
            continue
        sa, sb, sr, _, _ = paired(
            lambda p=path, i=ins, o=outs, x=uu: _slave_loop(p, i, o, {}, x, n, h),
            lambda p=path, s=sig, o=outs: simulate_fmu(
                str(p),
                stop_time=sc.stop_time,
                step_size=h,
                output_interval=h,
                input=s,
                output=list(o),
            ),
            repeats,
        )
        out[model] = {
            "master_slave": _per_step(sa, sc),
            "fmpy_simulate_fmu": _per_step(sb, sc),
            "ratio_master_fmpy": sr.to_dict(),
            "steps": n,
        }
        print(
            f"    {model} alone: cosim.fmi.Slave {sa.median:6.2f} s, fmpy.simulate_fmu "
            f"{sb.median:6.2f} s, ratio {sr.median:.3f}",
            flush=True,
        )
    return out


def vs_simulate_ssp(
    fmus: Path, repeats: int, stop_s: float, controller: str = "lpv"
) -> dict[str, Any]:
    """fmpy.ssp.simulate_ssp on the exported closed loop (Jacobi) vs the master (Gauss-Seidel)."""
    try:
        from fmpy.ssp.simulation import simulate_ssp

        from maglev_lpv.cosim.master import CoSimulation
        from maglev_lpv.cosim.ssp import export_ssp
    except ImportError as exc:
        return {"skipped": str(exc)}
    sc = ramp(stop_s)
    with tempfile.TemporaryDirectory(prefix="maglev_bench_ssp_") as tmp:
        ssp = export_ssp(sc, Path(fmus), Path(tmp) / "loop.ssp", controller)
        with CoSimulation(fmus) as sim:
            _fmu_run(sim, ramp(1.0), controller)
            sa, sb, sr, _, _ = paired(
                lambda: _fmu_run(sim, sc, controller),
                lambda: simulate_ssp(str(ssp), stop_time=sc.stop_time, step_size=sc.step),
                repeats,
            )
    print(
        f"    closed loop {controller}: master {sa.median:6.2f} s, fmpy.ssp.simulate_ssp "
        f"{sb.median:6.2f} s, ratio {sr.median:.3f}",
        flush=True,
    )
    return {
        "controller": controller,
        "master": _per_step(sa, sc),
        "fmpy_simulate_ssp": _per_step(sb, sc),
        "ratio_master_fmpy_ssp": sr.to_dict(),
        "stop_s": sc.stop_time,
        "steps": sc.n_steps,
    }


# ---- per-step split -------------------------------------------------------------------------
GROUPS = {
    "master": "master",
    "fmi_ctypes": "FMI calls",
    "fmi_fmpy": "FMI calls",
    "fmi_pythonfmu": "FMI calls",
    "slave": "slave code",
    "other": "other",
}


def _own_category(func: tuple[str, int, str]) -> str | None:
    filename, _line, name = func
    if filename.endswith(("cosim/master.py", "cosim/fmi.py", "cosim/stop.py")):
        return "fmi_ctypes" if name in ("set", "get", "step") else "master"
    if "maglev_rt_" in filename:
        return "slave"
    if "/pythonfmu/" in filename:
        return "fmi_pythonfmu"
    if "/fmpy/" in filename:
        return "fmi_fmpy"
    if filename.endswith("cosim/trajectory.py"):
        return "master"
    return None


def split_profile(stats: dict) -> dict[str, float]:
    """Own time (tottime) per category; numpy/builtin time goes to the category of its callers
    (in proportion to the time spent under each caller). Returns seconds per category."""
    memo: dict[Any, dict[str, float]] = {}

    def share(func: Any, seen: frozenset = frozenset()) -> dict[str, float]:
        if func in memo:
            return memo[func]
        cat = _own_category(func)
        if cat is not None:
            return {cat: 1.0}
        callers = stats.get(func, (0, 0, 0, 0, {}))[4]
        total = sum(c[2] for c in callers.values())
        result: dict[str, float] = {}
        if not callers or total <= 0 or func in seen:
            result = {"other": 1.0}
        else:
            for caller, c in callers.items():
                for k, v in share(caller, seen | {func}).items():
                    result[k] = result.get(k, 0.0) + v * c[2] / total
        memo[func] = result
        return result

    seconds: dict[str, float] = {}
    for func, (_cc, _nc, tt, _ct, _callers) in stats.items():
        for k, v in share(func).items():
            seconds[k] = seconds.get(k, 0.0) + tt * v
    return seconds


def profile_split(
    fmus: Path,
    controllers: tuple[str, ...],
    stop_s: float,
    unprofiled_us_per_step: dict[str, float],
) -> dict[str, Any]:
    """cProfile one FMU run per controller; fractions, and µs/step scaled to the unprofiled
    time per step (the profiler itself slows Python calls down)."""
    from maglev_lpv.cosim.master import CoSimulation

    sc = ramp(stop_s)
    out = {}
    with CoSimulation(fmus) as sim:
        for c in controllers:
            _fmu_run(sim, ramp(1.0), c)
            prof = cProfile.Profile()
            prof.runcall(_fmu_run, sim, sc, c)
            st = pstats.Stats(prof)
            seconds = split_profile(st.stats)  # type: ignore[attr-defined]
            total = sum(seconds.values())
            frac = {k: v / total for k, v in seconds.items()}
            groups: dict[str, float] = {}
            for k, v in frac.items():
                groups[GROUPS.get(k, "other")] = groups.get(GROUPS.get(k, "other"), 0.0) + v
            base = unprofiled_us_per_step.get(c)
            top = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:12]  # type: ignore
            out[c] = {
                "fractions": frac,
                "group_fractions": groups,
                "us_per_step_unprofiled": base,
                "group_us_per_step": {k: v * base for k, v in groups.items()} if base else None,
                "profiled_s": total,
                "steps": sc.n_steps,
                "top_tottime": [
                    {
                        "function": f"{Path(f[0]).name}:{f[1]}({f[2]})",
                        "tottime_s": v[2],
                        "calls": v[1],
                    }
                    for f, v in top
                ],
            }
            print(
                f"    profile {c:14s} "
                + ", ".join(f"{k} {100 * v:.0f} %" for k, v in sorted(groups.items())),
                flush=True,
            )
    return out


def run(
    fmus: Path,
    controllers_dir: Path,
    quick: bool,
    repeats: int | None = None,
    stop_s: float = STOP_S,
    inprocess_stop_s: float | None = None,
    controllers: tuple[str, ...] = CONTROLLERS,
) -> dict[str, Any]:
    """All co-simulation benchmarks."""
    r = repeats or (1 if quick else 3)
    short = inprocess_stop_s or (min(stop_s, 60.0) if quick else stop_s)
    prof_s = min(stop_s, 60.0)  # cProfile slows the run down several times
    print(f"  FMU path, {stop_s:g} s at {STEP_S * 1e3:g} ms …", flush=True)
    out: dict[str, Any] = {
        "step_s": STEP_S,
        "stop_s": stop_s,
        "fmu_path": fmu_path(fmus, controllers, r, stop_s),
    }
    print(f"  FMU path vs in-process, first {short:g} s …", flush=True)
    out["vs_inprocess"] = vs_inprocess(
        fmus, controllers_dir, controllers, max(1, r - 1) if not repeats else r, short
    )
    print("  fmpy.simulate_fmu (one FMU alone) …", flush=True)
    out["vs_simulate_fmu"] = vs_simulate_fmu(fmus, r, stop_s)
    print(f"  fmpy.ssp.simulate_ssp (closed loop, first {short:g} s) …", flush=True)
    try:
        out["vs_simulate_ssp"] = vs_simulate_ssp(fmus, r, short)
    except Exception as exc:  # the SSP export is another module's; report, do not fail
        out["vs_simulate_ssp"] = {"error": f"{type(exc).__name__}: {exc}"}
    print("  per-step split (cProfile) …", flush=True)
    base = {c: v["us_per_step"] for c, v in out["fmu_path"].items()}
    out["split"] = profile_split(
        fmus, tuple(c for c in ("lpv", "hinf_pointing") if c in controllers), prof_s, base
    )
    lpv = out["fmu_path"].get("lpv")
    out["targets"] = {
        "rtf_lpv": {
            "value": lpv["rtf"] if lpv else None,
            "target": TARGET_RTF,
            "met": bool(lpv and lpv["rtf"] >= TARGET_RTF),
        },
        "fmu_vs_inprocess": {
            c: {
                "ratio": v["ratio_fmu_inprocess"]["median"],
                "target": TARGET_FMU_VS_INPROCESS,
                "met": v["ratio_fmu_inprocess"]["median"] <= TARGET_FMU_VS_INPROCESS,
            }
            for c, v in out["vs_inprocess"].items()
        },
    }
    return out
