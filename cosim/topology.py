"""The closed loop as other FMI importers see it: components, connections, recorded signals.

Used by the SSP export (cosim.ssp) and by the importer runners of the test suite. Three
components, named as in SSP_COMPONENTS,
    reference (SlewReference.fmu) ─ θ_ref, θ_final ─▶ controller ─ τ_cmd ─▶ plant (MagLevPlant.fmu)
    plant ─ θ ─▶ controller.

Execution order and the one-step delay. cosim.master runs Gauss-Seidel (controller, then plant):
at t_k the controller samples e_k = θ_ref(t_k) − θ(t_k) and the plant holds its new output
τ = C x_k+1 + D e_k on [t_k, t_k+1). A Jacobi importer (ecos, libcosim, fmpy.ssp; expected of
Simulink's FMU blocks, docs/simulink.md) gives every FMU the outputs of the others at t_k, steps
them all, then transfers: the plant holds the controller's output at t_k, C x_k + D e_k−1,
computed from the sample at t_k−1, one communication step (h) more delay on the whole controller
output than the master. The master runs the same FMUs in that order with
CoSimulation.run(..., order="jacobi"), and the importers are compared with that run.

Rows of a Jacobi trajectory: row k holds what every importer sees at the communication point
t_k = k·h: θ_ref, θ, ω, τ_dist at t_k, the controller outputs at t_k (τ_cmd, held by the plant on
[t_k, t_k+1), and ρ, the ρ sampled at t_k−1) and τ_applied = sat(τ_cmd).
"""

from __future__ import annotations

from maglev_lpv.interface import CONTROLLER_FMUS, PLANT_FMU, REFERENCE_FMU

from .scenario import Scenario

REFERENCE, CONTROLLER, PLANT = "reference", "controller", "plant"
SSP_COMPONENTS = (REFERENCE, CONTROLLER, PLANT)
"""Component (instance) names of the closed loop, in the Gauss-Seidel order of cosim.master."""

CONNECTIONS = (
    (REFERENCE, "theta_ref", CONTROLLER, "theta_ref"),
    (REFERENCE, "theta_final", CONTROLLER, "theta_final"),
    (PLANT, "theta", CONTROLLER, "theta"),
    (CONTROLLER, "tau_cmd", PLANT, "tau_cmd"),
)
"""(source component, output, sink component, input) of every connection."""

SIGNALS = {
    "theta_ref": (REFERENCE, "theta_ref"),
    "theta": (PLANT, "theta"),
    "omega": (PLANT, "omega"),
    "tau_cmd": (PLANT, "tau_cmd"),  # the plant's input: the torque it holds over the step
    "tau_applied": (PLANT, "tau_applied"),
    "tau_dist": (PLANT, "tau_dist"),
    "rho": (CONTROLLER, "rho"),
}
"""Trajectory column (after time) → (component, variable) that an importer records."""


def component_models(controller: str) -> dict[str, str]:
    """Component name → FMU model name for the closed loop of `controller` (e.g. "lpv")."""
    return {REFERENCE: REFERENCE_FMU, CONTROLLER: CONTROLLER_FMUS[controller], PLANT: PLANT_FMU}


def scenario_parameters(scenario: Scenario, controller: str) -> dict[str, dict[str, float | bool]]:
    """Component name → {FMU parameter: value [SI]} for `controller` in `scenario`."""
    return {
        REFERENCE: scenario.reference.fmu_parameters(),
        CONTROLLER: scenario.controller_fmu_parameters(controller),
        PLANT: scenario.plant_parameters(),
    }
