"""Running a campaign on Dask distributed: every (sample, controller) run is one task.

Workers are processes with one thread each (a pythonfmu FMU runs in its host's Python
interpreter, one per process): by default a LocalCluster on this machine, or the workers of an
existing scheduler (`scheduler="tcp://host:port"`), whose workers must see the FMU folder at the
same path and run with one thread (checked before any run). Each worker process keeps one
CoSimulation per FMU folder: the FMU instances are made once and reset (fmi2Reset) between runs.
The runs are submitted in a bounded window (window()) and each result is recorded as it arrives.

A run that fails (an FMU refusing a value or discarding a step, a non-finite state) becomes a row
with status "failed" and its error; the campaign goes on. A run whose worker dies is retried by
Dask on another worker, and becomes a failed row (KilledWorker) only after Dask's
distributed.scheduler.allowed-failures deaths. Ctrl-C / SIGTERM
stop it: the finished runs are in the journal, the running ones are cancelled, and a rerun does
only what is missing.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.metrics import settle_time
from maglev_lpv.cosim.run import run_one
from maglev_lpv.cosim.scenario import Scenario
from maglev_lpv.cosim.stop import StopRequest

from ..errors import CampaignError
from .results import BAND_KEY, FAILED, OK
from .samples import Sample
from .spec import Success

log = logging.getLogger(__name__)

CONNECT_TIMEOUT_S = 10.0  # to reach a scheduler given by address

_SIMULATIONS: dict[str, CoSimulation] = {}
"""The worker process's CoSimulation per FMU folder (kept between tasks)."""


def _simulation(fmus: str) -> CoSimulation:
    if fmus not in _SIMULATIONS:
        _SIMULATIONS[fmus] = CoSimulation(Path(fmus))
    return _SIMULATIONS[fmus]


def _forget(fmus: str) -> None:
    """Free a folder's instances after a failed run (the next run starts from new ones)."""
    sim = _SIMULATIONS.pop(fmus, None)
    if sim is not None:
        try:
            sim.close()
        except Exception:  # noqa: BLE001 (an FMU that failed may fail to terminate too)
            pass


def worker_name() -> str:
    """host:pid of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def base_row(sample: Sample, controller: str, scenario: Scenario) -> dict[str, Any]:
    """The parameter part of a run's row."""
    return {
        "sample": sample.index,
        "controller": controller,
        **sample.values,
        "sensor_seed": sample.sensor_seed,
        "scenario_sha256": scenario.fingerprint,
    }


def failure_row(sample: Sample, controller: str, scenario: Scenario, error: str) -> dict:
    """The row of a failed run."""
    return {
        **base_row(sample, controller, scenario),
        "status": FAILED,
        "success": False,
        "error": error,
    }


def run_task(
    fmus: str,
    fmu_sha256: dict[str, str],
    sample: Sample,
    scenario: Scenario,
    controller: str,
    success: Success,
) -> dict[str, Any]:
    """One run on a worker: its row (metrics, success, wall time [s]); never raises for a
    failing run."""
    start = time.perf_counter()
    try:
        sim = _simulation(fmus)
        run = run_one(scenario, sim, controller)
        differ = [m for m, h in run.provenance["fmu_sha256"].items() if fmu_sha256.get(m) != h]
        if differ:
            raise CampaignError(f"{', '.join(differ)} on this worker differ from the client's FMUs")
        tr, final = run.trajectory, scenario.reference.final
        band = settle_time(tr.time, tr.theta - final, math.radians(success.band_deg))
        ok = success.judge(band, run.metrics["overshoot_deg"], scenario.stop_time)
        row = {
            **base_row(sample, controller, scenario),
            "status": OK,
            "success": ok,
            "error": "",
            **run.metrics,
            BAND_KEY: band,
            "fmu_kind": run.provenance["fmu_kind"],
        }
    except Exception as e:  # noqa: BLE001 (every failure of a run becomes its row)
        _forget(fmus)
        row = failure_row(sample, controller, scenario, f"{type(e).__name__}: {e}")
    row["seconds"] = time.perf_counter() - start
    row["worker"] = worker_name()
    return row


