"""SlaveBase: the pythonfmu Fmi2Slave extended to a standard-conforming, crash-proof FMU.

What it adds to pythonfmu 0.7:
- variables declared once in a `Var` table (variables.py): unit, description, start, explicit
  variability; the modelDescription completed by model_description.py at build time;
- get/set FMU state including internal (non-variable) state, serializable as JSON;
- no Python exception ever reaches pythonfmu (pythonfmu_fixes.guarded): problems are logged through
  the FMI logger (status error) and do_step returns False, which pythonfmu reports as
  fmi2Discard. fmi2Reset creates a fresh Python instance.
- the FMI 2.0 co-simulation state machine (instantiated → initialization mode → stepping →
  terminated): a call that is illegal in the current phase, a doStep whose communication point
  is not the FMU's own time (restoring an FMU state sets that time), setting an output, a
  fixed parameter after initialization or anything after terminate, and an invalid value
  reference are refused with a logged reason (status fmi2Error). pythonfmu 0.7 cannot return
  fmi2Error (see pythonfmu_fixes): doStep returns fmi2Discard, the other calls fmi2OK.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar
from xml.etree.ElementTree import Element

from pythonfmu import (
    Boolean,
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
    String,
)
from pythonfmu import __version__ as PYTHONFMU_VERSION
from pythonfmu.enums import Fmi2Status

from .model_description import complete_model_description
from .pythonfmu_fixes import drop_repeated_resources_path
from .pythonfmu_fixes import guarded as _guarded
from .variables import PARAMETERS_FILE, Var

INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED = (
    "instantiated",
    "initialization mode",
    "step mode",
    "terminated",
)
TIME_TOLERANCE = 1e-9
"""Relative tolerance of the doStep communication point against the FMU's own time (the time
the FMU computed, t + h, and the master's next t, e.g. (k+1)·h, differ by rounding)."""


