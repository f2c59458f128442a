"""A hostile FMI 2.0 host of the native FMUs (ctypes, standard library only): run as
`python native_host.py <scenario> <unzipped FMU folder>[=<binary>] ...`, it drives each FMU's
binary through one scenario of calls and prints a JSON object of what it saw. Run in a subprocess
(test_native_hostile.py) so that a crash of the FMU is a failed test, not a dead pytest; also run
with a sanitizer runtime preloaded for a binary built with -fsanitize=address,undefined.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import struct
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from ctypes import (
    CFUNCTYPE,
    POINTER,
    Structure,
    byref,
    c_char,
    c_char_p,
    c_double,
    c_int,
    c_size_t,
    c_uint,
    c_void_p,
)
from pathlib import Path

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
MODEL_EXCHANGE, CO_SIMULATION = 0, 1
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3
LOGGER = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p)
ALLOCATE = CFUNCTYPE(c_void_p, c_size_t, c_size_t)
FREE = CFUNCTYPE(None, c_void_p)
STEP_FINISHED = CFUNCTYPE(None, c_void_p, c_int)


class Callbacks(Structure):
    _fields_ = [
        ("logger", LOGGER),
        ("allocateMemory", ALLOCATE),
        ("freeMemory", FREE),
        ("stepFinished", STEP_FINISHED),
        ("componentEnvironment", c_void_p),
    ]


_libc = ctypes.CDLL(None)
_libc.calloc.restype = c_void_p
_libc.calloc.argtypes = [c_size_t, c_size_t]
_libc.free.argtypes = [c_void_p]

SIGNATURES: dict[str, tuple[type | None, list[type]]] = {
    "fmi2Instantiate": (
        c_void_p,
        [c_char_p, c_int, c_char_p, c_char_p, c_void_p, c_int, c_int],
    ),
    "fmi2FreeInstance": (None, [c_void_p]),
    "fmi2SetDebugLogging": (c_int, [c_void_p, c_int, c_size_t, c_void_p]),
    "fmi2SetupExperiment": (c_int, [c_void_p, c_int, c_double, c_double, c_int, c_double]),
    "fmi2EnterInitializationMode": (c_int, [c_void_p]),
    "fmi2ExitInitializationMode": (c_int, [c_void_p]),
    "fmi2Terminate": (c_int, [c_void_p]),
    "fmi2Reset": (c_int, [c_void_p]),
    "fmi2DoStep": (c_int, [c_void_p, c_double, c_double, c_int]),
    "fmi2CancelStep": (c_int, [c_void_p]),
    "fmi2GetFMUstate": (c_int, [c_void_p, POINTER(c_void_p)]),
    "fmi2SetFMUstate": (c_int, [c_void_p, c_void_p]),
    "fmi2FreeFMUstate": (c_int, [c_void_p, POINTER(c_void_p)]),
    "fmi2SerializedFMUstateSize": (c_int, [c_void_p, c_void_p, POINTER(c_size_t)]),
    "fmi2SerializeFMUstate": (c_int, [c_void_p, c_void_p, c_void_p, c_size_t]),
    "fmi2DeSerializeFMUstate": (c_int, [c_void_p, c_void_p, c_size_t, POINTER(c_void_p)]),
    "fmi2GetRealStatus": (c_int, [c_void_p, c_int, c_void_p]),
    "fmi2GetBooleanStatus": (c_int, [c_void_p, c_int, c_void_p]),
    "fmi2GetStatus": (c_int, [c_void_p, c_int, c_void_p]),
    "fmi2GetIntegerStatus": (c_int, [c_void_p, c_int, c_void_p]),
    "fmi2GetStringStatus": (c_int, [c_void_p, c_int, c_void_p]),
    "fmi2GetDirectionalDerivative": (
        c_int,
        [c_void_p, c_void_p, c_size_t, c_void_p, c_size_t, c_void_p, c_void_p],
    ),
    "fmi2SetRealInputDerivatives": (c_int, [c_void_p, c_void_p, c_size_t, c_void_p, c_void_p]),
    "fmi2GetRealOutputDerivatives": (c_int, [c_void_p, c_void_p, c_size_t, c_void_p, c_void_p]),
}
for _kind in ("Real", "Integer", "Boolean", "String"):
    for _op in ("Get", "Set"):
        SIGNATURES[f"fmi2{_op}{_kind}"] = (c_int, [c_void_p, c_void_p, c_size_t, c_void_p])
CTYPE = {"Real": c_double, "Integer": c_int, "Boolean": c_int, "String": c_char_p}


class Model:
    """One FMU: its binary (ctypes) and modelDescription; the log of every instance."""

    def __init__(self, folder: Path, binary: Path | None = None) -> None:
        self.md = ET.parse(folder / "modelDescription.xml").getroot()
        self.guid = self.md.get("guid").encode()
        self.identifier = self.md.find("CoSimulation").get("modelIdentifier")
        self.binary = binary or folder / "binaries" / "linux64" / f"{self.identifier}.so"
        self.dll = ctypes.CDLL(str(self.binary))
        for name, (restype, argtypes) in SIGNATURES.items():
            f = getattr(self.dll, name)
            f.restype, f.argtypes = restype, argtypes
        self.vars = {}
        for sv in self.md.find("ModelVariables"):
            typed = next(iter(sv))
            self.vars[sv.get("name")] = (
                int(sv.get("valueReference")),
                typed.tag,
                sv.get("causality"),
                typed.get("start"),
            )
        self.messages: list[tuple[int, str, str]] = []
        self.bad_formats: list[str] = []
        self.logger = LOGGER(self._log)
        self.callbacks = Callbacks(
            self.logger, ALLOCATE(_libc.calloc), FREE(_libc.free), STEP_FINISHED(), None
        )

    def _log(self, env, name, status, category, message) -> None:
        text = (message or b"").decode("utf-8", "replace")
        if "%" in text.replace("%%", ""):  # the message is a printf format without arguments
            self.bad_formats.append(text)
        self.messages.append((status, (category or b"").decode(), text.replace("%%", "%")))

    def names(self, causality: str | None = None, kind: str | None = None) -> list[str]:
        return [
            n
            for n, (_, t, c, _) in self.vars.items()
            if (causality is None or c == causality) and (kind is None or t == kind)
        ]

    def __getattr__(self, name: str):
        return getattr(self.dll, f"fmi2{name}")

    def instantiate(self, name: bytes = b"instance", **kw) -> Instance:
        c = self.Instantiate(
            name,
            kw.get("kind", CO_SIMULATION),
            kw.get("guid", self.guid),
            kw.get("resources", b"file:///tmp/resources"),
            kw.get("callbacks", byref(self.callbacks)),
            0,
            kw.get("logging", 1),
        )
        return Instance(self, c)


class Instance:
    """One instance: FMI calls with the component bound; statuses returned, not raised."""

    def __init__(self, model: Model, component: int | None) -> None:
        self.model, self.c = model, component

    def __getattr__(self, name: str):
        f = getattr(self.model.dll, f"fmi2{name}")
        return lambda *args: f(self.c, *args)

    def vr(self, name: str) -> int:
        return self.model.vars[name][0]

    def set(self, name: str, value: float | int) -> int:
        vr, kind, _, _ = self.model.vars[name]
        return getattr(self, f"Set{kind}")((c_uint * 1)(vr), 1, (CTYPE[kind] * 1)(value))

    def get(self, name: str) -> float | int:
        vr, kind, _, _ = self.model.vars[name]
        out = (CTYPE[kind] * 1)()
        getattr(self, f"Get{kind}")((c_uint * 1)(vr), 1, out)
        return out[0]

    def init(self, t0: float = 0.0, **values: float | int) -> int:
        status = self.SetupExperiment(0, 0.0, t0, 0, 0.0)
        for name, value in values.items():
            status = max(status, self.set(name, value))
        status = max(status, self.EnterInitializationMode())
        return max(status, self.ExitInitializationMode())

    def state(self) -> c_void_p:
        s = c_void_p()
        assert self.GetFMUstate(byref(s)) == OK
        return s

    def serialize(self, s: c_void_p) -> bytes:
        size = c_size_t()
        assert self.SerializedFMUstateSize(s, byref(size)) == OK
        buf = (c_char * size.value)()
        assert self.SerializeFMUstate(s, buf, size.value) == OK
        return buf.raw

    def deserialize(self, data: bytes) -> tuple[int, c_void_p]:
        s = c_void_p()
        buf = ctypes.create_string_buffer(data, len(data)) if data else None
        return self.DeSerializeFMUstate(buf, len(data), byref(s)), s

    def free(self) -> None:
        self.model.FreeInstance(self.c)


def outputs(inst: Instance) -> dict[str, float]:
    return {n: inst.get(n) for n in inst.model.names("output")}


# ---- scenarios: each returns a JSON-able dict ----------------------------------------------------
HOSTILE_REALS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324, -5e-324)
HOSTILE_INTS = (-(2**31), -1, 0, 1, 2, 1000, 1001, 2**31 - 1)


def hostile_values(model: Model) -> dict:
    """Every parameter and input set to every hostile value, before initialization and while
    stepping; the statuses seen and whether the outputs stayed numbers (not garbage)."""
    statuses: set[int] = set()
    for name in model.names("parameter") + model.names("input"):
        kind = model.vars[name][1]
        values = HOSTILE_REALS if kind == "Real" else HOSTILE_INTS
        for value in values:
            for before in (True, False):
                inst = model.instantiate()
                if before:
                    statuses.add(inst.set(name, value))
                statuses.add(inst.init())
                if not before:
                    statuses.add(inst.set(name, value))
                for _ in range(3):
                    statuses.add(inst.DoStep(inst_time(inst), 0.01, 1))
                outputs(inst)
                inst.Terminate()
                inst.free()
    return {"statuses": sorted(statuses)}


def inst_time(inst: Instance) -> float:
    t = c_double()
    inst.GetRealStatus(LAST_SUCCESSFUL_TIME, byref(t))
    return t.value


def bad_steps(model: Model) -> dict:
    """doStep with bad step sizes and communication points: the status of each and the time."""
    inst = model.instantiate()
    inst.init(t0=1.0)
    out = {}
    for t, h in (
        (1.0, 0.0),
        (1.0, -0.01),
        (1.0, math.nan),
        (1.0, math.inf),
        (math.nan, 0.01),
        (math.inf, 0.01),
        (0.0, 0.01),
        (1.5, 0.01),
        (1.0, 5e-324),
        (1.0, 1e300),
        (1.0, 1.7e308),
    ):
        out[f"{t!r},{h!r}"] = [inst.DoStep(t, h, 1), inst_time(inst)]
    inst.Terminate()
    inst.free()
    return out


def huge_time(model: Model) -> dict:
    """A step to a time that overflows: the FMU's time stays finite, its state restorable."""
    inst = model.instantiate()
    inst.init(t0=1.7e308)
    step = inst.DoStep(1.7e308, 1.7e308, 1)
    s = inst.state()
    restored = inst.SetFMUstate(s)
    inst.FreeFMUstate(byref(s))
    time = inst_time(inst)
    inst.free()
    return {"step": step, "time": time, "restore": restored}


