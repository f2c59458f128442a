"""FMU access for the masters and the tests: an FMU instance made with fmpy and instantiated with a
logger that collects its messages (Instance), the ctypes slave of the master's per-step path
(Slave over a shared Bus), and the parameters a modelDescription declares.

Per-step path. Value references are resolved once per FMU. The FMUs of a loop share one ctypes
array of every signal (Bus): each FMU's outputs and inputs are windows in it, so fmi2GetReal
writes where the next fmi2SetReal reads and the master copies no value. The calls of a step are
C functions of the FMU's library called through ctypes with their arguments prebuilt
(functools.partial of the pointer, no argtypes: fmpy's checked wrappers cost 3 times as much;
native FMUs through ctypes.PyDLL, without releasing the GIL for a call of 0.1 to 1 µs), the
caller checks each status itself and raises what those wrappers raise (Slave.refused).
"""

from __future__ import annotations

import ctypes
import json
import shutil
import stat
import zipfile
from collections import deque
from collections.abc import Sequence
from functools import partial
from pathlib import Path, PureWindowsPath
from xml.etree import ElementTree

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
)

from maglev_lpv.errors import FmuError
from maglev_lpv.fields import is_finite_number, shown

FMI2_WARNING = 1
"""Lowest status of an FMU log message the master keeps (fmi2Warning; fmi2OK messages dropped)."""
FMI2_INTEGER = (-(2**31), 2**31 - 1)
"""The range of an fmi2Integer (a C int): a larger value wrapped around in the FMU."""
KEPT_MESSAGES = 20
"""Log messages kept per instance of the master (the newest): what a failure report quotes."""


MAX_UNPACKED_BYTES = 2**30
"""Largest uncompressed size of an FMU archive accepted (1 GiB: ours are about 1 MB)."""
MAX_DESCRIPTION_BYTES = 2**24
"""Largest modelDescription.xml read (16 MiB)."""


def _refuse(path: Path, why: str) -> FmuError:
    return FmuError(f"{path}: not a usable FMU ({why}): rebuild it with `maglev-lpv build-fmus`")


def archive_resource_json(path: Path, name: str) -> dict | None:
    """The JSON file resources/<name> inside the FMU archive `path` (None if it has none)."""
    with zipfile.ZipFile(path) as archive:
        try:
            return json.loads(archive.read(f"resources/{name}"))
        except KeyError:
            return None


