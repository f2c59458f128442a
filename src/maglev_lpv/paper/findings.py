"""What our runs say about the paper's claims: which disturbance direction its results fit, and
which of its conclusions our closed loops reproduce. Every verdict is computed from the runs, with
the criterion stated beside it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from maglev_lpv.cosim.metrics import saturation_intervals
from maglev_lpv.cosim.run import Run
from maglev_lpv.design.plant import MagLevPlant

from .numbers import (
    DIRECTIONS,
    FIG6_THETA_AXIS_DEG,
    HIGH,
    NOMINAL,
    OPPOSING,
    POINTING_OVERSHOOT_HIGH_PCT,
    POINTING_SATURATED_S,
    RAMPS,
)

Runs = dict[tuple[str, str], Run]
START_S = 100.0  # the start of the slew: where a disturbance against it pushes θ below 0


def spans(run: Run) -> list[tuple[float, float]]:
    """Saturation intervals [s] of a run (|τ_cmd| > τ_max)."""
    return saturation_intervals(run.trajectory, run.scenario.plant_model().tau_max)


def overlap(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Intersection over union of two intervals (0 … 1)."""
    inter = max(0.0, min(a[1], b[1]) - max(a[0], b[0]))
    union = max(a[1], b[1]) - min(a[0], b[0])
    return inter / union if union > 0 else 0.0


def slew_window(run: Run) -> tuple[float, float]:
    """Start and end [s] of the run's reference ramp (a step: its time, twice)."""
    ref = run.scenario.reference
    if ref.profile == "step":
        return ref.start_time, ref.start_time
    return ref.start_time, ref.start_time + abs(ref.final - ref.start) / ref.rate


def saturated_within(run: Run, start: float, end: float) -> float:
    """Seconds of saturation inside [start, end] [s]."""
    return sum(max(0.0, min(b, end) - max(a, start)) for a, b in spans(run))


def unbrakable_span(plant: MagLevPlant) -> tuple[float, float] | None:
    """Attitudes [deg] where the disturbance as printed, s·(τ_d0 + τ_d1 sin θ), exceeds τ_max
    (no controller can hold or brake the satellite there); None if it never does."""
    if plant.tau_d1 <= 0:
        return None
    x = (plant.tau_max / plant.disturbance_scale - plant.tau_d0) / plant.tau_d1
    if x >= 1.0:
        return None
    low = math.degrees(math.asin(max(x, -1.0)))
    return low, 180.0 - low


@dataclass(frozen=True)
class Clue:
    """A statement of the paper about its Fig. 6 runs that depends on the disturbance direction."""

    paper: str
    criterion: str
    measure: Callable[[Callable[[str, str], Run | None]], tuple[str, bool | None]]


def _first_saturation(case: str, paper: tuple[float, float], min_overlap: float) -> Callable:
    def measure(get: Callable[[str, str], Run | None]) -> tuple[str, bool | None]:
        run = get(case, "hinf_pointing")
        if run is None:
            return "not run", None
        s = spans(run)
        if not s:
            return "never saturated", False
        first = max(s, key=lambda ab: overlap(ab, paper))  # the interval nearest the paper's
        return f"{first[0]:.1f}–{first[1]:.1f} s", overlap(first, paper) >= min_overlap

    return measure


def _pointing_overshoot(get: Callable[[str, str], Run | None]) -> tuple[str, bool | None]:
    run = get(HIGH, "hinf_pointing")
    if run is None:
        return "not run", None
    pct = run.metrics["overshoot_pct"]
    return f"{pct:.1f} %", 0.5 <= pct / POINTING_OVERSHOOT_HIGH_PCT <= 2.0


def _slewing_reach(get: Callable[[str, str], Run | None]) -> tuple[str, bool | None]:
    run = get(NOMINAL, "hinf_slewing")
    if run is None:
        return "not run", None
    reach = run.metrics["t_first_reach_s"]
    if reach is None:
        return f"never (ends {run.metrics['final_error_deg']:+.1f}° off)", True
    return f"reaches 180° at {reach:.1f} s", False


