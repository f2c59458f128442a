"""The host's C compiler, shared by the native FMU builder (fmu_src.native) and the master's
compiled stepping loop (cosim.native_loop)."""

from __future__ import annotations

import os
import shutil


def system_c_compiler() -> str | None:
    """$CC, else gcc, else cc on PATH (None: no C compiler)."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
