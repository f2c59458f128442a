"""Design files (TOML): the plant, the two design points, the schedule, the synthesis settings
and the margin requirements of one design, in the paper's units with the unit in the key name.

Every key is required (the shipped designs/paper.toml lists them all: copy it); only
``description`` is optional. A file is checked completely before anything is solved; a bad
value raises ParameterError in one line: "<file>: [<table>] <key> = <value> is invalid: allowed
<what>". The checked values come out in SI as the constructor arguments of design.plant,
design.weights and design.settings (design.spec builds those objects). paper.toml is the single
source of the paper's values: NOMINAL_PLANT, paper_weights and PAPER_DESIGN are read from it.
"""

from __future__ import annotations

import functools
import hashlib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from maglev_lpv.errors import ParameterError
from maglev_lpv.fields import Fields, read_toml, shipped_or_path

from .settings import BASES, REPRESENTATIONS, STRUCTURES

DESIGN_DIR = Path(__file__).parent / "designs"
"""The shipped design files."""
PAPER_FILE = DESIGN_DIR / "paper.toml"
DESIGN_FILE_NAME = "design.toml"
"""The design file's copy next to the controller files and in every FMU's resources/."""
INTERPOLATIONS = ("normalized", "literal")
POINTS = ("pointing", "slewing")

# (key, kind, allowed) per table; kind: "pos" finite > 0, "num" finite, "int", "name", "sign",
# or (low, high, low_open, high_open) for a finite number in that interval
PLANT_KEYS = {
    "J_kg_m2": "pos",
    "thrust_N": "pos",
    "lever_arm_m": "pos",
    "tau_d0_Nm": "num",
    "tau_d1_Nm": "num",
    "disturbance_sign": "sign",
}
POINT_KEYS = {
    "M": (1.0, math.inf, False, True),
    "omega_B_rad_s": "pos",
    "epsilon": (0.0, 1.0, True, True),
    "omega_u_rad_s": "pos",
    "h": (1.0, math.inf, True, True),
    "R_eu_deg_per_tau_max": "pos",
    "R_du": "pos",
}
SCHEDULE_KEYS = {
    "interpolation": INTERPOLATIONS,
    "rho_p_deg": (0.0, 180.0, False, True),
    "rho_a_deg": (0.0, 180.0, True, False),
    "steepness_per_rad": "pos",
}
MAX_GRID_POINTS = 200  # an LPV SDP over more grid points takes hours
SYNTHESIS_KEYS = {
    "nu_deg_s": (0.0, math.inf, False, True),
    "grid_points": (2, MAX_GRID_POINTS),
    "structure": STRUCTURES,
    "basis": tuple(BASES),
    "backoff": (1.0, 10.0, False, False),
    "lti_backoff": (1.0, 10.0, False, False),
    "representation": REPRESENTATIONS,
}
CHECK_KEYS = {
    "min_pm_deg": (0.0, 180.0, False, True),
    "min_gm_db": (0.0, math.inf, False, True),
}
TABLES = {
    "plant": PLANT_KEYS,
    "pointing": POINT_KEYS,
    "slewing": POINT_KEYS,
    "schedule": SCHEDULE_KEYS,
    "synthesis": SYNTHESIS_KEYS,
    "checks": CHECK_KEYS,
}
TOP_KEYS = ("description", *TABLES)


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    if hi == math.inf:
        return f"a finite number {'>' if lo_open else '≥'} {lo:g}"
    return f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def _value(f: Fields, key: str, value: object, kind: object) -> object:
    """One checked value in file units (kind as in PLANT_KEYS ...)."""
    if kind == "pos":
        return f.number(key, value, positive=True)
    if kind == "num":
        return f.number(key, value)
    if kind == "sign":
        if isinstance(value, bool) or value not in (1, -1):
            f.fail(key, value, "+1 (as printed in the paper) or -1 (opposing the slew)")
        return float(value)
    if isinstance(kind, tuple) and kind and isinstance(kind[0], str):  # names
        if value not in kind:
            f.fail(key, value, " or ".join(repr(k) for k in kind))
        return value
    if len(kind) == 2:  # integer range
        return f.integer(key, value, *kind)
    lo, hi, lo_open, hi_open = kind
    x = f.number(key, value)
    if not ((lo < x if lo_open else lo <= x) and (x < hi if hi_open else x <= hi)):
        f.fail(key, value, _interval(lo, hi, lo_open, hi_open))
    return x


