"""The native FMUs' C numerics against the Python runtime's and scipy's, on the real design."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from maglev_lpv.fmu_src.native.generate import C_DIR
from maglev_lpv.fmu_src.runtime.numerics import ControllerData, zoh

HARNESS = r"""
#include <stdio.h>
#include "maglev_numerics.h"
/* stdin: n h, then A (n x n, row-major) and b (n); stdout: Ad, then bd (%.17g each) */
int main(void) {
    int n; double h, a[400], b[20], ad[400], bd[20], work[7 * 21 * 21];
    if (scanf("%d %lf", &n, &h) != 2 || n < 1 || n > 20) return 1;
    for (int i = 0; i < n * n; i++) if (scanf("%lf", &a[i]) != 1) return 1;
    for (int i = 0; i < n; i++) if (scanf("%lf", &b[i]) != 1) return 1;
    if (zoh(n, a, b, h, ad, bd, work) != 0) return 2;
    for (int i = 0; i < n * n; i++) printf("%.17g\n", ad[i]);
    for (int i = 0; i < n; i++) printf("%.17g\n", bd[i]);
    return 0;
}
"""


@pytest.fixture(scope="module")
def c_zoh(tmp_path_factory) -> Path:
    """The native runtime's zoh() in a small program (the FMUs export only the FMI functions)."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    folder = tmp_path_factory.mktemp("c_zoh")
    (folder / "harness.c").write_text(HARNESS)
    exe = folder / "zoh"
    flags = ["-std=c99", "-O2", "-ffp-contract=off"]  # as native.compiler.FLAGS
    subprocess.run(
        [cc, *flags, "-I", str(C_DIR), str(folder / "harness.c"), str(C_DIR / "maglev_numerics.c")]
        + ["-lm", "-o", str(exe)],
        check=True,
    )
    return exe


def run_c(exe: Path, a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    n = a.shape[0]
    numbers = " ".join(repr(float(x)) for x in (*a.ravel(), *b.ravel()))
    out = subprocess.run([exe], input=f"{n} {h!r}\n{numbers}\n", capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    values = np.array([float(x) for x in out.stdout.split()])
    return values[: n * n].reshape(n, n), values[n * n :]


def relative(x: np.ndarray, reference: np.ndarray) -> float:
    return float(np.max(np.abs(x - reference)) / np.max(np.abs(reference)))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["hinf_pointing", "hinf_slewing", "lpv"])
def test_the_c_zoh_is_the_runtimes_on_every_table_entry(designed, c_zoh, name) -> None:
    """Every entry and interval midpoint of the design's tables at the paper's 0.1 s step and at
    0.01 s: the C and the Python [6/6] Padé ZOHs agree to 1e-11 and are both within 1e-10 of
    scipy's more accurate expm (measured worst, LPV at 0.1 s: 1.9e-12 apart, 8.3e-12 and
    6.9e-12 from scipy's; pointing H∞: 2.1e-14 apart, 3.9e-13 from scipy's), relative to the
    largest entry."""
    table = ControllerData(json.loads((designed / "controllers" / f"{name}.json").read_text()))
    grid = (
        table.rho
        if not table.scheduled
        else np.r_[table.rho, 0.5 * (table.rho[1:] + table.rho[:-1])]
    )
    for h in (0.1, 0.01):
        for rho in grid:
            a, b, _, _ = table.at(float(rho))
            ad_py, bd_py = zoh(a, b, h)
            ad_c, bd_c = run_c(c_zoh, a, b[:, 0], h)
            n = a.shape[0]
            m = np.zeros((n + 1, n + 1))
            m[:n, :n], m[:n, n:] = a * h, b * h
            exact = expm(m)
            assert relative(ad_c, ad_py) < 1e-11 and relative(bd_c, bd_py[:, 0]) < 1e-11, rho
            for ad, bd in ((ad_py, bd_py[:, 0]), (ad_c, bd_c)):
                assert relative(ad, exact[:n, :n]) < 1e-10 and relative(bd, exact[:n, n]) < 1e-10


def test_the_c_zoh_refuses_a_step_where_the_runtimes_scaling_overflows(c_zoh) -> None:
    """x' = u over h: ||[[0, h], [0, 0]]||_1 = h. From h = 2^1022 the scaling 2^s of expm is
    2^1024: Python's 2.0**s raises OverflowError (the doStep discards); the C refuses too instead
    of dividing by inf (which gave Ad = 1, Bd = 0: a wrong step accepted)."""
    a, b = np.zeros((1, 1)), np.ones((1, 1))
    for h in (1.5 * 2.0**1021, 2.0**1022, 1.5 * 2.0**1022):
        try:
            ad_py, bd_py = zoh(a, b, h)
        except OverflowError:
            ad_py = None
        out = subprocess.run([c_zoh], input=f"1 {h!r}\n0.0 1.0\n", capture_output=True, text=True)
        if ad_py is None:
            assert out.returncode == 2, (h, out.stdout)
        else:
            ad_c, bd_c = run_c(c_zoh, a, b[:, 0], h)
            assert np.array_equal(ad_c, ad_py) and np.array_equal(bd_c, bd_py[:, 0]), h
