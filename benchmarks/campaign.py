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

import contextlib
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
    """Throughput with 1 and 2 workers, plain-loop time, overhead per run (see the docstring).

    Both clusters are up and warm at once; every repeat times the plain loop, 1 worker and
    2 workers in a rotated order (a slow spell of the machine hits all three), and the ratios
    are taken per repeat."""
    from maglev_lpv.campaign.execute import client, execute, run_task
    from maglev_lpv.campaign.results import fmu_sha256
    from maglev_lpv.campaign.spec import load_campaign

    n = repeats or (2 if quick else 3)
    with tempfile.TemporaryDirectory(prefix="maglev_bench_campaign_") as tmp:
        spec = load_campaign(campaign_file(Path(tmp), 2 if quick else 5, stop_s))
        warm_spec = load_campaign(campaign_file(Path(tmp), 2, 1.0))
    hashes = fmu_sha256(fmus, spec)
    runs = [(s, sc, c) for s, sc in spec.check(fmus) for c in spec.controllers]
    warm = [(s, sc, c) for s, sc in warm_spec.check(fmus) for c in warm_spec.controllers]
    folder = str(Path(fmus).resolve())
    out: dict[str, Any] = {"runs": len(runs), "stop_s": stop_s, "steps": spec.base.n_steps}

    def plain() -> list[dict]:
        return [run_task(folder, hashes, *r, spec.success) for r in runs]

    def on(c: Any) -> list[dict]:
        rows: list[dict] = []
        execute(c, fmus, hashes, runs, spec.success, rows.append, False)
        return rows

    starts = {}
    with contextlib.ExitStack() as stack:
        clients = {}
        for w in (1, 2):
            t0 = time.perf_counter()
            clients[w] = stack.enter_context(client(None, w))
            starts[w] = time.perf_counter() - t0
            execute(clients[w], fmus, hashes, warm, spec.success, lambda row: None, False)
        for r in warm:
            run_task(folder, hashes, *r, spec.success)
        jobs = {"plain": plain, 1: lambda: on(clients[1]), 2: lambda: on(clients[2])}
        wall = {k: Stat() for k in jobs}
        inside, ratio, overhead, outside = Stat(), Stat(), Stat(), Stat()
        for i in range(n):
            order = list(jobs)[i % 3 :] + list(jobs)[: i % 3]
            took = {}
            for k in order:
                took[k], rows = timed(jobs[k])
                wall[k].add(took[k])
                assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
                if k == 1:
                    inside.add(sum(r["seconds"] for r in rows))
            ratio.add(took[1] / took[2])
            overhead.add((took[1] - took["plain"]) / took["plain"])
            outside.add((took[1] - inside.values[-1]) / len(runs))
    out["plain_s"] = wall["plain"].to_dict()
    for w in (1, 2):
        out[f"workers_{w}"] = {
            "wall_s": wall[w].to_dict(),
            "cluster_start_s": starts[w],
            "runs_per_s": len(runs) / wall[w].median,
        }
    out["in_task_s"] = inside.to_dict()  # the 1-worker runs' own wall times, summed
    out["throughput_ratio_2_1"] = ratio.to_dict()
    out["overhead_share_of_run"] = overhead.to_dict()  # (1 worker − plain) / plain, per repeat
    out["overhead_per_run_s"] = overhead.median * wall["plain"].median / len(runs)
    # what Dask adds outside the task function (scheduling, transfers, hand-off), apart from
    # the simulation's own speed in the worker process
    out["outside_task_per_run_s"] = outside.to_dict()
    out["in_task_vs_plain"] = inside.median / wall["plain"].median
    out["targets"] = {
        "throughput_ratio": {"target": TARGET_RATIO, "met": ratio.median >= TARGET_RATIO},
        "overhead_share": {"target": TARGET_OVERHEAD, "met": overhead.median < TARGET_OVERHEAD},
    }
    print(
        f"    {len(runs)} runs: plain {wall['plain'].median:.1f} s, 1 worker "
        f"{wall[1].median:.1f} s, 2 workers {wall[2].median:.1f} s; throughput 2/1 "
        f"{ratio.median:.2f}; Dask overhead {100 * overhead.median:.1f} % of a run (outside "
        f"the task {1e3 * outside.median:.1f} ms per run)",
        flush=True,
    )
    return out
