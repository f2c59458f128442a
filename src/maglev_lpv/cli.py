"""The `maglev-lpv` command line: one sub-command per pipeline stage, over the Python API.

design → controllers/*.json → build-fmus → fmus/*.fmu → simulate → runs/*.csv, metrics.json
`paper` runs the whole chain and writes report.md; `campaign` runs many samples on Dask.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import errno
import logging
import math
import os
import shutil
import signal
import sys
import threading
from pathlib import Path

from maglev_lpv.design.designfile import design_names
from maglev_lpv.design.settings import BASES, PAPER_DESIGN, STRUCTURES
from maglev_lpv.fmu_src.native.compiler import PLATFORMS

from .errors import Interrupted, MaglevError
from .interface import FMU_KINDS
from .outputs import output_file, output_folder

log = logging.getLogger("maglev_lpv")


def _design(args: argparse.Namespace) -> int:
    from maglev_lpv.design.spec import load_design

    from .api import design_controllers

    spec = load_design(args.design)  # the whole file checked before any output or solve
    with output_folder(Path(args.out), keep=True) as tmp:
        for own in ("controllers", "design"):  # this command's outputs: none of them kept
            shutil.rmtree(tmp / own, ignore_errors=True)
        nu = None if args.nu is None else math.radians(args.nu)
        d = design_controllers(
            nu=nu, grid=args.grid, structure=args.structure, basis=args.basis, design=spec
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
    from maglev_lpv.design.spec import load_design

    from .paper.job import run_paper

    spec = load_design(args.design)  # the whole file checked before any output or solve
    with output_folder(Path(args.out)) as tmp:
        run_paper(tmp, label=str(args.out), kind=args.kind, design=spec)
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


DESIGN_HELP = (
    "design file (TOML: plant, design points, schedule, synthesis, margin requirements; "
    f"docs/design-file.md) or the name of a shipped one ({', '.join(design_names())}); "
    "default: paper"
)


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
    d.add_argument("design", nargs="?", default=None, help=DESIGN_HELP)
    d.add_argument("--out", required=True, help="output folder (controllers/, design/)")
    d.add_argument(
        "--nu",
        type=float,
        default=None,
        help=f"LPV rate bound |ρ̇| ≤ ν [deg/s] instead of the design file's (the paper's: "
        f"{PAPER_DESIGN.nu_deg_s:g})",
    )
    d.add_argument(
        "--grid",
        type=int,
        default=None,
        help=f"LPV synthesis grid points over ρ instead of the design file's (the paper's: "
        f"{PAPER_DESIGN.grid_points})",
    )
    d.add_argument(
        "--structure",
        choices=STRUCTURES,
        default=None,
        help="LPV storage functions instead of the design file's: 'both' vary (controller "
        "built at ρ̇ = 0, proven by the closed-loop certificate) or X or Y constant (ρ̇-free "
        f"within the synthesis LMIs); the paper's: {PAPER_DESIGN.structure}",
    )
    d.add_argument(
        "--basis",
        choices=tuple(BASES),
        default=None,
        help="LPV storage functions' basis instead of the design file's: 'paper' {1, r², r⁴} "
        "(the paper's), 'quartic' {1, r, r², r³, r⁴} (r = ρ/ρ_a) or 'sigma' {1, σ, σ²} (σ: the "
        "weights' tanh blend); a design that fails its certificate is refused with the numbers",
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
    r.add_argument("--design", default=None, help=DESIGN_HELP)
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


def _importing(frame: object) -> bool:
    """Whether the Python stack from `frame` outwards runs an import."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


