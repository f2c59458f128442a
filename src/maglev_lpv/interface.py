"""The contract between the stages: controller and FMU names, the FMUs' signal names, and the
paper's slew reference as the default of every reference.

design writes controller files named after CONTROLLER_FMUS' keys, fmu_src builds the FMUs named
after its values, cosim connects them by the variable names below. The FMU runtime cannot import
this module (it runs inside the FMUs with numpy and the standard library only); a test checks that
its variable tables match these names.
"""

from __future__ import annotations

import math

CONTROLLER_FMUS = {
    "lpv": "LpvController",
    "hinf_pointing": "HinfPointingController",
    "hinf_slewing": "HinfSlewingController",
    "switching": "SwitchingController",
}
"""Controller name (scenarios, controller files) → FMU model name."""

CONTROLLER_DATA = {
    "lpv": ("lpv",),
    "hinf_pointing": ("hinf_pointing",),
    "hinf_slewing": ("hinf_slewing",),
    "switching": ("hinf_slewing", "hinf_pointing"),
}
"""Controller name → the controller data files `<name>.json` its FMU carries in resources/."""

FMU_KINDS = ("pythonfmu", "native")
"""FMU kinds: pythonfmu (the default: the runtime in an embedded Python interpreter) or native
(the same FMUs in C, no execution tool: for Simulink, OpenModelica and other non-Python hosts)."""

PLANT_FMU = "MagLevPlant"
REFERENCE_FMU = "SlewReference"
FMU_MODELS = (PLANT_FMU, *CONTROLLER_FMUS.values(), REFERENCE_FMU)
"""Every FMU model name, in build order."""

CONTROLLER_INPUTS = ("theta_ref", "theta_final", "theta")  # [rad]
CONTROLLER_OUTPUTS = ("tau_cmd", "rho")  # [N·m], [rad]
PLANT_INPUTS = ("tau_cmd",)  # [N·m]
PLANT_OUTPUTS = ("theta", "omega", "tau_applied", "tau_dist")  # [rad], [rad/s], [N·m], [N·m]
REFERENCE_OUTPUTS = ("theta_ref", "theta_final")  # [rad]
PLANT_INITIAL_STATE = ("theta0", "omega0")  # plant FMU parameters besides the plant constants
SENSOR_PARAMETERS = ("sensor_bias", "sensor_noise", "sensor_seed", "sensor_delay")
"""The attitude sensor in every controller FMU: bias and noise standard deviation [rad], noise
seed, delay [communication steps]; all 0 by default (the controller sees θ as it is)."""
MAX_SENSOR_SEED = 2**31 - 1  # an FMI Integer
MAX_SENSOR_DELAY = 1000  # [communication steps]

PAPER_RAMP = {
    "t_start": 20.0,  # [s]
    "rate": math.radians(1.0),  # [rad/s]
    "theta_start": 0.0,  # [rad]
    "theta_end": math.pi,  # [rad]
    "step": False,
}
"""The paper's slew (180° at 1 °/s from t = 20 s) as SlewReference FMU parameters [SI]: the start
values of that FMU and the defaults of a scenario's reference."""
