"""Build the MagLev FMUs (FMI 2.0 co-simulation) from the controller JSON files.

`maglev-lpv build-fmus --controllers DIR --out DIR` calls build_fmus: the FMUs are those of
specs.fmu_specs, built by the builder of the kind (pythonfmu_build, or native.fmu in C).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from maglev_lpv.errors import ParameterError
from maglev_lpv.interface import FMU_KINDS

from .native.fmu import build_native_fmus
from .pythonfmu_build import build_pythonfmu_fmus
from .specs import checked_specs


def build_fmus(
    controllers_dir: Path,
    out_dir: Path,
    kind: str = "pythonfmu",
    platforms: Iterable[str] | None = None,
) -> dict[str, Path]:
    """Build every FMU from the controller JSON files in `controllers_dir` into `out_dir`.

    kind: "pythonfmu" (default) or "native" (C; `platforms`: the binaries to build, default
    every platform whose compiler is available, see native.compiler). Returns {model name:
    .fmu path}. LpvController is skipped (with a message) if lpv.json is missing; the H∞
    controller files are required.
    """
    if kind not in FMU_KINDS:
        raise ParameterError(f"kind {kind!r} is invalid: allowed {', '.join(FMU_KINDS)}")
    controllers_dir, out_dir = Path(controllers_dir), Path(out_dir)
    specs = checked_specs(controllers_dir)  # every input checked before anything is written
    if kind == "native":
        return build_native_fmus(specs, controllers_dir, out_dir, platforms)
    return build_pythonfmu_fmus(specs, controllers_dir, out_dir)
