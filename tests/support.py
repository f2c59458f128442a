"""Helpers shared by the test modules (the session fixtures are in conftest.py): hand-made test
controllers, an fmpy driver for one FMU, interop references and limits."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Real, fmi2ValueReference
from scipy import signal

from importers import SignalAgreement
from maglev_lpv.cosim.fmi import Instance
from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.scenario import SCENARIO_DIR, Scenario, load_scenario
from maglev_lpv.cosim.topology import SIGNALS
from maglev_lpv.cosim.trajectory import Trajectory
from maglev_lpv.design.artifacts import ControllerTable
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.interface import FMU_MODELS

J = NOMINAL_PLANT.J
OMEGA_C = 0.2  # crossover of the test designs [rad/s] (slow enough for the paper ramps)
LPV_RHO = [0.0, 0.5, 1.0]  # [rad]
ALL_FMUS = FMU_MODELS


def lead_lag(wc: float = OMEGA_C, ratio: float = 3.0) -> signal.StateSpace:
    """Lead K (s + wc/ratio)/(s + wc·ratio) with |C P|(j wc) = 1 for P = 1/(J s²)."""
    z, p = wc / ratio, wc * ratio
    k = J * wc**2 * np.hypot(wc, p) / np.hypot(wc, z)
    return signal.TransferFunction([k, k * z], [1.0, p]).to_ss()


def lead_lag_lag(wc: float = OMEGA_C) -> signal.StateSpace:
    """Lead-lag of order 2: the lead times (s + wc/10)/(s + wc/200) (more low-frequency gain)."""
    lead = lead_lag(wc).to_tf()
    num = np.polymul(lead.num, [1.0, wc / 10])
    den = np.polymul(lead.den, [1.0, wc / 200])
    return signal.TransferFunction(num, den).to_ss()


def table(name: str, systems: list[signal.StateSpace], rho: list[float]) -> ControllerTable:
    """ControllerTable (design schema) from one state-space system per rho entry."""
    return ControllerTable(
        name,
        1.0,
        rho,
        *(
            [s.A for s in systems],
            [s.B for s in systems],
            [s.C for s in systems],
            [s.D for s in systems],
        ),
    )


def lpv_systems() -> list[signal.StateSpace]:
    """Three different 1-state controllers for the ρ table (gain and pole change with ρ)."""
    base = lead_lag()
    return [
        signal.StateSpace(base.A * f, base.B, base.C * g, base.D * g)
        for f, g in ((1.0, 1.0), (1.5, 0.5), (2.0, 0.25))
    ]


def write_controllers(folder: Path, lpv: bool = True) -> Path:
    """Write hinf_slewing.json (order 1), hinf_pointing.json (order 2), lpv.json (3 entries)."""
    table("hinf_slewing", [lead_lag()], [0.0]).write(folder / "hinf_slewing.json")
    table("hinf_pointing", [lead_lag_lag()], [0.0]).write(folder / "hinf_pointing.json")
    if lpv:
        table("lpv", lpv_systems(), LPV_RHO).write(folder / "lpv.json")
    return folder


class Fmu(Instance):
    """One FMU instance driven through fmpy's FMI 2.0 API; every log message (status, text)
    collected in .messages (cosim.fmi.Instance)."""

    def __init__(self, path: Path, instance_name: str = "instance") -> None:
        super().__init__(path, instance_name, min_status=0, kept=None)
        self.md, self.vars = self.description, self.variables

    def init(self, t0: float = 0.0, **start: float) -> Fmu:
        """setupExperiment, set start values, enter and exit initialization mode."""
        self.fmu.setupExperiment(startTime=t0)
        self.set(**start)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def set(self, **values: float | bool | int) -> None:
        for name, value in values.items():
            self.set_value(name, value)

    def get(self, name: str) -> float:
        v = self.vars[name]
        getter = {
            "Real": self.fmu.getReal,
            "Boolean": self.fmu.getBoolean,
            "Integer": self.fmu.getInteger,
        }[v.type]
        return getter([v.valueReference])[0]

    def call(self, method: str, *args: object) -> int:
        """An fmpy FMU2Slave method; returns the FMI status (0 ok, 2 discard, 3 error, ...)."""
        try:
            getattr(self.fmu, method)(*args)
        except FMICallException as exc:
            return exc.status
        return 0

    def get_real_status(self, vrs: list[int]) -> tuple[int, list[float]]:
        """fmi2GetReal without fmpy's status check: (status, values)."""
        refs, values = (fmi2ValueReference * len(vrs))(*vrs), (fmi2Real * len(vrs))()
        status = self.fmu.dll.fmi2GetReal(self.fmu.component, refs, len(vrs), values)
        return status, list(values)

    def step(self, t: float, h: float) -> int:
        """fmi2DoStep; returns the FMI status (0 ok, 2 discard, ...)."""
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException as exc:
            return exc.status
        return 0

    def errors(self) -> list[str]:
        """Messages logged with status error or worse."""
        return [m for s, m in self.messages if s >= 3]

    def close(self) -> None:
        self.call("terminate")  # (refused by a native FMU a test already terminated)
        self.free()


