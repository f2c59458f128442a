"""One simulated run: signals on the communication grid, with CSV input/output."""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from . import native_loop

COLUMNS = ("time", "theta_ref", "theta", "omega", "tau_cmd", "tau_applied", "tau_dist", "rho")
"""CSV columns, SI units: s, rad, rad, rad/s, N·m, N·m, N·m, rad."""


@dataclass
class Trajectory:
    """Signals at the communication points t_k = k·h [SI].

    Row k holds θ_ref, θ, ω, τ_dist and ρ at t_k and the torques τ_cmd, τ_applied that the
    zero-order hold applies on [t_k, t_k + h).
    """

    time: np.ndarray  # [s]
    theta_ref: np.ndarray  # [rad]
    theta: np.ndarray  # [rad]
    omega: np.ndarray  # [rad/s]
    tau_cmd: np.ndarray  # [N·m]
    tau_applied: np.ndarray  # [N·m]
    tau_dist: np.ndarray  # [N·m]
    rho: np.ndarray  # [rad]

    @classmethod
    def empty(cls, n: int) -> Trajectory:
        """A trajectory of n rows, preallocated (zeros)."""
        return cls(*(np.zeros(n) for _ in COLUMNS))

    def as_array(self) -> np.ndarray:
        """All columns as an (n, 8) array in COLUMNS order."""
        return np.column_stack([getattr(self, f.name) for f in fields(self)])

    def write_csv(self, path: Path) -> Path:
        """Write the CSV (header COLUMNS, full double precision: "%.17g"); folders created.

        The rows are formatted in C (native_loop.csv_rows, where line ends are '\\n'), the
        bytes np.savetxt writes, else by np.savetxt."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header, data = ",".join(COLUMNS), self.as_array()
        lib = native_loop.library() if os.linesep == "\n" else None
        if lib is None:
            np.savetxt(path, data, fmt="%.17g", delimiter=",", header=header, comments="")
        else:
            rows = native_loop.csv_rows(lib, data)
            with open(path, "wb") as f:
                f.write(f"{header}\n".encode())
                f.write(rows)
        return path

    @classmethod
    def read_csv(cls, path: Path) -> Trajectory:
        """Read a CSV written by write_csv."""
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        return cls(*data.T.copy())
