"""Work-arounds for pythonfmu 0.7, measured on its binaries (each function says what it fixes).

- pin_module: the slave script's globals are freed by the C wrapper (reference-count bug);
- release_pythonfmu_state: the process exit writes into freed memory (heap corruption, SIGABRT);
- guarded: a Python exception inside an FMI call becomes fmi2Fatal and the C wrapper frees the
  instance (later calls crash the host), so every entry point logs and returns a safe value.
"""

from __future__ import annotations

import atexit
import ctypes
import functools
import os
import sys
import threading
from collections.abc import Callable
from typing import Any

_PINNED: list[dict] = []  # see pin_module


def pin_module(namespace: dict) -> None:
    """Keep one more reference to a slave script's globals; call it at the script's top level.

    pythonfmu 0.7's C wrapper (findClass, once per fmi2Instantiate) imports the slave module,
    re-executes the script with the module's __dict__ as globals and then Py_DECREFs that
    __dict__, a borrowed reference. The dict is freed while the module still uses it: the
    second instance of an FMU in one process fails ("module has no attribute ...") or crashes.
    Called at top level, this runs both at import and in the re-execution, so every
    instantiation adds the one reference it takes away.
    """
    _PINNED.append(namespace)


class _DlPhdrInfo(ctypes.Structure):
    _fields_ = [
        ("dlpi_addr", ctypes.c_void_p),
        ("dlpi_name", ctypes.c_char_p),
        ("dlpi_phdr", ctypes.c_void_p),
        ("dlpi_phnum", ctypes.c_uint16),
    ]


_PHDR_CALLBACK = ctypes.CFUNCTYPE(
    ctypes.c_int, ctypes.POINTER(_DlPhdrInfo), ctypes.c_size_t, ctypes.c_void_p
)


def loaded_pythonfmu_libraries() -> list[str]:
    """Paths of the loaded shared libraries that are pythonfmu FMU binaries (Linux)."""
    names: list[bytes] = []

    def collect(info: Any, size: int, data: Any) -> int:
        name = info.contents.dlpi_name
        if name and name.endswith(b".so"):
            names.append(name)
        return 0

    ctypes.CDLL(None).dl_iterate_phdr(_PHDR_CALLBACK(collect), None)
    found = []
    for name in names:
        try:  # RTLD_NOLOAD: only a library that is loaded (found by name, even if deleted)
            lib = ctypes.CDLL(os.fsdecode(name), mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        except OSError:
            continue
        if hasattr(lib, "fmi2Instantiate") and hasattr(lib, "finalizePythonInterpreter"):
            found.append(os.fsdecode(name))
    return found


def release_pythonfmu_state() -> None:
    """Reset the interpreter state of every loaded pythonfmu binary before the C exit handlers.

    pythonfmu 0.7's binary keeps a static `std::shared_ptr<PyState> pyState`, created by the
    first fmi2Instantiate, and resets it in `finalizePythonInterpreter`, a library destructor
    (.fini_array). At dlclose the order is right (finalizePythonInterpreter, then the C++ static
    destructors). A library still loaded at process exit (measured: the first FMU binary loaded
    in a process stays loaded after dlclose - most likely because later copies bind to its
    STB_GNU_UNIQUE symbols - and any binary a host never unloads) gets the opposite order:
    exit() runs the C++ static destructors (atexit) first - the shared_ptr frees its control
    block but keeps the pointer - then _dl_fini calls finalizePythonInterpreter, which
    decrements the use count inside the freed block. That write lands on malloc's free-list
    links: "corrupted double-linked list" (SIGABRT) when malloc next touches the chunk;
    intermittent, it depends on which bin the chunk went to.
    Calling finalizePythonInterpreter now (Python's atexit, in Py_FinalizeEx, before exit())
    does the reset in the right order and leaves a null pointer for both exit paths; it is
    idempotent. Live instances hold their own reference to the state, so it stays valid for
    them. Only in a Python host (Python finalized by the process's main thread): when
    pythonfmu embeds the interpreter itself, its worker thread runs Py_Finalize inside the
    reset, possibly under the loader lock, and nothing may be done here.
    """
    try:
        if not sys.platform.startswith("linux") or threading.get_native_id() != os.getpid():
            return
        for path in loaded_pythonfmu_libraries():
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            finalize = lib.finalizePythonInterpreter
            finalize.argtypes, finalize.restype = [], None
            finalize()
    except Exception:  # never raise at exit
        pass


atexit.register(release_pythonfmu_state)  # every runtime copy: idempotent


def guarded(default: Callable[..., Any]) -> Callable:
    """Decorator: log any exception through the FMI logger and return default(*args) instead."""

    def decorate(method: Callable) -> Callable:
        @functools.wraps(method)
        def wrapper(self: Any, *args: Any) -> Any:
            try:
                return method(self, *args)
            except Exception as exc:  # an exception here would crash the host
                self.log_error(f"{method.__name__} failed: {type(exc).__name__}: {exc}")
                return default(*args)

        return wrapper

    return decorate
