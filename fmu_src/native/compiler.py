"""The compiler driver of the native FMUs: linux64 with the system C compiler, win64 and darwin64
cross-compiled with Zig (`python -m ziglang cc`, the optional extra `maglev-lpv[native]`)."""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import importlib.util
import os
import platform as host
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from maglev_lpv.ccompiler import cache_dir, digest_path, intact, store, system_c_compiler
from maglev_lpv.errors import FmuError

PLATFORMS = ("linux64", "win64", "darwin64")
"""FMI 2.0 binary folders the builder can produce."""
ZIG_TARGETS = {
    "linux64": "x86_64-linux-gnu",
    "win64": "x86_64-windows-gnu",
    "darwin64": "x86_64-macos",
}
SUFFIX = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}
FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra")
"""-ffp-contract=off: no fused multiply-add, so that the results are those of the Python
runtime's IEEE operations on every target."""
CACHED_BINARIES = 360
"""Binaries kept in the build cache (20 designs' six FMUs on three platforms, ~30 MB)."""


@dataclass(frozen=True)
class Toolchain:
    """How to build one platform's binary: the compiler command (None: unavailable, see
    `reason`)."""

    platform: str
    command: tuple[str, ...] | None
    reason: str

    @property
    def available(self) -> bool:
        return self.command is not None


def _zig() -> tuple[str, ...] | None:
    if importlib.util.find_spec("ziglang") is None:
        return None
    return (sys.executable, "-m", "ziglang", "cc")


def toolchain(platform: str) -> Toolchain:
    """The toolchain of `platform` (linux64: $CC, gcc or cc on a Linux x86_64 host, else Zig)."""
    if platform not in PLATFORMS:
        raise FmuError(f"platform {platform!r} is invalid: allowed {', '.join(PLATFORMS)}")
    if platform == "linux64" and sys.platform.startswith("linux") and host.machine() == "x86_64":
        if cc := system_c_compiler():
            return Toolchain(platform, (cc,), f"system C compiler {cc}")
    zig = _zig()
    if zig is None:
        return Toolchain(
            platform, None, "needs Zig: pip install 'maglev-lpv[native]' (the ziglang package)"
        )
    return Toolchain(platform, (*zig, "-target", ZIG_TARGETS[platform]), "Zig (ziglang)")


def compile_binary(tool: Toolchain, sources: Path, files: list[str], model: str, out: Path) -> Path:
    """Compile `files` (in the folder `sources`) into out/<model><suffix>; FmuError with the
    compiler's output if it fails. A binary built before from the same sources, flags and
    compiler is taken from the cache (ccompiler.cache_dir()/fmu-binaries), as ccache would."""
    if tool.command is None:
        raise FmuError(f"cannot build {tool.platform}: {tool.reason}")
    out.mkdir(parents=True, exist_ok=True)
    name = f"{model}{SUFFIX[tool.platform]}"
    try:
        cached = cache_dir() / "fmu-binaries" / f"{_cache_key(tool, sources, model)}-{name}"
    except (OSError, RuntimeError):  # RuntimeError: Path.home() unknown
        cached = None
    if cached is not None and intact(cached):
        with contextlib.suppress(OSError):
            os.utime(cached)  # recently used: pruned last
        return Path(shutil.copyfile(cached, out / name))
    with tempfile.TemporaryDirectory(prefix="maglev_cc_") as tmp:  # (Zig adds .pdb, .lib)
        binary = Path(tmp) / name
        _compile(tool, sources, files, model, binary)
        if cached is not None:
            with contextlib.suppress(OSError):  # a cache that cannot be written: no cache
                store(binary, cached)
                _prune(cached.parent)
        return Path(shutil.copyfile(binary, out / name))


def _prune(folder: Path) -> None:
    """Keep the CACHED_BINARIES most recently used binaries of the cache (and their digests)."""
    binaries = [f for f in folder.iterdir() if f.suffix in SUFFIX.values()]
    binaries.sort(key=lambda f: f.stat().st_mtime_ns, reverse=True)
    for f in binaries[CACHED_BINARIES:]:
        for path in (f, digest_path(f)):
            path.unlink(missing_ok=True)


def _cache_key(tool: Toolchain, sources: Path, model: str) -> str:
    """What a binary depends on: every file in `sources` (names and bytes), the command and
    flags, and the compiler (the ziglang version, or the system compiler's size and mtime)."""
    if tool.command[0] == sys.executable:  # Zig, whichever name this interpreter was run by
        compiler = ("ziglang", importlib.metadata.version("ziglang"), *tool.command[3:])
    else:
        cc = Path(shutil.which(tool.command[0]) or tool.command[0]).resolve()
        compiler = (str(cc), cc.stat().st_size, cc.stat().st_mtime_ns, *tool.command[1:])
    key = hashlib.sha256(repr((compiler, FLAGS, tool.platform, model)).encode())
    for f in sorted(sources.iterdir()):
        key.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return key.hexdigest()[:32]


def _compile(tool: Toolchain, sources: Path, files: list[str], model: str, binary: Path) -> None:
    pic = () if tool.platform == "win64" else ("-fPIC", "-fvisibility=hidden")
    libm = () if tool.platform == "win64" else ("-lm",)
    command = [
        *tool.command,
        *FLAGS,
        *pic,
        "-shared",
        "-I",
        str(sources),
        "-o",
        str(binary),
        *(str(sources / f) for f in files),
        *libm,
    ]
    proc = subprocess.run(command, capture_output=True, text=True)
    if proc.returncode != 0:
        raise FmuError(
            f"{tool.platform} build of {model} failed ({' '.join(command)}): "
            f"{(proc.stderr or proc.stdout).strip()}"
        )


def prepare(platform: str) -> float:
    """Build a one-function library for `platform` so that Zig builds and caches its C library
    for that target now (the first win64 build makes Zig compile the MinGW C runtime: 1–3 min on
    2 cores, then a build takes about a second); the wall time [s]. FmuError if the platform has
    no toolchain or the build fails."""
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="maglev_cc_prepare_") as tmp:
        sources = Path(tmp)
        (sources / "prepare.c").write_text(
            "#include <math.h>\n#include <stdio.h>\n"
            'int prepare(char *out, double x) { return snprintf(out, 32, "%g", exp(x)); }\n'
        )
        compile_binary(toolchain(platform), sources, ["prepare.c"], "prepare", sources / "out")
    return time.perf_counter() - start