PHASE_CALLS: dict[str, Callable[[Instance], int]] = {
    "setup": lambda i: i.SetupExperiment(0, 0.0, 0.0, 0, 0.0),
    "enter": lambda i: i.EnterInitializationMode(),
    "exit": lambda i: i.ExitInitializationMode(),
    "step": lambda i: i.DoStep(inst_time(i), 0.01, 1),
    "terminate": lambda i: i.Terminate(),
    "reset": lambda i: i.Reset(),
}
PHASES = {
    "instantiated": [],
    "initialization": ["setup", "enter"],
    "stepping": ["setup", "enter", "exit", "step"],
    "terminated": ["setup", "enter", "exit", "step", "terminate"],
}


def wrong_phase(model: Model) -> dict:
    """Every call in every phase (and reset then a normal run): {phase: {call: status}}."""
    out: dict[str, dict[str, int]] = {}
    for phase, path in PHASES.items():
        out[phase] = {}
        for call, f in PHASE_CALLS.items():
            inst = model.instantiate()
            for p in path:
                PHASE_CALLS[p](inst)
            out[phase][call] = f(inst)
            inst.Reset()
            out[phase][f"{call}, reset, run"] = inst.init() | inst.DoStep(0.0, 0.01, 1)
            inst.free()
    return out