def _theta_minimum(get: Callable[[str, str], Run | None]) -> tuple[str, bool | None]:
    lows = [
        math.degrees(float(np.min(r.trajectory.theta[r.trajectory.time <= START_S])))
        for case in (NOMINAL, HIGH)
        for c in ("lpv", "hinf_pointing", "switching")
        if (r := get(case, c)) is not None
    ]
    if not lows:
        return "not run", None
    return f"lowest θ {min(lows):.1f}°", min(lows) < -1.0


def saturated_for(case: str) -> float:
    """Length of the paper's saturation interval of pointing H∞ [s]."""
    a, b = POINTING_SATURATED_S[case]
    return b - a


def _span(case: str) -> str:
    a, b = POINTING_SATURATED_S[case]
    return f"{a:g}–{b:g} s"


CLUES = (
    Clue(
        f"pointing H∞ saturated for the first {saturated_for(NOMINAL):g} s of the slew (nominal)",
        f"its saturation interval overlaps {_span(NOMINAL)} by ≥ 50 %",
        _first_saturation(NOMINAL, POINTING_SATURATED_S[NOMINAL], 0.5),
    ),
    Clue(
        "pointing H∞ at 1.6× saturated from {:g} s until {:g} s".format(
            *POINTING_SATURATED_S[HIGH]
        ),
        f"its saturation interval overlaps {_span(HIGH)} by ≥ 50 %",
        _first_saturation(HIGH, POINTING_SATURATED_S[HIGH], 0.5),
    ),
    Clue(
        f"pointing H∞ at 1.6× overshoots ≈ {POINTING_OVERSHOOT_HIGH_PCT:g} %",
        f"overshoot within {0.5 * POINTING_OVERSHOOT_HIGH_PCT:g}–"
        f"{2 * POINTING_OVERSHOOT_HIGH_PCT:g} %",
        _pointing_overshoot,
    ),
    Clue(
        "the slewing H∞ controller fails to reach the final attitude (nominal)",
        "it never reaches 180°",
        _slewing_reach,
    ),
    Clue(
        f"Fig. 6's θ axis reaches down to {FIG6_THETA_AXIS_DEG[0]:g}°",
        f"θ of a Fig. 6 run goes below −1° in the first {START_S:g} s",
        _theta_minimum,
    ),
)
"""The direction clues, in the order of the report's table."""


def getter(runs: Runs, direction: str) -> Callable[[str, str], Run | None]:
    """(case, controller) → the run of the paper's ramp in `direction` (None if not run)."""
    return lambda case, controller: runs.get((RAMPS[case, direction], controller))


def direction_rows(runs: Runs) -> list[tuple[Clue, dict[str, tuple[str, bool | None]]]]:
    """Every clue with our value and whether it fits, per direction."""
    return [(c, {d: c.measure(getter(runs, d)) for d in DIRECTIONS}) for c in CLUES]


def fitting_direction(rows: list) -> str | None:
    """The direction that fits more clues (None on a tie)."""
    score = {d: sum(1 for _, by in rows if by[d][1]) for d in DIRECTIONS}
    best = max(score, key=score.get)
    return None if list(score.values()).count(score[best]) > 1 else best


@dataclass(frozen=True)
class Finding:
    """A conclusion of the paper, checked on our runs: holds (True/False, None if not run)."""

    claim: str
    holds: bool | None
    evidence: str


def _pct(run: Run) -> str:
    return f"{run.metrics['overshoot_pct']:.1f} %"


def _t(value: float | None) -> str:
    return "never" if value is None else f"{value:.0f} s"