def ecos_available() -> bool:
    try:
        import ecospy  # noqa: F401
    except (ImportError, OSError):  # OSError: libtbb12 missing (see .ci/setup)
        return False
    return True


OK, DISCARD, ERROR = 0, 2, 3  # fmi2Status
REFUSED_STEP = {"pythonfmu": DISCARD, "native": ERROR}
"""Status of a doStep illegal in the current phase: pythonfmu 0.7 cannot return fmi2Error (see
the runtime's pythonfmu_fixes), the native FMUs do."""
REFUSED_CALL = {"pythonfmu": OK, "native": ERROR}
"""Status of any other refused call (illegal in the phase, invalid value reference, setting an
output or a fixed parameter after initialization): fmi2OK with a logged error for pythonfmu."""


RAMPS = ("paper_ramp_nominal", "paper_ramp_1p6")
REL_TOL = 1e-9
"""Allowed |importer − fmpy| relative to the reference signal's range. Both importers run the
same FMU code on the same doubles; the only difference is the communication time: ecos passes
t_k+1 = t_k + h (accumulated, ~1e-12 s off after 6000 steps), the fmpy runs k·h. One step of
timing difference (Gauss-Seidel vs Jacobi) is ~1e-3 of the range. Measured (ecospy 0.7.2, both
ramps, lpv and hinf_pointing): ecos within 6.9e-12 of the range (τ_applied), fmpy.simulate_fmu
on the cross-check package within 2.5e-14; the limit is 145× the worst."""
LIBCOSIM_REL_TOL = 1e-11
"""Allowed |libcosim − fmpy Jacobi| relative to the reference signal's range: round-off only.
libcosim keeps time in integer nanoseconds and hands the FMUs t_k = k·h converted to a double
and the step t_k+1 − t_k of those doubles: h off by up to one ulp of t (1.1e-13 s at 600 s,
~1e-12 of h) on every step; the deviations this makes are ≤ 1e-12 of the range (largest for
τ_applied, 9e-13 on the nominal ramp), and the limit leaves a factor 10. A real difference is
far larger: one step of timing (Gauss-Seidel vs Jacobi, or a signal recorded one communication
point off) is ~1e-3 of the range."""
ECOS_CSV_RESOLUTION = 5e-7
"""Half a unit of the 6th decimal: the ecos command line prints values with std::to_string."""


needs_ecos = pytest.mark.skipif(not ecos_available(), reason="ecospy or libtbb12 missing")


def libcosim_available() -> bool:
    try:
        import libcosimpy.CosimExecution  # noqa: F401  (loads the bundled libcosimc.so)
    except (ImportError, OSError):
        return False
    return True


needs_libcosim = pytest.mark.skipif(
    not libcosim_available(), reason="libcosimpy cannot be imported (pip install libcosimpy)"
)


@functools.cache
def scenario(name: str) -> Scenario:
    """A shipped scenario by name."""
    return load_scenario(SCENARIO_DIR / f"{name}.toml")


@functools.cache
def jacobi(fmus: Path, name: str, controller: str) -> Trajectory:
    """The fmpy run of `controller` in scenario `name` with the FMUs in the folder `fmus`,
    Jacobi order (cached per process)."""
    with CoSimulation(fmus) as sim:
        return sim.run(scenario(name), controller, order="jacobi")


def rows(traj: Trajectory, start: int, stop: int | None = None) -> Trajectory:
    """Rows start..stop−1 of a trajectory."""
    return Trajectory(*traj.as_array()[start:stop].T.copy())


def limit(reference: Trajectory, name: str, extra: float = 0.0, rel_tol: float = REL_TOL) -> float:
    """Allowed deviation of signal `name` [SI]: rel_tol of its range (plus `extra`)."""
    y = getattr(reference, name)
    return rel_tol * float(np.ptp(y)) + extra


def assert_agree(
    agreement: dict[str, SignalAgreement],
    reference: Trajectory,
    resolution: float = 0.0,
    rel_tol: float = REL_TOL,
) -> None:
    """Every deviation within `limit` (rel_tol of the range + `resolution`, the rounding of a
    printed result) and no sample outside fmpy's epsilon band, for the signals whose band
    (±10 % of the range) is wider than the rounding (else rounding alone puts samples outside
    it)."""
    assert set(agreement) == set(SIGNALS)
    for name, a in agreement.items():
        allowed = limit(reference, name, resolution, rel_tol)
        assert a.max_abs <= allowed, f"{name}: max |Δ| = {a.max_abs:.3g} > {allowed:.3g}"
        if 0.1 * np.ptp(getattr(reference, name)) > 2 * resolution:
            assert a.outliers == 0.0, f"{name}: {a.outliers:.1%} outside the epsilon band"
