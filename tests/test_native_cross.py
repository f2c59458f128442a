"""The native FMUs' win64 and darwin64 binaries, cross-compiled on Linux with Zig: the file
formats a Windows and a macOS host load (PE32+ DLL, Mach-O x86_64 dylib) exporting the FMI 2.0
functions. (Loading them needs those hosts; the Linux build of the same sources is tested by
running it.)"""

from __future__ import annotations

import importlib.util
import struct
import zipfile
from pathlib import Path

import pytest

from maglev_lpv.fmu_src.native.compiler import toolchain
from maglev_lpv.fmu_src.native.fmu import build_native_fmu
from maglev_lpv.fmu_src.specs import fmu_specs

pytestmark = [
    pytest.mark.slow,  # Zig builds its C library for a target the first time: 10 s to 2 min
    pytest.mark.skipif(
        importlib.util.find_spec("ziglang") is None,
        reason="Zig not installed (pip install 'maglev-lpv[native]'); .ci/setup installs it",
    ),
]

FMI_FUNCTIONS = (b"fmi2Instantiate", b"fmi2DoStep", b"fmi2GetReal", b"fmi2SerializeFMUstate")


def cross_built(built, platform: str, tmp_path: Path) -> bytes:
    """The `platform` binary of a native SlewReference FMU (the smallest) built with Zig."""
    spec = next(s for s in fmu_specs(built.controllers) if s.name == "SlewReference")
    fmu = build_native_fmu(spec, built.controllers, tmp_path, [toolchain(platform)])
    suffix = {"win64": "dll", "darwin64": "dylib"}[platform]
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        assert [n for n in names if n.startswith("binaries/")] == [
            f"binaries/{platform}/SlewReference.{suffix}"
        ]
        return zf.read(f"binaries/{platform}/SlewReference.{suffix}")


def test_the_win64_binary_is_a_pe32plus_dll_exporting_fmi2(built, tmp_path):
    dll = cross_built(built, "win64", tmp_path)
    assert dll[:2] == b"MZ"
    (pe,) = struct.unpack_from("<I", dll, 0x3C)
    assert dll[pe : pe + 4] == b"PE\0\0"
    machine, _, _, _, _, optional_size, characteristics = struct.unpack_from(
        "<HHIIIHH", dll, pe + 4
    )
    assert machine == 0x8664  # x86-64
    assert characteristics & 0x2000  # IMAGE_FILE_DLL
    (magic,) = struct.unpack_from("<H", dll, pe + 24)
    assert magic == 0x20B and optional_size > 0  # PE32+
    for name in FMI_FUNCTIONS:
        assert name + b"\0" in dll, name  # in the export name table


def test_the_darwin64_binary_is_a_mach_o_x86_64_dylib_exporting_fmi2(built, tmp_path):
    dylib = cross_built(built, "darwin64", tmp_path)
    magic, cputype, _, filetype = struct.unpack_from("<IiiI", dylib, 0)
    assert magic == 0xFEEDFACF  # 64-bit Mach-O
    assert cputype == 0x01000007  # CPU_TYPE_X86_64
    assert filetype == 6  # MH_DYLIB
    for name in FMI_FUNCTIONS:
        assert b"_" + name + b"\0" in dylib, name  # exported symbols carry a leading underscore
