"""The `maglev-lpv` command line: one sub-command per pipeline stage, over the Python API.

design → controllers/*.json → build-fmus → fmus/*.fmu → simulate → runs/*.csv, metrics.json
`paper` runs the whole chain and writes report.md; `campaign` runs many samples on Dask.
"""

from __future__ import annotations

import argparse
import logging
import math
import shutil
import signal
import sys
import threading
from pathlib import Path

from maglev_lpv.design.settings import BASES, PAPER_DESIGN, STRUCTURES
from maglev_lpv.fmu_src.native.compiler import PLATFORMS

from .errors import Interrupted, MaglevError
from .interface import FMU_KINDS
from .outputs import output_file, output_folder

log = logging.getLogger("maglev_lpv")


def _design(args: argparse.Namespace) -> int:
    from .api import design_controllers

    with output_folder(Path(args.out), keep=True) as tmp:
        for own in ("controllers", "design"):  # this command's outputs: none of them kept
            shutil.rmtree(tmp / own, ignore_errors=True)
        d = design_controllers(
            nu=math.radians(args.nu), grid=args.grid, structure=args.structure, basis=args.basis
        )
        d.write(tmp)
    return 0


def _build_fmus(args: argparse.Namespace) -> int:
    from .api import build_fmus

    build_fmus(Path(args.controllers), Path(args.out), kind=args.kind, platforms=args.platform)
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from maglev_lpv.cosim.run import check_fmus, read_metrics, write_runs
    from maglev_lpv.cosim.scenario import resolve_scenario

    from .api import simulate

    scenario = resolve_scenario(args.scenario)
    fmus = Path(args.fmus)
    check_fmus(fmus, scenario.controllers)
    with output_folder(Path(args.out), inputs=[fmus], keep=True) as tmp:
        read_metrics(tmp)  # a corrupt metrics.json is found before the runs, not after
        log.info("scenario %s: %s", scenario.name, scenario.description)
        write_runs(simulate(scenario, fmus, kind=args.kind), tmp)
    return 0


def _paper(args: argparse.Namespace) -> int:
    from .paper.job import run_paper

    with output_folder(Path(args.out)) as tmp:
        run_paper(tmp, label=str(args.out), kind=args.kind)
    return 0


def _campaign(args: argparse.Namespace) -> int:
    from .api import run_campaign

    run_campaign(
        args.campaign,
        Path(args.fmus),
        Path(args.out),
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.quiet,
    )
    return 0


def _export_ssp(args: argparse.Namespace) -> int:
    from maglev_lpv.cosim.scenario import resolve_scenario
    from maglev_lpv.cosim.ssp import export_ssp

    scenario = resolve_scenario(args.scenario)
    with output_file(Path(args.out), inputs=[Path(args.fmus)]) as tmp:
        export_ssp(scenario, Path(args.fmus), tmp, args.controller)
    log.info("wrote %s", args.out)
    return 0


