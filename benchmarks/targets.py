"""The speed targets where users iterate, each against its baseline measured in the same run.

- `maglev-lpv design --out D` as a process, against the same design with the independent steps
  one after the other in one process (run_design(parallel=False): the code path before the
  frozen grid, the dense checks and the figures ran beside the synthesis and the certificate)
  and the certificate SDP posed as before (`certificate_before`), alternately.
  Target ≤ TARGET_DESIGN_S with the certificate guarantee (proved bound ≤ 1.05 γ, checked here).
- `maglev-lpv paper` (run_paper) with pythonfmu FMUs and with --kind native, against
  run_paper(workers=1) with that baseline design (everything one after the other, as before);
  the two must give the same controllers and the same metrics (every metrics.json entry but its
  provenance, which holds the UTC time and the BLAS thread count), and the same table of the
  step-sensitivity runs in report.md (those run on native FMUs now: fine_native). Targets
  TARGET_PAPER_S.
- The native LPV ramp (600 s at 10 ms) through `maglev-lpv simulate`: real-time factor beyond
  process start, i.e. 600 s / (process wall − the wall of a process that only imports what
  simulate imports). Target ≥ TARGET_SIMULATE_RTF. The split beyond start (FMU loading,
  stepping, metrics, CSV) is measured in this process by timing wrappers around those calls.
  Baseline, alternately: the same command without the compiled loop and CSV writer
  (cosim.native_loop.library() None: the FMUs stepped from Python, np.savetxt), whose CSV and
  metrics must be the same.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import multiprocessing
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from benchmarks.timing import Stat, timed

TARGET_DESIGN_S = 5.0
TARGET_PAPER_S = {"pythonfmu": 45.0, "native": 20.0}
TARGET_SIMULATE_RTF = 2000.0
RAMP_STEP_S = 0.01
BASELINE_DESIGN = (
    "import sys; from pathlib import Path; from maglev_lpv.design.pipeline import run_design; "
    "from benchmarks.targets import certificate_before\n"
    "with certificate_before(): run_design(parallel=False).write(Path(sys.argv[1]))"
)
SIMULATE_IMPORTS = (
    "import maglev_lpv.cli, maglev_lpv.api, maglev_lpv.cosim.run, maglev_lpv.cosim.scenario"
)
BASELINE_SIMULATE = (
    "import sys; from maglev_lpv.cosim import native_loop; native_loop.library = lambda: None; "
    "from maglev_lpv import cli; sys.exit(cli.main(sys.argv[1:]))"
)


@contextlib.contextmanager
def certificate_before() -> Iterator[None]:
    """The certificate SDP as it was posed before: solved by Clarabel alone, γ in the loops'
    own units, with P̃ ⪯ 1e6·I at every node from the start and Clarabel's equilibration on
    (71 instead of 40 interior-point iterations on the paper's design)."""
    from maglev_lpv.design import certificate

    names = ("SOLVER_OPTIONS", "BrlSdp", "SOLVERS", "FROZEN_UNITS")
    saved = {name: getattr(certificate, name) for name in names}

    class Bounded(certificate.BrlSdp):
        def __init__(self, *args: Any) -> None:
            *head, bound, margin = args
            super().__init__(*head, 1e6 if bound is None else bound, margin)

    certificate.SOLVER_OPTIONS, certificate.BrlSdp = {}, Bounded
    certificate.SOLVERS, certificate.FROZEN_UNITS = ("clarabel",), False
    try:
        yield
    finally:
        for name, value in saved.items():
            setattr(certificate, name, value)


def _process(cmd: list[str]) -> float:
    """Wall time [s] of a subprocess that must succeed."""
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - start


def _guarantee(out: Path) -> dict[str, Any]:
    """The LPV certificate and γ of a design folder, and whether bound ≤ 1.05 γ holds."""
    s = json.loads((out / "design" / "summary.json").read_text())
    lpv = s["lpv"]
    cert = lpv["certificate"]["induced_l2_bound"]
    return {"certificate": cert, "gamma": lpv["gamma"], "met": cert <= 1.05 * lpv["gamma"]}


def design(repeats: int) -> dict[str, Any]:
    """`maglev-lpv design` vs the one-process baseline, alternately; both as processes."""
    new, base, ratio = Stat(), Stat(), Stat()
    with tempfile.TemporaryDirectory(prefix="maglev_bench_design_") as tmp:
        root = Path(tmp)
        for i in range(max(1, repeats)):
            runs = [
                ("new", [sys.executable, "-m", "maglev_lpv.cli", "design", "--out"]),
                ("base", [sys.executable, "-c", BASELINE_DESIGN]),
            ]
            walls = {}
            for name, cmd in runs if i % 2 == 0 else runs[::-1]:
                walls[name] = _process([*cmd, str(root / f"{name}{i}")])
            new.add(walls["new"])
            base.add(walls["base"])
            ratio.add(walls["base"] / walls["new"])
            print(f"    design: {walls['new']:.1f} s, baseline {walls['base']:.1f} s", flush=True)
        same = all(
            (root / "new0" / "controllers" / f.name).read_bytes() == f.read_bytes()
            for f in sorted((root / "base0" / "controllers").glob("*.json"))
        )
        guarantee = _guarantee(root / "new0")
    return {
        "new_s": new.to_dict(),
        "baseline_s": base.to_dict(),
        "speedup": ratio.to_dict(),
        "target_s": TARGET_DESIGN_S,
        "met": new.median <= TARGET_DESIGN_S and guarantee["met"],
        "controllers_identical": same,
        "guarantee": guarantee,
    }


def _metrics_file(out: Path) -> list[dict]:
    """out/metrics.json's entries without their provenance (UTC time, thread count)."""
    entries = json.loads((out / "metrics.json").read_text())
    return [{k: v for k, v in e.items() if k != "provenance"} for e in entries]


def _metrics(out: Path) -> list[dict]:
    """The paper job's metrics.json entries without their provenance."""
    return _metrics_file(out / "runs")


def _fine_table(out: Path) -> list[str]:
    """The rows of report.md's step-sensitivity table (the fine runs are not in metrics.json)."""
    text = (out / "report.md").read_text()
    section = text.split("## Sensitivity to the communication step", 1)[-1].split("\n## ", 1)[0]
    return [line for line in section.splitlines() if line.startswith("|")]


def _one_process_design() -> Any:
    from maglev_lpv.design.pipeline import run_design

    with certificate_before():
        return run_design(parallel=False)


def _paper_job(name: str, kind: str, keep: str) -> dict[str, Any]:
    """benchmarks.mainjob.run of the paper job ("new": run_paper as `maglev-lpv paper` runs it;
    "base": workers=1 with the baseline design) into `keep`."""
    from benchmarks.mainjob import run as mainjob
    from maglev_lpv.paper.job import run_paper

    if name == "new":
        fn = functools.partial(run_paper, kind=kind)
    else:
        fn = functools.partial(
            run_paper,
            make_design=_one_process_design,
            kind=kind,
            workers=1,
            fine_native=False,
        )
    return mainjob(1, keep=Path(keep), run_paper=fn)


def _fresh_process(fn: Callable[..., Any], *args: Any) -> Any:
    """fn(*args) in a new interpreter, as `maglev-lpv paper` runs: a process that has run a Dask
    cluster keeps a thread of it ('Dask-Offload'), and the paper job forks its workers and the
    design's children only from a thread-free process (measured: the pythonfmu job after the
    native one in one benchmark process took 112 s, its runs and design one after the other)."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def paper(kind: str, repeats: int) -> dict[str, Any]:
    """run_paper (kind) vs run_paper(workers=1) with the one-process design, alternately, each
    in a new interpreter."""
    new, base, ratio = Stat(), Stat(), Stat()
    same = fine_same = True
    stages: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="maglev_bench_paper_") as tmp:
        root = Path(tmp)
        for i in range(max(1, repeats)):
            res = {}
            for name in ("new", "base") if i % 2 == 0 else ("base", "new"):
                res[name] = _fresh_process(_paper_job, name, kind, str(root / f"{name}{i}"))
            t_new, t_base = res["new"]["total_s"]["median"], res["base"]["total_s"]["median"]
            new.add(t_new)
            base.add(t_base)
            ratio.add(t_base / t_new)
            stages = {name: r["stages_s"] for name, r in res.items()}
            a, b = root / f"new{i}" / "paper_0", root / f"base{i}" / "paper_0"
            same = same and _metrics(a) == _metrics(b)
            same = same and all(
                (a / "controllers" / f.name).read_bytes() == f.read_bytes()
                for f in sorted((b / "controllers").glob("*.json"))
            )
            fine = _fine_table(a) == _fine_table(b)
            fine_same = fine and fine_same
            print(f"    paper ({kind}): {t_new:.1f} s, baseline {t_base:.1f} s", flush=True)
    return {
        "kind": kind,
        "new_s": new.to_dict(),
        "baseline_s": base.to_dict(),
        "speedup": ratio.to_dict(),
        "target_s": TARGET_PAPER_S[kind],
        "met": new.median <= TARGET_PAPER_S[kind],
        "results_identical": same,
        "fine_step_table_identical": fine_same,
        "stages_s": {name: {k: v["median"] for k, v in s.items()} for name, s in stages.items()},
    }


class _Split:
    """Seconds spent in named calls while active (timing wrappers, restored on exit)."""

    def __init__(self, targets: dict[str, tuple[Any, str]]) -> None:
        self.targets, self.seconds = targets, defaultdict(float)
        self._saved: list[tuple[Any, str, Any]] = []

    def __enter__(self) -> _Split:
        for label, (owner, name) in self.targets.items():
            orig = getattr(owner, name)

            @functools.wraps(orig)
            def wrapper(*a: Any, _orig: Callable = orig, _label: str = label, **k: Any) -> Any:
                start = time.perf_counter()
                try:
                    return _orig(*a, **k)
                finally:
                    self.seconds[_label] += time.perf_counter() - start

            static = isinstance(inspect.getattr_static(owner, name), staticmethod)
            self._saved.append((owner, name, inspect.getattr_static(owner, name)))
            setattr(owner, name, staticmethod(wrapper) if static else wrapper)
        return self

    def __exit__(self, *exc: object) -> None:
        for owner, name, orig in reversed(self._saved):
            setattr(owner, name, orig)
        self._saved.clear()


def simulate(native: Path, repeats: int, stop_s: float = 600.0) -> dict[str, Any]:
    """RTF beyond process start of the native LPV ramp through `maglev-lpv simulate` and against
    the baseline (BASELINE_SIMULATE), alternately, and the split of that time (in this process,
    through cli.main)."""
    from maglev_lpv import cli
    from maglev_lpv.cosim import master, run
    from maglev_lpv.cosim.fmi import Slave
    from maglev_lpv.cosim.native_loop import library
    from maglev_lpv.cosim.scenario import load_scenario
    from maglev_lpv.cosim.trajectory import Trajectory

    library()  # compiled once per machine (into the user cache): not part of a run
    wall, start, beyond, base, ratio = Stat(), Stat(), Stat(), Stat(), Stat()
    parts: dict[str, Stat] = defaultdict(Stat)
    same = True
    with tempfile.TemporaryDirectory(prefix="maglev_bench_simulate_") as tmp:
        root = Path(tmp)
        toml = root / "ramp_10ms.toml"
        toml.write_text(_scenario_toml(stop_s))
        sc = load_scenario(toml)
        args = ["-q", "simulate", str(toml), "--fmus", str(native), "--out"]
        for i in range(max(1, repeats)):
            runs = [
                ("new", [sys.executable, "-m", "maglev_lpv.cli", *args]),
                ("base", [sys.executable, "-c", BASELINE_SIMULATE, *args]),
            ]
            walls = {}
            for name, cmd in runs if i % 2 == 0 else runs[::-1]:
                walls[name] = _process([*cmd, str(root / f"{name}{i}")])
            s = _process([sys.executable, "-c", SIMULATE_IMPORTS])
            wall.add(walls["new"])
            start.add(s)
            beyond.add(walls["new"] - s)
            base.add(walls["base"] - s)
            ratio.add((walls["base"] - s) / (walls["new"] - s))
            a, b = root / f"new{i}", root / f"base{i}"
            same = same and _metrics_file(a) == _metrics_file(b)
            same = same and all(
                (a / f.relative_to(b)).read_bytes() == f.read_bytes() for f in b.rglob("*.csv")
            )
            targets = {
                "FMU loading": (Slave, "__init__"),
                "stepping": (master.CoSimulation, "_loop"),
                "metrics": (run, "compute_metrics"),
                "provenance": (run, "provenance"),
                "CSV": (Trajectory, "write_csv"),
            }
            with _Split(targets) as split:
                dt, _ = timed(
                    lambda i=i: cli.main(
                        ["-q", "simulate", str(toml), "--fmus", str(native), "--out"]
                        + [str(root / f"in{i}")]
                    )
                )
            for label, seconds in split.seconds.items():
                parts[label].add(seconds)
            parts["rest"].add(dt - sum(split.seconds.values()))
    rtf = sc.stop_time / beyond.median
    return {
        "steps": sc.n_steps,
        "process_s": wall.to_dict(),
        "startup_s": start.to_dict(),
        "beyond_start_s": beyond.to_dict(),
        "baseline_beyond_start_s": base.to_dict(),
        "speedup": ratio.to_dict(),
        "results_identical": same,
        "rtf_beyond_start": rtf,
        "target_rtf": TARGET_SIMULATE_RTF,
        "met": rtf >= TARGET_SIMULATE_RTF,
        "split_s": {k: s.median for k, s in parts.items()},
    }


def _scenario_toml(stop_s: float) -> str:
    """The shipped nominal ramp (paper_ramp_nominal.toml) at RAMP_STEP_S, LPV only, to stop_s."""
    from maglev_lpv.cosim.scenario import SCENARIO_DIR

    text = (SCENARIO_DIR / "paper_ramp_nominal.toml").read_text()
    for pattern, line in (
        (r"^controllers = .*$", 'controllers = ["lpv"]'),
        (r"^step_s = .*$", f"step_s = {RAMP_STEP_S!r}"),
        (r"^stop_time_s = .*$", f"stop_time_s = {float(stop_s)!r}"),
    ):
        text, n = re.subn(pattern, line, text, count=1, flags=re.MULTILINE)
        if n != 1:
            raise RuntimeError(f"paper_ramp_nominal.toml has no line {pattern!r}")
    return text


def run(controllers: Path | None, repeats: int, paper_repeats: int) -> dict[str, Any]:
    """Every target (the paper job `paper_repeats` times per kind, the others `repeats` times);
    `controllers`: the design's controller JSON files for the native FMUs (None: designed)."""
    from maglev_lpv.fmu_src.build import build_fmus

    out: dict[str, Any] = {}
    print("  maglev-lpv design vs one-process baseline …", flush=True)
    out["design"] = design(repeats)
    for kind in ("native", "pythonfmu"):
        print(f"  maglev-lpv paper ({kind}) vs one-process baseline …", flush=True)
        out[f"paper_{kind}"] = paper(kind, paper_repeats)
    with tempfile.TemporaryDirectory(prefix="maglev_bench_native_") as tmp:
        if controllers is None:
            from maglev_lpv.design.pipeline import run_design

            controllers = Path(tmp) / "controllers"
            run_design().write(Path(tmp))
        native = Path(tmp) / "native"
        build_fmus(controllers, native, kind="native", platforms=["linux64"])
        print("  maglev-lpv simulate, native LPV ramp at 10 ms …", flush=True)
        out["simulate"] = simulate(native, repeats)
    return out
