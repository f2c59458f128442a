"""The host's C compiler and the cache of compiled binaries, shared by the native FMU builder
(fmu_src.native) and the master's compiled stepping loop (cosim.native_loop)."""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path


def system_c_compiler() -> str | None:
    """$CC, else gcc, else cc on PATH (None: no C compiler)."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def cache_dir() -> Path:
    """Where compiled binaries are kept: $MAGLEV_LPV_CACHE, else $XDG_CACHE_HOME/maglev-lpv,
    else ~/.cache/maglev-lpv."""
    if os.environ.get("MAGLEV_LPV_CACHE"):
        return Path(os.environ["MAGLEV_LPV_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "maglev-lpv"


def digest_path(binary: Path) -> Path:
    """The file beside a cached `binary` holding the SHA-256 its build wrote."""
    return binary.with_suffix(".sha256")


def intact(binary: Path) -> bool:
    """Whether the cached `binary` is the file its build wrote (loading a damaged library, e.g.
    one cut short, can kill the process with SIGBUS inside dlopen instead of raising)."""
    try:
        return digest_path(binary).read_text() == hashlib.sha256(binary.read_bytes()).hexdigest()
    except OSError:
        return False


def store(built: Path, binary: Path) -> None:
    """Put the file `built` into the cache as `binary`, with its digest (each replaced
    atomically: a concurrent store leaves whole files, at worst a digest that asks for another
    build). OSError if the cache cannot be written."""
    binary.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="maglev_store_", dir=binary.parent) as tmp:
        copy, digest = Path(tmp) / binary.name, Path(tmp) / digest_path(binary).name
        shutil.copyfile(built, copy)
        digest.write_text(hashlib.sha256(copy.read_bytes()).hexdigest())
        os.replace(copy, binary)
        os.replace(digest, digest_path(binary))
