"""What the paper's storage basis costs: the LPV design with every other basis of
design.settings.BASES (each in a child process with one BLAS thread, beside the paper job's
other work), its certificate and checks (a basis that fails them is shown as "not certified",
never shipped), and its controller run on the paper's four ramps through native FMUs."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.run import Run, run_scenario
from maglev_lpv.cosim.scenario import SCENARIO_DIR, load_scenario
from maglev_lpv.design.background import Background
from maglev_lpv.design.plant import NOMINAL_PLANT
from maglev_lpv.design.settings import BASES, PAPER_DESIGN
from maglev_lpv.design.weights import paper_weights

from .numbers import RAMPS

log = logging.getLogger(__name__)

LPV_FMU = "LpvController"
OTHER_BASES = tuple(b for b in BASES if b != PAPER_DESIGN.basis)
"""The bases the paper job compares with the paper's (its design is the shipped one)."""


@dataclass
class BasisResult:
    """One basis: its design numbers (None where not computed), why it is not certified (None:
    certified) and its LPV runs of the paper's ramps by (case, direction)."""

    basis: str
    describe: str
    gamma_opt: float | None
    gamma: float | None
    certificate: float | None
    limit: float | None  # check_tolerance·γ: certificate and frozen norms must stay below
    min_pm_deg: float | None
    min_gm_db: float | None
    failure: str | None
    runs: dict[tuple[str, str], Run] = field(default_factory=dict)

    @property
    def certified(self) -> bool:
        return self.failure is None


@contextlib.contextmanager
def _quiet(logger: logging.Logger) -> Iterator[None]:
    """Only warnings and errors from `logger` for the time (in this process)."""
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def _basis(
    basis: str, frozen_gamma: list[float] | None, folder: Path, native_fmus: Path
) -> BasisResult:
    """The paper's LPV design with `basis` (its table in folder/controllers/lpv.json), its
    native FMUs in folder/fmus (native_fmus with this LpvController.fmu) and its runs of the
    paper's ramps; with one BLAS thread (its own process runs beside others)."""
    from threadpoolctl import threadpool_limits

    from maglev_lpv.design.lpv import check_failure, checked_lpv

    settings = dataclasses.replace(PAPER_DESIGN, basis=basis)
    # finish_bases logs the result; the steps would interleave with the caller's own log
    with threadpool_limits(1), _quiet(logging.getLogger("maglev_lpv")):
        frozen = None if frozen_gamma is None else np.asarray(frozen_gamma)
        # parallel=False: it runs beside the caller's work (in a child where it can fork)
        c = checked_lpv(NOMINAL_PLANT, paper_weights(), settings, frozen, parallel=False)
        c.table.write(folder / "controllers" / "lpv.json")
        fmus = folder / "fmus"
        shutil.rmtree(fmus, ignore_errors=True)
        shutil.copytree(native_fmus, fmus, ignore=shutil.ignore_patterns(f"{LPV_FMU}.fmu"))
        _lpv_fmu(folder / "controllers", fmus)
        ramps = {key: load_scenario(SCENARIO_DIR / f"{name}.toml") for key, name in RAMPS.items()}
        with CoSimulation(fmus) as sim:
            runs = {key: run_scenario(sc, sim, ["lpv"])[0] for key, sc in ramps.items()}
    d = c.design
    return BasisResult(
        basis,
        d.basis.describe(),
        d.gamma_opt,
        d.gamma,
        c.certificate.gamma,
        settings.check_tolerance * d.gamma,
        c.dense.min_pm_deg,
        c.dense.min_gm_db,
        check_failure(c, settings),
        runs,
    )


def shipped_result(summary: dict, runs: dict[tuple[str, str], Run]) -> BasisResult:
    """The shipped design's row (from the design summary) with its LPV runs of the ramps."""
    lpv = summary.get("lpv") or {}
    dense = lpv.get("dense_grid") or {}
    settings = summary.get("lpv_settings") or {}
    gamma = lpv.get("gamma")
    return BasisResult(
        settings.get("basis", PAPER_DESIGN.basis),
        lpv.get("basis", "—"),
        lpv.get("gamma_opt"),
        gamma,
        (lpv.get("certificate") or {}).get("induced_l2_bound"),
        None if gamma is None else PAPER_DESIGN.check_tolerance * gamma,
        dense.get("min_pm_deg"),
        dense.get("min_gm_db"),
        None,
        {key: runs[name, "lpv"] for key, name in RAMPS.items() if (name, "lpv") in runs},
    )


def _lpv_fmu(controllers: Path, fmus: Path) -> None:
    """Build the native LpvController.fmu (linux64) of controllers/ into fmus/."""
    from maglev_lpv.fmu_src.native.fmu import build_native_fmu, toolchains
    from maglev_lpv.fmu_src.specs import checked_specs

    spec = next(s for s in checked_specs(controllers) if s.name == LPV_FMU)
    build_native_fmu(spec, controllers, fmus, toolchains(["linux64"]))


Pending = dict[str, Background[BasisResult]]
"""The basis comparisons started by start_bases, by basis."""


def start_bases(
    out: Path,
    controllers: Path,
    native_fmus: Path | None,
    frozen_gamma: list[float] | None = None,
    bases: tuple[str, ...] = OTHER_BASES,
) -> Pending:
    """Start designing, checking and running the LPV controller of every basis in `bases` into
    out/<basis>/ (controllers/, fmus/: `native_fmus` with that basis' LpvController.fmu), each
    in a forked child process (design.background) while the caller goes on; the H∞
    controllers are those of `controllers`. frozen_gamma: the frozen LTI optima of the
    synthesis grid, if known. Nothing (logged) without native FMUs. finish_bases waits."""
    if bases and native_fmus is None:
        log.warning("storage bases not compared: no native FMUs to run them on")
        return {}
    folders = {b: Path(out) / b for b in bases}
    for folder in folders.values():
        (folder / "controllers").mkdir(parents=True, exist_ok=True)
        for name in ("hinf_pointing", "hinf_slewing"):
            shutil.copyfile(controllers / f"{name}.json", folder / "controllers" / f"{name}.json")
    return {
        b: Background(functools.partial(_basis, b, frozen_gamma, folders[b], native_fmus))
        for b in bases
    }


def finish_bases(pending: Pending) -> list[BasisResult]:
    """The results of start_bases, in its order of bases (each raises what its child raised)."""
    results = []
    for r in (job.result() for job in pending.values()):
        log.info(
            "basis %s: γ_opt %.4g, certificate %.4g (%s), min PM %.2f°",
            r.basis,
            r.gamma_opt,
            r.certificate,
            "certified" if r.certified else "not certified",
            r.min_pm_deg,
        )
        results.append(r)
    return results
