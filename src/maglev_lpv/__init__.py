"""maglev-lpv: LPV attitude control of the MagLev CubeSat testbed, as FMI 2.0 FMUs.

design → controller files → FMUs → co-simulation → metrics/figures:

>>> import maglev_lpv as m
>>> d = m.design_controllers()                # the paper's design; no files written
>>> sorted(d.controllers)
['hinf_pointing', 'hinf_slewing', 'lpv']
>>> fmus = m.build_fmus(d, "fmus")            # {model name: .fmu path}
>>> runs = m.simulate("paper_ramp_nominal", fmus, controllers=["lpv"])
>>> metrics = runs[0].metrics                 # times in s, angles in deg
>>> metrics["t_settle_1deg_s"] < 400 and abs(metrics["final_error_deg"]) < 0.1
True

Subpackages: ``maglev_lpv.design`` (plant, weights, H∞ and LPV synthesis, analysis),
``maglev_lpv.fmu_src`` (the FMUs), ``maglev_lpv.cosim`` (master, scenarios, metrics, SSP),
``maglev_lpv.campaign`` (robustness campaigns on Dask), ``maglev_lpv.paper`` (the paper job).
"""

from __future__ import annotations

from . import startup  # noqa: F401, I001 (first: the program's signal handlers, see startup)

# isort: split
from maglev_lpv.design.settings import PAPER_DESIGN, DesignSettings

from .api import build_fmus, campaigns, design_controllers, run_campaign, scenarios, simulate
from .errors import (
    CampaignError,
    FmuError,
    MaglevError,
    MissingExtraError,
    ParameterError,
    ScenarioError,
    SynthesisError,
)

__all__ = [
    "PAPER_DESIGN",
    "CampaignError",
    "DesignSettings",
    "FmuError",
    "MaglevError",
    "MissingExtraError",
    "ParameterError",
    "ScenarioError",
    "SynthesisError",
    "build_fmus",
    "campaigns",
    "design_controllers",
    "run_campaign",
    "scenarios",
    "simulate",
]
