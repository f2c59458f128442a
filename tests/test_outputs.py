"""Outputs that never mix, tear or get lost, and inputs checked before any work: each test
reproduces a measured finding of the command line and shows it fixed."""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from maglev_lpv.cli import main
from maglev_lpv.cosim.scenario import SCENARIO_DIR
from maglev_lpv.errors import ParameterError
from maglev_lpv.outputs import output_folder
from support import lead_lag, table, write_controllers

QUICK = """controllers = ["hinf_pointing"]
stop_time_s = 5.0
step_s = 0.1
[reference]
profile = "step"
start_time_s = 1.0
final_deg = 5.0
"""


def digest(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under `folder`, by relative path."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def scenario_file(folder: Path, name: str = "quick", text: str = QUICK) -> Path:
    path = folder / f"{name}.toml"
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def start(args: list[str]) -> subprocess.Popen:
    """`maglev-lpv ARGS` in a child process, its stderr piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "maglev_lpv.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def cli(args: list[str], capsys) -> tuple[int, str]:
    rc = main(args)
    return rc, capsys.readouterr().err


def test_a_failed_design_leaves_the_previous_output(tmp_path, capsys):
    out = tmp_path / "d"
    write_controllers(out / "controllers")  # a previous, complete output
    (out / "design").mkdir()
    (out / "design" / "summary.json").write_text("{}")
    before = digest(out)
    rc, err = cli(["design", "--out", str(out), "--grid", "1"], capsys)
    assert rc == 2 and "grid = 1 is invalid" in err
    assert digest(out) == before and not list(tmp_path.glob(".d.*new*"))


def test_an_interrupted_command_leaves_the_previous_output(tmp_path):
    out = tmp_path / "runs"
    out.mkdir()
    (out / "metrics.json").write_text("[]")
    before = digest(out)
    with pytest.raises(KeyboardInterrupt), output_folder(out, keep=True) as tmp:
        (tmp / "metrics.json").write_text('[{"torn": ')  # half written when Ctrl-C comes
        raise KeyboardInterrupt
    assert digest(out) == before and sorted(p.name for p in tmp_path.iterdir()) == [
        ".runs.lock",
        "runs",
    ]


def test_build_fmus_replaces_the_whole_folder(built, tmp_path, capsys):
    out = tmp_path / "fmus"
    out.mkdir()
    (out / "LpvController.fmu").write_bytes(built.paths["LpvController"].read_bytes())  # stale
    controllers = write_controllers(tmp_path / "c", lpv=False)
    rc, _ = cli(["build-fmus", "--controllers", str(controllers), "--out", str(out)], capsys)
    assert rc == 0 and not (out / "LpvController.fmu").exists()
    assert len(list(out.glob("*.fmu"))) == 5


@pytest.mark.slow
def test_two_simulate_commands_on_one_output_lose_nothing(built, tmp_path):
    out = tmp_path / "runs"
    files = [scenario_file(tmp_path, f"quick{i}") for i in range(2)]
    procs = [
        start(["-q", "simulate", str(f), "--fmus", str(built.folder), "--out", str(out)])
        for f in files
    ]
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read()
    entries = json.loads((out / "metrics.json").read_text())
    assert sorted(e["scenario"] for e in entries) == ["quick0", "quick1"]
    assert all((out / e["csv"]).is_file() for e in entries)


@pytest.mark.slow
def test_two_build_fmus_commands_on_one_output_give_valid_fmus(tmp_path):
    controllers = write_controllers(tmp_path / "c")
    out = tmp_path / "fmus"
    procs = [
        start(["-q", "build-fmus", "--controllers", str(controllers), "--out", str(out)])
        for _ in range(2)
    ]
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
    fmus = sorted(out.glob("*.fmu"))
    assert len(fmus) == 6 and all(zipfile.ZipFile(f).testzip() is None for f in fmus)


def test_export_ssp_onto_an_input_fmu_is_refused(built, tmp_path, capsys):
    folder = tmp_path / "fmus"
    folder.mkdir()
    for path in built.paths.values():
        (folder / path.name).write_bytes(path.read_bytes())
    before = digest(folder)
    target = folder / "LpvController.fmu"
    rc, err = cli(
        ["export-ssp", "paper_ramp_nominal", "--fmus", str(folder), "--out", str(target)], capsys
    )
    assert rc == 2 and "is invalid" in err and "an input" in err
    assert digest(folder) == before


def test_an_output_that_is_a_file_fails_before_the_work(tmp_path, capsys, caplog):
    out = tmp_path / "taken"
    out.write_text("not a folder")
    with caplog.at_level("INFO", logger="maglev_lpv"):
        rc, err = cli(["design", "--out", str(out)], capsys)
    assert rc == 2 and "it is a file, allowed a folder" in err
    assert "LTI" not in caplog.text  # no synthesis ran


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("..", QUICK, "scenario name '..' is invalid"),
        ("metrics.json", QUICK, "scenario name 'metrics.json' is invalid"),
        ("quick", QUICK.replace('["hinf_pointing"]', '[["lpv"]]'), "controllers = ['lpv']"),
        ("quick", QUICK.replace('["hinf_pointing"]', '["lpv", "lpv"]'), "each controller once"),
        ("quick", QUICK.replace("stop_time_s = 5.0", "stop_time_s = 3e7"), "at most 1e+07 steps"),
        ("quick", QUICK + "[plant]\ntheta0 = 1e300\n", "plant.theta0 = 1e+300 is invalid"),
        ("quick", QUICK.replace("final_deg = 5.0", "final_deg = 1e308"), "reference.final_deg"),
        (
            "quick",
            QUICK + "[controller_parameters.switching]\nrho_switch = 0.1\n",
            "parameters of the controllers the scenario runs",
        ),
        ("quick", "controllers = ['lpv']\n# \xe9\n".encode("latin-1"), "not UTF-8"),
    ],
)
def test_bad_scenarios_are_one_line_errors_before_any_run(
    built, tmp_path, capsys, name, text, message
):
    path = scenario_file(tmp_path, name, text)
    out = tmp_path / "runs"
    rc, err = cli(["simulate", str(path), "--fmus", str(built.folder), "--out", str(out)], capsys)
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_corrupt_metrics_file_or_fmu_fails_before_the_runs(built, tmp_path, capsys):
    path = scenario_file(tmp_path)
    out = tmp_path / "runs"
    out.mkdir()
    (out / "metrics.json").write_text("[{")
    rc, err = cli(["simulate", str(path), "--fmus", str(built.folder), "--out", str(out)], capsys)
    assert rc == 2 and "not a metrics file" in err
    broken = tmp_path / "fmus"
    broken.mkdir()
    for p in built.paths.values():
        (broken / p.name).write_bytes(p.read_bytes()[:1000])
    rc, err = cli(
        ["simulate", str(path), "--fmus", str(broken), "--out", str(tmp_path / "r2")], capsys
    )
    assert rc == 2 and "not an FMU (not a zip archive)" in err


def test_a_controller_that_destabilizes_the_loop_is_refused(tmp_path, capsys):
    controllers = write_controllers(tmp_path / "c")
    lead = lead_lag()
    lead.C = -lead.C  # positive feedback
    lead.D = -lead.D
    table("hinf_slewing", [lead], [0.0]).write(controllers / "hinf_slewing.json")
    rc, err = cli(
        ["build-fmus", "--controllers", str(controllers), "--out", str(tmp_path / "f")], capsys
    )
    assert rc == 2 and "hinf_slewing.json: the loop with the plant is unstable at ρ = 0°" in err
    assert not (tmp_path / "f").exists()


def test_check_output_refuses_an_output_inside_an_input(tmp_path):
    from maglev_lpv.outputs import check_output

    with pytest.raises(ParameterError, match="an input"):
        check_output(tmp_path / "fmus" / "x", inputs=[tmp_path / "fmus"])
    assert check_output(tmp_path / "new" / "x") == (tmp_path / "new" / "x").resolve()
    assert SCENARIO_DIR.is_dir()


def test_outputs_get_the_permissions_of_a_plain_folder(tmp_path):
    plain = tmp_path / "plain"
    plain.mkdir()
    with output_folder(tmp_path / "made") as tmp:
        (tmp / "x").write_text("1")
    assert (tmp_path / "made").stat().st_mode == plain.stat().st_mode


def _stop_after(args: list[str], first_line: str, signum: int, delay: float) -> tuple[int, str]:
    """Run `maglev-lpv ARGS`, send `signum` `delay` s after the line starting `first_line`;
    (exit code, stderr)."""
    proc = start(args)
    try:
        seen = ""
        while not seen.startswith(first_line):
            seen = proc.stderr.readline()
            assert seen, "the command ended before the signal"
        time.sleep(delay)
        proc.send_signal(signum)
        return proc.wait(timeout=60), proc.stderr.read()
    finally:
        proc.kill()


@pytest.mark.slow
def test_an_interrupted_simulate_leaves_the_previous_results(built, tmp_path):
    long = scenario_file(
        tmp_path,
        "long",
        QUICK.replace("stop_time_s = 5.0", "stop_time_s = 600.0").replace(
            "step_s = 0.1", "step_s = 0.002"
        ),
    )
    out = tmp_path / "runs"
    assert (
        main(
            [
                "-q",
                "simulate",
                str(scenario_file(tmp_path)),
                "--fmus",
                str(built.folder),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    before = digest(out)
    rc, err = _stop_after(
        ["simulate", str(long), "--fmus", str(built.folder), "--out", str(out)],
        "scenario long",
        signal.SIGINT,
        1.0,
    )
    assert rc == 130 and "stopped by SIGINT" in err
    assert digest(out) == before


@pytest.mark.slow
def test_a_terminated_design_leaves_the_previous_output(tmp_path):
    out = tmp_path / "d"
    write_controllers(out / "controllers")
    before = digest(out)
    rc, err = _stop_after(["design", "--out", str(out)], "== frozen grid", signal.SIGTERM, 0.5)
    assert rc == 143 and "stopped by SIGTERM" in err
    assert digest(out) == before
