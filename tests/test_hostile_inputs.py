"""Hostile inputs: each a one-line error naming the field and what is allowed (exit code 2 on
the command line, a maglev_lpv.errors exception from Python), before any work, nothing written.
Integers too big for a float, 50 000-level nesting, integer FMU parameters past 32 bits,
controller files that lie, scenarios with a BOM or a table as description, hostile FMU archives
and API arguments of the wrong type."""

from __future__ import annotations

import json
import os
import shutil
import stat
import zipfile
from pathlib import Path

import pytest

import maglev_lpv as m
from maglev_lpv.cli import main
from maglev_lpv.errors import MaglevError, ParameterError
from support import write_controllers

QUICK = """controllers = ["lpv"]
stop_time_s = 2.0
step_s = 0.1
[reference]
profile = "step"
start_time_s = 1.0
final_deg = 5.0
"""
HUGE = "1" + "0" * 400  # an integer no float holds
DEEP = 50_000


def cli(args: list[str], capsys) -> tuple[int, str]:
    rc = main(["-q", *args])  # errors only: one line
    return rc, capsys.readouterr().err


def one_line(rc: int, err: str, *parts: str) -> None:
    assert rc == 2 and len(err.strip().splitlines()) == 1, (rc, err[-2000:])
    assert "Traceback" not in err and all(p in err for p in parts), err


def simulate(tmp_path: Path, fmus: Path, text: str | bytes, capsys) -> tuple[int, str]:
    path = tmp_path / "s.toml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "runs"
    result = cli(["simulate", str(path), "--fmus", str(fmus), "--out", str(out)], capsys)
    assert not out.exists() or result[0] == 0
    return result


@pytest.mark.parametrize(
    ("text", "parts"),
    [
        (QUICK.replace("stop_time_s = 2.0", f"stop_time_s = {HUGE}"), ["stop_time_s", "finite"]),
        (QUICK + f"[plant]\ntheta0 = {HUGE}\n", ["plant.theta0"]),
        (QUICK + f"[controller_parameters.lpv]\nschedule = {HUGE}\n", ["lpv.schedule"]),
        ("a = " + "[" * DEEP + "]" * DEEP + "\n", ["nested too deeply"]),
        ('description = { text = "x" }\n' + QUICK, ["description", "a string"]),
    ],
    ids=["huge-stop", "huge-plant", "huge-parameter", "deep", "description-table"],
)
def test_hostile_scenarios_are_one_line_errors(built, tmp_path, capsys, text, parts):
    one_line(*simulate(tmp_path, built.folder, text, capsys), *parts)


def test_a_32_bit_wrap_of_an_integer_fmu_parameter_is_refused(built, tmp_path, capsys):
    """lpv.schedule = 2³² + 1 ran as schedule = 1 (a C int) while metrics.json said 4294967297."""
    text = QUICK + "[controller_parameters.lpv]\nschedule = 4294967297\n"
    one_line(*simulate(tmp_path, built.folder, text, capsys), "schedule", "2147483647")


def test_a_scenario_with_a_bom_is_read(built, tmp_path, capsys):
    rc, err = simulate(tmp_path, built.folder, b"\xef\xbb\xbf" + QUICK.encode(), capsys)
    assert rc == 0, err


def test_hostile_campaign_numbers_are_one_line_errors(built, tmp_path, capsys):
    (tmp_path / "base.toml").write_text(QUICK)
    for text, part in [
        (
            f'scenario = "base.toml"\nseed = {HUGE}\n[parameters]\n'
            "plant.J = { grid = [0.006] }\n",
            "seed",
        ),
        (f'scenario = "base.toml"\n[parameters]\nplant.J = {{ grid = [{HUGE}] }}\n', "plant.J"),
        ('scenario = "base.toml"\n' + "x = " + "{a = " * DEEP + "1" + "}" * DEEP, "nested"),
    ]:
        path = tmp_path / "c.toml"
        path.write_text(text)
        out = tmp_path / "out"
        rc, err = cli(
            ["campaign", str(path), "--fmus", str(built.folder), "--out", str(out)], capsys
        )
        one_line(rc, err, part)
        assert not out.exists()


