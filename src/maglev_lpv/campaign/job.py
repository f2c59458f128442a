"""`maglev-lpv campaign`: validate everything, run what the output folder lacks, write the table
and (once every run is done) the report."""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from maglev_lpv.cosim.run import check_fmus
from maglev_lpv.cosim.scenario import run_bytes

from ..errors import CampaignError
from ..metadata import usable_cores
from ..outputs import check_output, locked
from .execute import client, execute
from .results import Journal, finished_runs, manifest, open_folder, previous, write_table
from .spec import Campaign, resolve_campaign

log = logging.getLogger(__name__)


@dataclass
class CampaignResult:
    """The output of a campaign: its folder, the table of every finished run (pyarrow), the
    report (None until every run is done) and what this invocation ran."""

    out: Path
    table: pa.Table
    report: Path | None
    total: int  # runs of the campaign
    ran: int  # runs done by this invocation
    failed: int  # runs of this invocation that failed

    @property
    def complete(self) -> bool:
        return self.table.num_rows == self.total


def default_workers() -> int:
    """One worker process per CPU this process may use (at most the runs, see run_campaign)."""
    return usable_cores()


CLIENT_BYTES = 256 * 2**20
"""The client's memory before its runs [B]: the imports and, for a local cluster, its scheduler
(measured 180-200 MiB for a campaign of 10 steps a run)."""
CLIENT_BYTES_PER_RUN = 1500
"""The client's memory per run [B], measured as the growth of the peak RSS between 1e4 and 1e5
runs: the table of the finished runs 955 B (results.write_table), their journal keys 144 B
(results.finished_runs), the sample table 377 B per sample (Campaign.validate). The runs in
flight are bounded (execute.window)."""


def available_memory() -> int | None:
    """The memory this machine can give without swapping [B] (Linux: MemAvailable; else the
    free pages; None if unknown)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_estimate(campaign: Campaign, workers: int | None) -> int:
    """The memory [B] `campaign` takes on this machine: the client's, and with `workers` local
    worker processes one run of the base scenario's length each (cosim.scenario.run_bytes)."""
    need = CLIENT_BYTES + CLIENT_BYTES_PER_RUN * campaign.n_runs
    return need + (workers or 0) * run_bytes(campaign.base.n_steps)


def check_memory(campaign: Campaign, workers: int | None) -> None:
    """CampaignError if the campaign's memory estimate exceeds the available memory (checked
    before the samples are drawn: a million of them take minutes)."""
    need, have = memory_estimate(campaign, workers), available_memory()
    if have is None or need <= have:
        return
    spare = have - CLIENT_BYTES - (workers or 0) * run_bytes(campaign.base.n_steps)
    most = max(0, spare // CLIENT_BYTES_PER_RUN)
    raise CampaignError(
        f"{campaign.source}: {campaign.n_runs} runs need about {need / 2**30:.1f} GiB of "
        f"memory, more than the {have / 2**30:.1f} GiB available: allowed at most about "
        f"{most} runs here (fewer samples or grid points, or split the campaign)"
    )


def run_campaign(
    campaign: Campaign | str | Path,
    fmus: Path,
    out: Path,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
    report: bool = True,
) -> CampaignResult:
    """Run `campaign` (a Campaign, a campaign file, or a shipped campaign's name) through the
    FMUs in `fmus` into the folder `out` (see results.py for its files), on a LocalCluster of
    `workers` processes (default one per CPU) or the Dask scheduler at `scheduler`.

    Everything is checked before any run: the campaign file, its memory estimate against the
    available memory (check_memory), every sample's scenario, the
    controller FMU parameters it sets, the FMUs, the output folder (and that a previous output
    there belongs to the same campaign). A rerun skips the finished runs. Raises CampaignError
    (or the FmuError / ParameterError of a bad FMU folder / output path); KeyboardInterrupt
    (Ctrl-C) stops it with the finished runs kept. report=False: no report.md and figures
    (a caller that reads the table only).
    """
    source = None if isinstance(campaign, Campaign) else campaign
    spec = resolve_campaign(campaign)
    fmus = Path(fmus)
    check_fmus(fmus, spec.controllers)
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise CampaignError(f"--workers = {workers!r} is invalid: allowed an integer >= 1")
    if scheduler is not None and workers is not None:
        raise CampaignError("--workers is for the local cluster: not allowed with --scheduler")
    n = min(workers or default_workers(), spec.n_runs)
    check_memory(spec, None if scheduler else n)
    samples = spec.validate(fmus)
    inputs = [fmus] if source is None else [fmus, Path(spec.source)]
    out = check_output(Path(out), inputs)
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out = {str(out)!r} is invalid: it is a file, allowed a folder")
    new = manifest(spec, fmus)
    previous(out, new)  # another campaign's folder: refused before a cluster starts
    with client(scheduler, n) as c, locked(out):
        record = open_folder(out, new, Path(spec.source) if source else None)  # checked again
        finished = finished_runs(out)
        due = [(s, [k for k in spec.controllers if (s.index, k) not in finished]) for s in samples]
        due = [(s, ks) for s, ks in due if ks]
        missing = sum(len(ks) for _, ks in due)
        todo = (  # read lazily by execute: a sample's scenario is made when its runs are due
            (sample, scenario, controller)
            for sample, controllers in due
            for scenario in (spec.scenario(sample),)
            for controller in controllers
        )
        where = scheduler or f"a local cluster of {n} worker process{'es' * (n > 1)}"
        log.info(
            "campaign %s: %d of %d runs to do (%d done before) on %s",
            spec.name,
            missing,
            spec.n_runs,
            len(finished),
            where,
        )
        journal = Journal(out)
        start = time.perf_counter()
        ran = failed = 0
        try:
            ran, failed = execute(
                c,
                fmus,
                record["fmu_sha256"],
                todo,
                spec.success,
                journal.append,
                progress,
                total=missing,
            )
        finally:
            journal.close()
            table = write_table(out, spec)
        seconds = time.perf_counter() - start
        log.info(
            "campaign %s: %d runs in %.1f s (%.2f runs/s), %d failed; %d of %d in %s",
            spec.name,
            ran,
            seconds,
            ran / seconds if seconds else 0.0,
            failed,
            table.num_rows,
            spec.n_runs,
            out / "results.parquet",
        )
        written = None
        if report and table.num_rows == spec.n_runs:
            from .report import write_report

            written = write_report(out, spec, table, record)
            log.info("wrote %s", written)
    return CampaignResult(out, table, written, spec.n_runs, ran, failed)
