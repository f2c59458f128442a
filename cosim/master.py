"""fmpy co-simulation master: SlewReference → controller → MagLevPlant, fixed communication step.

Gauss-Seidel order at every communication point t_k = k·h (h fixed), k = 0..N:
  1. the reference (θ_ref, θ_final) and plant (θ, ω, τ_dist) outputs at t_k are at hand;
  2. controller: set θ_ref, θ_final, θ at t_k, doStep(t_k, h), read τ_cmd and ρ;
  3. plant: set τ_cmd, doStep(t_k, h), read θ, ω, τ_dist at t_k+1 and τ_applied = sat(τ_cmd);
  4. reference: doStep(t_k, h), read θ_ref, θ_final at t_k+1.
Delay convention. The controller FMUs have no direct feedthrough: doStep(t_k, h) samples e_k =
θ_ref − θ at t_k, advances x_k+1 = A_d x_k + B_d e_k and outputs τ_cmd(t_k+1) = C x_k+1 + D e_k.
Running the controller before the plant hands that value to the plant for the same interval
[t_k, t_k+1) (zero-order hold), so the measurement reaches the torque without a communication
step of delay. A Jacobi scheme, or the plant first, would give the plant the previous output
C x_k + D e_k-1 instead: one step of delay on the feedthrough D e. The remaining sampling effect
is the ZOH itself; cosim.inprocess simulates exactly this sampled loop without FMUs.
Initialization: reference and plant first (their outputs do not depend on the controller), then
the controller with its inputs set in initialization mode (the switching controller picks its
initial mode from ρ_0). Row k of the result holds the signals at t_k and the torque held on
[t_k, t_k+1); every FMU is stepped at every row, also the last one (t = stop time).

Interruption. Python runs a signal handler in the main thread at the next bytecode, which during
an FMI call is the FMU's own Python code (pythonfmu runs it in the caller's thread): a
KeyboardInterrupt raised there becomes fmi2Fatal and crashed the process. While the master runs
or closes FMUs, SIGINT and SIGTERM only set a flag (StopRequest); the loop checks it once per
communication step, terminates and frees the instances and raises errors.Interrupted from its
own code.

Per-step path. Value references are resolved once per FMU. The three FMUs of a loop share one
ctypes array of every signal (Bus; SIGNALS order): each FMU's outputs and inputs are windows in
it, so fmi2GetReal writes where the next fmi2SetReal reads and the master copies no value. The 8
calls of a step are C functions of the FMU's library called through ctypes with their arguments
prebuilt (functools.partial of the pointer, no argtypes: fmpy's checked wrappers cost 3 times
as much; native FMUs through ctypes.PyDLL, without releasing the GIL for a call of 0.1 to 1 µs),
the master checks each status itself and raises what those wrappers raise. After each
step the bus is kept as bytes; the trajectory is assembled from them with numpy at the end.
Instances are kept and reused with fmi2Reset for the next run.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import signal
import threading
from collections import deque
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path

import numpy as np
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

from ..errors import FmuError, Interrupted
from ..interface import (
    CONTROLLER_DATA,
    CONTROLLER_FMUS,
    CONTROLLER_INPUTS,
    CONTROLLER_OUTPUTS,
    PLANT_FMU,
    PLANT_INPUTS,
    PLANT_OUTPUTS,
    REFERENCE_FMU,
    REFERENCE_OUTPUTS,
)
from .scenario import Scenario
from .trajectory import COLUMNS, Trajectory

ORDERS = ("gauss-seidel", "jacobi")
SIGNALS = REFERENCE_OUTPUTS + PLANT_OUTPUTS + CONTROLLER_OUTPUTS
"""The bus of a loop: every FMU output once; the controller's and the plant's inputs are runs in
it (CONTROLLER_INPUTS = θ_ref, θ_final, θ; PLANT_INPUTS = τ_cmd)."""
HELD = ("tau_cmd", "tau_applied", "rho")
"""Gauss-Seidel columns of row k read after the step from t_k (held on [t_k, t_k+1))."""
FMI2_WARNING = 1
"""Lowest status of an FMU log message the master keeps (fmi2Warning; fmi2OK messages dropped)."""
KEPT_MESSAGES = 20
"""Log messages kept per instance (the newest): what a failure report quotes."""


class StopRequest:
    """A stop flag for a master loop: set by SIGINT/SIGTERM while active (as a context manager,
    main thread only: the signals' handlers are replaced and restored) or by `should_stop()`.

    Calling it returns whether a stop was requested. A signal that arrived and was not taken
    (`take()`) is delivered again to the restored handler on exit, in the caller's code.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, should_stop: Callable[[], bool] | None = None) -> None:
        self.should_stop = should_stop
        self.signum: int | None = None
        self.requested = False
        self._saved: dict[int, object] = {}

    def _handler(self, signum: int, frame: object) -> None:
        if self.signum is None:
            self.signum = signum
        self.requested = True

    def __call__(self) -> bool:
        if not self.requested and self.should_stop is not None and self.should_stop():
            self.requested = True
        return self.requested

    def take(self) -> int | None:
        """The signal that requested the stop (None: should_stop), marked as handled."""
        signum, self.signum = self.signum, None
        return signum

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._saved[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._saved.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        self._saved.clear()
        if self.signum is not None:  # not taken: the restored handler decides
            signal.raise_signal(self.take())


def parameter_starts(path: Path) -> dict[str, float | bool]:
    """Start values of the Real and Boolean parameters of an FMU, from its modelDescription."""
    out: dict[str, float | bool] = {}
    for v in read_model_description(str(path)).modelVariables:
        if v.causality == "parameter" and v.start is not None:
            out[v.name] = v.start in ("true", "1") if v.type == "Boolean" else float(v.start)
    return out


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
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if kind == "Real" and number:
        return float(value)
    if kind in ("Integer", "Enumeration") and number and float(value).is_integer():
        return int(value)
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
    raise FmuError(f"{fmu}: parameter {name} = {value!r} is invalid: allowed {allowed}")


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


class Slave:
    """One co-simulation FMU instance with its real inputs and outputs resolved to value references.

    `inputs`/`outputs`: variable names, in the order of the `u`/`y` ctypes arrays; these are
    windows in `bus` (a master's shared Bus, see the module docstring; default: a Bus of its own).
    `set_real`, `do_step` and `get_real` are the FMU's fmi2SetReal(u), fmi2DoStep(bus.time,
    bus.step) and fmi2GetReal(y) with their arguments bound: they return the fmi2Status and raise
    nothing (see `refused`).
    Logging is on: the FMU's messages of status fmi2Warning or worse reach the master's own
    logger callback (no fmpy logger proxy), which keeps the newest KEPT_MESSAGES in `messages`;
    a failing call's FmuError quotes them.
    """

    def __init__(
        self, path: Path, inputs: Sequence[str], outputs: Sequence[str], bus: Bus | None = None
    ) -> None:
        path = Path(path)
        if not path.is_file():
            raise FmuError(f"FMU not found: {path}")
        self.path, self.name = path, path.stem
        self.description = read_model_description(str(path))
        self.variables = {v.name: v for v in self.description.modelVariables}
        in_vr = [self._vr(n, "input") for n in inputs]
        out_vr = [self._vr(n, "output") for n in outputs]
        self.u_vr = (fmi2ValueReference * len(in_vr))(*in_vr)
        self.y_vr = (fmi2ValueReference * len(out_vr))(*out_vr)
        self.bus = Bus((*inputs, *outputs)) if bus is None else bus
        self.u, self.y = self.bus.window(inputs), self.bus.window(outputs)
        # native FMUs need no execution tool (the pythonfmu ones: a Python)
        self.kind = "pythonfmu" if self.description.coSimulation.needsExecutionTool else "native"
        self._unzip = extract(str(path))
        self.fmu = FMU2Slave(
            guid=self.description.guid,
            unzipDirectory=self._unzip,
            modelIdentifier=self.description.coSimulation.modelIdentifier,
            instanceName=self.name,
        )
        self.messages: deque[str] = deque(maxlen=KEPT_MESSAGES)
        self._resources: dict[str, dict | None] = {}
        # the callbacks must live as long as the instance (the FMU keeps a pointer to them)
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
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

    def _log(self, env: object, name: bytes, status: int, category: bytes, message: bytes) -> None:
        """fmi2CallbackLogger: keep messages of status >= fmi2Warning. The FMU passes the
        message as a printf format without arguments ('%' escaped as '%%'): no formatting here,
        the escape is undone."""
        if status >= FMI2_WARNING and message:
            self.messages.append(message.decode("utf-8", "replace").replace("%%", "%"))

    def failure(self, what: str, exc: Exception) -> FmuError:
        """FmuError "<name>: <what> failed: <exc>: <the FMU's log messages>" (and forget
        them)."""
        said = "; ".join(dict.fromkeys(self.messages)) or "the FMU logged no reason"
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
            v = self.variables[name]
            setter = {
                "Real": self.fmu.setReal,
                "Integer": self.fmu.setInteger,
                "Enumeration": self.fmu.setInteger,
                "Boolean": self.fmu.setBoolean,
                "String": self.fmu.setString,
            }[v.type]
            setter([v.valueReference], [value])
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
            path = Path(self._unzip) / "resources" / name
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
            shutil.rmtree(self._unzip, ignore_errors=True)


class CoSimulation:
    """The FMUs of one folder (`fmus`), instantiated on first use and reused across runs.

    Use as a context manager (or call close()).
    """

    def __init__(self, fmus: Path) -> None:
        self.fmus = Path(fmus)
        self._slaves: dict[str, Slave] = {}
        self.bus = Bus(SIGNALS)

    def slave(self, model: str) -> Slave:
        """The instance of `model` (e.g. "MagLevPlant"), created on first use."""
        if model not in self._slaves:
            if model == PLANT_FMU:
                io = (PLANT_INPUTS, PLANT_OUTPUTS)
            elif model == REFERENCE_FMU:
                io = ((), REFERENCE_OUTPUTS)
            else:
                io = (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS)
            self._slaves[model] = Slave(self.fmus / f"{model}.fmu", *io, bus=self.bus)
        return self._slaves[model]

    def run(
        self,
        scenario: Scenario,
        controller: str,
        order: str = "gauss-seidel",
        should_stop: Callable[[], bool] | None = None,
    ) -> Trajectory:
        """One run of `controller` (a scenario controller name, e.g. "lpv") in `scenario`.

        SIGINT, SIGTERM (when called in the main thread) or `should_stop()` returning True
        (checked once per communication step) stop the run: every instance is terminated and
        freed, then errors.Interrupted (a KeyboardInterrupt) is raised.

        order "gauss-seidel" (the master's own, see the module docstring; rows k = 0..N) or
        "jacobi" (every FMU gets the others' outputs at t_k, as ecos, libcosim, fmpy.ssp and
        Simulink step them: one more step of delay on the controller output; row k holds what
        every importer sees at t_k, the torque held on [t_k, t_k+1) and ρ sampled at t_k−1).
        """
        if controller not in CONTROLLER_FMUS:
            raise FmuError(
                f"controller {controller!r} is invalid: allowed {', '.join(CONTROLLER_FMUS)}"
            )
        if order not in ORDERS:
            raise FmuError(f"order {order!r} is invalid: allowed {', '.join(ORDERS)}")
        n, h = scenario.n_steps, scenario.step
        frames: list[bytes] = []
        done = 0
        with StopRequest(should_stop) as stop:
            ref, ctrl, plant = (
                self.slave(m) for m in (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
            )
            ref.initialize(scenario.reference.fmu_parameters())
            plant.initialize(scenario.plant_parameters())
            ctrl.initialize(
                scenario.controller_fmu_parameters(controller), (ref.y[0], ref.y[1], plant.y[0])
            )
            if not stop():
                self.bus.step.value = h
                done = self._loop(ref, ctrl, plant, n, frames, stop, order == "jacobi")
            if stop():
                signum = stop.take()
                self.close()
                by = "should_stop" if signum is None else signal.Signals(signum).name
                raise Interrupted(
                    signum, f"{controller} run stopped by {by} after {done} of {n + 1} steps"
                )
        return Trajectory(*self._rows(frames, h, HELD if order == "gauss-seidel" else ()).T.copy())

    def kind(self, controller: str) -> str:
        """The FMU kind (interface.FMU_KINDS) of `controller`'s loop; "mixed" if its three FMUs
        are not all of one kind."""
        models = (REFERENCE_FMU, CONTROLLER_FMUS[controller], PLANT_FMU)
        with StopRequest():
            kinds = {self.slave(m).kind for m in models}
        return kinds.pop() if len(kinds) == 1 else "mixed"

    def controller_tables(self, controller: str) -> list[dict]:
        """What the controller's FMU carries in resources/ of each controller table: name, γ,
        number of ρ entries and representation ("lti", "grid", "dense"; "" if not recorded)."""
        with StopRequest():
            slave = self.slave(CONTROLLER_FMUS[controller])
        info = []
        for name in CONTROLLER_DATA[controller]:
            data = slave.resource_json(f"{name}.json") or {}
            entries = len(data.get("rho", []))
            kind = "lti" if entries == 1 else data.get("representation", "")
            info.append(
                {
                    "name": name,
                    "gamma": data.get("gamma"),
                    "entries": entries,
                    "representation": kind,
                }
            )
        return info

    @staticmethod
    def _loop(
        ref: Slave,
        ctrl: Slave,
        plant: Slave,
        n: int,
        frames: list[bytes],
        stop: StopRequest,
        jacobi: bool,
    ) -> int:
        """Rows 0..N in Gauss-Seidel order (see the module docstring; the bus is appended to
        `frames` after initialization and after every row's steps) or in Jacobi order (see run;
        the bus of every row, after its inputs are set). Returns the number of rows done.

        The bound FMI functions are called inline (a Python method per call cost about 0.1 µs
        each); the bus is kept as bytes (0.12 µs per row)."""
        ok, clock, h = FMI2_WARNING, ctrl.bus.time, ctrl.bus.step.value
        keep, snapshot = frames.append, memoryview(ctrl.bus.values).tobytes
        c_set, c_step, c_get = ctrl.set_real, ctrl.do_step, ctrl.get_real
        p_set, p_step, p_get = plant.set_real, plant.do_step, plant.get_real
        r_step, r_get = ref.do_step, ref.get_real
        polled = stop.should_stop is not None
        if not jacobi:
            keep(snapshot())
        for k in range(n + 1):
            if stop.requested or (polled and stop()):
                return k
            if (status := c_set()) > ok:
                raise ctrl.refused("fmi2SetReal", status)
            if jacobi:
                if (status := p_set()) > ok:
                    raise plant.refused("fmi2SetReal", status)
                # τ_applied = sat(τ_cmd) follows the new input (direct feedthrough)
                if (status := p_get()) > ok:
                    raise plant.refused("fmi2GetReal", status)
                keep(snapshot())
                if k == n:
                    break
            clock.value = k * h
            if (status := c_step()) > ok:
                raise ctrl.refused("fmi2DoStep", status)
            if (status := c_get()) > ok:
                raise ctrl.refused("fmi2GetReal", status)
            if not jacobi and (status := p_set()) > ok:
                raise plant.refused("fmi2SetReal", status)
            if (status := p_step()) > ok:
                raise plant.refused("fmi2DoStep", status)
            if (status := p_get()) > ok:
                raise plant.refused("fmi2GetReal", status)
            if (status := r_step()) > ok:
                raise ref.refused("fmi2DoStep", status)
            if (status := r_get()) > ok:
                raise ref.refused("fmi2GetReal", status)
            if not jacobi:
                keep(snapshot())
        return n + 1

    @staticmethod
    def _rows(frames: list[bytes], h: float, held: Sequence[str]) -> np.ndarray:
        """The (rows, COLUMNS) array of a loop's bus frames: row k at t_k = k·h [s] from frame k;
        the `held` columns from frame k+1 (one frame more than rows)."""
        bus = np.frombuffer(b"".join(frames)).reshape(len(frames), len(SIGNALS))
        n_rows = len(frames) - (1 if held else 0)
        rows = np.empty((n_rows, len(COLUMNS)))
        rows[:, 0] = np.arange(n_rows) * h
        for j, name in enumerate(COLUMNS[1:], start=1):
            i = SIGNALS.index(name)
            rows[:, j] = bus[1:, i] if name in held else bus[:n_rows, i]
        return rows

    def close(self) -> None:
        """Free every instance (SIGINT/SIGTERM deferred until they are freed)."""
        with StopRequest():
            slaves, self._slaves = list(self._slaves.values()), {}
            for s in slaves:
                s.close()

    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