def check_archive(path: Path) -> None:
    """FmuError (one line naming `path`) unless the FMU archive is safe to unpack and read:
    a zip whose entries are relative paths inside it (no absolute path, no '..', no symlink),
    at most MAX_UNPACKED_BYTES unpacked, with a modelDescription.xml without a DOCTYPE (no
    entities: XXE, billion laughs), and, for a pythonfmu FMU (needsExecutionTool), its
    resources/slavemodule.txt (without it pythonfmu's wrapper crashed the host process)."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            entries = zf.infolist()
            for e in entries:
                name = e.filename.replace("\\", "/")
                if name.startswith("/") or PureWindowsPath(name).drive:
                    raise _refuse(path, f"entry {name!r} is an absolute path")
                if ".." in name.split("/"):
                    raise _refuse(path, f"entry {name!r} leads out of the archive ('..')")
                if stat.S_ISLNK(e.external_attr >> 16):
                    raise _refuse(path, f"entry {name!r} is a symbolic link")
            unpacked = sum(e.file_size for e in entries)
            if unpacked > MAX_UNPACKED_BYTES:
                raise _refuse(path, f"{unpacked / 2**30:.1f} GiB unpacked, allowed at most 1 GiB")
            names = {e.filename for e in entries}
            if "modelDescription.xml" not in names:
                raise _refuse(path, "no modelDescription.xml")
            info = zf.getinfo("modelDescription.xml")
            if info.file_size > MAX_DESCRIPTION_BYTES:
                raise _refuse(path, "modelDescription.xml larger than 16 MiB")
            xml = zf.read(info)
    except (zipfile.BadZipFile, OSError, EOFError) as e:  # EOFError: a truncated member
        raise _refuse(path, f"not a readable zip archive: {e}") from None
    if b"<!DOCTYPE" in xml or b"<!ENTITY" in xml:
        raise _refuse(path, "its modelDescription.xml declares a DOCTYPE or entities")
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as e:
        raise _refuse(path, f"modelDescription.xml is not XML: {e}") from None
    cs = root.find("CoSimulation")
    if cs is not None and cs.get("needsExecutionTool") == "true":
        if "resources/slavemodule.txt" not in names:
            raise _refuse(path, "a pythonfmu FMU without its resources/ (slavemodule.txt)")


def parameter_starts(path: Path) -> dict[str, float | bool]:
    """Start values of the Real and Boolean parameters of an FMU, from its modelDescription."""
    out: dict[str, float | bool] = {}
    for v in read_model_description(str(path)).modelVariables:
        if v.causality == "parameter" and v.start is not None:
            out[v.name] = v.start in ("true", "1") if v.type == "Boolean" else float(v.start)
    return out


def model_variables(path: Path) -> dict:
    """The variables of an FMU by name (fmpy ScalarVariable), from its modelDescription;
    FmuError if the FMU is missing or broken."""
    try:
        md = read_model_description(str(path))
    except Exception as e:  # a missing or broken FMU: fmpy raises many kinds
        raise FmuError(f"{path}: cannot read its modelDescription ({e})") from None
    return {v.name: v for v in md.modelVariables}


def typed_parameter(
    variables: dict, fmu: str, name: str, value: float | int | bool | str
) -> float | int | bool | str:
    """`value` as the type of the parameter `name` among an FMU's `variables` (name → fmpy
    ScalarVariable; `fmu` names the FMU in messages); FmuError if it has no such parameter or the
    value does not fit the type (numbers for Real, integral numbers for Integer, true/false for
    Boolean)."""
    v = variables.get(name)
    if v is None or v.causality != "parameter":
        allowed = sorted(n for n, x in variables.items() if x.causality == "parameter")
        raise FmuError(f"parameter {name!r} does not exist in {fmu}: allowed {', '.join(allowed)}")
    kind = v.type
    number = is_finite_number(value)
    if kind == "Real" and number:
        return float(value)
    integral = isinstance(value, int) or (number and float(value).is_integer())
    if kind in ("Integer", "Enumeration") and number and integral:
        if FMI2_INTEGER[0] <= int(value) <= FMI2_INTEGER[1]:
            return int(value)
        raise FmuError(
            f"{fmu}: parameter {name} = {shown(value)} is invalid: allowed an integer in "
            f"[{FMI2_INTEGER[0]}, {FMI2_INTEGER[1]}] (fmi2Integer, 32 bits)"
        )
    if kind == "Boolean" and isinstance(value, bool):
        return value
    if kind == "String" and isinstance(value, str):
        return value
    allowed = {
        "Real": "a number",
        "Integer": "an integer",
        "Enumeration": "an integer",
        "Boolean": "true or false",
        "String": "a string",
    }[kind]
    raise FmuError(f"{fmu}: parameter {name} = {shown(value)} is invalid: allowed {allowed}")


class Instance:
    """One co-simulation instance of the FMU at `path` (fmpy's FMU2Slave in `fmu`), instantiated
    with logging on as `instance_name` (default: the model name).

    The FMU's messages of status `min_status` or worse reach this object's own logger callback
    (no fmpy logger proxy) and are kept in `messages` as (status, text), the newest `kept`
    (None: all). The FMU passes a message as a printf format without arguments ('%' escaped as
    '%%'): no formatting here, the escape is undone.
    """

    def __init__(
        self,
        path: Path,
        instance_name: str | None = None,
        min_status: int = FMI2_WARNING,
        kept: int | None = KEPT_MESSAGES,
    ) -> None:
        path = Path(path)
        if not path.is_file():
            raise FmuError(f"FMU not found: {path}")
        self.path, self.name = path, path.stem
        self.description = read_model_description(str(path))
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.unzipped = extract(str(path))
        self.fmu = FMU2Slave(
            guid=self.description.guid,
            unzipDirectory=self.unzipped,
            modelIdentifier=self.description.coSimulation.modelIdentifier,
            instanceName=self.name if instance_name is None else instance_name,
        )
        self.min_status = min_status
        self.messages: deque[tuple[int, str]] = deque(maxlen=kept)
        # the callbacks must live as long as the instance (the FMU keeps a pointer to them)
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)

    def _log(self, env: object, name: bytes, status: int, category: bytes, message: bytes) -> None:
        """fmi2CallbackLogger: keep the messages of status >= min_status."""
        if status >= self.min_status and message:
            self.messages.append((status, message.decode("utf-8", "replace").replace("%%", "%")))

    def set_value(self, name: str, value: float | int | bool | str) -> None:
        """Set the variable `name` with fmpy's checked setter of its type."""
        v = self.variables[name]
        setter = {
            "Real": self.fmu.setReal,
            "Integer": self.fmu.setInteger,
            "Enumeration": self.fmu.setInteger,
            "Boolean": self.fmu.setBoolean,
            "String": self.fmu.setString,
        }[v.type]
        setter([v.valueReference], [value])

    def free(self) -> None:
        """Free the instance and delete the extracted files."""
        try:
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.unzipped, ignore_errors=True)


