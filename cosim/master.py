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

Interruption. While the master runs or closes FMUs, SIGINT and SIGTERM only set a flag
(stop.StopRequest); the loop checks it once per communication step (the compiled loop: once per
native_loop.CHUNK_ROWS steps), terminates and frees the instances and raises errors.Interrupted
from its own code.

Per-step path (see fmi): the three FMUs of a loop share one Bus of every signal (SIGNALS order)
and the 8 calls of a step are the Slaves' bound FMI functions, called inline with the status
checked here. After each step the bus is kept as bytes; the trajectory is assembled from them
with numpy at the end. When all three FMUs are native, the same calls run in C
(native_loop, bit-identical frames; Python if no C compiler is there). Instances are kept and
reused with fmi2Reset for the next run.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from maglev_lpv.errors import FmuError, Interrupted
from maglev_lpv.interface import (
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

from . import native_loop
from .fmi import FMI2_WARNING, Bus, Slave
from .scenario import Scenario
from .stop import StopRequest
from .trajectory import COLUMNS, Trajectory

ORDERS = ("gauss-seidel", "jacobi")
SIGNALS = REFERENCE_OUTPUTS + PLANT_OUTPUTS + CONTROLLER_OUTPUTS
"""The bus of a loop: every FMU output once; the controller's and the plant's inputs are runs in
it (CONTROLLER_INPUTS = θ_ref, θ_final, θ; PLANT_INPUTS = τ_cmd)."""
HELD = ("tau_cmd", "tau_applied", "rho")
"""Gauss-Seidel columns of row k read after the step from t_k (held on [t_k, t_k+1))."""


class CoSimulation:
    """The FMUs of one folder (`fmus`), instantiated on first use and reused across runs.

    Use as a context manager (or call close()). compiled=False: always the Python loop (the
    compiled one is used for three native FMUs when a C compiler is there).
    """

    def __init__(self, fmus: Path, compiled: bool = True) -> None:
        self.fmus = Path(fmus)
        self.compiled = compiled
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
        (checked once per communication step, or per chunk of the compiled loop) stop the run:
        every instance is terminated and freed, then errors.Interrupted (a KeyboardInterrupt)
        is raised.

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
                jacobi = order == "jacobi"
                frames, done = self._loop(ref, ctrl, plant, n, stop, jacobi, self.compiled)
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
        stop: StopRequest,
        jacobi: bool,
        compiled: bool = True,
    ) -> tuple[np.ndarray, int]:
        """Rows 0..N (see _python_loop): the bus frames (one per row of the array) and the
        number of rows done; in C (native_loop) when the three FMUs are native and `compiled`."""
        slaves = (ref, ctrl, plant)
        if compiled and all(s.kind == "native" for s in slaves):
            lib = native_loop.library()
            if lib is not None:
                return native_loop.run_loop(lib, slaves, n, stop, jacobi)
        frames: list[bytes] = []
        done = CoSimulation._python_loop(ref, ctrl, plant, n, frames, stop, jacobi)
        bus = np.frombuffer(b"".join(frames)).reshape(len(frames), len(SIGNALS))
        return bus, done

    @staticmethod
    def _python_loop(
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
    def _rows(bus: np.ndarray, h: float, held: Sequence[str]) -> np.ndarray:
        """The (rows, COLUMNS) array of a loop's bus frames (one per row of `bus`): row k at
        t_k = k·h [s] from frame k; the `held` columns from frame k+1 (one frame more than
        rows)."""
        n_rows = len(bus) - (1 if held else 0)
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