class SlaveBase(Fmi2Slave):
    """Base of the MagLev FMU slaves. Subclasses set `variables` and implement the hooks
    `_initialize` (initial state/outputs from parameters and inputs), `_output(name)`,
    `_problems()` (list of messages, empty if parameters/inputs are valid), `_step(t, h)`,
    and optionally `_internal_state` / `_restore_internal_state` for non-variable state.
    """

    variables: ClassVar[tuple[Var, ...]] = ()
    author = "maglev-lpv"
    version = "0"  # the builder sets the package version
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=300.0, step_size=0.1)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        drop_repeated_resources_path(self.resources)
        self._spec = {v.name: v for v in self.variables}
        self._valid = False  # True while the last _problems() found none (see _problems_now)
        defaults = self._read_resource_json(PARAMETERS_FILE, missing_ok=True) or {}
        for v in self.variables:
            if v.causality != "output":  # parameters and inputs are attributes
                start = defaults.get(v.name, v.start)
                if start is None:
                    raise ValueError(f"parameter {v.name!r} has no default in {PARAMETERS_FILE}")
                setattr(self, v.name, v.kind(start))
            self.register_variable(self._make_variable(v))
        self._getters, self._inputs = self._dispatch_tables()
        self._start_time = 0.0
        self._time = 0.0
        self._initialized = False
        self._phase = INSTANTIATED
        self._interrupted = ""  # set by pythonfmu_fixes.guarded on a KeyboardInterrupt
        self._setup()
        self._initialize()

    # ---- resources -------------------------------------------------------------------------
    def _read_resource_json(self, name: str, missing_ok: bool = False) -> Any:
        """Parse resources/<name> as JSON (None if missing and missing_ok)."""
        path = Path(self.resources or ".") / name
        if missing_ok and not path.is_file():
            return None
        return json.loads(path.read_text())

    # ---- variables -------------------------------------------------------------------------
    def _make_variable(self, v: Var) -> Real | Boolean | Integer:
        cls = {float: Real, bool: Boolean, int: Integer}[v.kind]
        initial = {"parameter": Fmi2Initial.exact, "output": Fmi2Initial.calculated}.get(
            v.causality
        )
        return cls(
            v.name,
            causality=Fmi2Causality[v.causality],
            variability=Fmi2Variability[v.fmi_variability],
            initial=initial,
            description=v.description + (f" [{v.unit}]" if v.unit else ""),
            getter=functools.partial(self._get_value, v.name),
            setter=functools.partial(self._set_value, v.name),
        )

    def _dispatch_tables(
        self,
    ) -> tuple[dict[type, dict[int, Callable[[], Any]]], dict[int, str]]:
        """The fast paths of get_* and set_real: per variable type {value reference: getter}
        (an output's through _get_output), and {value reference: name} of the Real inputs."""
        getters: dict[type, dict[int, Callable[[], Any]]] = {}
        inputs = {}
        for vr, var in self.vars.items():
            v = self._spec[var.name]
            if v.causality == "output":
                getter = functools.partial(self._get_output, v.name, v.kind)
            else:
                getter = functools.partial(getattr, self, v.name)
            getters.setdefault(type(var), {})[vr] = getter
            if v.causality == "input" and v.kind is float:
                inputs[vr] = v.name
        return getters, inputs

    def _get_output(self, name: str, kind: type) -> float | bool | int:
        if not self._initialized:
            self._initialize()
        return kind(self._output(name))

    def _get_value(self, name: str) -> float | bool | int:
        v = self._spec[name]
        if v.causality != "output":
            return getattr(self, name)
        if not self._initialized:
            self._initialize()
        return v.kind(self._output(name))

    def _set_value(self, name: str, value: float | bool | int) -> None:
        v = self._spec[name]
        if self._phase == TERMINATED:
            self.log_error(f"cannot set {name!r} after terminate: ignored")
        elif v.causality == "output":
            self.log_error(f"cannot set output {name!r}: ignored")
        elif self._initialized and v.fmi_variability == "fixed":
            self.log_error(f"cannot set fixed parameter {name!r} after initialization: ignored")
        else:
            setattr(self, name, v.kind(value))
            self._valid = False

    def _finite_problems(self) -> list[str]:
        """Messages for every non-finite real parameter or input."""
        return [
            f"{v.causality} {v.name} = {getattr(self, v.name)!r} is not a finite number"
            for v in self.variables
            if v.kind is float
            and v.causality != "output"
            and not math.isfinite(getattr(self, v.name))
        ]

    # ---- logging ---------------------------------------------------------------------------
    def log(
        self,
        msg: str,
        status: Fmi2Status = Fmi2Status.ok,
        category: str | None = None,
        debug: Any = None,
    ) -> None:
        """Queue a message for the FMI logger ('%' escaped: pythonfmu passes it as a format)."""
        super().log(msg.replace("%", "%%"), status, category)

    def log_error(self, msg: str) -> None:
        """Log `msg` with status fmi2Error (category logStatusError)."""
        self.log(f"{self.instance_name}: {msg}", Fmi2Status.error)

    def _refuse(self, call: str, *allowed: str) -> bool:
        """Log and return True if `call` is illegal in the current phase (allowed: phases)."""
        if self._phase in allowed:
            return False
        self.log_error(f"{call} is illegal in {self._phase}: refused")
        return True

    # ---- FMI lifecycle ---------------------------------------------------------------------
    @_guarded(lambda *a: None)
    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        if self._refuse("setupExperiment", INSTANTIATED):
            return
        if not math.isfinite(start_time):
            self.log_error(f"setupExperiment: start time {start_time!r} s is not finite: ignored")
            return
        self._start_time = self._time = float(start_time)

    @_guarded(lambda *a: None)
    def enter_initialization_mode(self) -> None:
        if self._refuse("enterInitializationMode", INSTANTIATED):
            return
        self._initialized = False
        self._phase = INITIALIZATION

    @_guarded(lambda *a: None)
    def exit_initialization_mode(self) -> None:
        if self._refuse("exitInitializationMode", INITIALIZATION):
            return
        problems = self._problems()
        if problems:
            self.log_error(
                "invalid at end of initialization (do_step will discard): " + "; ".join(problems)
            )
        self._time = self._start_time
        self._initialize()
        self._initialized = True
        self._phase = STEPPING

    @_guarded(lambda *a: False)
    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._refuse("doStep", STEPPING):
            return False
        if self._interrupted:
            self.log_error(f"doStep discarded: {self._interrupted} (reset the instance)")
            return False
        problems = []
        if not (math.isfinite(step_size) and step_size > 0):
            problems.append(f"communication step size {step_size!r} s must be finite and > 0")
        if not math.isfinite(current_time):
            problems.append(f"current time {current_time!r} s is not finite")
        elif abs(current_time - self._time) > TIME_TOLERANCE * max(1.0, abs(self._time)):
            problems.append(
                f"communication point {current_time!r} s is not the FMU's time {self._time!r} s "
                "(only setFMUstate moves the time)"
            )
        if math.isfinite(current_time) and math.isfinite(step_size):
            end = current_time + step_size
            if not math.isfinite(end):
                problems.append(
                    f"the step would end at t + h = {end!r} s: the time must stay finite"
                )
        if not self._valid:
            problems += self._problems_now()
        if problems:
            self.log_error(
                f"do_step(t={current_time!r} s, h={step_size!r} s) discarded: "
                + "; ".join(problems)
            )
            return False
        self._step(current_time, step_size)
        self._time = current_time + step_size
        return True

    @_guarded(lambda *a: None)
    def terminate(self) -> None:
        if not self._refuse("terminate", STEPPING):
            self._phase = TERMINATED

    # ---- guarded get/set (a Python exception would be fatal for the host) -------------------
    def _checked(self, call: str, vrs: list[int], kind: type) -> list[Any]:
        """The variables of `vrs`, None (and a logged reason) for each invalid value reference
        (unknown, or not of type `kind`)."""
        found = []
        for vr in vrs:
            var = self.vars.get(vr)
            if not isinstance(var, kind):
                what = "unknown" if var is None else f"not a {kind.__name__} ({var.name!r})"
                self.log_error(f"{call}: value reference {vr} is {what}: refused")
                var = None
            found.append(var)
        return found

    def _get(self, call: str, vrs: list[int], kind: type, convert: type, bad: Any) -> list[Any]:
        getters = self._getters.get(kind, {})
        try:
            found = [getters[vr] for vr in vrs]
        except (KeyError, TypeError):  # an invalid value reference: the checked path logs it
            return [
                bad if var is None else convert(var.getter())
                for var in self._checked(call, vrs, kind)
            ]
        return [convert(get()) for get in found]

    def _set(self, call: str, vrs: list[int], values: list[Any], kind: type) -> None:
        if kind is Real and self._phase != TERMINATED:
            try:  # inputs only: nothing to refuse; a non-finite one is a problem of do_step
                names = [self._inputs[vr] for vr in vrs]
            except (KeyError, TypeError):
                pass
            else:
                for name, value in zip(names, values, strict=False):
                    value = float(value)
                    setattr(self, name, value)
                    if not math.isfinite(value):
                        self._valid = False
                return
        for var, value in zip(self._checked(call, vrs, kind), values, strict=False):
            if var is not None:
                var.setter(value)

    @_guarded(lambda vrs: [math.nan] * len(vrs))
    def get_real(self, vrs: list[int]) -> list[float]:
        return self._get("getReal", vrs, Real, float, math.nan)

    @_guarded(lambda vrs: [0] * len(vrs))
    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get("getInteger", vrs, Integer, int, 0)

    @_guarded(lambda vrs: [False] * len(vrs))
    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._get("getBoolean", vrs, Boolean, bool, False)

    @_guarded(lambda vrs: [""] * len(vrs))
    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get("getString", vrs, String, str, "")

    @_guarded(lambda *a: None)
    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._set("setReal", vrs, values, Real)

    @_guarded(lambda *a: None)
    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set("setInteger", vrs, values, Integer)

    @_guarded(lambda *a: None)
    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._set("setBoolean", vrs, values, Boolean)

    @_guarded(lambda *a: None)
    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set("setString", vrs, values, String)

    # ---- FMU state -------------------------------------------------------------------------
    @_guarded(lambda *a: {})
    def _get_fmu_state(self) -> dict[str, Any]:
        """Complete state: parameters, inputs, time, phase and internal state (JSON-able copy)."""
        return {
            "variables": {
                v.name: getattr(self, v.name) for v in self.variables if v.causality != "output"
            },
            "start_time": self._start_time,
            "time": self._time,
            "initialized": self._initialized,
            "phase": self._phase,
            "internal": self._internal_state(),
        }

    @_guarded(lambda *a: None)
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        """Restore a state from _get_fmu_state; an invalid one is logged and changes nothing."""
        backup = self._get_fmu_state()
        try:
            self._apply_state(state)
        except Exception as exc:  # restore the previous state rather than half of a bad one
            self._apply_state(backup)
            self.log_error(f"set FMU state: not a state of this FMU ({exc!r}): ignored")

    def _apply_state(self, state: dict[str, Any]) -> None:
        self._valid = False
        variables = state["variables"]
        if set(variables) != {v.name for v in self.variables if v.causality != "output"}:
            raise KeyError("variables do not match")
        for name, value in variables.items():
            setattr(self, name, self._spec[name].kind(value))
        self._start_time = float(state["start_time"])
        self._time = float(state["time"])
        self._initialized = bool(state["initialized"])
        phase = state.get("phase", STEPPING if self._initialized else INSTANTIATED)
        if phase not in (INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED):
            raise ValueError(f"phase {phase!r}")
        self._phase = phase
        self._restore_internal_state(state["internal"])

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        try:
            return json.loads(state.decode("utf-8"))
        except Exception:  # must not raise into the host
            return {}

    # ---- hooks -----------------------------------------------------------------------------
    def _setup(self) -> None:
        """Load data from the resources (called once by __init__, before _initialize)."""

    def _initialize(self) -> None:
        """Set the initial state and outputs from the current parameters and inputs."""

    def _output(self, name: str) -> float | bool | int:
        raise NotImplementedError(name)

    def _problems(self) -> list[str]:
        return self._finite_problems()

    def _problems_now(self) -> list[str]:
        """_problems(), skipped by do_step while it stays valid: they are a function of the
        parameters and inputs only, so a clean result holds until a parameter is set (or a
        non-finite input, or an FMU state restored)."""
        problems = self._problems()
        self._valid = not problems
        return problems

    def _step(self, t: float, h: float) -> None:
        raise NotImplementedError

    def _internal_state(self) -> dict[str, Any]:
        return {}

    def _restore_internal_state(self, state: dict[str, Any]) -> None:
        pass

    # ---- model description -----------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """pythonfmu's modelDescription plus units, ModelStructure and capability flags."""
        root = super().to_xml(model_options or {})
        starts = {
            v.name: getattr(self, v.name)
            for v in self.variables
            if v.causality != "output" and v.kind is float
        }
        tool = f"maglev-lpv {self.version} (PythonFMU {PYTHONFMU_VERSION})"
        return complete_model_description(root, self.variables, starts, tool)
