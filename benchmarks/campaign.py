"""Campaign benchmarks: throughput of the Dask execution with 1 and 2 local worker processes, and
the Dask overhead per run against a plain loop in one process.

The runs are the paper campaign's (cosim/scenarios/paper_ramp_nominal.toml: the 600 s ramp at
0.1 s, 6001 steps) over `scales` disturbance scales × both directions × the four controllers.
Each measurement times maglev_lpv.campaign.execute.execute alone, on a cluster that is already
up and warm (one short run per worker first: imports and FMU instances); the cluster's start is
reported apart. The plain loop calls the same task function (execute.run_task) in this process
with one CoSimulation, so the difference is what Dask adds: serialization, scheduling,
transfers, the worker's thread hand-off. Overhead per run = (1-worker time − plain time) / runs,
also as a share of the plain loop's mean run (target < 10 % of a 600 s ramp run), split into
the time outside the task function (1-worker time − the runs' own times, summed) and the runs'
own speed in a worker against the plain loop; throughput = runs / time, ratio 2 workers /
1 worker (target ≥ 1.8 on the 2-core machine: only if nothing else runs there).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.timing import Stat, timed

TARGET_RATIO = 1.8  # throughput 2 workers / 1 worker
TARGET_OVERHEAD = 0.10  # Dask overhead per run / plain run time


def campaign_file(folder: Path, scales: int, stop_s: float) -> Path:
    """The paper campaign with `scales` disturbance scales in [0, 2] and `stop_s` [s]."""
    text = f"""scenario = "paper_ramp_nominal"
controllers = ["lpv", "hinf_pointing", "hinf_slewing", "switching"]
[overrides]
stop_time_s = {stop_s}
[parameters]
plant.disturbance_scale = {{ grid = {{ start = 0.0, stop = 2.0, count = {scales} }} }}
plant.disturbance_sign = {{ grid = [1.0, -1.0] }}
"""
    path = Path(folder) / "bench_campaign.toml"
    path.write_text(text)
    return path


def run(fmus: Path, quick: bool, repeats: int | None, stop_s: float = 600.0) -> dict[str, Any]:
    """Throughput with 1 and 2 workers, plain-loop time, overhead per run (see the docstring)."""
    from maglev_lpv.campaign.execute import client, execute, run_task
    from maglev_lpv.campaign.results import fmu_sha256
    from maglev_lpv.campaign.spec import load_campaign

    n = repeats or 1
    with tempfile.TemporaryDirectory(prefix="maglev_bench_campaign_") as tmp:
        spec = load_campaign(campaign_file(Path(tmp), 2 if quick else 5, stop_s))
        warm_spec = load_campaign(campaign_file(Path(tmp), 2, 1.0))
    hashes = fmu_sha256(fmus, spec)
    runs = [(s, sc, c) for s, sc in spec.check(fmus) for c in spec.controllers]
    warm = [(s, sc, c) for s, sc in warm_spec.check(fmus) for c in warm_spec.controllers]
    folder = str(Path(fmus).resolve())
    out: dict[str, Any] = {"runs": len(runs), "stop_s": stop_s, "steps": spec.base.n_steps}

    plain = Stat()
    for s, sc, c in warm:
        run_task(folder, hashes, s, sc, c, spec.success)
    for _ in range(n):
        dt, rows = timed(lambda: [run_task(folder, hashes, *r, spec.success) for r in runs])
        plain.add(dt)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["error"]]
    out["plain_s"] = plain.to_dict()
    print(f"    plain loop: {len(runs)} runs in {plain.median:.1f} s", flush=True)
    for workers in (1, 2):
        wall, start, inside = Stat(), Stat(), Stat()
        for _ in range(n):
            t0 = time.perf_counter()
            with client(None, workers) as c:
                start.add(time.perf_counter() - t0)
                execute(c, fmus, hashes, warm, spec.success, lambda row: None, False)
                rows: list[dict] = []
                dt, _ = timed(
                    lambda c=c, rows=rows: execute(
                        c, fmus, hashes, runs, spec.success, rows.append, False
                    )
                )
                wall.add(dt)
                inside.add(sum(r["seconds"] for r in rows))
        out[f"workers_{workers}"] = {
            "wall_s": wall.to_dict(),
            "in_task_s": inside.to_dict(),  # the runs' own wall times, summed
            "cluster_start_s": start.to_dict(),
            "runs_per_s": len(runs) / wall.median,
        }
        print(
            f"    {workers} worker(s): {len(runs)} runs in {wall.median:.1f} s "
            f"({len(runs) / wall.median:.2f} runs/s), cluster start {start.median:.1f} s",
            flush=True,
        )
    one, two = out["workers_1"], out["workers_2"]
    ratio = two["runs_per_s"] / one["runs_per_s"]
    per_run = (one["wall_s"]["median"] - plain.median) / len(runs)
    share = per_run / (plain.median / len(runs))
    out["throughput_ratio_2_1"] = ratio
    out["overhead_per_run_s"] = per_run
    out["overhead_share_of_run"] = share
    # what Dask adds outside the task function (scheduling, transfers, hand-off), apart from
    # the simulation's own speed in the worker process
    out["outside_task_per_run_s"] = (one["wall_s"]["median"] - one["in_task_s"]["median"]) / len(
        runs
    )
    out["in_task_vs_plain"] = one["in_task_s"]["median"] / plain.median
    out["targets"] = {
        "throughput_ratio": {"target": TARGET_RATIO, "met": ratio >= TARGET_RATIO},
        "overhead_share": {"target": TARGET_OVERHEAD, "met": share < TARGET_OVERHEAD},
    }
    print(
        f"    throughput 2/1 workers {ratio:.2f}, Dask overhead {1e3 * per_run:.1f} ms per run "
        f"({100 * share:.1f} % of a run; outside the task {1e3 * out['outside_task_per_run_s']:.1f}"
        f" ms, runs inside a worker {out['in_task_vs_plain']:.3f}× the plain loop's time)",
        flush=True,
    )
    return out
