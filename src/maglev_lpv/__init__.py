"""maglev-lpv: LPV attitude control of the MagLev CubeSat testbed, as FMI 2.0 FMUs.

design → controller files → FMUs → co-simulation → metrics/figures:

>>> import maglev_lpv as m
>>> d = m.design()                                            # doctest: +SKIP
>>> fmus = m.build_fmus(d, "fmus")                            # doctest: +SKIP
>>> runs = m.simulate("paper_ramp_nominal", fmus, controllers=["lpv"])  # doctest: +SKIP
>>> runs[0].metrics["overshoot_pct"]                          # doctest: +SKIP

Subpackages: ``maglev_lpv.design`` (plant, weights, H∞ and LPV synthesis, analysis),
``maglev_lpv.fmu_src`` (the FMUs), ``maglev_lpv.cosim`` (master, scenarios, metrics, SSP).
Note: ``maglev_lpv.design`` is the function below; import the subpackage's modules with
``from maglev_lpv.design import plant``.
"""

from __future__ import annotations

from .api import build_fmus, design, scenarios, simulate
from .design.settings import PAPER_DESIGN, DesignSettings
from .errors import FmuError, MaglevError, ParameterError, ScenarioError, SynthesisError

__all__ = [
    "PAPER_DESIGN",
    "DesignSettings",
    "FmuError",
    "MaglevError",
    "ParameterError",
    "ScenarioError",
    "SynthesisError",
    "build_fmus",
    "design",
    "scenarios",
    "simulate",
]