def ranking_findings(runs: Runs, direction: str = OPPOSING) -> list[Finding]:
    """The paper's ranking on the Fig. 6 ramps in `direction` (the paper's conclusion)."""
    get = getter(runs, direction)
    out = []
    lpv, pointing = get(HIGH, "lpv"), get(HIGH, "hinf_pointing")
    if lpv and pointing:
        a, b = lpv.metrics["overshoot_pct"], pointing.metrics["overshoot_pct"]
        out.append(
            Finding(
                "at 1.6× the LPV overshoot is ≤ 15 % and below pointing H∞'s",
                a <= 15.0 and a < b,
                f"LPV {a:.1f} %, pointing H∞ {b:.1f} %",
            )
        )
    for case in (NOMINAL, HIGH):
        run = get(case, "lpv")
        if run:
            t = run.metrics["t_settle_1deg_s"]
            out.append(
                Finding(
                    f"the LPV loop gets inside 1° before 600 s ({case})",
                    t is not None and t < 600.0,
                    f"inside 1° after {_t(t)}",
                )
            )
    if pointing:
        start, end = slew_window(pointing)
        sat = saturated_within(pointing, start, end)
        out.append(
            Finding(
                f"pointing H∞ is saturated over most of the slew at 1.6× ({start:g}–{end:g} s)",
                sat > 0.5 * (end - start),
                f"saturated {sat:.0f} s of the {end - start:g} s slew",
            )
        )
    slewing = get(NOMINAL, "hinf_slewing")
    if slewing:
        reach = slewing.metrics["t_first_reach_s"]
        err = slewing.metrics["final_error_deg"]
        text = "never reaches 180°" if reach is None else f"first reaches 180° at {reach:.0f} s"
        out.append(
            Finding(
                "the slewing H∞ controller does not reach 180° (nominal)",
                reach is None,
                f"{text}, final error {err:+.1f}°",
            )
        )
    switching = get(HIGH, "switching")
    if switching:
        t = switching.metrics["t_settle_1deg_s"]
        out.append(
            Finding(
                "the switching baseline fails to acquire the attitude at 1.6×",
                t is None,
                f"inside 1° after {_t(t)}, overshoot {_pct(switching)}",
            )
        )
    return out


def anti_windup_findings(runs: Runs, step: str, suffix: str) -> list[Finding]:
    """The 180° step settles inside 1° with anti-windup (scenario `step` + `suffix`) for the LPV
    and the pointing H∞ controller, and what it did without."""
    out = []
    for c in ("lpv", "hinf_pointing"):
        on, off = runs.get((step + suffix, c)), runs.get((step, c))
        if on is None:
            continue
        t = on.metrics["t_settle_1deg_s"]
        before = (
            f"; without: overshoot {_pct(off)}, inside 1° after "
            + _t(off.metrics["t_settle_1deg_s"])
            if off
            else ""
        )
        out.append(
            Finding(
                f"with anti-windup the 180° step settles inside 1° ({c})",
                t is not None,
                f"overshoot {_pct(on)}, inside 1° after {_t(t)}" + before,
            )
        )
    return out


@dataclass(frozen=True)
class Difference:
    """One way our runs differ from the paper: what it says, ours, and the cause with a number
    from our runs (or that no studied value reproduces it)."""

    item: str
    paper: str
    ours: str
    cause: str


def _settle(run: Run | None) -> str:
    if run is None:
        return "not run"
    return f"{_pct(run)} overshoot, inside 1° after {_t(run.metrics['t_settle_1deg_s'])}"


def study_cause(rows: list, statement: str, target_s: float | None = None) -> str:
    """What the studies say about one statement: the values it holds for, or that none of the
    studied values reproduces it (with the nearest one when the statement is a time)."""
    mine = [r for r in rows if r.statement == statement]
    if not mine:
        return "studies not run"
    holds = [
        f"{r.study.label} {', '.join(dict.fromkeys(e.main for e in r.holds))}"
        for r in mine
        if r.holds
    ]
    if holds:
        return "holds for " + "; ".join(holds)
    n = sum(len(r.fails) for r in mine)
    text = f"none of the {n} studied values reproduces it"
    near = [(e, r) for r in mine if (e := r.nearest(target_s)) is not None] if target_s else []
    if near:
        e, r = min(near, key=lambda er: abs(er[0].t - target_s))
        text += f" (nearest: {r.study.label} {e.main}{'/' + e.sub if e.sub else ''}: {e.outcome})"
    return text


