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

from ..errors import CampaignError
from ..outputs import check_output, locked
from .execute import client, execute
from .results import Journal, manifest, open_folder, previous, read_journal, write_table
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
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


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

    Everything is checked before any run: the campaign file, every sample's scenario, the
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
    runs = spec.check(fmus)
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise CampaignError(f"--workers = {workers!r} is invalid: allowed an integer >= 1")
    if scheduler is not None and workers is not None:
        raise CampaignError("--workers is for the local cluster: not allowed with --scheduler")
    inputs = [fmus] if source is None else [fmus, Path(spec.source)]
    out = check_output(Path(out), inputs)
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out = {str(out)!r} is invalid: it is a file, allowed a folder")
    new = manifest(spec, fmus)
    previous(out, new)  # another campaign's folder: refused before a cluster starts
    n = min(workers or default_workers(), spec.n_runs)
    with client(scheduler, n) as c, locked(out):
        record = open_folder(out, new, Path(spec.source) if source else None)  # checked again
        finished = read_journal(out)
        todo = [
            (sample, scenario, controller)
            for sample, scenario in runs
            for controller in spec.controllers
            if (sample.index, controller) not in finished
        ]
        where = scheduler or f"a local cluster of {n} worker process{'es' * (n > 1)}"
        log.info(
            "campaign %s: %d of %d runs to do (%d done before) on %s",
            spec.name,
            len(todo),
            spec.n_runs,
            len(finished),
            where,
        )
        journal = Journal(out)
        start = time.perf_counter()
        ran = failed = 0
        try:
            ran, failed = execute(
                c, fmus, record["fmu_sha256"], todo, spec.success, journal.append, progress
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
