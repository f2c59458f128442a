"""Per-step cost of the pythonfmu loop: this FMU runtime against a baseline runtime, same run.

The baseline is fmu_src/runtime as committed at a git revision (default BASELINE_REF, the
runtime before the per-step work), extracted with `git show` and built into pythonfmu FMUs from
the same controller files as the current runtime's. Both FMU sets run in one process through
cosim.master.CoSimulation (reused instances, as `maglev-lpv paper` runs them), alternately per
repeat, on the paper job's scenarios: µs per communication step for each controller kind, the
ratio baseline / current per repeat (median), and whether the two trajectories are identical
bit for bit (the per-step work must not change a number).
"""

from __future__ import annotations

import dataclasses
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.timing import paired

BASELINE_REF = "0076318"
"""The commit whose fmu_src/runtime is the baseline (main before the per-step work)."""
SCENARIOS = ("step_slew", "paper_ramp_nominal", "paper_ramp_nominal+aw")
"""Shipped scenarios by name; "+aw": with anti_windup on (the paper job's second stage)."""
CONTROLLERS = ("lpv", "hinf_pointing", "hinf_slewing", "switching")
REPO = Path(__file__).resolve().parents[1]


def baseline_runtime(ref: str, into: Path) -> Path:
    """fmu_src/runtime/*.py of git revision `ref` written into `into`/runtime; that folder."""
    folder = Path(into) / "runtime"
    folder.mkdir(parents=True)
    names = subprocess.run(
        ["git", "-C", str(REPO), "ls-tree", "--name-only", f"{ref}:fmu_src/runtime"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    for name in (n for n in names if n.endswith(".py")):
        data = subprocess.run(
            ["git", "-C", str(REPO), "show", f"{ref}:fmu_src/runtime/{name}"],
            check=True,
            capture_output=True,
        ).stdout
        (folder / name).write_bytes(data)
    return folder


def _identical(a: Any, b: Any) -> bool:
    """True if two Trajectory objects hold the same arrays, byte for byte."""
    fa, fb = dataclasses.asdict(a), dataclasses.asdict(b)
    return fa.keys() == fb.keys() and all(
        np.asarray(fa[k]).tobytes() == np.asarray(fb[k]).tobytes() for k in fa
    )


def run(
    controllers: Path,
    repeats: int = 3,
    ref: str | None = None,
    scenarios: tuple[str, ...] = SCENARIOS,
    stop_s: float | None = None,
) -> dict[str, Any]:
    """Build the current and the baseline pythonfmu FMUs from `controllers` and time every
    controller kind on every scenario (its first stop_s seconds if given), alternately; ref:
    the baseline's git revision (default BASELINE_REF)."""
    ref = ref or BASELINE_REF
    from maglev_lpv.cosim.master import CoSimulation
    from maglev_lpv.cosim.scenario import SCENARIO_DIR, load_scenario
    from maglev_lpv.fmu_src.pythonfmu_build import build_pythonfmu_fmus
    from maglev_lpv.fmu_src.specs import checked_specs

    res: dict[str, Any] = {"baseline_ref": ref, "runs": {}}
    with tempfile.TemporaryDirectory(prefix="maglev_pystep_") as tmp:
        specs = checked_specs(Path(controllers))
        build_pythonfmu_fmus(specs, Path(controllers), Path(tmp) / "current")
        runtime = baseline_runtime(ref, Path(tmp))
        build_pythonfmu_fmus(specs, Path(controllers), Path(tmp) / "baseline", runtime)
        with (
            CoSimulation(Path(tmp) / "current") as cur,
            CoSimulation(Path(tmp) / "baseline") as base,
        ):
            for name in scenarios:
                sc = load_scenario(SCENARIO_DIR / f"{name.removesuffix('+aw')}.toml")
                if name.endswith("+aw"):
                    sc = dataclasses.replace(sc, anti_windup=True)
                if stop_s is not None:
                    sc = dataclasses.replace(sc, stop_time=min(stop_s, sc.stop_time))
                for controller in CONTROLLERS:
                    cur.run(sc, controller)  # warm-up: instances, caches
                    base.run(sc, controller)
                    sb, sc_, ratio, tb, tc = paired(
                        lambda c=controller, s=sc: base.run(s, c),
                        lambda c=controller, s=sc: cur.run(s, c),
                        repeats,
                    )
                    res["runs"][f"{name}/{controller}"] = {
                        "steps": sc.n_steps,
                        "baseline_us_per_step": 1e6 * sb.median / sc.n_steps,
                        "current_us_per_step": 1e6 * sc_.median / sc.n_steps,
                        "baseline_s": sb.to_dict(),
                        "current_s": sc_.to_dict(),
                        "ratio": ratio.to_dict(),
                        "identical": _identical(tb, tc),
                    }
    res["all_identical"] = all(r["identical"] for r in res["runs"].values())
    return res
