"""The package's own metadata (version), for the FMUs, the cross-check package and provenance."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

DISTRIBUTION = "maglev-lpv"


def package_version() -> str:
    """The installed maglev-lpv version ("0+unknown" when not installed)."""
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return "0+unknown"
