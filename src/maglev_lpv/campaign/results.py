"""A campaign's output folder: one row per run, kept as it finishes, in Parquet at the end.

    OUT/campaign.json    what the rows belong to: the campaign file's and the FMUs' SHA-256, the
                         sample table's SHA-256, the package version, the UTC time of the start
    OUT/campaign.toml    a copy of the campaign file
    OUT/runs.jsonl       the journal: one JSON line per finished run, appended and flushed to
                         disk as it finishes (a run killed mid-line leaves a torn last line,
                         which is ignored: that run is simply done again)
    OUT/results.parquet  the journal's rows as one table (written atomically after every
                         invocation, also an interrupted one)

A rerun into the same folder reads the journal and submits only the runs it lacks; it refuses a
folder written by another campaign file or other FMUs (the rows would not belong together).
"""

from __future__ import annotations

import datetime
import json
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from maglev_lpv.cosim.metrics import METRIC_KEYS
from maglev_lpv.cosim.run import file_sha256

from ..errors import CampaignError
from ..interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU
from ..metadata import environment, package_version
from ..outputs import output_file
from .spec import Campaign

MANIFEST, JOURNAL, TABLE, COPY = "campaign.json", "runs.jsonl", "results.parquet", "campaign.toml"
BAND_KEY = "t_settle_band_s"  # settling time into the success band [s]
OK, FAILED = "ok", "failed"


def columns(campaign: Campaign) -> pa.Schema:
    """The row schema: sample, controller, one column per parameter, the noise seed, status,
    success, error, the metrics (cosim.metrics; times in s, angles in deg), the settling time
    into the success band, wall time [s], worker (host:pid), the FMUs' kind (pythonfmu, native;
    empty for a failed run), the run's scenario SHA-256."""
    types = {float: pa.float64(), int: pa.int64(), bool: pa.bool_(), str: pa.string()}
    fields = [pa.field("sample", pa.int64()), pa.field("controller", pa.string())]
    fields += [pa.field(p.name, types[p.dtype]) for p in campaign.parameters]
    fields += [
        pa.field("sensor_seed", pa.int64()),
        pa.field("status", pa.string()),
        pa.field("success", pa.bool_()),
        pa.field("error", pa.string()),
        *(pa.field(k, pa.float64()) for k in (*METRIC_KEYS, BAND_KEY)),
        pa.field("seconds", pa.float64()),
        pa.field("worker", pa.string()),
        pa.field("fmu_kind", pa.string()),
        pa.field("scenario_sha256", pa.string()),
    ]
    return pa.schema(fields)


def fmu_sha256(fmus: Path, campaign: Campaign) -> dict[str, str]:
    """SHA-256 of every FMU the campaign's loops use, by model name."""
    models = (REFERENCE_FMU, PLANT_FMU, *(CONTROLLER_FMUS[c] for c in campaign.controllers))
    return {m: file_sha256(Path(fmus) / f"{m}.fmu") for m in models}


def manifest(campaign: Campaign, fmus: Path) -> dict:
    """What campaign.json records (and a rerun must match, the time aside)."""
    return {
        "campaign": campaign.name,
        "campaign_sha256": campaign.sha256,
        "sample_table_sha256": campaign.table_sha256(),
        "fmu_sha256": fmu_sha256(fmus, campaign),
        "runs": campaign.n_runs,
        "maglev_lpv": package_version(),
        "utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "environment": environment(),
    }


def previous(out: Path, new: dict) -> dict | None:
    """The manifest of an earlier invocation in `out` (None: there is none); CampaignError if
    it belongs to another campaign file or other FMUs than the manifest `new`."""
    path = Path(out) / MANIFEST
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise CampaignError(f"{path}: not a campaign manifest ({e}): move it away") from None
        keys = ("campaign_sha256", "sample_table_sha256", "fmu_sha256")
        differ = [k for k in keys if old.get(k) != new[k]]
        if differ:
            raise CampaignError(
                f"--out = {str(out)!r} holds runs of another campaign ({', '.join(differ)} "
                "differ): allowed the same campaign file and FMUs, or another --out"
            )
        return old
    return None


