"""The paper's own numbers (its "Controller Evaluation" section): data shown beside ours in the
report, never test targets. This table is the only place they are written down."""

from __future__ import annotations

from dataclasses import dataclass

NAMES = {
    "lpv": "LPV",
    "hinf_pointing": "pointing H∞",
    "hinf_slewing": "slewing H∞",
    "switching": "switching",
}
"""Controller name → the name the paper uses."""

DESIGN, NOMINAL, HIGH = "design", "nominal", "1.6×"
"""PaperNumber.case: the design, or the Fig. 6 ramp with the nominal or the 1.6× disturbance."""

PRINTED, OPPOSING = "printed", "opposing"
DIRECTIONS = {PRINTED: "τ_d as printed", OPPOSING: "τ_d opposing the slew"}
"""The two disturbance directions the report runs (scenario key plant.disturbance_sign +1, −1)."""

RAMPS = {
    (NOMINAL, PRINTED): "paper_ramp_nominal",
    (HIGH, PRINTED): "paper_ramp_1p6",
    (NOMINAL, OPPOSING): "paper_ramp_nominal_opposing",
    (HIGH, OPPOSING): "paper_ramp_1p6_opposing",
}
"""(case, direction) → the shipped scenario of the paper's 180° ramp."""


@dataclass(frozen=True)
class PaperNumber:
    """One number (or qualitative statement) of the paper's evaluation."""

    case: str  # NOMINAL, HIGH or DESIGN
    controller: str
    quantity: str  # key of report.QUANTITIES (runs) or of report.design_numbers() (DESIGN)
    paper: str  # as the paper states it


PAPER_NUMBERS = (
    # stability margins of the LPV controller across the domain (the paper states no γ)
    PaperNumber(DESIGN, "lpv", "min_pm_deg", "44.03°"),
    PaperNumber(DESIGN, "lpv", "min_gm_db", "13.15 dB"),
    # 180° ramp at 1 °/s from t = 20 s (Fig. 6), nominal disturbance
    PaperNumber(NOMINAL, "lpv", "t_first_reach_s", "225 s"),
    PaperNumber(NOMINAL, "lpv", "t_settle_1deg_s", "225 s"),
    PaperNumber(NOMINAL, "lpv", "t_settle_0p1deg_s", "495 s"),
    PaperNumber(NOMINAL, "lpv", "overshoot_pct", "≈ 8 %"),
    PaperNumber(NOMINAL, "hinf_pointing", "saturation_intervals", "the first 65 s of the slew"),
    PaperNumber(NOMINAL, "hinf_pointing", "t_first_reach_s", "191 s"),
    PaperNumber(NOMINAL, "hinf_pointing", "overshoot_pct", "≈ 10 %"),
    PaperNumber(NOMINAL, "hinf_pointing", "t_settle_1deg_s", "384 s"),
    PaperNumber(NOMINAL, "hinf_pointing", "t_settle_0p2deg_s", "520 s"),
    PaperNumber(NOMINAL, "hinf_slewing", "t_first_reach_s", "fails to reach the final attitude"),
    PaperNumber(NOMINAL, "switching", "t_settle_1deg_s", "worse than LPV and pointing H∞"),
    # the same with the disturbance scaled by 1.6
    PaperNumber(HIGH, "hinf_pointing", "overshoot_pct", "≈ 36 %"),
    PaperNumber(HIGH, "hinf_pointing", "saturation_intervals", "from 22 s until 224 s"),
    PaperNumber(HIGH, "hinf_pointing", "t_settle_1deg_s", "490 s"),
    PaperNumber(HIGH, "lpv", "overshoot_pct", "11 %"),
    PaperNumber(HIGH, "lpv", "saturation_time_s", "sporadic, total 60 s"),
    PaperNumber(HIGH, "lpv", "t_settle_1deg_s", "426 s"),
    PaperNumber(HIGH, "switching", "t_first_reach_s", "fails to acquire the final attitude"),
)
"""The paper's numbers, the only place they are written down."""

POINTING_SATURATED_S = {NOMINAL: (20.0, 85.0), HIGH: (22.0, 224.0)}
"""When the paper's pointing H∞ controller was saturated [s]: "the first 65 s of the slew" (which
starts at 20 s), "from 22 s until 224 s" at 1.6× (the same statements as in PAPER_NUMBERS)."""
POINTING_OVERSHOOT_HIGH_PCT = 36.0  # "approximately 36 %" at 1.6×

FIG6_THETA_AXIS_DEG = (-35.0, 270.0)
"""The θ axis of the paper's Fig. 6 [deg] (its lower end is a clue to the disturbance direction)."""
FIG6_TIME_AXIS_S = (0.0, 500.0)

DESIGN_LABELS = {
    "min_pm_deg": "smallest phase margin",
    "min_gm_db": "smallest absolute gain margin",
}