def _export_crosscheck(args: argparse.Namespace) -> int:
    from maglev_lpv.cosim.crosscheck import DEFAULT_SCENARIO, export_crosscheck

    scenario = Path(args.scenario) if args.scenario else DEFAULT_SCENARIO
    with output_folder(Path(args.out), inputs=[Path(args.fmus)]) as tmp:
        folders = export_crosscheck(Path(args.fmus), tmp, scenario)
    log.info("wrote %d cross-check model folders under %s", len(folders), args.out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Argument parser with every sub-command (defaults from design.settings.PAPER_DESIGN)."""
    p = argparse.ArgumentParser(prog="maglev-lpv", description=__doc__.splitlines()[0])
    verbosity = p.add_mutually_exclusive_group()
    verbosity.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    verbosity.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="also the solver details (SDP sizes, Clarabel status, checks)",
    )
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("design", help="synthesize the H∞ and LPV controllers, write artifacts")
    d.add_argument("--out", required=True, help="output folder (controllers/, design/)")
    d.add_argument(
        "--nu",
        type=float,
        default=PAPER_DESIGN.nu_deg_s,
        help="LPV rate bound |ρ̇| ≤ ν [deg/s] (default %(default)g, the paper's)",
    )
    d.add_argument(
        "--grid",
        type=int,
        default=PAPER_DESIGN.grid_points,
        help="LPV synthesis grid points over ρ (default %(default)s)",
    )
    d.add_argument(
        "--structure",
        choices=STRUCTURES,
        default=PAPER_DESIGN.structure,
        help="LPV storage functions: 'both' vary (controller built at ρ̇ = 0, proven by the "
        "closed-loop certificate) or X or Y constant (ρ̇-free within the synthesis LMIs)",
    )
    d.add_argument(
        "--basis",
        choices=tuple(BASES),
        default=PAPER_DESIGN.basis,
        help="LPV storage functions' basis: 'paper' {1, r², r⁴} (default), 'quartic' "
        "{1, r, r², r³, r⁴} (r = ρ/ρ_a) or 'sigma' {1, σ, σ²} (σ: the weights' tanh blend); a "
        "design that fails its certificate is refused with the numbers",
    )
    d.set_defaults(func=_design)

    b = sub.add_parser("build-fmus", help="package plant, controllers and reference as FMUs")
    b.add_argument("--controllers", required=True, help="folder with the controller JSON files")
    b.add_argument("--out", required=True, help="output folder for the .fmu files")
    b.add_argument(
        "--kind",
        choices=FMU_KINDS,
        default="pythonfmu",
        help="pythonfmu (default) or native (C, for Simulink, OpenModelica, real-time targets)",
    )
    b.add_argument(
        "--platform",
        action="append",
        choices=PLATFORMS,
        help="native only, repeatable: the binaries to build (default: every platform whose "
        "compiler is available: linux64 with gcc/cc, win64 and darwin64 with Zig)",
    )
    b.set_defaults(func=_build_fmus)

    s = sub.add_parser("simulate", help="run a scenario through the FMUs")
    s.add_argument("scenario", help="scenario TOML file or the name of a shipped scenario")
    s.add_argument("--fmus", required=True, help="folder with the .fmu files")
    s.add_argument("--out", required=True, help="output folder (CSV per run, metrics.json)")
    s.add_argument(
        "--kind", choices=FMU_KINDS, help="the FMU kind --fmus must hold (default: either)"
    )
    s.set_defaults(func=_simulate)

    c = sub.add_parser(
        "campaign", help="a robustness campaign (Monte Carlo / grid) on Dask, report.md"
    )
    c.add_argument("campaign", help="campaign TOML file or the name of a shipped campaign")
    c.add_argument("--fmus", required=True, help="folder with the .fmu files")
    c.add_argument(
        "--out", required=True, help="output folder (results.parquet, report.md, figures)"
    )
    c.add_argument(
        "--scheduler",
        default=None,
        help="address of a running Dask scheduler, tcp://host:port (default: a local cluster)",
    )
    c.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes of the local cluster (default: one per CPU)",
    )
    c.set_defaults(func=_campaign)

    e = sub.add_parser("export-ssp", help="write one closed loop of a scenario as an SSP 1.0 file")
    e.add_argument("scenario", help="scenario TOML file or shipped scenario name")
    e.add_argument("--fmus", required=True, help="folder with the .fmu files")
    e.add_argument("--out", required=True, help="SSP file to write (e.g. closed_loop.ssp)")
    e.add_argument(
        "--controller",
        default=None,
        help="lpv, hinf_pointing, hinf_slewing or switching (default: the "
        "scenario's first controller)",
    )
    e.set_defaults(func=_export_ssp)

    x = sub.add_parser("export-crosscheck", help="FMI Cross-Check folders with reference results")
    x.add_argument("--fmus", required=True, help="folder with the .fmu files")
    x.add_argument("--out", required=True, help="output folder (fmus/2.0/cs/<platform>/...)")
    x.add_argument(
        "--scenario",
        default=None,
        help="scenario TOML file for the inputs (default: paper_ramp_nominal)",
    )
    x.set_defaults(func=_export_crosscheck)

    r = sub.add_parser("paper", help="design + FMUs + the paper's scenarios, report.md")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument(
        "--kind", choices=FMU_KINDS, default="pythonfmu", help="the FMUs to build and run"
    )
    r.set_defaults(func=_paper)
    return p


def configure_logging(quiet: bool = False, verbose: bool = False) -> logging.Handler:
    """Progress lines on stderr: INFO by default, WARNING with quiet, DEBUG with verbose.

    Returns the handler, which the caller removes again (main does, so that calling main from
    Python leaves the logging set-up as it was)."""
    level = logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.setLevel(level)
    log.addHandler(handler)
    log.setLevel(level)
    return handler


def _terminated(signum: int, frame: object) -> None:
    """SIGTERM handler of main: stop like Ctrl-C (the master defers it while FMUs run)."""
    raise Interrupted(signum, "terminated")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `maglev-lpv` console script.

    Bad input and failed solves end with their message on stderr and exit code 2, not a traceback.
    Ctrl-C (SIGINT) and SIGTERM end with a one-line message and exit code 130 / 143 (128 +
    signal), after the FMU instances are freed.
    """
    args = build_parser().parse_args(argv)
    level = log.level
    handler = configure_logging(args.quiet, args.verbose)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    try:
        return int(args.func(args))
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", None) or signal.SIGINT
        detail = f": {exc}" if str(exc) else ""
        name = signal.Signals(signum).name
        print(f"maglev-lpv {args.command}: stopped by {name}{detail}", file=sys.stderr)
        return 128 + signum
    except (MaglevError, FileNotFoundError) as exc:
        print(f"maglev-lpv {args.command}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)
        log.removeHandler(handler)
        log.setLevel(level)


if __name__ == "__main__":
    sys.exit(main())