def _unit_hint(key: str, allowed: dict) -> str:
    """' (another unit than <known>?)' for the key of `allowed` that names the same quantity as
    `key` (the most leading "_" words in common), else ''."""
    words = key.split("_")

    def common(known: str) -> int:
        n = 0
        for a, b in zip(words, known.split("_"), strict=False):
            if a != b:
                break
            n += 1
        return n

    best = max(allowed, key=common)
    return f" (another unit than {best!r}?)" if common(best) > 0 else ""


def _table(f: Fields, name: str, d: dict) -> dict[str, object]:
    """The checked values of table [name] (file units)."""
    spec = TABLES[name]
    if name not in d:
        raise ParameterError(
            f"{f.source}: table [{name}] is missing: allowed a table with the keys "
            f"{', '.join(spec)} (every table of a design file is required)"
        )
    table = f.table(f"[{name}]", d[name], f"a table with the keys {', '.join(spec)}")
    for key in table:
        if key not in spec:
            raise ParameterError(
                f"{f.source}: unknown key [{name}] {key!r}{_unit_hint(key, spec)}: allowed keys "
                f"are {', '.join(spec)}"
            )
    for key, kind in spec.items():
        if key not in table:
            raise ParameterError(
                f"{f.source}: [{name}] {key} is missing: allowed {allowed_text(kind)} (every key "
                "of a design file is required)"
            )
    return {key: _value(f, f"[{name}] {key}", table[key], kind) for key, kind in spec.items()}


def allowed_text(kind: object) -> str:
    """What a key of `kind` allows, as the messages say it."""
    if kind == "pos":
        return "a finite number > 0"
    if kind == "num":
        return "a finite number"
    if kind == "sign":
        return "+1 or -1"
    if isinstance(kind, tuple) and kind and isinstance(kind[0], str):
        return " or ".join(repr(k) for k in kind)
    if isinstance(kind, tuple) and len(kind) == 2:
        return f"an integer in [{kind[0]}, {kind[1]}]"
    if isinstance(kind, tuple):
        return _interval(*kind)
    return ""


@dataclass(frozen=True)
class DesignFile:
    """A checked design file: its text, SHA-256 and values.

    values: {table: {key: value}} in the file's units; plant, points, schedule, synthesis:
    the SI constructor arguments of MagLevPlant, DesignPoint (by name in POINTS),
    ScheduledWeights (without the points) and DesignSettings.
    """

    source: str
    text: str
    sha256: str
    description: str
    values: dict[str, dict[str, object]]

    @property
    def name(self) -> str:
        """The file name without .toml."""
        return Path(self.source).stem

    @property
    def plant(self) -> dict[str, float]:
        """MagLevPlant arguments [SI]: J, tau_max, tau_d0, tau_d1, disturbance_sign."""
        p = self.values["plant"]
        return {
            "J": p["J_kg_m2"],
            "tau_max": p["thrust_N"] * p["lever_arm_m"],
            "tau_d0": p["tau_d0_Nm"],
            "tau_d1": p["tau_d1_Nm"],
            "disturbance_sign": p["disturbance_sign"],
        }

    def point(
        self, name: str, tau_max: float | None = None, h: float | None = None
    ) -> dict[str, float]:
        """DesignPoint arguments [SI] of design point `name` (pointing or slewing); R_eu for
        the file's τ_max unless `tau_max` [N·m] is given, h the file's unless given."""
        p = self.values[name]
        tau_max = self.plant["tau_max"] if tau_max is None else tau_max
        return {
            "M": p["M"],
            "wB": p["omega_B_rad_s"],
            "A": p["epsilon"],
            "wu": p["omega_u_rad_s"],
            "h": p["h"] if h is None else h,
            "Reu": math.radians(p["R_eu_deg_per_tau_max"]) / tau_max,
            "Rdu": p["R_du"],
        }

    @property
    def schedule(self) -> dict[str, object]:
        """ScheduledWeights arguments besides the points [SI]."""
        s = self.values["schedule"]
        return {
            "rho_p": math.radians(s["rho_p_deg"]),
            "rho_a": math.radians(s["rho_a_deg"]),
            "steepness": s["steepness_per_rad"],
            "interpolation": s["interpolation"],
        }

    @property
    def synthesis(self) -> dict[str, object]:
        """DesignSettings arguments [SI] (nu in rad/s)."""
        s = dict(self.values["synthesis"])
        s["nu"] = math.radians(s.pop("nu_deg_s"))
        s["grid_points"] = s.pop("grid_points")
        return s

    @property
    def checks(self) -> dict[str, float]:
        """The margin requirements: min_pm_deg [deg], min_gm_db [dB]."""
        return dict(self.values["checks"])

    def record(self) -> dict[str, object]:
        """What travels with the design (summary.json, provenance): file name, SHA-256, text."""
        return {"file": self.source, "name": self.name, "sha256": self.sha256, "text": self.text}


