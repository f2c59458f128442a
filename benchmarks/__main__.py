"""`python -m benchmarks`: run the benchmarks, write results.json, print the Markdown table."""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from maglev_lpv.metadata import environment

AREAS = ("targets", "synthesis", "cosim", "pystep", "campaign", "native", "paper")
DEFAULT_OUT = Path(__file__).parent / "results.json"


def _json_safe(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str):  # numpy scalars
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    p.add_argument(
        "--quick",
        action="store_true",
        help="small repeat counts (and a 60 s in-process comparison)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help="results JSON (default benchmarks/results.json, gitignored)",
    )
    p.add_argument(
        "--only", default=",".join(AREAS), help=f"comma-separated subset of {', '.join(AREAS)}"
    )
    p.add_argument("--repeats", type=int, default=None, help="override every repeat count")
    p.add_argument("--grids", default="5,10,20,40,80", help="LPV grid sizes")
    p.add_argument("--nus", default="0.1,1", help="LPV rate bounds [deg/s]")
    p.add_argument("--stop", type=float, default=600.0, help="simulated time of the ramp [s]")
    p.add_argument(
        "--inprocess-stop",
        type=float,
        default=None,
        help="horizon of the FMU vs in-process and fmpy.ssp comparisons [s] "
        "(default: --stop; quick: 60)",
    )
    p.add_argument(
        "--pystep-baseline",
        default=None,
        help="git revision whose fmu_src/runtime is the pystep baseline "
        "(default benchmarks.pystep.BASELINE_REF)",
    )
    p.add_argument("--paper-repeats", type=int, default=1, help="runs of `maglev-lpv paper`")
    p.add_argument(
        "--controllers",
        type=Path,
        default=None,
        help="use these controller JSON files instead of designing them",
    )
    p.add_argument("--workdir", type=Path, default=None, help="keep the design and FMUs here")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    areas = [a.strip() for a in args.only.split(",") if a.strip()]
    unknown = set(areas) - set(AREAS)
    if unknown:
        print(f"unknown area(s) {sorted(unknown)}; choose from {AREAS}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res: dict[str, Any] = {
        "meta": {
            "date": f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC",
            "cpus": os.cpu_count(),
            "load_start": round(os.getloadavg()[0], 2),
            "quick": args.quick,
            "python": sys.version.split()[0],
            "argv": sys.argv[1:],
            "environment": environment(),
        }
    }
    from benchmarks import report

    with tempfile.TemporaryDirectory(prefix="maglev_bench_") as tmp:
        work = args.workdir or Path(tmp)
        data = None
        if {"cosim", "pystep", "campaign", "native"} & set(areas):
            from benchmarks.data import prepare

            print("== controller data: design + FMUs …", flush=True)
            data = prepare(work, args.controllers)
            res["meta"]["design_s"], res["meta"]["fmus_build_s"] = data.design_s, data.fmus_s
            print(f"   design {data.design_s:.1f} s, FMUs {data.fmus_s:.1f} s", flush=True)
        if "targets" in areas:
            from benchmarks import targets

            print("== targets: design, paper job, native simulate vs their baselines …", flush=True)
            res["targets"] = targets.run(
                data.controllers if data else args.controllers,
                args.repeats or 3,
                args.paper_repeats,
            )
        if "synthesis" in areas:
            from benchmarks import synthesis

            print("== synthesis …", flush=True)
            res["synthesis"] = synthesis.run(
                args.quick,
                tuple(int(g) for g in args.grids.split(",")),
                tuple(float(v) for v in args.nus.split(",")),
                args.repeats,
            )
        if "cosim" in areas and data is not None:
            from benchmarks import cosimulation

            print("== co-simulation …", flush=True)
            res["cosim"] = cosimulation.run(
                data.fmus,
                data.controllers,
                args.quick,
                args.repeats,
                args.stop,
                args.inprocess_stop,
            )
        if "pystep" in areas and data is not None:
            from benchmarks import pystep

            print("== pythonfmu per step: this runtime vs the baseline runtime …", flush=True)
            res["pystep"] = pystep.run(
                data.controllers,
                args.repeats or 3,
                args.pystep_baseline,
                stop_s=60.0 if args.quick else None,
            )
        if "campaign" in areas and data is not None:
            from benchmarks import campaign

            print("== campaign: Dask throughput and overhead …", flush=True)
            res["campaign"] = campaign.run(data.fmus, args.quick, args.repeats, args.stop)
        if "native" in areas and data is not None:
            from benchmarks import native

            print("== native FMUs: fmpy master vs pythonfmu, ecos command line …", flush=True)
            res["native"] = native.run(data.fmus, data.controllers, args.repeats or 3, args.stop)
        if "paper" in areas:
            from benchmarks import mainjob

            print("== main job: maglev-lpv paper …", flush=True)
            res["paper"] = mainjob.run(args.paper_repeats)
    res["meta"]["wall_s"] = time.perf_counter() - t0
    res["meta"]["load_end"] = round(os.getloadavg()[0], 2)
    res = _json_safe(res)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table = report.markdown(res)
    res["table_markdown"] = table
    args.out.write_text(json.dumps(res, indent=1, ensure_ascii=False))
    print()
    print(table)
    print(f"wrote {args.out} (the table is also its table_markdown entry)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
