"""A campaign's statistics from its results table: success rates with their Wilson interval, the
curves over a parameter (binned where it has many values), the rows per disturbance direction."""

from __future__ import annotations

import functools
import math

import numpy as np
import pyarrow as pa
from scipy.stats import norm

from maglev_lpv.cosim.scenario import resolve_scenario

from ..interface import CONTROLLER_FMUS
from ..paper.numbers import HIGH, PRINTED, RAMPS
from .results import BAND_KEY
from .spec import Campaign

Z95 = float(norm.ppf(0.975))  # two-sided 95 % normal quantile
SCALE, SIGN = "plant.disturbance_scale", "plant.disturbance_sign"
MAX_LEVELS = 30  # a parameter with more distinct values (a random one) is binned ...
BINS = 10  # ... into this many equal bins
METRICS = {  # column → (label, unit)
    BAND_KEY: ("settling into the success band", "s"),
    "t_settle_0p1deg_s": ("settling into 0.1°", "s"),
    "overshoot_deg": ("overshoot", "deg"),
    "saturation_time_s": ("time saturated", "s"),
    "impulse_Ns": ("impulse", "N·s"),
}
DIRECTION_NAMES = {1.0: "τ_d as printed (+1)", -1.0: "τ_d opposing the slew (−1)"}


@functools.cache
def paper_high_scale() -> float:
    """The disturbance scale of the paper's high case: that of its shipped ramp scenario."""
    return resolve_scenario(RAMPS[(HIGH, PRINTED)]).disturbance_scale


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate k/n (95 % by default): (low, high)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def col(table: pa.Table, name: str) -> np.ndarray:
    """A column as a numpy array (None → nan for numbers)."""
    values = table.column(name).to_pylist()
    if pa.types.is_floating(table.schema.field(name).type):
        return np.array([np.nan if v is None else v for v in values], dtype=float)
    return np.array(values, dtype=object)


def table_controllers(table: pa.Table) -> list[str]:
    """The controllers in the table, in the order of interface.CONTROLLER_FMUS."""
    present = set(table.column("controller").to_pylist())
    return [c for c in CONTROLLER_FMUS if c in present]


def binned(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(level of each value, the levels, half their width): the distinct values (a grid;
    width 0), or BINS equal bins (levels = bin centres) for more than MAX_LEVELS."""
    distinct = np.unique(x)
    if distinct.size <= MAX_LEVELS:
        return x, distinct, 0.0
    edges = np.linspace(x.min(), x.max(), BINS + 1)
    index = np.clip(np.digitize(x, edges) - 1, 0, BINS - 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    return centres[index], centres, 0.5 * (edges[1] - edges[0])


def curves(table: pa.Table, x_name: str, where: np.ndarray | None = None) -> dict:
    """Per controller: (levels of x, success rate, median settling time into the band of the
    successful runs [s], runs) over the parameter `x_name`, for the rows in `where`."""
    x, levels, _ = binned(col(table, x_name).astype(float))
    ok = col(table, "success").astype(bool)
    settle = col(table, BAND_KEY)
    controller = col(table, "controller")
    mask = np.ones(len(x), bool) if where is None else where
    out = {}
    for c in table_controllers(table):
        rate, median, count = [], [], []
        for level in levels:
            sel = mask & (controller == c) & (x == level)
            count.append(int(sel.sum()))
            rate.append(ok[sel].mean() if sel.any() else np.nan)
            good = settle[sel & ok]
            median.append(float(np.median(good)) if good.size else np.nan)
        out[c] = (levels, np.array(rate), np.array(median), np.array(count))
    return out


def by_direction(table: pa.Table, campaign: Campaign) -> dict[float, np.ndarray]:
    """Disturbance sign → rows with it (the base scenario's sign if it is not varied)."""
    if SIGN in table.column_names:
        sign = col(table, SIGN).astype(float)
        return {s: sign == s for s in sorted(set(sign.tolist()), reverse=True)}
    return {campaign.base.disturbance_sign: np.ones(table.num_rows, bool)}


def varied_parameters(table: pa.Table, campaign: Campaign) -> list[str]:
    """The numeric parameters with more than one value, but the disturbance scale and sign."""
    names = []
    for p in campaign.parameters:
        if p.dtype in (float, int) and p.name not in (SCALE, SIGN):
            if np.unique(col(table, p.name).astype(float)).size > 1:
                names.append(p.name)
    return names
