"""The optional extras of maglev-lpv (pyproject's optional-dependencies) and the check that a
command needing one runs only where it is installed: one line naming the extra, before any
work, instead of an ImportError halfway through."""

from __future__ import annotations

import importlib.util

from .errors import MissingExtraError

# extra → the modules it brings (the import names of its packages)
EXTRAS: dict[str, tuple[str, ...]] = {
    "campaign": ("dask", "distributed", "pyarrow", "tqdm"),
    "native": ("ziglang",),
}


def missing(extra: str) -> list[str]:
    """The modules of `extra` that are not installed (without importing any of them)."""
    return [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]


def require(extra: str, what: str) -> None:
    """MissingExtraError naming the extra if any module of `extra` is not installed; `what`
    (plural) says what needs it (e.g. "campaigns")."""
    absent = missing(extra)
    if absent:
        raise MissingExtraError(
            f"{what} need {', '.join(absent)} (not installed): pip install 'maglev-lpv[{extra}]'"
        )
