"""The package's own metadata (version) and the environment that produced a result (the
numeric stack's versions, the BLAS numpy runs, the CPU, Python), for the FMUs, the cross-check
package and the provenance of every output."""

from __future__ import annotations

import functools
import os
import platform
from importlib.metadata import PackageNotFoundError, version

DISTRIBUTION = "maglev-lpv"

# The packages whose versions move γ, margins and metrics (solver outputs, floating-point
# kernels, the FMI importer and the FMU wrapper) and the campaign engine, in report order.
NUMERIC_STACK = (
    "numpy",
    "scipy",
    "cvxpy",
    "clarabel",
    "control",
    "slycot",
    "fmpy",
    "pythonfmu",
    "dask",
)


def package_version() -> str:
    """The installed maglev-lpv version ("0+unknown" when not installed)."""
    return distribution_version(DISTRIBUTION) or "0+unknown"


def distribution_version(name: str) -> str | None:
    """The installed version of distribution `name` (None when it is not installed)."""
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo; elsewhere what `platform` knows)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity where the OS has one, else all)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def blas() -> str:
    """The BLAS numpy calls, as the process loaded it: library, version, the kernel chosen for
    this CPU and the thread count (threadpoolctl), plus OPENBLAS_CORETYPE when set (it
    overrides the kernel and so changes round-off)."""
    import numpy  # noqa: F401  (loads numpy's BLAS, so threadpoolctl finds it)

    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "unknown (threadpoolctl not installed)"
    libs = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    mine = [i for i in libs if "numpy" in str(i.get("filepath", ""))] or libs
    if not mine:
        return "unknown (no BLAS loaded)"
    info = mine[0]
    text = f"{info.get('internal_api', '?')} {info.get('version') or '?'}"
    arch = info.get("architecture")
    text += f" ({arch + ' kernel, ' if arch else ''}{info.get('num_threads', '?')} threads)"
    coretype = os.environ.get("OPENBLAS_CORETYPE")
    return text + (f", OPENBLAS_CORETYPE={coretype}" if coretype else "")


@functools.cache
def environment() -> dict:
    """What produced a number: maglev-lpv, Python, the numeric stack's versions (None: not
    installed), the BLAS numpy runs, the CPU model and core count, the OS."""
    return {
        "maglev_lpv": package_version(),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "packages": {name: distribution_version(name) for name in NUMERIC_STACK},
        "blas": blas(),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "os": f"{platform.system()} {platform.release()} {platform.machine()}",
    }


def environment_line(env: dict | None = None) -> str:
    """The environment in one line, for a report (default: this process's)."""
    env = environment() if env is None else env
    packages = ", ".join(f"{k} {v}" for k, v in env.get("packages", {}).items() if v)
    return (
        f"maglev-lpv {env.get('maglev_lpv')}, {env.get('python')}; {packages}; "
        f"BLAS {env.get('blas')}; CPU {env.get('cpu')} ({env.get('cores')} cores), "
        f"{env.get('os')}"
    )