def difference_rows(
    runs: Runs, summary: dict, study_rows: list, bases: list, suffix: str
) -> list[Difference]:
    """Items 1–5: where our runs (τ_d opposing the slew) differ from the paper, and why."""
    get = getter(runs, OPPOSING)
    out = []
    pointing, lpv_nom, switching = (
        get(HIGH, "hinf_pointing"),
        get(NOMINAL, "lpv"),
        get(HIGH, "switching"),
    )
    shipped = (summary.get("lpv_settings") or {}).get("basis")
    high = RAMPS[HIGH, OPPOSING]
    p_aw, l_aw = runs.get((high + suffix, "hinf_pointing")), runs.get((high + suffix, "lpv"))
    if pointing:
        if p_aw and p_aw.metrics["t_settle_1deg_s"] is not None:
            aw = f"windup: with anti-windup {_settle(p_aw)}; "
        else:
            aw = f"with anti-windup {_settle(p_aw)}; " if p_aw else ""
        out.append(
            Difference(
                "1. pointing H∞ at 1.6×",
                "36 % overshoot, inside 1° at 490 s",
                _settle(pointing),
                aw + "studies: " + study_cause(study_rows, "pointing", 490.0),
            )
        )
    if lpv_nom:
        others = ", ".join(
            f"{b.basis} {_t(b.runs[NOMINAL, OPPOSING].metrics['t_settle_1deg_s'])}"
            for b in bases
            if b.basis != shipped and (NOMINAL, OPPOSING) in b.runs
        )
        out.append(
            Difference(
                "2. LPV, nominal",
                "reaches 180° and inside 1° at 225 s, ≈ 8 % overshoot",
                f"reaches 180° at {_t(lpv_nom.metrics['t_first_reach_s'])}, " + _settle(lpv_nom),
                "studies: "
                + study_cause(study_rows, "lpv", 225.0)
                + (f"; inside 1° with the other storage bases: {others}" if others else "")
                + "; what is left is our LPV synthesis itself (our solver, not the paper's "
                "LPVTools design)",
            )
        )
    if switching:
        out.append(
            Difference(
                "3. switching at 1.6×",
                "fails to acquire the attitude",
                _settle(switching),
                "ρ_switch and hysteresis are ours (the paper gives none); studies: "
                + study_cause(study_rows, "switching"),
            )
        )
    lpv_high = get(HIGH, "lpv")
    if p_aw and l_aw and pointing and lpv_high:
        tp, tl = p_aw.metrics["t_settle_1deg_s"], l_aw.metrics["t_settle_1deg_s"]
        wins = tp is not None and (tl is None or tp < tl)
        out.append(
            Difference(
                "4. windup decides the 1.6× ranking",
                "no anti-windup (future work); the LPV controller beats pointing H∞",
                f"with anti-windup: pointing H∞ {_settle(p_aw)}; LPV {_settle(l_aw)}",
                f"without anti-windup pointing H∞ {_settle(pointing)}, LPV {_settle(lpv_high)}; "
                "with it the fixed-gain controller "
                + ("beats" if wins else "does not beat")
                + " the LPV one",
            )
        )
    lpv = summary.get("lpv") or {}
    pm = (lpv.get("dense_grid") or {}).get("min_pm_deg")
    if isinstance(pm, float):
        others = "; ".join(
            f"basis {b.basis}: γ_opt {b.gamma_opt:.3g}, min PM {b.min_pm_deg:.1f}°, "
            + (
                "certified"
                if b.certified
                else f"not certified (certificate {b.certificate:.4g} > {b.limit:.4g})"
            )
            for b in bases
            if b.gamma_opt is not None and b.basis != shipped
        )
        low = lpv.get("gamma_lower_bound_frozen")
        opt = lpv.get("gamma_opt")
        cost = (
            f"the storage basis {lpv.get('basis')}: γ_opt {opt:.3g} against frozen optima "
            f"≤ {low:.3g}"
            if isinstance(low, float) and isinstance(opt, float)
            else "the storage basis"
        )
        out.append(
            Difference(
                "5. margins of the LPV table",
                "min PM 44.03°",
                f"min PM {pm:.2f}°",
                cost + ("; " + others if others else ""),
            )
        )
    return out
