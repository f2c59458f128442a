"""The native FMUs against a hostile host: non-finite and out-of-range values, bad steps, calls in
the wrong phase, invalid value references and NULL pointers, corrupted FMU states and states of
another FMU, odd instance names, the sensor delay line at its limit, thousands of instances.

Each scenario runs in a subprocess (native_host.py, ctypes), so that a crash of an FMU is a
failed test and not a dead pytest; the slow test runs every scenario again on binaries built
with -fsanitize=address,undefined from the FMUs' own sources.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from maglev_lpv.interface import PLANT_FMU, REFERENCE_FMU

HOST = Path(__file__).with_name("native_host.py")
OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3


@pytest.fixture(scope="module")
def unzipped(built_native, tmp_path_factory) -> dict[str, Path]:
    """{model: the unzipped native FMU folder}."""
    root = tmp_path_factory.mktemp("native_unzipped")
    folders = {}
    for name, fmu in built_native.paths.items():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(root / name)
        folders[name] = root / name
    return folders


def run_host(
    scenario: str,
    folders: dict[str, Path],
    binaries: dict[str, Path] | None = None,
    env: dict[str, str] | None = None,
) -> dict:
    """native_host.py `scenario` on every FMU of `folders` (binaries: replacements) in a
    subprocess; its JSON result. A crash (signal, sanitizer report) fails the test."""
    binaries = binaries or {}
    args = [f"{folder}={binaries.get(name, '')}" for name, folder in folders.items()]
    proc = subprocess.run(
        [sys.executable, str(HOST), scenario, *args],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, **(env or {})},
    )
    assert proc.returncode == 0, (
        f"{scenario} killed the host (exit status {proc.returncode}): {proc.stderr[-3000:]}"
    )
    return json.loads(proc.stdout.splitlines()[-1])


def test_hostile_parameter_and_input_values_never_crash(unzipped) -> None:
    for name, seen in run_host("hostile_values", unzipped).items():
        assert set(seen["statuses"]) <= {OK, WARNING, DISCARD, ERROR}, name


def test_bad_steps_discard_and_leave_the_time(unzipped) -> None:
    for name, seen in run_host("bad_steps", unzipped).items():
        for case in (
            "1.0,0.0",
            "1.0,-0.01",
            "1.0,nan",
            "1.0,inf",
            "nan,0.01",
            "inf,0.01",
            "0.0,0.01",
            "1.5,0.01",
        ):
            assert seen[case] == [DISCARD, 1.0], (name, case)
        assert seen["1.0,5e-324"] == [OK, 1.0], name  # t + h == t
        if name != PLANT_FMU:  # (the plant refuses 1e300 s: too many RK4 sub-steps)
            assert seen["1.0,1e+300"] == [OK, 1e300], name


def test_a_step_beyond_the_largest_double_is_discarded_and_the_state_stays_restorable(
    unzipped,
) -> None:
    for name, seen in run_host("huge_time", unzipped).items():
        assert seen == {"step": DISCARD, "time": 1.7e308, "restore": OK}, name


def test_every_call_in_every_phase(unzipped) -> None:
    allowed = {
        "instantiated": {"setup", "enter", "reset"},
        "initialization": {"exit", "reset"},
        "stepping": {"step", "terminate", "reset"},
        "terminated": {"reset"},
    }
    for name, seen in run_host("wrong_phase", unzipped).items():
        for phase, calls in seen.items():
            for call, status in calls.items():
                if call.endswith(", reset, run"):
                    assert status == OK, (name, phase, call)  # fmi2Reset works from anywhere
                else:
                    expected = OK if call in allowed[phase] else ERROR
                    assert status == expected, (name, phase, call)


def test_invalid_value_references_and_null_pointers_are_refused(unzipped) -> None:
    for name, seen in run_host("value_references", unzipped).items():
        for case, status in seen.items():
            if "nvr=0 NULL" in case or case.startswith("FreeFMUstate") or "works" in case:
                assert status == OK, (name, case)
            elif case.startswith(("GetStatus", "GetIntegerStatus", "GetStringStatus")):
                assert status in (DISCARD, ERROR), (name, case)
            elif case.startswith("SetDebugLogging categories"):
                assert status == OK, (name, case)
            else:
                assert status == ERROR, (name, case)


def test_instantiate_refuses_a_wrong_guid_or_model_exchange_and_survives_null_arguments(
    unzipped,
) -> None:
    refused = {"guid wrong", "guid NULL", "guid prefix", "model exchange", "kind 7"}
    for name, seen in run_host("instantiation", unzipped).items():
        for case, (instance, run) in seen.items():
            expected = [False, None] if case in refused else [True, OK]
            assert [instance, run] == expected, (name, case)


def test_the_callbacks_are_copied_at_instantiation(unzipped) -> None:
    # the host's fmi2CallbackFunctions struct overwritten after fmi2Instantiate
    for name, seen in run_host("callbacks_copied", unzipped).items():
        assert seen["logged"] >= 1, name


def test_instance_names_reach_the_logger_whole_and_escaped(unzipped) -> None:
    for name, seen in run_host("names_and_logging", unzipped).items():
        assert seen.pop("bad formats") == [], name  # every '%' escaped for a printf logger
        for instance, log in seen.items():
            assert log["messages"] == 2 and log["starts with the name"], (name, instance)


def test_corrupted_or_truncated_serialized_states_are_refused(unzipped) -> None:
    for name, seen in run_host("states", unzipped).items():
        refused = {k: v for k, v in seen.items() if k not in ("good", "restored")}
        refused.pop("corrupted words accepted")  # plain numbers: accepted, then stepped
        assert seen["good"] == OK and seen["restored"], name
        assert set(refused.values()) == {ERROR}, (name, refused)


def test_states_of_another_fmu_are_refused_before_they_are_read(unzipped) -> None:
    three = {k: unzipped[k] for k in (PLANT_FMU, REFERENCE_FMU, "LpvController")}
    for pair, seen in run_host("other_model", three).items():
        a, _, b = pair.partition(" <- ")
        step = seen.pop("step")
        assert step == OK, pair  # the instance unharmed
        assert set(seen.values()) == ({OK} if a == b else {ERROR}), (pair, seen)


def test_a_state_of_another_instance_can_be_set_serialized_and_freed(unzipped) -> None:
    for name, seen in run_host("other_instance", unzipped).items():
        assert seen.pop("serialize") > 0
        assert seen == {
            "set": OK,
            "same outputs": True,
            "same bytes": True,
            "step": OK,
            "free": OK,
            "after free of a": OK,
        }, name


def test_the_sensor_delay_line_at_its_limit(unzipped) -> None:
    seen = run_host("sensor_delay", unzipped)
    controllers = {k: v for k, v in seen.items() if v}
    assert len(controllers) == 4, seen.keys()
    for name, result in controllers.items():
        assert result == {
            "init": OK,
            "steps": OK,
            "first change": 1010,  # theta changed before doStep 10, seen 1000 steps later
            "set delay after init": ERROR,  # a fixed parameter
            "restore in another instance": OK,
            "replayed": True,
            "reset then delay 1001": WARNING,
            "step with 1001": DISCARD,
        }, name


def test_a_restored_doStep_counter_at_int64_max_discards_instead_of_overflowing(
    unzipped,
) -> None:
    for name, seen in run_host("counter_overflow", unzipped).items():
        if seen:
            assert seen["deserialize"] == OK and seen["set"] == OK, name
            assert seen["step"] == DISCARD and seen["step again"] == DISCARD, name


def test_thousands_of_instances_do_not_leak(unzipped) -> None:
    for name, seen in run_host("cycles", unzipped).items():
        # an instance with its FMU states is a few kB to tens of kB: 3000 leaked ones, >10 MB
        assert seen["after"] - seen["before"] < 2048, (name, seen)


SCENARIOS = (
    "hostile_values",
    "bad_steps",
    "huge_time",
    "wrong_phase",
    "value_references",
    "instantiation",
    "callbacks_copied",
    "names_and_logging",
    "states",
    "other_model",
    "other_instance",
    "sensor_delay",
    "counter_overflow",
    "cycles",
)


def sanitizer_runtime() -> str | None:
    """libasan's path from gcc, None without gcc or the runtime."""
    gcc = shutil.which("gcc")
    if not gcc:
        return None
    path = subprocess.run([gcc, "-print-file-name=libasan.so"], capture_output=True, text=True)
    lib = path.stdout.strip()
    return lib if os.path.isabs(lib) and Path(lib).exists() else None


@pytest.mark.slow
@pytest.mark.skipif(sanitizer_runtime() is None, reason="needs gcc with libasan (ASan/UBSan)")
def test_every_scenario_is_clean_under_address_and_undefined_behaviour_sanitizers(
    unzipped, tmp_path
) -> None:
    binaries = {}
    for name, folder in unzipped.items():
        sources = folder / "sources"
        binaries[name] = tmp_path / f"{name}.so"
        subprocess.run(
            [
                "gcc",
                "-std=c99",
                "-O1",
                "-g",
                "-fno-omit-frame-pointer",
                "-ffp-contract=off",
                "-fsanitize=address,undefined",
                "-fno-sanitize-recover=all",
                "-fPIC",
                "-shared",
                "-I",
                str(sources),
                "-o",
                str(binaries[name]),
                *map(str, sorted(sources.glob("*.c"))),
                "-lm",
            ],
            check=True,
        )
    env = {
        "LD_PRELOAD": sanitizer_runtime(),
        "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0",  # (Python's own leaks)
        "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
        "CYCLES": "300",
    }
    for scenario in SCENARIOS:
        run_host(scenario, unzipped, binaries, env)
