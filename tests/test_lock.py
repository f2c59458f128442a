"""requirements-lock.txt: every dependency of pyproject.toml (the test extra, which holds the
others) pinned with hashes at a version its specifier allows, so `.ci/setup` installs one
known set."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent


def pins() -> dict[str, list[tuple[str, str]]]:
    """name → [(version, marker)] of the lock (a name may be pinned once per Python range)."""
    text = (ROOT / "requirements-lock.txt").read_text()
    out: dict[str, list[tuple[str, str]]] = {}
    for entry in re.split(r"\n(?=[a-z0-9])", text):
        m = re.match(r"([A-Za-z0-9._-]+)==([^ ;\\\n]+)(?: ; ([^\\\n]+))?", entry)
        if m:
            assert "--hash=sha256:" in entry, m.group(1)  # every pin carries its hashes
            out.setdefault(canonicalize_name(m.group(1)), []).append(
                (m.group(2), (m.group(3) or "").strip())
            )
    return out


def requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra if not r.startswith("maglev-lpv")]
    return reqs


def test_every_dependency_is_pinned_with_hashes_within_its_range():
    locked = pins()
    assert len(locked) > 30
    for req in requirements():
        name = canonicalize_name(req.name)
        assert name in locked, f"{name} is not in requirements-lock.txt: run bash .ci/lock"
        for ver, _ in locked[name]:
            assert req.specifier.contains(ver, prereleases=True), (name, ver, str(req.specifier))


def test_one_numeric_stack_for_every_python():
    """The packages whose versions move the numbers are pinned once, for every Python."""
    locked = pins()
    for name in ("numpy", "scipy", "cvxpy", "clarabel", "control", "slycot", "fmpy", "pythonfmu"):
        assert [m for _, m in locked[name]] == [""], (name, locked[name])