class _Stop:
    """What the program's signal handlers do: raise while the command works (the command stops
    and cleans up), print one line and exit at once after it (nothing left to clean up).

    A signal during an import is deferred until the import is done (an exception raised inside
    one, numpy's for instance, became an ImportError traceback): SIGALRM delivers it again
    every DEFER_S seconds."""

    command = "maglev-lpv"
    working = True
    deferred: int | None = None
    received: int | None = None  # the signal raised into the work (a library may rewrap it)
    DEFER_S = 0.05

    @classmethod
    def handler(cls, signum: int, frame: object) -> None:
        if not cls.working:
            cls.exit(signum, "after its work was done (the output is complete)")
        if _importing(frame):
            cls.deferred = signum
            signal.setitimer(signal.ITIMER_REAL, cls.DEFER_S)
            return
        cls.received = signum
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Interrupted(signum, "terminated")

    @classmethod
    def again(cls, signum: int, frame: object) -> None:
        """SIGALRM: deliver the deferred signal again."""
        deferred, cls.deferred = cls.deferred, None
        if deferred is not None:
            signal.raise_signal(deferred)

    @classmethod
    def exit(cls, signum: int, when: str) -> None:
        """One line on stderr and exit 128 + signum now (no interpreter teardown to break)."""
        name = signal.Signals(signum).name
        with contextlib.suppress(OSError, ValueError):
            sys.stdout.flush()
            print(f"{cls.command}: stopped by {name} {when}", file=sys.stderr, flush=True)
        os._exit(128 + signum)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def hold_signals() -> None:
    """Install the program's SIGINT/SIGTERM handlers (see _Stop): for the process, until it
    exits."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, _Stop.handler)
    signal.signal(signal.SIGALRM, _Stop.again)


def _os_failure(exc: BaseException) -> str | None:
    """ "no space left on device" and its kind (the disk or the quota is full, the file system
    is read-only) for an OSError or shutil.Error of writing; None for any other exception."""
    if isinstance(exc, shutil.Error):  # copytree: a list of (source, destination, reason)
        reasons = [e[2] for e in exc.args[0] if isinstance(e, tuple)] if exc.args else []
        return next((r.split("] ", 1)[-1] for r in reasons if "[Errno" in str(r)), None)
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS):
        return os.strerror(exc.errno)
    return None


def _ignore_from_here() -> None:
    """The program's last atexit hook: SIGINT/SIGTERM ignored for the interpreter's teardown
    (it resets a Python handler to the default, and a signal then killed the process; an
    ignored one it leaves alone), and SIGALRM's re-delivery of a signal deferred during an
    import cancelled (it killed the process by SIGALRM there); a signal still deferred ends it
    with its line. Until here _Stop.handler reports a signal with one line."""
    signal.setitimer(signal.ITIMER_REAL, 0)  # no deferred delivery into the teardown
    for signum in (*STOP_SIGNALS, signal.SIGALRM):
        signal.signal(signum, signal.SIG_IGN)
    if _Stop.deferred is not None:  # it came during an import at the very end
        _Stop.exit(_Stop.deferred, "as it exited")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `maglev-lpv` console script.

    Bad input and failed solves end with their message on stderr and exit code 2, not a traceback;
    a full disk (or quota, or a read-only file system) with one line naming the output and exit
    code 1, the previous output intact. Ctrl-C (SIGINT) and SIGTERM end with a one-line message
    and exit code 130 / 143 (128 + signal), after the FMU instances are freed. As the program
    (`argv` None) the signal handlers hold until the process exits: a signal after the work
    ends it at once with that line; called from Python (`argv` given) they are restored.
    """
    program = argv is None
    main_thread = threading.current_thread() is threading.main_thread()
    held = (*STOP_SIGNALS, signal.SIGALRM)
    previous = {s: signal.getsignal(s) for s in held} if main_thread else {}
    if main_thread:
        _Stop.working, _Stop.received = True, None
        hold_signals()
        if program:  # runs after the atexit hooks of what the command imported (LIFO)
            atexit.register(_ignore_from_here)
    try:
        args = build_parser().parse_args(argv)
        _Stop.command = f"maglev-lpv {args.command}"
        level = log.level
        handler = configure_logging(args.quiet, args.verbose)
        try:
            rc = int(args.func(args))
            _Stop.working = False
            return rc
        except KeyboardInterrupt as exc:
            _Stop.working = False
            signum = getattr(exc, "signum", None) or signal.SIGINT
            detail = f": {exc}" if str(exc) else ""
            name = signal.Signals(signum).name
            print(f"maglev-lpv {args.command}: stopped by {name}{detail}", file=sys.stderr)
            return 128 + signum
        except (MaglevError, FileNotFoundError) as exc:
            _Stop.working = False
            print(f"maglev-lpv {args.command}: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 2
        except (OSError, shutil.Error) as exc:
            _Stop.working = False
            reason = _os_failure(exc)
            if reason is None:
                raise
            out = getattr(args, "out", None)
            where = f" while writing {out}" if out else ""
            print(
                f"maglev-lpv {args.command}: {reason.lower()}{where} (the previous output is "
                "unchanged): free space and run it again",
                file=sys.stderr,
            )
            return 1
        except Exception as exc:
            _Stop.working = False
            signum = _Stop.received
            if signum is None:
                raise
            # the interrupt raised inside a library (an FMU's instantiation, for instance)
            # came back as that library's error: it is still the signal that stopped us
            name = signal.Signals(signum).name
            why = next(iter(str(exc).splitlines()), type(exc).__name__)
            print(f"maglev-lpv {args.command}: stopped by {name} ({why})", file=sys.stderr)
            return 128 + signum
        finally:
            _Stop.working = False
            log.removeHandler(handler)
            log.setLevel(level)
    except KeyboardInterrupt as exc:  # before the command started (parsing the arguments)
        _Stop.working = False
        signum = getattr(exc, "signum", None) or signal.SIGINT
        print(f"maglev-lpv: stopped by {signal.Signals(signum).name}", file=sys.stderr)
        return 128 + signum
    finally:
        if main_thread and not program:
            signal.setitimer(signal.ITIMER_REAL, 0)
            for signum, before in previous.items():
                signal.signal(signum, signal.SIG_DFL if before is None else before)
            deferred, _Stop.deferred = _Stop.deferred, None
            if deferred is not None:  # a signal deferred during an import: the caller's now
                signal.raise_signal(deferred)


if __name__ == "__main__":
    sys.exit(main())