def open_folder(out: Path, new: dict, source: Path | None) -> dict:
    """Start or continue `out` for the manifest `new`: write campaign.json (and the copy of the
    campaign file `source`) if new, else check that it belongs to the same campaign and FMUs
    (see previous). Returns the manifest."""
    out.mkdir(parents=True, exist_ok=True)
    old = previous(out, new)
    if old is not None:
        return old
    path = out / MANIFEST
    if source is not None:
        (out / COPY).write_bytes(Path(source).read_bytes())
    with output_file(path, field="campaign.json") as tmp:
        tmp.write_text(json.dumps(new, indent=1))
    return new


def _journal_rows(out: Path) -> Iterator[dict]:
    """The rows in out/runs.jsonl in the order they were written, read line by line (a torn
    last line, from a process killed while writing it, is skipped)."""
    path = Path(out) / JOURNAL
    if not path.exists():
        return
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and "sample" in row and "controller" in row:
                yield row


def read_journal(out: Path) -> dict[tuple[int, str], dict]:
    """The finished runs in out/runs.jsonl by (sample, controller) (see _journal_rows)."""
    return {(int(r["sample"]), str(r["controller"])): r for r in _journal_rows(out)}


def finished_runs(out: Path) -> set[tuple[int, str]]:
    """The (sample, controller) of every finished run in out/runs.jsonl, without keeping the
    rows (a million of them as dicts took gigabytes)."""
    return {(int(r["sample"]), sys.intern(str(r["controller"]))) for r in _journal_rows(out)}


class Journal:
    """Appends finished runs to out/runs.jsonl, one flushed and fsync'ed line each."""

    def __init__(self, out: Path) -> None:
        path = Path(out) / JOURNAL
        if path.exists() and path.stat().st_size and not path.read_bytes().endswith(b"\n"):
            with open(path, "ab") as f:  # end a torn last line: the next row starts fresh
                f.write(b"\n")
        self._file = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed by close())

    def append(self, row: dict) -> None:
        clean = {
            k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()
        }
        self._file.write(json.dumps(clean) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


TABLE_CHUNK = 10_000
"""Journal lines turned into a table at a time (the rows as dicts cost about 3 kB each)."""


def write_table(out: Path, campaign: Campaign) -> pa.Table:
    """results.parquet from the journal (rows sorted by sample and controller; of a run
    journaled twice, the last line), atomically. Reads the journal in chunks of TABLE_CHUNK
    lines: the client holds the table (a few hundred bytes per row), not the rows."""
    schema = columns(campaign)
    names = schema.names
    chunks, chunk = [], []
    for row in _journal_rows(out):
        chunk.append({k: row.get(k) for k in names})
        if len(chunk) == TABLE_CHUNK:
            chunks.append(pa.Table.from_pylist(chunk, schema=schema))
            chunk = []
    chunks.append(pa.Table.from_pylist(chunk, schema=schema))
    table = pa.concat_tables(chunks)
    line = pa.array(np.arange(table.num_rows))
    order = pc.sort_indices(
        table.append_column("line", line),
        [("sample", "ascending"), ("controller", "ascending"), ("line", "descending")],
    )
    table = table.take(order)
    if table.num_rows > 1:  # the first of each (sample, controller): its last line
        sample = table.column("sample").to_numpy()
        code = pc.dictionary_encode(table.column("controller").combine_chunks()).indices
        code = code.to_numpy()
        first = np.ones(table.num_rows, bool)
        first[1:] = (sample[1:] != sample[:-1]) | (code[1:] != code[:-1])
        table = table.filter(pa.array(first))
    with output_file(Path(out) / TABLE, field="results.parquet") as tmp:
        pq.write_table(table, tmp)
    return table


def read_table(out: Path) -> pa.Table:
    """out/results.parquet."""
    return pq.read_table(Path(out) / TABLE)
