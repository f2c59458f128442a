"""A full disk and a missing extra: one line, the previous output intact. ENOSPC is injected
(the writer of each command raises OSError(ENOSPC) in a child process) rather than a small
tmpfs, which needs root to mount."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

from maglev_lpv.cli import main
from support import write_controllers

FULL = r"""
import errno, importlib, os, sys
module, name = sys.argv[1].rsplit(":", 1)
owner = importlib.import_module(module)
parts = name.split(".")
for p in parts[:-1]:
    owner = getattr(owner, p)


def full(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


setattr(owner, parts[-1], full)
from maglev_lpv.cli import main
sys.exit(main(sys.argv[2:]))
"""


def digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def commands(built, tmp: Path) -> dict:
    controllers = write_controllers(tmp / "c")
    return {
        "simulate": (
            "maglev_lpv.cosim.trajectory:Trajectory.write_csv",  # the C writer or np.savetxt
            ["simulate", "step_slew", "--fmus", str(built.folder), "--out", str(tmp / "out")],
        ),
        "export-ssp": (
            "zipfile:ZipFile.write",
            ["export-ssp", "step_slew", "--fmus", str(built.folder), "--out", str(tmp / "out")],
        ),
        "build-fmus": (
            "zipfile:ZipFile.write",
            ["build-fmus", "--controllers", str(controllers), "--out", str(tmp / "out")],
        ),
    }


@pytest.mark.slow
@pytest.mark.parametrize("command", ["simulate", "export-ssp", "build-fmus"])
def test_a_full_disk_is_one_line_and_the_output_stays(built, tmp_path, command):
    writer, args = commands(built, tmp_path)[command]
    out = tmp_path / "out"
    if command == "export-ssp":
        out.write_bytes(b"previous")
    else:
        out.mkdir()
        (out / "previous").write_text("kept")
    before = digest(out) if out.is_dir() else out.read_bytes()
    proc = subprocess.run(
        [sys.executable, "-c", FULL, writer, "-q", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert f"no space left on device while writing {out}" in proc.stderr, proc.stderr
    assert (digest(out) if out.is_dir() else out.read_bytes()) == before
    assert not list(tmp_path.glob(".out.new-*"))


def test_dask_without_tqdm_names_the_extra(built, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # importlib.util.find_spec: not installed
    out = tmp_path / "out"
    rc = main(["campaign", "paper_robustness", "--fmus", str(built.folder), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "tqdm" in err and "maglev-lpv[campaign]" in err and not out.exists()