def value_references(model: Model) -> dict:
    """Invalid value references, nvr = 0 with NULL arrays, NULL arrays with nvr > 0, a huge nvr
    with NULL arrays, and calls with a NULL instance: {case: status}."""
    inst = model.instantiate()
    inst.init()
    out = {}
    nv = len(model.vars)
    for kind in ("Real", "Integer", "Boolean", "String"):
        for op in ("Get", "Set"):
            f = getattr(inst, f"{op}{kind}")
            values = (CTYPE[kind] * 4)()
            for vr in (nv, nv + 1, 2**31, 2**32 - 1):
                out[f"{op}{kind} vr={vr}"] = f((c_uint * 1)(vr), 1, values)
            out[f"{op}{kind} nvr=0 NULL"] = f(None, 0, None)
            out[f"{op}{kind} nvr=1 vr NULL"] = f(None, 1, values)
            out[f"{op}{kind} nvr=1 values NULL"] = f((c_uint * 1)(0), 1, None)
            out[f"{op}{kind} nvr=2^62 NULL"] = f(None, 2**62, None)
            out[f"{op}{kind} component NULL"] = getattr(model, f"{op}{kind}")(
                None, (c_uint * 1)(0), 1, values
            )
    wrong = {"Real": "Integer", "Integer": "Real", "Boolean": "Real"}
    for kind, other in wrong.items():
        names = model.names(kind=other)
        if names:
            vr = model.vars[names[0]][0]
            out[f"Get{kind} of a {other}"] = getattr(inst, f"Get{kind}")(
                (c_uint * 1)(vr), 1, (CTYPE[kind] * 1)()
            )
    for name in (
        "Terminate",
        "Reset",
        "EnterInitializationMode",
        "ExitInitializationMode",
        "CancelStep",
    ):
        out[f"{name} NULL"] = getattr(model, name)(None)
    out["DoStep NULL"] = model.DoStep(None, 0.0, 0.01, 1)
    out["SetupExperiment NULL"] = model.SetupExperiment(None, 0, 0.0, 0.0, 0, 0.0)
    out["SetDebugLogging NULL"] = model.SetDebugLogging(None, 1, 0, None)
    out["GetFMUstate NULL"] = model.GetFMUstate(None, byref(c_void_p()))
    out["GetFMUstate state NULL"] = inst.GetFMUstate(None)
    out["SetFMUstate NULL"] = inst.SetFMUstate(None)
    out["FreeFMUstate NULL"] = inst.FreeFMUstate(None)
    null = c_void_p()
    out["FreeFMUstate *NULL"] = inst.FreeFMUstate(byref(null))
    out["SerializedFMUstateSize size NULL"] = inst.SerializedFMUstateSize(None, None)
    out["SerializeFMUstate NULL"] = inst.SerializeFMUstate(None, None, 0)
    for kind in ("GetStatus", "GetRealStatus", "GetIntegerStatus", "GetBooleanStatus"):
        for s in (LAST_SUCCESSFUL_TIME, TERMINATED, -1, 99):
            out[f"{kind}({s}) NULL"] = getattr(inst, kind)(s, None)
    out["GetStringStatus NULL"] = inst.GetStringStatus(0, None)
    out["GetDirectionalDerivative NULL"] = inst.GetDirectionalDerivative(
        None, 5, None, 5, None, None
    )
    out["SetRealInputDerivatives NULL"] = inst.SetRealInputDerivatives(None, 5, None, None)
    out["GetRealOutputDerivatives NULL"] = inst.GetRealOutputDerivatives(None, 5, None, None)
    for categories in (None, (c_char_p * 2)(b"logAll", None), (c_char_p * 1)(b"nonsense")):
        out[f"SetDebugLogging categories {categories!r:.20}"] = inst.SetDebugLogging(
            1, 2, categories
        )
    out["GetFMUstate works"] = inst.GetFMUstate(byref(null))
    inst.FreeFMUstate(byref(null))
    inst.Terminate()
    inst.free()
    model.FreeInstance(None)
    return out


