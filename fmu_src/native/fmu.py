"""Pack the native FMUs: modelDescription, sources/, binaries/<platform>/, resources/."""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import threading
import zipfile
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import fmpy

from maglev_lpv.errors import FmuError
from maglev_lpv.metadata import usable_cores

from ..specs import FmuSpec
from . import generate
from .compiler import PLATFORMS, Toolchain, compile_binary, toolchain

log = logging.getLogger(__name__)

FMI_C_CODE = Path(fmpy.__file__).parent / "c-code"
"""fmpy's FMI headers, copied into every FMU's sources/."""
_DESCRIBING = threading.Lock()
"""The model description comes from pythonfmu, which imports the slave with sys.path changed
for the time: one FMU at a time (build_native_fmus builds them in threads)."""


def toolchains(platforms: Iterable[str] | None = None) -> list[Toolchain]:
    """The toolchains of `platforms` (None: every platform, the unavailable ones reported by
    the builder and skipped; given explicitly, an unavailable one is an error at build)."""
    return [toolchain(p) for p in (PLATFORMS if platforms is None else platforms)]


def build_native_fmu(
    spec: FmuSpec, controllers_dir: Path, out_dir: Path, tools: list[Toolchain]
) -> Path:
    """Build the native FMU of `spec` into out_dir/<name>.fmu with a binary per toolchain."""
    with _DESCRIBING:
        xml = generate.native_model_description(spec, controllers_dir)
    path = Path(out_dir) / f"{spec.name}.fmu"
    with tempfile.TemporaryDirectory(prefix="maglev_native_") as tmp:
        root = Path(tmp)
        sources = root / "sources"
        sources.mkdir()
        model = generate.model_source(spec)
        for name in (
            *generate.COMMON_SOURCES,
            *generate.COMMON_HEADERS,
            f"{model}.c",
            f"{model}.h",
        ):
            shutil.copyfile(generate.C_DIR / name, sources / name)
        for name in generate.FMI_HEADERS:
            shutil.copyfile(FMI_C_CODE / name, sources / name)
        for name, text in generate.model_data(spec, controllers_dir, xml).items():
            (sources / name).write_text(text)
        (root / "modelDescription.xml").write_bytes(generate.model_description_bytes(xml))
        resources = root / "resources"
        resources.mkdir()
        (resources / "parameters.json").write_text(json.dumps(spec.parameters, indent=1))
        for name in (*spec.controller_files, *spec.resource_files):
            shutil.copyfile(Path(controllers_dir) / name, resources / name)
        files = list(generate.source_files(spec))
        for tool in tools:
            compile_binary(tool, sources, files, spec.name, root / "binaries" / tool.platform)
        tmp_fmu = root / f"{spec.name}.fmu"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(root.rglob("*")):
                if f.is_file() and f != tmp_fmu:
                    zf.write(f, f.relative_to(root).as_posix())
        shutil.move(tmp_fmu, path)
    return path


def build_native_fmus(
    specs: list[FmuSpec],
    controllers_dir: Path,
    out_dir: Path,
    platforms: Iterable[str] | None = None,
) -> dict[str, Path]:
    """Build the native FMUs of `specs` into `out_dir`; the log says which platforms were
    built and why others were skipped."""
    tools = toolchains(platforms)
    chosen = [t for t in tools if t.available or platforms is not None]
    for t in tools:
        if t.available:
            log.info("native FMUs: building %s with %s", t.platform, t.reason)
        else:
            log.warning("native FMUs: skipping %s: %s", t.platform, t.reason)
    if not any(t.available for t in chosen):
        raise FmuError("native FMUs: no platform can be built (no C compiler, no Zig)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # the compilers are separate processes: one FMU per core at a time (the threads only wait
    # for them, and they are joined before this returns, so the caller may fork afterwards)
    workers = max(1, min(len(specs), usable_cores()))
    built = {}
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="native-fmu") as pool:
        futures = [
            pool.submit(build_native_fmu, spec, controllers_dir, out_dir, chosen) for spec in specs
        ]
        for spec, future in zip(specs, futures, strict=True):
            built[spec.name] = future.result()
            log.info(
                "built %s (native: %s)", built[spec.name], ", ".join(t.platform for t in chosen)
            )
    return built
