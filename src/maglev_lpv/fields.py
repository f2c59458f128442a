"""The fields of the TOML input files (scenarios, campaigns): reading a file and checking its
values, with one message style: "<file>: <key> = <value> is invalid: allowed <what>" and
"<file>: unknown key [<table>] <key>: allowed keys are ..."."""

from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

from .errors import ScenarioError


def is_finite_number(value: object) -> bool:
    """An int or float (not a bool) that is finite as a float: an int too big for a float
    (1 followed by 400 zeros) is not (math.isfinite raised OverflowError for it)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    if isinstance(value, int):
        return abs(value) <= sys.float_info.max
    return math.isfinite(value)


def shown(value: object, limit: int = 80) -> str:
    """repr(value), cut to `limit` characters (an int of 400 digits, a table of 50 000 levels)."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # ValueError: an int beyond Python's digit limit
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else f"{text[: limit - 5]}...{text[-2:]}"


@dataclass(frozen=True)
class Fields:
    """The checks of one file's fields: `source` names the file in the messages, `error` (a
    MaglevError) is what they raise."""

    source: str
    error: type[Exception]

    def fail(self, key: str, value: object, allowed: str) -> NoReturn:
        """Raise `error` naming the file, the key, the value and what is allowed."""
        raise self.error(f"{self.source}: {key} = {shown(value)} is invalid: allowed {allowed}")

    def keys(self, section: str, table: dict, allowed: tuple[str, ...]) -> None:
        """Raise `error` for the first key of `table` (a [section] of the file) not in
        `allowed`."""
        for key in table:
            if key not in allowed:
                where = f"[{section}] " if section else ""
                raise self.error(
                    f"{self.source}: unknown key {where}{key!r}: allowed keys are "
                    f"{', '.join(allowed)}"
                )

    def number(self, key: str, value: object, positive: bool = False) -> float:
        """A finite number (> 0 if `positive`) as a float."""
        if not is_finite_number(value) or (positive and value <= 0):
            self.fail(key, value, "a finite number > 0" if positive else "a finite number")
        return float(value)

    def number_or_bool(self, key: str, value: object) -> float | bool:
        """true/false, or a finite number as a float."""
        if isinstance(value, bool):
            return value
        if not is_finite_number(value):
            self.fail(key, value, "a finite number or true/false")
        return float(value)

    def string(self, key: str, value: object) -> str:
        if not isinstance(value, str):
            self.fail(key, value, "a string")
        return value

    def boolean(self, key: str, value: object) -> bool:
        if not isinstance(value, bool):
            self.fail(key, value, "true or false")
        return value

    def integer(self, key: str, value: object, low: int, high: int) -> int:
        """An integer low ≤ value ≤ high (not a boolean, not a float)."""
        if not (isinstance(value, int) and not isinstance(value, bool) and low <= value <= high):
            self.fail(key, value, f"an integer in [{low}, {high}]")
        return value

    def subset(
        self, key: str, value: object, allowed: tuple[str, ...], what: str = "name"
    ) -> tuple[str, ...]:
        """A non-empty list of names from `allowed` (each a `what`), each once; the message
        names the first entry that is not allowed."""
        listed = f"a non-empty list of {', '.join(allowed)}"
        if not (isinstance(value, list) and value):
            self.fail(key, value, listed)
        for v in value:
            if v not in allowed:
                self.fail(key, v, listed)
        if len(set(value)) < len(value):
            self.fail(key, value, f"each {what} once")
        return tuple(value)

    def table(self, key: str, value: object, allowed: str = "a table") -> dict:
        if not isinstance(value, dict):
            self.fail(key, value, allowed)
        return value


def read_toml(
    path: Path, what: str = "scenario", error: type[Exception] = ScenarioError
) -> tuple[dict, bytes]:
    """(parsed TOML, the file's bytes) of a `what` file; `error` naming the path if it is
    missing, not UTF-8 or not TOML."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: {what} file not found")
    raw = path.read_bytes()
    try:
        return tomllib.loads(raw.decode("utf-8-sig")), raw  # -sig: a leading BOM is read
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise error(f"{path}: not valid TOML: nested too deeply") from None


def shipped_or_path(
    name: str | Path,
    folder: Path,
    what: str = "scenario",
    error: type[Exception] = ScenarioError,
) -> Path:
    """The file of a shipped `what` (a name without .toml, from `folder`) or the path given."""
    path = Path(name)
    if path.suffix != ".toml" and path.name == str(name):
        shipped = folder / f"{name}.toml"
        if not shipped.is_file():
            names = ", ".join(sorted(p.stem for p in folder.glob("*.toml")))
            raise error(
                f"no shipped {what} {str(name)!r}: allowed {names} or the path of a .toml file"
            )
        return shipped
    return path