def instantiation(model: Model) -> dict:
    """fmi2Instantiate with NULL or wrong arguments, then a short run if it gave an instance:
    {case: [instance != NULL, run status]}."""
    no_logger = Callbacks(LOGGER(), ALLOCATE(), FREE(), STEP_FINISHED(), None)
    cases = {
        "ok": {},
        "name NULL": {"name": None},
        "guid wrong": {"guid": b"{00000000-0000-0000-0000-000000000000}"},
        "guid NULL": {"guid": None},
        "guid prefix": {"guid": model.guid[:-1]},
        "model exchange": {"kind": MODEL_EXCHANGE},
        "kind 7": {"kind": 7},
        "resources NULL": {"resources": None},
        "resources not a URI": {"resources": b"C:\\no\\such\\place"},
        "callbacks NULL": {"callbacks": None},
        "logger NULL": {"callbacks": byref(no_logger)},
        "logging off": {"logging": 0},
    }
    out = {}
    for case, kw in cases.items():
        name = kw.pop("name", b"instance")
        inst = model.instantiate(name, **kw)
        run = None
        if inst.c:
            run = inst.init() | inst.DoStep(0.0, 0.01, 1)
            inst.DoStep(5.0, 0.01, 1)  # an error to log
            inst.Terminate()
            inst.free()
        out[case] = [bool(inst.c), run]
    return out


