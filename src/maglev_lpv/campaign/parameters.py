"""The names of a campaign's parameters: one grammar, parsed once (ParameterName.parse), for what a
name sets in the scenario and in the controller FMUs.

Names: ``stop_time_s``, ``step_s``, ``anti_windup`` (scenario-file keys), ``reference.<key>``,
``plant.<key>``, ``sensor.<key>`` (the keys of those scenario tables), ``controllers.<FMU
parameter>`` (every controller of the campaign), ``controller_parameters.<controller>.<FMU
parameter>`` (one) and the derived ``thruster_authority`` (a factor on the plant's tau_max).
"""

from __future__ import annotations

from dataclasses import dataclass

from maglev_lpv.cosim.scenario import PLANT_KEYS, REFERENCE_KEYS, SENSOR_KEYS

from ..errors import CampaignError
from ..interface import CONTROLLER_FMUS, SENSOR_PARAMETERS

SCENARIO_PARAMETERS = ("stop_time_s", "step_s", "anti_windup")
AUTHORITY = "thruster_authority"
TABLES = {"reference": REFERENCE_KEYS, "plant": PLANT_KEYS, "sensor": SENSOR_KEYS}
"""Scenario tables a name can set a key of, with their keys."""
EVERY_CONTROLLER, ONE_CONTROLLER = "controllers", "controller_parameters"
SENSOR_FMU = dict(zip(SENSOR_KEYS, SENSOR_PARAMETERS, strict=True))  # [sensor] key → FMU name


@dataclass(frozen=True)
class ParameterName:
    """A parsed parameter name: `group` "" (a top-level scenario key, or thruster_authority), a
    key of TABLES, EVERY_CONTROLLER or ONE_CONTROLLER (then `controller` names it); `key` the
    scenario key or the FMU parameter it sets. str() gives the name as written."""

    text: str
    group: str
    key: str
    controller: str = ""

    @classmethod
    def parse(
        cls, text: str, controllers: tuple[str, ...] = tuple(CONTROLLER_FMUS)
    ) -> ParameterName:
        """The name `text` of a campaign of `controllers`; CampaignError listing the allowed
        names otherwise."""
        group, _, rest = text.partition(".")
        controller, _, own = rest.partition(".")
        if text in (*SCENARIO_PARAMETERS, AUTHORITY):
            return cls(text, "", text)
        if group in TABLES and rest in TABLES[group]:
            return cls(text, group, rest)
        if group == EVERY_CONTROLLER and rest and "." not in rest:
            return cls(text, group, rest)
        if group == ONE_CONTROLLER and controller in controllers and own and "." not in own:
            return cls(text, group, own, controller)
        allowed = (
            f"{', '.join((*SCENARIO_PARAMETERS, AUTHORITY))}, "
            + "".join(f"{g}.<{'|'.join(keys)}>, " for g, keys in TABLES.items())
            + f"{EVERY_CONTROLLER}.<controller FMU parameter>, "
            f"{ONE_CONTROLLER}.<{'|'.join(controllers)}>.<FMU parameter>"
        )
        raise CampaignError(f"unknown parameter {text!r}: allowed {allowed}")

    def __str__(self) -> str:
        return self.text

    def controllers(self, campaign: tuple[str, ...]) -> tuple[str, ...]:
        """The controllers (of those of the `campaign`) whose FMU parameter `key` it sets."""
        if self.group == EVERY_CONTROLLER:
            return campaign
        return (self.controller,) if self.group == ONE_CONTROLLER else ()

    def fmu_parameters(self, campaign: tuple[str, ...]) -> list[tuple[str, str]]:
        """(controller, FMU parameter) of every controller FMU parameter it sets directly: its
        own for the controller groups, the sensor model's for a [sensor] key."""
        if self.group == "sensor":
            return [(c, SENSOR_FMU[self.key]) for c in campaign]
        return [(c, self.key) for c in self.controllers(campaign)]

    def targets(self, campaign: tuple[str, ...]) -> set[str]:
        """What it sets: scenario keys and "controller/FMU parameter", to find two parameters
        that set the same thing."""
        if self.text == AUTHORITY:
            return {"plant.tau_max"}
        if self.text == "anti_windup":
            return {f"{c}/anti_windup" for c in campaign}
        fmu = {f"{c}/{p}" for c, p in self.fmu_parameters(campaign)}
        return fmu if self.group in (EVERY_CONTROLLER, ONE_CONTROLLER) else {self.text, *fmu}
