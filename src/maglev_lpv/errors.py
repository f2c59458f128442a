"""The exceptions of maglev-lpv: one base class, one subclass per kind of failure.

Every message names the file or field, the value and the allowed values, so that the command line
can print it as one line (exit code 2) instead of a traceback.
"""

from __future__ import annotations

__all__ = [
    "CampaignError",
    "FmuError",
    "Interrupted",
    "MaglevError",
    "MissingExtraError",
    "ParameterError",
    "ScenarioError",
    "SynthesisError",
]


class MaglevError(Exception):
    """Base of every error maglev-lpv raises on purpose (bad input, failed solve, bad FMU)."""


class ParameterError(MaglevError, ValueError):
    """An input parameter is outside its allowed range (the message names field and range)."""


class ScenarioError(MaglevError, ValueError):
    """A scenario is invalid; the message names the file, the key and the allowed values."""


class CampaignError(MaglevError, ValueError):
    """A campaign file is invalid, or its runs do not fit the FMUs or the output folder; the
    message names the file, the key and the allowed values."""


class SynthesisError(MaglevError, RuntimeError):
    """An SDP failed (infeasible, numerical trouble, solver status) or its solution did not
    verify a posteriori (LMI eigenvalues, closed-loop poles, H∞ norm, certificate)."""


class FmuError(MaglevError, RuntimeError):
    """An FMU is missing, lacks a variable the master needs, or failed during a run."""


class MissingExtraError(MaglevError, ImportError):
    """A command needs an optional extra that is not installed; the message names the extra
    (``pip install 'maglev-lpv[campaign]'``)."""


class Interrupted(KeyboardInterrupt):
    """A run stopped on request (SIGINT, SIGTERM or a `should_stop` callable), raised from the
    master's own code after its FMU instances were terminated and freed. `signum`: the signal
    (None for should_stop); the command line exits with 128 + signum."""

    def __init__(self, signum: int | None, message: str) -> None:
        super().__init__(message)
        self.signum = signum
