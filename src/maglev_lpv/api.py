"""The Python API: design → FMUs → simulation → metrics in four calls (re-exported by the package).

The heavy modules (cvxpy, control, fmpy, pythonfmu) are imported when a function is first called.
"""

from __future__ import annotations

import logging
import math
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from maglev_lpv.design.settings import PAPER_DESIGN, BasisName, DesignSettings, Structure

from .errors import FmuError, ParameterError, ScenarioError
from .extras import require
from .interface import CONTROLLER_FMUS, FMU_KINDS
from .outputs import output_folder

if TYPE_CHECKING:
    from maglev_lpv.cosim.run import Run
    from maglev_lpv.cosim.scenario import Scenario
    from maglev_lpv.design.pipeline import Design
    from maglev_lpv.design.plant import MagLevPlant
    from maglev_lpv.design.weights import ScheduledWeights

    from .campaign.job import CampaignResult

log = logging.getLogger(__name__)


def design_controllers(
    plant: MagLevPlant | None = None,
    weights: ScheduledWeights | None = None,
    nu: float = PAPER_DESIGN.nu,
    grid: int = PAPER_DESIGN.grid_points,
    structure: Structure = PAPER_DESIGN.structure,
    backoff: float = PAPER_DESIGN.backoff,
    lpv: bool = True,
    basis: BasisName = PAPER_DESIGN.basis,
) -> Design:
    """Design the pointing and slewing H∞ controllers and the certified LPV controller.

    No file is written; ``Design.write(out)`` writes the artifacts that ``maglev-lpv design``
    writes.

    Parameters
    ----------
    plant : MagLevPlant, optional
        The plant constants (SI); default the nominal MagLev testbed.
    weights : ScheduledWeights, optional
        The parameter-varying weights; default the paper's, for the plant's τ_max.
    nu : float
        Rate bound |ρ̇| ≤ ν of the LPV synthesis and certificate [rad/s]; the paper's 0.1 °/s.
    grid : int
        LPV synthesis grid points over [ρ_p, ρ_a] (the paper: 20).
    structure : {"both", "X_const", "Y_const"}
        Which storage functions vary with ρ (see ``maglev_lpv.design.lmi``).
    backoff : float
        The LPV controller is built at γ = backoff·γ_opt.
    lpv : bool
        False skips the LPV synthesis (LTI controllers only).
    basis : {"paper", "quartic", "sigma"}
        The LPV storage functions' basis: the paper's {1, r², r⁴} or the full quartic
        {1, r, r², r³, r⁴} in r = ρ/ρ_a, or {1, σ, σ²} in the weights' tanh blend σ(ρ)
        (``maglev_lpv.design.settings.BASES``).

    Returns
    -------
    Design
        ``controllers`` ({"hinf_pointing", "hinf_slewing", "lpv"} → ControllerTable),
        ``statespace(name, rho)`` (a ``control.StateSpace``), ``lti`` (γ, slycot reference,
        margins), ``lpv`` (synthesis, certificate, dense checks), ``summary()``, ``write(out)``.

    Raises
    ------
    ParameterError
        A setting is out of range (the message names it and the allowed range).
    SynthesisError
        An SDP failed (solver status), a solution did not verify, or the LPV controller failed
        its certificate or dense checks (then no LPV controller is returned at all).

    Examples
    --------
    ``d`` is the paper's design, ``m.design_controllers()`` as in the package's example:

    >>> K = d.statespace("lpv", rho=0.5)   # control.StateSpace, e [rad] → τ_cmd [N·m], at ρ [rad]
    >>> K.ninputs, K.noutputs
    (1, 1)
    >>> round(d.lpv.design.gamma_opt, 2)      # the LPV γ_opt (paper's weights and storage basis)
    1.81
    >>> d.lpv.certificate.gamma <= 1.05 * d.lpv.design.gamma   # the proved induced-L2 bound
    True
    >>> lti = m.design_controllers(lpv=False)   # the two H∞ controllers only
    >>> sorted(lti.controllers)
    ['hinf_pointing', 'hinf_slewing']
    >>> m.design_controllers(grid=1)
    Traceback (most recent call last):
        ...
    maglev_lpv.errors.ParameterError: grid = 1 is invalid: allowed an integer >= 2
    """
    from maglev_lpv.design.pipeline import run_design

    for name, value in (("nu", nu), ("backoff", backoff)):
        ok = isinstance(value, int | float) and math.isfinite(value)
        if not ok:
            raise ParameterError(f"{name} = {value!r} is invalid: allowed a finite number")
    if not (isinstance(grid, int) and grid >= 2):
        raise ParameterError(f"grid = {grid!r} is invalid: allowed an integer >= 2")
    settings = DesignSettings(
        nu=float(nu), grid_points=grid, structure=structure, backoff=float(backoff), basis=basis
    )
    return run_design(plant, weights, settings, lpv=lpv)