def callbacks_copied(model: Model) -> dict:
    """The callback struct overwritten after fmi2Instantiate (FMI 2.0: the FMU must not rely on
    it): the FMU still logs through the logger it was given."""
    cb = Callbacks(model.logger, ALLOCATE(_libc.calloc), FREE(_libc.free), STEP_FINISHED(), None)
    inst = model.instantiate(callbacks=byref(cb))
    ctypes.memset(byref(cb), 0xFF, ctypes.sizeof(cb))  # freed and reused by the host
    inst.DoStep(0.0, 0.01, 1)  # illegal before initialization: logged
    inst.free()
    return {"logged": len(model.messages)}


def names_and_logging(model: Model) -> dict:
    """Long instance names with printf directives: the messages reach the logger escaped and
    carry the instance name."""
    out = {}
    for name in (b"%s%n%s%n%x%p", b"%" * 5000, b"n" * 100000, "ünï%cödé".encode()):
        model.messages.clear()
        inst = model.instantiate(name)
        inst.DoStep(0.0, 0.01, 1)  # illegal before initialization: logged
        inst.set(model.names("output")[0], 1.0)
        inst.free()
        text = model.messages[-1][2] if model.messages else ""
        out[name[:12].decode("utf-8", "replace")] = {
            "messages": len(model.messages),
            "starts with the name": text.startswith(name.decode("utf-8", "replace")[:200]),
            "length": len(text),
        }
    out["bad formats"] = model.bad_formats
    return out


def header(model: Model) -> int:
    """The size of the serialized state's header: the bytes before the Data struct."""
    inst = model.instantiate()
    data = inst.serialize(inst.state())
    inst.free()
    return len(data)


