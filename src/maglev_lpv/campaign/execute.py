"""Running a campaign on Dask distributed: every (sample, controller) run is one task.

Workers are processes with one thread each (a pythonfmu FMU runs in its host's Python
interpreter, one per process): by default a LocalCluster on this machine, or the workers of an
existing scheduler (`scheduler="tcp://host:port"`), whose workers must see the FMU folder at the
same path and run with one thread (checked before any run). Each worker process keeps one
CoSimulation per FMU folder: the FMU instances are made once and reset (fmi2Reset) between runs.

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


def execute(
    c: Any,
    fmus: Path,
    fmu_sha256: dict[str, str],
    runs: Iterable[tuple[Sample, Scenario, str]],
    success: Success,
    record: Callable[[dict], None],
    progress: bool = True,
) -> tuple[int, int]:
    """Submit every run to the Dask client `c`, hand each finished row to `record` (in the
    order they finish); returns (runs done, runs failed). A KeyboardInterrupt cancels what is
    still running."""
    from distributed import as_completed
    from tqdm import tqdm

    runs = list(runs)
    folder = str(Path(fmus).resolve())
    done = failed = 0
    if runs:
        futures = {}
        for priority, (sample, scenario, controller) in enumerate(runs):
            f = c.submit(
                run_task,
                folder,
                fmu_sha256,
                sample,
                scenario,
                controller,
                success,
                pure=False,
                priority=-priority,
                key=f"run-{sample.index}-{controller}-{os.getpid()}-{time.time_ns()}",
            )
            futures[f] = (sample, scenario, controller)
        bar = tqdm(
            total=len(runs),
            unit="run",
            disable=None if progress else True,
            dynamic_ncols=True,
            smoothing=0.1,
        )
        try:
            for f in as_completed(futures):
                try:
                    row = f.result()
                except Exception as e:  # noqa: BLE001 (a dead worker, a lost task)
                    sample, scenario, controller = futures[f]
                    row = failure_row(sample, controller, scenario, f"{type(e).__name__}: {e}")
                    row["seconds"], row["worker"] = None, ""
                record(row)
                done += 1
                failed += row["status"] == FAILED
                bar.update()
                bar.set_postfix(failed=failed, refresh=False)
        finally:
            bar.close()
            if done < len(runs):
                c.cancel(list(futures), force=True)
    return done, failed
