"""The Python API: design → FMUs → simulation → metrics in four calls (re-exported by the package).

The heavy modules (cvxpy, control, fmpy, pythonfmu) are imported when a function is first called.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from maglev_lpv.design.settings import BasisName, Structure

from .errors import FmuError, ParameterError, ScenarioError
from .extras import require
from .fields import is_finite_number, shown
from .interface import CONTROLLER_FMUS, FMU_KINDS
from .outputs import output_folder

if TYPE_CHECKING:
    from maglev_lpv.cosim.run import Run
    from maglev_lpv.cosim.scenario import Scenario
    from maglev_lpv.design.pipeline import Design
    from maglev_lpv.design.plant import MagLevPlant
    from maglev_lpv.design.spec import DesignSpec
    from maglev_lpv.design.weights import ScheduledWeights

    from .campaign.job import CampaignResult

log = logging.getLogger(__name__)

PATH = (str, os.PathLike)


def _check_type(name: str, value: object, types: tuple[type, ...], allowed: str) -> None:
    """ParameterError naming the argument and the allowed type unless `value` is one of
    `types` (a bool is not a number here)."""
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
        raise ParameterError(f"{name} = {shown(value)} is invalid: allowed {allowed}")


def _names(name: str, value: object) -> None:
    """A list of names, not a single str (a str would be taken letter by letter)."""
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        raise ParameterError(f"{name} = {shown(value)} is invalid: allowed a list of names")
    for v in value:
        _check_type(name, v, (str,), "a list of names (str)")


def design_controllers(
    plant: MagLevPlant | None = None,
    weights: ScheduledWeights | None = None,
    nu: float | None = None,
    grid: int | None = None,
    structure: Structure | None = None,
    backoff: float | None = None,
    lpv: bool = True,
    basis: BasisName | None = None,
    design: str | Path | DesignSpec | None = None,
) -> Design:
    """Design the pointing and slewing H∞ controllers and the certified LPV controller.

    No file is written; ``Design.write(out)`` writes the artifacts that ``maglev-lpv design``
    writes. Every default is the design file's (``design``; the paper's by default).

    Parameters
    ----------
    plant : MagLevPlant, optional
        The plant constants (SI) instead of the design file's.
    weights : ScheduledWeights, optional
        The parameter-varying weights instead of the design file's (those for ``plant``'s
        τ_max if a plant is given).
    nu : float, optional
        Rate bound |ρ̇| ≤ ν of the LPV synthesis and certificate [rad/s]; the paper's 0.1 °/s.
    grid : int, optional
        LPV synthesis grid points over [ρ_p, ρ_a] (the paper: 20).
    structure : {"both", "X_const", "Y_const"}, optional
        Which storage functions vary with ρ (see ``maglev_lpv.design.lmi``).
    backoff : float, optional
        The LPV controller is built at γ = backoff·γ_opt.
    lpv : bool
        False skips the LPV synthesis (LTI controllers only).
    basis : {"paper", "quartic", "sigma"}, optional
        The LPV storage functions' basis: the paper's {1, r², r⁴} or the full quartic
        {1, r, r², r³, r⁴} in r = ρ/ρ_a, or {1, σ, σ²} in the weights' tanh blend σ(ρ)
        (``maglev_lpv.design.settings.BASES``); default the design file's.
    design : path, str or DesignSpec, optional
        A design file (docs/design-file.md), the name of a shipped one ("paper",
        "6u_example") or a ``DesignSpec`` (``maglev_lpv.design.spec.load_design``); default the
        shipped paper.toml. It is checked completely before anything is solved, and it travels
        with the design (summary.json, controllers/design.toml, the FMUs, every run's
        provenance) unless ``plant`` or ``weights`` replace its own.

    Returns
    -------
    Design
        ``controllers`` ({"hinf_pointing", "hinf_slewing", "lpv"} → ControllerTable),
        ``statespace(name, rho)`` (a ``control.StateSpace``), ``lti`` (γ, slycot reference,
        margins), ``lpv`` (synthesis, certificate, dense checks), ``summary()``, ``write(out)``.

    Raises
    ------
    ParameterError
        A setting or a design file's key is out of range (the message names the file, the key
        and the allowed range).
    SynthesisError
        An SDP failed (the design point and the solver status), a solution did not verify, or
        the LPV controller failed its certificate or dense checks (then no LPV controller is
        returned at all).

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
    from maglev_lpv.design.plant import MagLevPlant
    from maglev_lpv.design.spec import load_design
    from maglev_lpv.design.weights import ScheduledWeights

    _check_type("plant", plant, (MagLevPlant, type(None)), "a MagLevPlant or None")
    _check_type("weights", weights, (ScheduledWeights, type(None)), "ScheduledWeights or None")
    _check_type("lpv", lpv, (bool,), "True or False")
    spec = load_design(design)
    for name, value in (("nu", nu), ("backoff", backoff)):
        if not (value is None or is_finite_number(value)):
            raise ParameterError(f"{name} = {shown(value)} is invalid: allowed a finite number")
    if not (grid is None or (isinstance(grid, int) and grid >= 2)):
        raise ParameterError(f"grid = {grid!r} is invalid: allowed an integer >= 2")
    given = {
        "nu": None if nu is None else float(nu),
        "grid_points": grid,
        "structure": structure,
        "backoff": None if backoff is None else float(backoff),
        "basis": basis,
    }
    changed = {k: v for k, v in given.items() if v is not None and v != getattr(spec.settings, k)}
    settings = dataclasses.replace(spec.settings, **changed)
    own = (plant is None or plant == spec.plant) and (weights is None or weights == spec.weights)
    if "nu" in changed:  # recorded in the file's unit
        changed["nu_deg_s"] = math.degrees(changed.pop("nu"))
    if weights is None:
        weights = spec.weights if plant is None else spec.weights_for(plant.tau_max)
    return run_design(
        spec.plant if plant is None else plant,
        weights,
        settings,
        lpv=lpv,
        design_file=spec.file if own else None,
        overrides=changed,
    )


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
        writes them to ``D/controllers``, with the design file as ``design.toml``). The plant
        FMU takes its parameters (J, τ_max, disturbance) from the design file, the paper's
        without one; every FMU carries the file in its ``resources/``.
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
    from maglev_lpv.design.designfile import DESIGN_FILE_NAME
    from maglev_lpv.fmu_src.build import build_fmus as build

    # a Design can exist only once its module is imported: building from a folder does not
    # import the design (and python-control with it, 1.3 s of `maglev-lpv build-fmus`)
    pipeline = sys.modules.get("maglev_lpv.design.pipeline")
    designs = () if pipeline is None else (pipeline.Design,)
    what = "a Design or a folder path"
    _check_type("design_or_controllers", design_or_controllers, (*designs, *PATH), what)
    _check_type("out", out, PATH, "a path (str or os.PathLike)")
    if kind not in FMU_KINDS:
        raise ParameterError(f"kind = {shown(kind)} is invalid: allowed {', '.join(FMU_KINDS)}")
    if platforms is not None:
        _names("platforms", platforms)
    if platforms is not None and kind != "native":
        raise ParameterError(f"platforms are for kind 'native' only, got kind {kind!r}")
    if platforms is not None:
        from maglev_lpv.fmu_src.native.compiler import toolchain

        for p in platforms:  # a platform asked for by name: its compiler before any work
            if not toolchain(p).available:
                require("native", f"native {p} binaries")
    with tempfile.TemporaryDirectory(prefix="maglev_controllers_") as tmp:
        if isinstance(design_or_controllers, designs):
            for name, table in design_or_controllers.controllers.items():
                table.write(Path(tmp) / f"{name}.json")
            if (f := design_or_controllers.design_file) is not None:  # the plant's parameters
                (Path(tmp) / DESIGN_FILE_NAME).write_text(f.text)
            controllers = Path(tmp)
        else:
            controllers = Path(design_or_controllers)
        with output_folder(Path(out), inputs=[controllers]) as new:
            built = build(controllers, new, kind=kind, platforms=platforms)
    return {name: Path(out) / path.name for name, path in built.items()}


def _fmu_folder(fmus: str | Path | Mapping[str, Path]) -> Path:
    _check_type("fmus", fmus, (*PATH, Mapping), "a folder path or build_fmus' dict")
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
    from maglev_lpv.cosim.run import check_fmus, run_scenario
    from maglev_lpv.cosim.scenario import Scenario, resolve_scenario

    _check_type("scenario", scenario, (Scenario, *PATH), "a Scenario, a shipped name or a path")
    if controllers is not None:
        _names("controllers", controllers)
    _check_type("kind", kind, (str, type(None)), f"{', '.join(FMU_KINDS)} or None")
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
    check_fmus(folder, chosen)  # before any FMU is loaded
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
    from .campaign.spec import Campaign

    _check_type("campaign", campaign, (Campaign, *PATH), "a Campaign, a shipped name or a path")
    _check_type("out", out, PATH, "a path (str or os.PathLike)")
    _check_type("scheduler", scheduler, (str, type(None)), "an address tcp://host:port or None")
    _check_type("workers", workers, (int, type(None)), "an integer >= 1 or None")
    _check_type("progress", progress, (bool,), "True or False")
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
