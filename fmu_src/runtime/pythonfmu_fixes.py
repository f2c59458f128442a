"""Work-arounds for pythonfmu 0.7, measured on its binaries (each function says what it fixes).

- pin_module: the slave script's globals are freed by the C wrapper (reference-count bug);
- drop_repeated_resources_path: every fmi2Instantiate inserts the resources folder into sys.path
  again (one more entry and a leaked string per instance);
- FIND_CLASS_KEY: the C wrapper leaks every class its re-execution of the script binds (~5 KB per
  fmi2Instantiate);
- release_pythonfmu_state: the process exit writes into freed memory (heap corruption, SIGABRT);
- guarded: a Python exception inside an FMI call becomes fmi2Fatal and the C wrapper frees the
  instance (later calls crash the host), so every entry point logs and returns a safe value -
  also for KeyboardInterrupt and the other BaseExceptions.

What pythonfmu 0.7 cannot do (its C wrapper, PySlaveInstance.cpp / fmi2.cpp): return fmi2Error.
Every Python exception is rethrown as pythonfmu::fatal_error (fmi2Fatal, after the wrapper has
released the instance's Python objects); a Python method that returns normally gives fmi2OK, and
do_step's return value only chooses between fmi2OK and fmi2Discard. An illegal call therefore
logs its reason with status fmi2Error and returns fmi2OK (get/set/lifecycle) or fmi2Discard
(doStep), the closest safe statuses.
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

FIND_CLASS_KEY = ""
"""Module attribute under which a slave script publishes its slave class (see the builder's
SCRIPT_TEMPLATE). pythonfmu 0.7's findClass re-executes the script once per fmi2Instantiate with
an empty dict as locals, then for every class the re-execution bound there leaks the list of its
MRO and two strings per MRO entry - and the list keeps the class alive, so a class statement in
the re-execution leaks a whole new class (measured: ~5 KB per instantiate/free cycle). The class
name it looks up in the module is the one of the deepest Fmi2Slave subclass in those locals, or
"" when there is none. The script binds no class in the re-execution and publishes its class as
module attribute "": findClass then finds it without leaking anything."""

_incref = ctypes.pythonapi.Py_IncRef
_incref.argtypes, _incref.restype = [ctypes.py_object], None
_decref = ctypes.pythonapi.Py_DecRef
_decref.argtypes, _decref.restype = [ctypes.py_object], None


def drop_repeated_resources_path(resources: str | None) -> None:
    """Undo the second and later sys.path entries pythonfmu 0.7 adds for one resources folder.

    The C wrapper's constructor (once per fmi2Instantiate, not for fmi2Reset) does
    `PyList_Insert(sys.path, 0, PyUnicode_FromString(resources))` and never releases the new
    string: sys.path grows by one entry and one leaked string per instance (~90 bytes, and every
    later import scans the longer path). Called from the slave's __init__, which that constructor
    runs right after the insert: if sys.path[0] is the resources folder and the folder is also
    further down, sys.path[0] is this instantiation's copy - remove it and, if the reference
    count shows exactly the wrapper's leaked reference besides ours, release that too.
    """
    if not resources or not sys.path or sys.path[0] != resources or resources not in sys.path[1:]:
        return
    entry = sys.path.pop(0)
    # references: the wrapper's leaked one, `entry`, getrefcount's argument
    if sys.getrefcount(entry) == 3:
        _decref(entry)


def pin_module(namespace: dict) -> None:
    """Keep one more reference to a slave script's globals; call it at the script's top level.

    pythonfmu 0.7's C wrapper (findClass, once per fmi2Instantiate) imports the slave module,
    re-executes the script with the module's __dict__ as globals and then Py_DECREFs that
    __dict__, a borrowed reference. The dict is freed while the module still uses it: the
    second instance of an FMU in one process fails ("module has no attribute ...") or crashes.
    Called at top level, this runs both at import and in the re-execution, so every
    instantiation adds the one reference it takes away (Py_IncRef: no memory per call).
    """
    _incref(namespace)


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
    """Decorator: log any exception through the FMI logger and return default(*args) instead.

    Also KeyboardInterrupt (a host's SIGINT handler runs in whatever Python code the main
    thread executes, so also inside an FMI call), SystemExit and the other BaseExceptions: let
    out, pythonfmu makes them fmi2Fatal and the host crashes later. The instance remembers an
    interruption (`self._interrupted`, its message): do_step discards from then on, so that the
    host's loop ends at its next step instead of running on as if nothing had happened.
    Not airtight: an interrupt handled at the wrapper's first bytecode (before its `try`) or in
    the slave's __init__ (fmi2Instantiate, fmi2Reset) still escapes. A host must not raise from
    a signal handler during FMI calls; the project's master defers SIGINT/SIGTERM.
    """

    def decorate(method: Callable) -> Callable:
        @functools.wraps(method)
        def wrapper(self: Any, *args: Any) -> Any:
            try:
                return method(self, *args)
            except BaseException as exc:  # an exception here would crash the host
                reason = f"{method.__name__} failed: {type(exc).__name__}" + (
                    f": {exc}" if str(exc) else ""
                )
                try:
                    if not isinstance(exc, Exception):
                        self._interrupted = f"{method.__name__} interrupted by {type(exc).__name__}"
                    self.log_error(reason)
                except BaseException:  # a second interrupt while logging: still return
                    pass
                return default(*args)

        return wrapper

    return decorate
