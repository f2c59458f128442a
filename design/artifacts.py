"""Controller data files: the interface between design and everything downstream.

Schema "maglev-lpv/controller/1" (JSON object):
  schema  "maglev-lpv/controller/1"
  name    controller name, e.g. "hinf_pointing", "hinf_slewing", "lpv"
  gamma   closed-loop performance level γ of the design (dimensionless)
  rho     list of scheduling values ρ = |θ − θ_final| [rad], ascending; one entry for LTI
  A, B, C, D  one matrix (list of rows) per rho entry: continuous-time controller
          ẋ_K = A x_K + B e,  τ_cmd = C x_K + D e,  e = θ_ref − θ [rad], τ_cmd [N·m]
  units   {"input": "rad", "output": "N.m", "rho": "rad", "time": "s"}
Between rho entries the matrices are interpolated linearly; outside, ρ is clipped to the range.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maglev_lpv.errors import ParameterError
from maglev_lpv.fields import is_finite_number, shown

SCHEMA = "maglev-lpv/controller/1"


def interpolate(
    grid: np.ndarray, stacks: tuple[np.ndarray, ...], rho: float
) -> tuple[np.ndarray, ...]:
    """Each (m, ...) stack linearly interpolated at ρ over the ascending grid (m,), ρ clipped."""
    if grid.size == 1:
        return tuple(M[0] for M in stacks)
    r = float(np.clip(rho, grid[0], grid[-1]))
    i = int(np.clip(np.searchsorted(grid, r) - 1, 0, grid.size - 2))
    t = (r - grid[i]) / (grid[i + 1] - grid[i])
    return tuple((1 - t) * M[i] + t * M[i + 1] for M in stacks)


@dataclass
class ControllerTable:
    """A (possibly ρ-scheduled) continuous-time controller from e [rad] to τ_cmd [N·m]."""

    name: str
    gamma: float
    rho: np.ndarray  # (m,) [rad], ascending
    A: np.ndarray  # (m, n, n)
    B: np.ndarray  # (m, n, 1)
    C: np.ndarray  # (m, 1, n)
    D: np.ndarray  # (m, 1, 1)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.rho = np.atleast_1d(np.asarray(self.rho, dtype=float))
        m = self.rho.size
        self.A, self.B, self.C, self.D = (
            np.asarray(x, dtype=float).reshape(m, *np.shape(x)[-2:])
            for x in (self.A, self.B, self.C, self.D)
        )
        n = self.A.shape[1]
        if (
            self.A.shape != (m, n, n)
            or self.B.shape != (m, n, 1)
            or self.C.shape != (m, 1, n)
            or self.D.shape != (m, 1, 1)
        ):
            raise ValueError(
                f"controller {self.name!r}: inconsistent matrix shapes (A, B, C, D "
                f"{self.A.shape}, {self.B.shape}, {self.C.shape}, {self.D.shape} for "
                f"{m} rho entries; allowed (m, n, n), (m, n, 1), (m, 1, n), (m, 1, 1))"
            )
        if not np.all(np.isfinite(self.rho)) or not np.isfinite(self.gamma):
            raise ValueError(f"controller {self.name!r}: rho and gamma must be finite")
        if m > 1 and np.any(np.diff(self.rho) <= 0):
            raise ValueError(f"controller {self.name!r}: rho must be strictly ascending")
        for key in ("A", "B", "C", "D"):
            if not np.all(np.isfinite(getattr(self, key))):
                raise ValueError(f"controller {self.name!r}: {key} has non-finite entries")

    def at(self, rho: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Matrices at ρ [rad]: linear interpolation, ρ clipped to [rho[0], rho[-1]]."""
        return interpolate(self.rho, (self.A, self.B, self.C, self.D), rho)

    def to_json(self) -> dict:
        """JSON-ready dict in the schema above."""
        d = {
            "schema": SCHEMA,
            "name": self.name,
            "gamma": float(self.gamma),
            "rho": self.rho.tolist(),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "units": {"input": "rad", "output": "N.m", "rho": "rad", "time": "s"},
        }
        d.update(self.extra)
        return d

    def write(self, path: Path) -> Path:
        """Write the table as JSON to `path` (folders created)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1))
        return path


def _only_numbers(value: object) -> bool:
    """True if `value` is a finite number or a (nested) list of them (no strings, no booleans,
    no int too big for a float)."""
    if isinstance(value, list):
        return all(_only_numbers(v) for v in value)
    return is_finite_number(value)


def read_controller(path: Path) -> ControllerTable:
    """Load a controller JSON file, checking it strictly: JSON, the schema, every key, numbers
    only (no strings or booleans), finite, consistent shapes, ρ strictly ascending.

    Raises ParameterError naming the file and the field.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParameterError(f"{path}: controller file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParameterError(f"{path}: not a controller file ({exc})") from None
    except RecursionError:
        raise ParameterError(f"{path}: not a controller file (nested too deeply)") from None
    if not isinstance(d, dict) or d.get("schema") != SCHEMA:
        got = d.get("schema") if isinstance(d, dict) else type(d).__name__
        raise ParameterError(f"{path}: schema = {got!r} is invalid: allowed {SCHEMA!r}")
    for key in ("name", "gamma", "rho", "A", "B", "C", "D"):
        if key not in d:
            raise ParameterError(f"{path}: {key} is missing")
    if d["name"] != path.stem:
        raise ParameterError(
            f"{path}: name = {shown(d['name'])} is invalid: allowed {path.stem!r} (the file name "
            "without .json: the name says which controller it is)"
        )
    for key in ("gamma", "rho", "A", "B", "C", "D"):
        if not _only_numbers(d[key]):
            raise ParameterError(
                f"{path}: {key} is invalid: allowed finite numbers only (no strings, no "
                "true/false, no integers too big for a float)"
            )
    rho = d["rho"]
    if not (isinstance(rho, list) and rho and all(not isinstance(r, list) for r in rho)):
        raise ParameterError(
            f"{path}: rho = {shown(rho)} is invalid: allowed a non-empty list of numbers"
        )
    if min(rho) < 0:
        raise ParameterError(
            f"{path}: rho = {shown(rho)} is invalid: allowed values ρ = |θ − θ_final| ≥ 0 [rad]"
        )
    core = {"schema", "name", "gamma", "rho", "A", "B", "C", "D", "units"}
    extra = {k: v for k, v in d.items() if k not in core}
    try:
        return ControllerTable(
            d["name"], d["gamma"], d["rho"], d["A"], d["B"], d["C"], d["D"], extra
        )
    except ValueError as exc:
        raise ParameterError(f"{path}: {exc}") from None