def parse_design(d: dict, source: str, text: str = "") -> DesignFile:
    """Check a design given as parsed TOML; `source` names it in the messages."""
    f = Fields(source, ParameterError)
    for key in d:
        if key not in TOP_KEYS:
            what = "table" if isinstance(d[key], dict) else "key"
            raise ParameterError(f"{source}: unknown {what} {key!r}: allowed {', '.join(TOP_KEYS)}")
    description = d.get("description", "")
    if not isinstance(description, str):
        f.fail("description", description, "a string")
    values = {name: _table(f, name, d) for name in TABLES}
    p, a = values["pointing"], values["slewing"]
    if p["epsilon"] > a["epsilon"]:
        f.fail(
            "[pointing] epsilon",
            p["epsilon"],
            f"≤ [slewing] epsilon = {a['epsilon']!r} (pointing is the tighter design point)",
        )
    for name in POINTS:
        pt = values[name]
        if not pt["omega_u_rad_s"] > pt["omega_B_rad_s"]:
            f.fail(
                f"[{name}] omega_u_rad_s",
                pt["omega_u_rad_s"],
                f"> [{name}] omega_B_rad_s = {pt['omega_B_rad_s']!r} (roll-off above bandwidth)",
            )
    s = values["schedule"]
    if not s["rho_a_deg"] > s["rho_p_deg"]:
        f.fail(
            "[schedule] rho_a_deg",
            s["rho_a_deg"],
            f"> [schedule] rho_p_deg = {s['rho_p_deg']!r} (slewing beyond pointing)",
        )
    sha = hashlib.sha256(text.encode()).hexdigest()
    return DesignFile(source, text, sha, description, values)


def read_design(path: str | Path) -> DesignFile:
    """Read and check a design file: a path, or the name of a shipped design (see
    design_names)."""
    path = shipped_or_path(path, DESIGN_DIR, "design", ParameterError)
    d, raw = read_toml(path, "design", ParameterError)
    return parse_design(d, str(path), raw.decode("utf-8"))


def design_text(text: str, source: str) -> DesignFile:
    """A design file given as its text (e.g. the design.toml an FMU carries)."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{source}: not valid TOML: {e}") from None
    return parse_design(d, source, text)


@functools.cache
def paper_file() -> DesignFile:
    """The shipped paper.toml, checked (read once)."""
    return read_design(PAPER_FILE)


def design_names() -> list[str]:
    """Names of the shipped design files (without .toml), sorted."""
    return sorted(p.stem for p in DESIGN_DIR.glob("*.toml"))


def compare_with_paper(design: DesignFile) -> list[dict[str, object]]:
    """Every key of `design` beside the paper's value (file units): table, key, value, paper,
    same."""
    paper = paper_file().values
    return [
        {
            "table": table,
            "key": key,
            "value": value,
            "paper": paper[table][key],
            "same": value == paper[table][key],
        }
        for table, values in design.values.items()
        for key, value in values.items()
    ]