def controller_edits() -> dict:
    return {
        "huge": (lambda d: d["A"][0][0].__setitem__(0, int(HUGE)), "A is invalid"),
        "negative-rho": (lambda d: d.__setitem__("rho", [-0.1, 0.2, 0.5]), "≥ 0"),
        "scalar-rho": (lambda d: d.__setitem__("rho", 0.3), "a non-empty list"),
        "name": (lambda d: d.__setitem__("name", "hinf_pointing"), "allowed 'lpv'"),
        "string": (lambda d: d["A"][0][0].__setitem__(0, "1.0"), "A is invalid: allowed finite"),
        "bool": (lambda d: d["D"][0][0].__setitem__(0, True), "D is invalid: allowed finite"),
        "descending-rho": (
            lambda d: d.__setitem__("rho", [0.0, 0.5, 0.4]),
            "rho must be strictly ascending",
        ),
        "missing": (lambda d: d.pop("B"), "B is missing"),
    }


@pytest.mark.parametrize("case", controller_edits(), ids=list(controller_edits()))
def test_controller_files_that_lie_are_refused_before_anything_is_written(tmp_path, capsys, case):
    edit, part = controller_edits()[case]
    controllers = write_controllers(tmp_path / "c")
    d = json.loads((controllers / "lpv.json").read_text())
    edit(d)
    (controllers / "lpv.json").write_text(json.dumps(d))
    out = tmp_path / "fmus"
    rc, err = cli(["build-fmus", "--controllers", str(controllers), "--out", str(out)], capsys)
    one_line(rc, err, "lpv.json", part)
    assert not out.exists()


def test_a_controller_file_nested_50000_deep_is_one_line(tmp_path, capsys):
    controllers = write_controllers(tmp_path / "c")
    (controllers / "lpv.json").write_text("[" * DEEP + "]" * DEEP)
    rc, err = cli(
        ["build-fmus", "--controllers", str(controllers), "--out", str(tmp_path / "f")], capsys
    )
    one_line(rc, err, "lpv.json", "nested too deeply")