@contextmanager
def client(scheduler: str | None, workers: int) -> Iterator[Any]:
    """A Dask client: of a new LocalCluster of `workers` one-thread processes, or of the
    scheduler at `scheduler` (CampaignError if it cannot be reached or a worker has more than
    one thread)."""
    from distributed import Client, LocalCluster

    if scheduler is None:
        # The worker processes inherit an ignored SIGINT: Ctrl-C in a terminal reaches the whole
        # process group, and only this process handles it (it shuts the cluster down); without
        # this every worker printed a KeyboardInterrupt traceback. (A Ctrl-C during the start,
        # about a second, is lost.)
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # a free port: campaigns side by side do not collide
                silence_logs=logging.ERROR,
            )
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
        try:
            with Client(cluster) as c:
                yield c
        finally:
            cluster.close()
        return
    try:
        c = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as e:
        raise CampaignError(
            f"--scheduler = {scheduler!r} is invalid: no Dask scheduler there ({e})"
        ) from None
    try:
        info = c.scheduler_info()["workers"]
        wide = {w: d["nthreads"] for w, d in info.items() if d["nthreads"] != 1}
        if wide:
            raise CampaignError(
                f"--scheduler = {scheduler!r}: workers with more than one thread {wide}: "
                "allowed workers started with --nthreads 1 (pythonfmu: one interpreter per process)"
            )
        if not info:
            c.wait_for_workers(1, timeout=60)
        yield c
    finally:
        c.close()


WINDOW_PER_WORKER = 4
"""Runs in flight per worker thread: enough to keep a worker busy while the client journals a
result and submits the next run; the others are not submitted yet (every run of a campaign of
100 000 submitted at once held 641 MiB in the client after 4 minutes, and no result was read
before the last one was submitted)."""
MIN_WINDOW = 8


def window(c: Any) -> int:
    """How many runs to keep submitted to the Dask client `c` (WINDOW_PER_WORKER per thread of
    its workers now; MIN_WINDOW while none has joined yet)."""
    return max(MIN_WINDOW, WINDOW_PER_WORKER * sum(c.nthreads().values()))


def execute(
    c: Any,
    fmus: Path,
    fmu_sha256: dict[str, str],
    runs: Iterable[tuple[Sample, Scenario, str]],
    success: Success,
    record: Callable[[dict], None],
    progress: bool = True,
    total: int | None = None,
) -> tuple[int, int]:
    """Run every (sample, scenario, controller) of `runs` on the Dask client `c`, handing each
    finished row to `record` as it arrives (in the order they finish); returns (runs done, runs
    failed). `runs` is read lazily: at most window(c) runs are submitted at a time, the next one
    as soon as one finishes, so the client holds a bounded number of tasks whatever the size
    of the campaign. `total`: the number of runs (for the progress bar; default len(runs)).
    A KeyboardInterrupt cancels the runs in flight (every row handed to `record` before it
    is kept)."""
    from distributed import as_completed
    from tqdm import tqdm

    folder = str(Path(fmus).resolve())
    todo = iter(runs)
    if total is None:
        total = len(runs)  # type: ignore[arg-type]  (a sized collection without `total`)
    flying: dict[Any, tuple[Sample, Scenario, str]] = {}
    queue = as_completed()
    tag = f"{os.getpid()}-{time.time_ns()}"

    def submit() -> bool:
        """Submit the next run (False: there is none left)."""
        run = next(todo, None)
        if run is None:
            return False
        sample, scenario, controller = run
        f = c.submit(
            run_task,
            folder,
            fmu_sha256,
            sample,
            scenario,
            controller,
            success,
            pure=False,
            key=f"run-{sample.index}-{controller}-{tag}",
        )
        flying[f] = run
        queue.add(f)
        return True

    done = failed = 0
    bar = tqdm(
        total=total,
        unit="run",
        disable=None if progress else True,
        dynamic_ncols=True,
        smoothing=0.1,
    )
    try:
        for _ in range(window(c)):
            if not submit():
                break
        for f in queue:
            with StopRequest():  # a Ctrl-C arrives after the row is journaled, not in between
                sample, scenario, controller = flying.pop(f)
                try:
                    row = f.result()
                except Exception as e:  # noqa: BLE001 (a dead worker, a lost task)
                    row = failure_row(sample, controller, scenario, f"{type(e).__name__}: {e}")
                    row["seconds"], row["worker"] = None, ""
                f.release()
                record(row)
            done += 1
            failed += row["status"] == FAILED
            bar.update()
            bar.set_postfix(failed=failed, refresh=False)
            submit()
    finally:
        bar.close()
        if flying:
            c.cancel(list(flying), force=True)
    return done, failed
