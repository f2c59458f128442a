"""The master's stepping loop and the CSV rows compiled in C (c/native_loop.c), for speed.

A loop of three native FMUs runs in C: the same fmi2 calls in the same order as the Python loop
(master.CoSimulation._python_loop), through the function pointers and arguments the Slaves bind,
on the same bus, so the frames are bit-identical. It runs in chunks of CHUNK_ROWS rows; between
chunks the StopRequest is checked (SIGINT/SIGTERM and should_stop), and a refused call raises
what the Python loop raises (Slave.refused).

The library is compiled once with the host's C compiler and cached (cache_dir(), keyed by the
source's hash, the compiler and the platform). Without a compiler (or if the build fails) the
callers fall back to Python: library() is None and the reason is logged once.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from maglev_lpv.ccompiler import cache_dir, intact, store, system_c_compiler

if TYPE_CHECKING:  # (the CSV writer needs neither fmpy nor the signals)
    from .fmi import Slave
    from .stop import StopRequest

log = logging.getLogger(__name__)

SOURCE = Path(__file__).parent / "c" / "native_loop.c"
FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-fPIC", "-shared")
CHUNK_ROWS = 4096
"""Rows per C call: the stop latency (a few ms at about 1 µs per row)."""
CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
"""The call that refused, by its index in the C loop's report."""


class _Slave(ctypes.Structure):
    """One FMU for the C loop (maglev_slave): the bound calls' pointers and arguments."""

    _fields_ = [
        ("component", ctypes.c_void_p),
        ("set_real", ctypes.c_void_p),
        ("get_real", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("u_vr", ctypes.c_void_p),
        ("nu", ctypes.c_size_t),
        ("u", ctypes.c_void_p),
        ("y_vr", ctypes.c_void_p),
        ("ny", ctypes.c_size_t),
        ("y", ctypes.c_void_p),
    ]


def _address(obj: object) -> int:
    return ctypes.cast(obj, ctypes.c_void_p).value or 0


def _slave_struct(slave: Slave) -> _Slave:
    """The C view of `slave`'s bound set_real, get_real and do_step (functools.partial of the
    library's function with its leading arguments)."""
    component, u_vr, nu, u = slave.set_real.args
    _, y_vr, ny, y = slave.get_real.args
    return _Slave(
        component.value,
        _address(slave.set_real.func),
        _address(slave.get_real.func),
        _address(slave.do_step.func),
        _address(u_vr),
        nu.value,
        _address(u),
        _address(y_vr),
        ny.value,
        _address(y),
    )


def _build(cc: str, binary: Path) -> None:
    """Compile SOURCE into the cached `binary` (with its digest)."""
    with tempfile.TemporaryDirectory(prefix="maglev_loop_") as tmp:
        built = Path(tmp) / binary.name
        cmd = [cc, *FLAGS, "-o", str(built), str(SOURCE), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise OSError(f"{' '.join(cmd)}: {(proc.stderr or proc.stdout).strip()}")
        store(built, binary)


POW10_Q = (-300, 345)
"""The powers 10^q of the CSV formatter's table (q = 16 − the decimal exponent of a double)."""


def _pow10_table() -> tuple[ctypes.Array, ctypes.Array, ctypes.Array]:
    """10^q ≈ P·2^b for q in POW10_Q, P the truncation to 128 bits (top bit set): the high and
    low 64 bits of P and b, from exact integers."""
    hi, lo, exp2 = [], [], []
    for q in range(POW10_Q[0], POW10_Q[1] + 1):
        if q >= 0:
            b = (10**q).bit_length() - 128
            p = 10**q >> b if b >= 0 else 10**q << -b
        else:
            b = -(127 + (10**-q).bit_length())
            p = (1 << -b) // 10**-q
        hi.append(p >> 64)
        lo.append(p & (2**64 - 1))
        exp2.append(b)
    n = len(hi)
    return (ctypes.c_ulonglong * n)(*hi), (ctypes.c_ulonglong * n)(*lo), (ctypes.c_int * n)(*exp2)


def _bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    p, size, long = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_long
    lib.maglev_loop.restype = long
    lib.maglev_loop.argtypes = [p, p, size, p, ctypes.c_double, long, long, long, ctypes.c_int]
    lib.maglev_loop.argtypes += [p, p]
    lib.maglev_csv_rows.restype = size
    lib.maglev_csv_rows.argtypes = [p, size, size, p]
    lib.maglev_csv_field_max.restype = size
    lib.pow10 = _pow10_table()  # kept alive with the library: it reads them
    lib.maglev_csv_init(*lib.pow10, *POW10_Q)
    return lib


@functools.cache
def library() -> ctypes.CDLL | None:
    """The compiled loop and CSV writer (built on first use); None without a C compiler or if
    it does not build (said once in the log)."""
    cc = None if sys.platform == "win32" else system_c_compiler()
    why = "no C compiler ($CC, gcc, cc)" if sys.platform != "win32" else "not built on Windows"
    if cc is not None:
        key = hashlib.sha256(SOURCE.read_bytes())
        key.update(repr((cc, FLAGS, sys.platform, platform.machine())).encode())
        try:
            binary = cache_dir() / f"native_loop-{key.hexdigest()[:16]}.so"
            if not intact(binary):  # not built yet, or damaged (disk trouble, a bad copy)
                _build(cc, binary)
            return _bind(ctypes.CDLL(str(binary)))
        except (OSError, RuntimeError) as e:  # RuntimeError: Path.home() unknown
            why = f"the compiled loop is not available ({e})"
    log.info("%s: native FMUs are stepped and CSV files written from Python", why)
    return None


def run_loop(
    lib: ctypes.CDLL, slaves: tuple[Slave, Slave, Slave], n: int, stop: StopRequest, jacobi: bool
) -> tuple[np.ndarray, int]:
    """Rows 0..N of the loop of (reference, controller, plant) in C (see master._python_loop for
    the orders and the frames): the bus frames (one row per frame) and the number of rows done
    (fewer than N + 1 if `stop` was requested; checked before every chunk)."""
    structs = (_Slave * 3)(*(_slave_struct(s) for s in slaves))
    bus = slaves[1].bus
    nbus = len(bus.values)
    frames = np.empty((n + 1 if jacobi else n + 2, nbus))
    failed = (ctypes.c_int * 3)()
    polled = stop.should_stop is not None
    args = (structs, bus.values, nbus, ctypes.addressof(bus.time), bus.step.value)
    k = 0
    while k <= n:
        if stop.requested or (polled and stop()):
            return frames, k
        end = min(k + CHUNK_ROWS, n + 1)
        k = lib.maglev_loop(*args, k, end, n, jacobi, frames.ctypes.data, failed)
        if k < end:  # a refused call: its row
            who, call, status = failed
            raise slaves[who].refused(CALLS[call], status)
    return frames, n + 1


def csv_rows(lib: ctypes.CDLL, data: np.ndarray) -> memoryview:
    """The rows of the 2-D float64 array `data` as np.savetxt(fmt="%.17g", delimiter=",")
    writes them ('\\n' line ends)."""
    data = np.ascontiguousarray(data, dtype=np.float64)
    rows, cols = data.shape
    out = np.empty(max(1, data.size * lib.maglev_csv_field_max()), dtype=np.uint8)
    size = lib.maglev_csv_rows(data.ctypes.data, rows, cols, out.ctypes.data)
    return memoryview(out)[:size]