def build_fmus(
    design_or_controllers: Design | str | Path,
    out: str | Path,
    kind: str = "pythonfmu",
    platforms: Iterable[str] | None = None,
) -> dict[str, Path]:
    """Build the six FMI 2.0 co-simulation FMUs into the folder `out`.

    Parameters
    ----------
    design_or_controllers : Design or path
        A ``Design`` or the folder of controller JSON files (``maglev-lpv design --out D``
        writes them to ``D/controllers``).
    out : path
        Output folder; one ``<Model>.fmu`` per model. It is replaced as a whole, and only when
        every FMU has been built (a failed build leaves the previous folder as it was).
    kind : {"pythonfmu", "native"}
        pythonfmu (default): the Python runtime in an embedded interpreter. native: the same
        FMUs in C with their sources (linux64 binaries with the system C compiler, win64 and
        darwin64 with Zig if installed: ``pip install maglev-lpv[native]``); no Python needed
        by the importer.
    platforms : iterable of {"linux64", "win64", "darwin64"}, optional
        native only: the binaries to build (each must have its compiler); default every
        platform whose compiler is available, the others skipped with a message.

    Returns
    -------
    dict
        Model name (MagLevPlant, LpvController, HinfPointingController, HinfSlewingController,
        SwitchingController, SlewReference) → path of its .fmu file.

    Examples
    --------
    >>> fmus = m.build_fmus(d, "fmus")      # d: the design, as in design_controllers
    >>> sorted(fmus)  # doctest: +NORMALIZE_WHITESPACE
    ['HinfPointingController', 'HinfSlewingController', 'LpvController', 'MagLevPlant',
     'SlewReference', 'SwitchingController']
    >>> fmus["LpvController"].name
    'LpvController.fmu'
    """
    from maglev_lpv.design.pipeline import Design
    from maglev_lpv.fmu_src.build import build_fmus as build

    if platforms is not None and kind != "native":
        raise ParameterError(f"platforms are for kind 'native' only, got kind {kind!r}")
    if platforms is not None:
        from maglev_lpv.fmu_src.native.compiler import toolchain

        for p in platforms:  # a platform asked for by name: its compiler before any work
            if not toolchain(p).available:
                require("native", f"native {p} binaries")
    with tempfile.TemporaryDirectory(prefix="maglev_controllers_") as tmp:
        if isinstance(design_or_controllers, Design):
            for name, table in design_or_controllers.controllers.items():
                table.write(Path(tmp) / f"{name}.json")
            controllers = Path(tmp)
        else:
            controllers = Path(design_or_controllers)
        with output_folder(Path(out), inputs=[controllers]) as new:
            built = build(controllers, new, kind=kind, platforms=platforms)
    return {name: Path(out) / path.name for name, path in built.items()}


def _fmu_folder(fmus: str | Path | Mapping[str, Path]) -> Path:
    if isinstance(fmus, Mapping):
        folders = {Path(p).parent for p in fmus.values()}
        if len(folders) != 1:
            raise FmuError(f"fmus: the FMUs must be in one folder, got {sorted(map(str, folders))}")
        return folders.pop()
    return Path(fmus)