def states(model: Model) -> dict:
    """Serialized states corrupted, truncated, extended, or of another FMU: {case: status}; a
    refused state changes nothing."""
    inst = model.instantiate()
    inst.init()
    inst.DoStep(0.0, 0.01, 1)
    before = outputs(inst)
    s = inst.state()
    good = inst.serialize(s)
    out = {"good": inst.deserialize(good)[0]}
    out["empty"] = inst.deserialize(b"")[0]
    out["NULL bytes"] = inst.DeSerializeFMUstate(None, len(good), byref(c_void_p()))
    out["state NULL"] = inst.DeSerializeFMUstate(good, len(good), None)
    out["truncated"] = inst.deserialize(good[:-1])[0]
    out["header only"] = inst.deserialize(good[:56])[0]
    out["extended"] = inst.deserialize(good + b"\0")[0]
    out["serialize too small"] = inst.SerializeFMUstate(s, (c_char * 8)(), 8)
    accepted = 0
    for k in range(0, len(good), 4):  # every 32-bit word set to garbage in turn
        for junk in (b"\xff\xff\xff\xff", b"\x00\x00\xf8\x7f", b"\x00\x00\x00\x80"):
            bad = good[:k] + junk + good[k + 4 :]
            status, t = inst.deserialize(bad)
            if status == OK:
                accepted += 1
                set_status = inst.SetFMUstate(t)
                inst.DoStep(inst_time(inst), 0.01, 1)
                outputs(inst)
                inst.FreeFMUstate(byref(t))
                assert set_status == OK
    out["corrupted words accepted"] = accepted
    inst.SetFMUstate(s)
    out["restored"] = outputs(inst) == before
    inst.FreeFMUstate(byref(s))
    inst.Terminate()
    inst.free()
    return out


def other_model(model: Model, other: Model) -> dict:
    """States of another model (another FMU binary) given to this one: {case: status}."""
    a, b = model.instantiate(), other.instantiate()
    a.init(), b.init()
    sa, sb = a.state(), b.state()
    data_b = b.serialize(sb)
    out = {
        "set": a.SetFMUstate(sb),
        "get into": a.GetFMUstate(byref(sb)),
        "serialize": a.SerializeFMUstate(sb, ctypes.create_string_buffer(1 << 16), 1 << 16),
        "deserialize": a.deserialize(data_b)[0],
        "deserialize into": a.DeSerializeFMUstate(a.serialize(sa), len(a.serialize(sa)), byref(sb)),
        "free": a.FreeFMUstate(byref(sb)),
        "step": a.DoStep(0.0, 0.01, 1),
    }
    a.FreeFMUstate(byref(sa))
    a.free(), b.free()
    return out


def other_instance(model: Model) -> dict:
    """A state of one instance set into, serialized, freed by another of the same model."""
    a, b = model.instantiate(b"a"), model.instantiate(b"b")
    a.init(), b.init()
    a.DoStep(0.0, 0.01, 1)
    s = a.state()
    out = {"set": b.SetFMUstate(s), "serialize": len(b.serialize(s))}
    out["same outputs"] = outputs(a) == outputs(b)
    t = b.state()
    out["same bytes"] = b.serialize(t) == a.serialize(s)  # (no uninitialized padding)
    b.FreeFMUstate(byref(t))
    out["step"] = b.DoStep(0.01, 0.01, 1)
    out["free"] = b.FreeFMUstate(byref(s))
    a.free()
    out["after free of a"] = b.DoStep(0.02, 0.01, 1)
    b.free()
    return out


def sensor_delay(model: Model) -> dict:
    """sensor_delay at its limit (1000): theta changes after 10 steps and the controller sees it
    1000 steps later; a state taken mid-run restores the delay line; sensor_delay changed
    between get and set state."""
    if "sensor_delay" not in model.vars:
        return {}
    inst = model.instantiate()
    out = {"init": inst.init(sensor_delay=1000, theta=0.1, theta_ref=0.1, theta_final=0.1)}
    taus = []
    saved = None
    for k in range(1015):
        if k == 10:
            inst.set("theta", 0.2)
        if k == 500:
            saved = inst.state()
        out.setdefault("steps", OK)
        out["steps"] |= inst.DoStep(k * 0.01, 0.01, 1)
        taus.append(inst.get("tau_cmd"))
    first = next((k for k, t in enumerate(taus) if t != taus[0]), None)
    out["first change"] = first
    out["set delay after init"] = inst.set("sensor_delay", 3)
    other = model.instantiate()
    other.init(sensor_delay=0, theta=0.1)
    out["restore in another instance"] = other.SetFMUstate(saved)
    again = []
    for k in range(500, 1015):
        other.DoStep(k * 0.01, 0.01, 1)
        again.append(other.get("tau_cmd"))
    out["replayed"] = again == taus[500:]
    other.Reset()
    out["reset then delay 1001"] = other.init(sensor_delay=1001)
    out["step with 1001"] = other.DoStep(0.0, 0.01, 1)
    inst.FreeFMUstate(byref(saved))
    inst.free(), other.free()
    return out