class Bus:
    """The memory a master shares with its FMUs: the signal values `values` (a ctypes array in
    the order of `names`) and the clock passed to fmi2DoStep (`time` and `step`, c_double [s])."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self.values = (fmi2Real * len(self.names))()
        self.time, self.step = fmi2Real(), fmi2Real()

    def window(self, names: Sequence[str]) -> ctypes.Array:
        """The ctypes array over `values` of the signals `names` (a run of consecutive names)."""
        start = self.names.index(names[0]) if names else 0
        if tuple(names) != self.names[start : start + len(names)]:
            raise ValueError(f"signals {list(names)} are not consecutive in the bus {self.names}")
        size = ctypes.sizeof(fmi2Real)
        return (fmi2Real * len(names)).from_buffer(self.values, start * size)


class Slave(Instance):
    """One co-simulation FMU instance with its real inputs and outputs resolved to value references.

    `inputs`/`outputs`: variable names, in the order of the `u`/`y` ctypes arrays; these are
    windows in `bus` (a master's shared Bus, see the module docstring; default: a Bus of its own).
    `set_real`, `do_step` and `get_real` are the FMU's fmi2SetReal(u), fmi2DoStep(bus.time,
    bus.step) and fmi2GetReal(y) with their arguments bound: they return the fmi2Status and raise
    nothing (see `refused`).
    Logging is on (Instance): the newest KEPT_MESSAGES of status fmi2Warning or worse are kept;
    a failing call's FmuError quotes them.
    """

    def __init__(
        self, path: Path, inputs: Sequence[str], outputs: Sequence[str], bus: Bus | None = None
    ) -> None:
        super().__init__(path)
        in_vr = [self._vr(n, "input") for n in inputs]
        out_vr = [self._vr(n, "output") for n in outputs]
        self.u_vr = (fmi2ValueReference * len(in_vr))(*in_vr)
        self.y_vr = (fmi2ValueReference * len(out_vr))(*out_vr)
        self.bus = Bus((*inputs, *outputs)) if bus is None else bus
        self.u, self.y = self.bus.window(inputs), self.bus.window(outputs)
        # native FMUs need no execution tool (the pythonfmu ones: a Python)
        self.kind = "pythonfmu" if self.description.coSimulation.needsExecutionTool else "native"
        self._resources: dict[str, dict | None] = {}
        self._fresh = True
        dll, component = self.fmu.dll, ctypes.c_void_p(self.fmu.component)
        if self.kind == "native":  # keeps the GIL: releasing it cost 8 % of a 4.6 µs step
            dll = ctypes.PyDLL(None, handle=dll._handle)  # (its logger callback takes it again)
        self.set_real = partial(
            dll["fmi2SetReal"], component, self.u_vr, ctypes.c_size_t(len(self.u)), self.u
        )
        self.get_real = partial(
            dll["fmi2GetReal"], component, self.y_vr, ctypes.c_size_t(len(self.y)), self.y
        )
        self.do_step = partial(dll["fmi2DoStep"], component, self.bus.time, self.bus.step, fmi2True)

    def failure(self, what: str, exc: Exception) -> FmuError:
        """FmuError "<name>: <what> failed: <exc>: <the FMU's log messages>" (and forget
        them)."""
        said = "; ".join(dict.fromkeys(m for _, m in self.messages)) or "the FMU logged no reason"
        self.messages.clear()
        return FmuError(f"{self.name}: {what} failed: {str(exc).rstrip('.')}: {said}")

    def refused(self, function: str, status: int) -> Exception:
        """What fmpy's checked wrapper raises when `function` ("fmi2SetReal", "fmi2DoStep",
        "fmi2GetReal") returns `status` > fmi2Warning: FMICallException; for fmi2DoStep as the
        FmuError of `failure` with the step (bus.time, bus.step) and the FMU's messages."""
        exc = FMICallException(function=function, status=status)
        if function != "fmi2DoStep":
            return exc
        t, h = self.bus.time.value, self.bus.step.value
        return self.failure(f"doStep(t = {t:g} s, h = {h:g} s)", exc)

    def _vr(self, name: str, causality: str) -> int:
        v = self.variables.get(name)
        if v is None or v.causality != causality or v.type != "Real":
            have = sorted(x.name for x in self.variables.values() if x.causality == causality)
            raise FmuError(f"{self.path}: no Real {causality} {name!r}; {causality}s: {have}")
        return v.valueReference

    def initialize(
        self, parameters: dict[str, float | int | bool | str], inputs: Sequence[float] = ()
    ) -> None:
        """(Reset if used before,) set parameters, initialize at t = 0 with `inputs` (in the
        order of `u`, if given) and read the outputs."""
        values = {name: self._typed(name, value) for name, value in parameters.items()}
        self.messages.clear()
        try:
            self._initialize(values, inputs)
        except FMICallException as e:
            raise self.failure("initialization", e) from None

    def _initialize(self, values: dict, inputs: Sequence[float]) -> None:
        if not self._fresh:
            self.fmu.reset()
        self._fresh = False
        for name, value in values.items():
            self.set_value(name, value)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if inputs:  # fmpy's checked calls (once per run)
            self.u[:] = inputs
            self.fmu.setReal(list(self.u_vr), list(self.u))
        self.fmu.exitInitializationMode()
        self.y[:] = self.fmu.getReal(list(self.y_vr))

    def _typed(self, name: str, value: float | int | bool | str) -> float | int | bool | str:
        return typed_parameter(self.variables, self.path.name, name, value)

    def resource_json(self, name: str) -> dict | None:
        """The FMU's resources/<name> as JSON (None if it has no such file), read once."""
        if name not in self._resources:
            path = Path(self.unzipped) / "resources" / name
            self._resources[name] = json.loads(path.read_text()) if path.is_file() else None
        return self._resources[name]

    def set(self) -> None:
        """Write the input array `u` to the FMU."""
        if (status := self.set_real()) > FMI2_WARNING:
            raise self.refused("fmi2SetReal", status)

    def get(self) -> None:
        """Read the FMU outputs into the array `y`."""
        if (status := self.get_real()) > FMI2_WARNING:
            raise self.refused("fmi2GetReal", status)

    def step(self, t: float, h: float) -> None:
        """doStep(t, h) [s], then read the outputs."""
        self.bus.time.value, self.bus.step.value = t, h
        if (status := self.do_step()) > FMI2_WARNING:
            raise self.refused("fmi2DoStep", status)
        self.get()

    def close(self) -> None:
        """Terminate, free the instance and delete the extracted files."""
        try:
            if not self._fresh:
                self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.unzipped, ignore_errors=True)