def rebuilt(src: Path, dst: Path, edit) -> Path:
    """A copy of the FMU `src` at `dst`, its entries passed through edit(zipfile_out, info,
    data)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            edit(zout, info, zin.read(info))
    return dst


def hostile_fmus() -> dict:
    def absolute(z, info, data):
        z.writestr(info, data)
        if info.filename == "modelDescription.xml":
            z.writestr("/tmp/maglev-escaped.txt", b"x")

    def parent(z, info, data):
        z.writestr(info, data)
        if info.filename == "modelDescription.xml":
            z.writestr("resources/../../escaped.txt", b"x")

    def symlink(z, info, data):
        z.writestr(info, data)
        if info.filename == "modelDescription.xml":
            link = zipfile.ZipInfo("resources/link")
            link.external_attr = (stat.S_IFLNK | 0o777) << 16
            z.writestr(link, "/etc/passwd")

    def xxe(z, info, data):
        if info.filename == "modelDescription.xml":
            head = (
                b'<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/passwd">]>\n'
            )
            data = head + data.split(b"?>", 1)[1]
        z.writestr(info, data)

    def laughs(z, info, data):
        if info.filename == "modelDescription.xml":
            ents = "".join(f'<!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10))
            head = f'<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY l0 "lol">{ents}]>\n'.encode()
            data = head + data.split(b"?>", 1)[1]
        z.writestr(info, data)

    def no_resources(z, info, data):
        if not info.filename.startswith("resources/"):
            z.writestr(info, data)

    return {
        "absolute": (absolute, "absolute path"),
        "dotdot": (parent, "'..'"),
        "symlink": (symlink, "symbolic link"),
        "xxe": (xxe, "DOCTYPE"),
        "billion-laughs": (laughs, "DOCTYPE"),
        "no-resources": (no_resources, "without its resources/"),
    }


@pytest.mark.parametrize("case", hostile_fmus(), ids=list(hostile_fmus()))
def test_hostile_fmus_are_refused_by_simulate_and_export_ssp(built, tmp_path, capsys, case):
    edit, part = hostile_fmus()[case]
    folder = tmp_path / "fmus"
    shutil.copytree(built.folder, folder)
    target = folder / "MagLevPlant.fmu"
    rebuilt(built.paths["MagLevPlant"], target, edit)
    one_line(*simulate(tmp_path, folder, QUICK, capsys), "MagLevPlant.fmu", part)
    ssp = tmp_path / "x.ssp"
    rc, err = cli(
        ["export-ssp", str(tmp_path / "s.toml"), "--fmus", str(folder), "--out", str(ssp)], capsys
    )
    one_line(rc, err, "MagLevPlant.fmu", part)
    assert not ssp.exists() and not os.path.exists("/tmp/maglev-escaped.txt")


def test_export_ssp_refuses_an_fmu_over_1_gib_unpacked(built, tmp_path, capsys):
    folder = tmp_path / "fmus"
    shutil.copytree(built.folder, folder)

    def huge(z, info, data):
        z.writestr(info, data)
        if info.filename == "modelDescription.xml":
            with z.open(zipfile.ZipInfo("resources/huge.bin"), "w", force_zip64=True) as f:
                block = bytes(2**24)
                for _ in range(65):  # 1.02 GiB of zeros, a few MB compressed
                    f.write(block)

    rebuilt(built.paths["MagLevPlant"], folder / "MagLevPlant.fmu", huge)
    ssp = tmp_path / "x.ssp"
    rc, err = cli(["export-ssp", "step_slew", "--fmus", str(folder), "--out", str(ssp)], capsys)
    one_line(rc, err, "GiB unpacked")


def api_calls(fmus: Path, tmp: Path) -> dict:
    return {
        "design plant": (lambda: m.design_controllers(plant="x"), "plant"),
        "design weights": (lambda: m.design_controllers(weights=3), "weights"),
        "design nu huge": (lambda: m.design_controllers(nu=int(HUGE)), "nu"),
        "design grid": (lambda: m.design_controllers(grid="20"), "grid"),
        "design lpv": (lambda: m.design_controllers(lpv="no"), "lpv"),
        "build design": (lambda: m.build_fmus(42, tmp / "f"), "design_or_controllers"),
        "build out": (lambda: m.build_fmus(tmp, None), "out"),
        "build kind": (lambda: m.build_fmus(tmp, tmp / "f", kind=1), "kind"),
        "build platforms": (lambda: m.build_fmus(tmp, tmp / "f", "native", "linux64"), "platforms"),
        "simulate scenario": (lambda: m.simulate(42, fmus), "scenario"),
        "simulate fmus": (lambda: m.simulate("step_slew", None), "fmus"),
        "simulate controllers": (lambda: m.simulate("step_slew", fmus, "lpv"), "controllers"),
        "simulate kind": (lambda: m.simulate("step_slew", fmus, kind=3), "kind"),
        "simulate override": (
            lambda: m.simulate("step_slew", fmus, stop_time_s=int(HUGE)),
            "stop_time_s",
        ),
        "campaign campaign": (lambda: m.run_campaign(42, fmus, tmp / "c"), "campaign"),
        "campaign fmus": (lambda: m.run_campaign("paper_robustness", None, tmp / "c"), "fmus"),
        "campaign out": (lambda: m.run_campaign("paper_robustness", fmus, None), "out"),
        "campaign workers": (
            lambda: m.run_campaign("paper_robustness", fmus, tmp, workers="2"),
            "workers",
        ),
        "campaign progress": (
            lambda: m.run_campaign("paper_robustness", fmus, tmp, progress="y"),
            "progress",
        ),
        "campaign scheduler": (
            lambda: m.run_campaign("paper_robustness", fmus, tmp, scheduler=1),
            "scheduler",
        ),
    }


def test_api_arguments_of_the_wrong_type_are_parameter_errors(built, tmp_path):
    """Every public function: a MaglevError naming the argument (before: AttributeError or
    TypeError in 11 of 46 calls, and controllers="lpv" taken letter by letter)."""
    for case, (call, name) in api_calls(built.folder, tmp_path).items():
        with pytest.raises(MaglevError) as raised:
            call()
        assert name in str(raised.value) and "allowed" in str(raised.value), (case, raised.value)
        if case.split()[0] != "simulate" or case == "simulate override":
            continue
        assert isinstance(raised.value, ParameterError), (case, raised.value)
    assert not (tmp_path / "f").exists()