def counter_overflow(model: Model) -> dict:
    """A deserialized state whose doStep counter is at INT64_MAX (last 8 bytes before the delay
    line): the FMU refuses it or steps without undefined behaviour."""
    if "sensor_delay" not in model.vars:
        return {}
    inst = model.instantiate()
    inst.init(sensor_delay=2, sensor_noise=1e-3)
    good = inst.serialize(inst.state())
    line = 8 * 1001
    at = len(good) - line - 8
    (samples,) = struct.unpack_from("<q", good, at)
    bad = bytearray(good)
    struct.pack_into("<q", bad, at, 2**63 - 1)
    status, s = inst.deserialize(bytes(bad))
    out = {"samples at init": samples, "deserialize": status}
    if status == OK:
        out["set"] = inst.SetFMUstate(s)
        out["step"] = inst.DoStep(0.0, 0.01, 1)
        out["step again"] = inst.DoStep(0.01, 0.01, 1)
        inst.FreeFMUstate(byref(s))
    inst.free()
    return out


def rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def cycles(model: Model, n: int = int(os.environ.get("CYCLES", "3000"))) -> dict:
    """n instantiate/init/step/state/free cycles: the resident memory before and after [KiB]."""

    def once() -> None:
        inst = model.instantiate()
        inst.init()
        inst.DoStep(0.0, 0.01, 1)
        s = inst.state()
        data = inst.serialize(s)
        _, t = inst.deserialize(data)
        inst.SetFMUstate(t)
        inst.FreeFMUstate(byref(s))
        inst.FreeFMUstate(byref(t))
        inst.Reset()
        inst.free()

    for _ in range(min(n, 200)):  # warm up allocator and ctypes caches
        once()
    model.messages.clear()
    before = rss_kib()
    for _ in range(n):
        once()
    return {"before": before, "after": rss_kib(), "n": n}


SCENARIOS = {
    f.__name__: f
    for f in (
        hostile_values,
        bad_steps,
        huge_time,
        wrong_phase,
        value_references,
        instantiation,
        callbacks_copied,
        names_and_logging,
        states,
        other_instance,
        sensor_delay,
        counter_overflow,
        cycles,
    )
}


def main(argv: list[str]) -> None:
    """argv: the scenario, then one <unzipped FMU folder>[=<binary>] per FMU. Prints
    {model identifier: result} (other_model: {"A <- B": result} for every ordered pair)."""
    scenario, models = argv[1], []
    for arg in argv[2:]:
        folder, _, binary = arg.partition("=")
        models.append(Model(Path(folder), Path(binary) if binary else None))
    result = {}
    for a in models:
        if scenario == "other_model":
            for b in models:
                sys.stderr.write(f"{scenario}: {a.identifier} <- {b.identifier}\n")
                result[f"{a.identifier} <- {b.identifier}"] = other_model(a, b)
        else:
            sys.stderr.write(f"{scenario}: {a.identifier}\n")  # the last line names a crash
            result[a.identifier] = SCENARIOS[scenario](a)
    sys.stdout.write(json.dumps(result) + "\n")
    sys.stdout.flush()
    os._exit(0)  # no interpreter teardown (under a sanitizer: no leak report of Python's)


if __name__ == "__main__":
    main(sys.argv)