def simulate(
    scenario: Scenario | str | Path,
    fmus: str | Path | Mapping[str, Path],
    controllers: Iterable[str] | None = None,
    kind: str | None = None,
    **overrides: object,
) -> list[Run]:
    """Run a scenario's closed loops through the FMUs with the fmpy master (Gauss-Seidel).

    Parameters
    ----------
    scenario : Scenario, str or path
        A ``Scenario``, the name of a shipped scenario (see ``scenarios()``) or a TOML file.
    fmus : path or dict
        The folder with the .fmu files, or the dict that ``build_fmus`` returns.
    controllers : list of str, optional
        Controllers to run (lpv, hinf_pointing, hinf_slewing, switching); default the
        scenario's.
    kind : {"pythonfmu", "native"}, optional
        The FMU kind the folder must hold (FmuError otherwise); default: whichever it holds.
        Each run's provenance records the kind.
    **overrides
        Scenario-file keys to change, validated like the file: ``stop_time_s``, ``step_s``,
        ``plant={"disturbance_scale": 1.6}``, ``reference={...}``,
        ``controller_parameters={...}``.

    Returns
    -------
    list of Run
        Per controller: ``trajectory`` (numpy arrays ``time``, ``theta_ref``, ``theta``,
        ``omega``, ``tau_cmd``, ``tau_applied``, ``tau_dist``, ``rho``; SI units) and
        ``metrics`` (times in s, angles in deg).

    Examples
    --------
    The 10° slew, shortened to 200 s, with the FMUs of ``build_fmus``:

    >>> runs = m.simulate("small_slew_10deg", fmus, ["lpv", "hinf_slewing"], stop_time_s=200)
    >>> [(r.controller, r.metrics["t_settle_1deg_s"] is not None) for r in runs]
    [('lpv', True), ('hinf_slewing', False)]
    >>> t = runs[0].trajectory                 # SI units: s, rad
    >>> float(t.time[-1]), t.theta.shape
    (200.0, (2001,))
    """
    from maglev_lpv.cosim.master import CoSimulation
    from maglev_lpv.cosim.run import run_scenario
    from maglev_lpv.cosim.scenario import resolve_scenario

    sc = resolve_scenario(scenario)
    if overrides:
        sc = sc.with_overrides(**overrides)
    chosen = sc.controllers if controllers is None else tuple(controllers)
    allowed = ", ".join(CONTROLLER_FMUS)
    if not chosen or len(set(chosen)) < len(chosen) or not set(chosen) <= set(CONTROLLER_FMUS):
        raise ScenarioError(
            f"controllers = {list(chosen)!r} is invalid: allowed each of {allowed} at most once"
        )
    if kind is not None and kind not in FMU_KINDS:
        raise FmuError(f"kind {kind!r} is invalid: allowed {', '.join(FMU_KINDS)}")
    folder = _fmu_folder(fmus)
    with CoSimulation(folder) as sim:
        for c in chosen if kind else ():
            if (found := sim.kind(c)) != kind:
                raise FmuError(
                    f"{folder}: the FMUs of {c} are {found}, not {kind} "
                    f"(build them with `maglev-lpv build-fmus --kind {kind}`)"
                )
        return run_scenario(sc, sim, chosen)


def scenarios() -> list[str]:
    """Names of the shipped scenarios, for ``simulate``.

    Examples
    --------
    >>> "paper_ramp_nominal" in m.scenarios()
    True
    """
    from maglev_lpv.cosim.scenario import scenario_names

    return scenario_names()


def run_campaign(
    campaign: str | Path,
    fmus: str | Path | Mapping[str, Path],
    out: str | Path,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
) -> CampaignResult:
    """Run a robustness campaign (Monte Carlo and/or grid) on Dask: every (sample, controller)
    run is one task.

    Parameters
    ----------
    campaign : str or path
        A campaign TOML file (see ``maglev_lpv.campaign.spec``) or the name of a shipped one
        (see ``campaigns()``).
    fmus : path or dict
        The folder with the .fmu files (any kind: pythonfmu or native), or ``build_fmus``' dict.
    out : path
        Output folder: results.parquet (one row per run), report.md and figures once every run
        is done. A rerun into it skips the finished runs.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:port``); default a LocalCluster.
    workers : int, optional
        Worker processes of the LocalCluster (default one per CPU).
    progress : bool
        A progress bar on stderr (runs done, failures, rate, time left).

    Returns
    -------
    CampaignResult
        ``table`` (pyarrow.Table of the finished runs), ``report`` (report.md or None),
        ``total``, ``ran``, ``failed``, ``complete``.

    Raises
    ------
    MissingExtraError
        The extra ``campaign`` (dask, distributed, pyarrow, tqdm) is not installed.
    CampaignError
        The campaign file, one of its samples or the output folder is invalid (the message
        names the key), before any run. A failing run is a row, not an exception.

    Examples
    --------
    A small campaign (the shipped ones run 168 and 800 simulations): the 10° slew, shortened,
    at two disturbance scales, with the FMUs of ``build_fmus``:

    >>> from pathlib import Path
    >>> spec = Path("short.toml")
    >>> _ = spec.write_text('''
    ... scenario = "small_slew_10deg"
    ... controllers = ["lpv", "hinf_pointing"]
    ... [overrides]
    ... stop_time_s = 200.0
    ... [parameters]
    ... plant.disturbance_scale = { grid = [0.0, 1.6] }
    ... ''')
    >>> res = m.run_campaign(spec, fmus, "campaign", workers=1)
    >>> res.total, res.ran, res.failed, res.complete, res.report.name
    (4, 4, 0, True, 'report.md')
    >>> m.run_campaign(spec, fmus, "campaign", workers=1).ran   # done: nothing to run again
    0
    """
    require("campaign", "campaigns")
    from .campaign import job

    return job.run_campaign(campaign, _fmu_folder(fmus), Path(out), scheduler, workers, progress)


def campaigns() -> list[str]:
    """Names of the shipped campaigns, for ``run_campaign``.

    Examples
    --------
    >>> "paper_robustness" in m.campaigns()
    True
    """
    from .campaign.spec import campaign_names

    return campaign_names()
