"""FMU lifecycle in a host process: several FMUs instantiated, stepped, reset, freed, process exit.

The host must exit with code 0 every time. The crash this guards against (SIGABRT "corrupted
double-linked list" / "free(): corrupted unsorted chunks" after the host's last output) was
intermittent: pythonfmu 0.7's binary, when still loaded at process exit, decrements a reference
count inside its freed interpreter-state block (see release_pythonfmu_state in the runtime's
pythonfmu_fixes).
Whether that write crashes depends on the malloc bin the block went to, so besides running the
pattern several times each child checks the cause itself: after everything else has run at
exit, no loaded pythonfmu binary may still hold its `pyState` pointer (it must be null before
the C exit handlers run, or the freed block gets written). The child does not import
maglev_lpv.fmu_src: the FMUs' own runtime must do it.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def fmus(built):
    """{model name: .fmu path} of the session's six FMUs."""
    return built.paths


RUNS = 8
STALE_EXIT = 17  # the child's exit code when a pythonfmu binary still holds its state at exit

CHILD = r"""
import atexit, ctypes, json, os, subprocess, sys
from pathlib import Path

paths, pystate = json.loads(sys.argv[1]), int(sys.argv[2])


class PhdrInfo(ctypes.Structure):
    _fields_ = [("addr", ctypes.c_void_p), ("name", ctypes.c_char_p),
                ("phdr", ctypes.c_void_p), ("phnum", ctypes.c_uint16)]


CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(PhdrInfo), ctypes.c_size_t,
                            ctypes.c_void_p)


def pythonfmu_libraries():
    found = []

    def collect(info, size, data):
        name = info.contents.name
        if name and name.endswith(b".so"):
            try:
                lib = ctypes.CDLL(os.fsdecode(name), mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            except OSError:
                return 0
            if hasattr(lib, "fmi2Instantiate") and hasattr(lib, "finalizePythonInterpreter"):
                found.append((os.fsdecode(name), info.contents.addr or 0))
        return 0

    ctypes.CDLL(None).dl_iterate_phdr(CALLBACK(collect), None)
    return found


def check_state_released():
    # registered before any FMU is loaded: runs after every other atexit callback
    stale = [name for name, base in pythonfmu_libraries()
             if any(ctypes.c_uint64.from_address(base + pystate + 8 * i).value for i in (0, 1))]
    if stale:
        print("pythonfmu state still held at exit:", stale, file=sys.stderr, flush=True)
        os._exit(STALE_EXIT)


atexit.register(check_state_released)

from maglev_lpv.cosim.master import CoSimulation
from maglev_lpv.cosim.scenario import Reference, Scenario

assert not [m for m in sys.modules if m.startswith("maglev_lpv.fmu_src")]
for session in range(2):  # instantiate, step, reset (second run of a controller), free; twice
    with CoSimulation(Path(paths)) as sim:
        for controller in ("lpv", "hinf_pointing", "switching", "lpv"):
            short = Scenario("short", (controller,), Reference(start_time=0.5, final=0.05),
                             stop_time=3.0, step=0.1)
            traj = sim.run(short, controller)
            assert traj.theta.shape == (31,)
print("done", flush=True)
""".replace("STALE_EXIT", str(STALE_EXIT))


def pystate_offset() -> int:
    """Offset of pythonfmu's static `(anonymous namespace)::pyState` in its binary (symtab)."""
    import pythonfmu

    binary = (
        Path(pythonfmu.__file__).parent
        / "resources"
        / "binaries"
        / "linux64"
        / "libpythonfmu-export.so"
    )
    if shutil.which("nm") is None or not binary.is_file():
        pytest.skip("needs nm and pythonfmu's linux64 binary")
    symbols = subprocess.run(
        ["nm", "-C", str(binary)], capture_output=True, text=True, check=True
    ).stdout
    for line in symbols.splitlines():
        if line.endswith(" (anonymous namespace)::pyState"):
            return int(line.split()[0], 16)
    pytest.skip("pythonfmu binary without the pyState symbol (not pythonfmu 0.7?)")


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux64 binaries only")
def test_host_process_exits_cleanly_every_time(fmus: dict[str, Path], tmp_path: Path) -> None:
    folder = tmp_path / "fmus"
    folder.mkdir()
    for path in fmus.values():
        shutil.copy(path, folder / path.name)
    args = [sys.executable, "-c", CHILD, json.dumps(str(folder)), str(pystate_offset())]
    root = Path(__file__).resolve().parent.parent
    failures = []
    for i in range(RUNS):
        run = subprocess.run(args, cwd=root, capture_output=True, text=True, timeout=120)
        if run.returncode != 0 or run.stdout.split() != ["done"]:
            failures.append(f"run {i}: exit code {run.returncode}: {run.stderr[-1500:]}")
    assert not failures, "\n".join(failures)
