"""What the modelDescription.xml of a MagLev FMU has beyond pythonfmu's: units, exact start values,
ModelStructure with dependencies, generationTool and the co-simulation capability flags."""

from __future__ import annotations

from collections.abc import Iterable
from xml.etree.ElementTree import Element, SubElement

from .variables import UNITS, Var


def complete_model_description(
    root: Element, variables: Iterable[Var], starts: dict[str, float], generation_tool: str
) -> Element:
    """Add units, start values, ModelStructure and capability flags to pythonfmu's `root`.

    starts: the current value of every variable with a Real start (written exactly, repr);
    the variables' order in `root` gives the ModelStructure indices.
    """
    variables = list(variables)
    spec = {v.name: v for v in variables}
    root.set("generationTool", generation_tool)
    cosim = root.find("CoSimulation")
    cosim.set("canHandleVariableCommunicationStepSize", "true")
    cosim.set("canGetAndSetFMUstate", "true")
    cosim.set("canSerializeFMUstate", "true")
    cosim.set("canBeInstantiatedOnlyOncePerProcess", "false")

    used = sorted({v.unit for v in variables if v.unit})
    if used:
        unit_defs = Element("UnitDefinitions")
        for name in used:
            base, display = UNITS[name]
            unit = SubElement(unit_defs, "Unit", name=name)
            SubElement(unit, "BaseUnit", base)
            for dname, factor in display.items():
                SubElement(unit, "DisplayUnit", name=dname, factor=repr(factor))
        root.insert(list(root).index(cosim) + 1, unit_defs)

    index = {}
    for i, sv in enumerate(root.find("ModelVariables")):
        v, real = spec[sv.get("name")], sv.find("Real")
        index[v.name] = i + 1
        if real is not None and real.get("start") is not None:
            real.set("start", repr(float(starts[v.name])))  # exact round trip
        if v.unit:
            real.set("unit", v.unit)

    structure = root.find("ModelStructure")
    structure.clear()
    outputs = [v for v in variables if v.causality == "output"]
    if outputs:
        out_node = SubElement(structure, "Outputs")
        init_node = SubElement(structure, "InitialUnknowns")
        for v in sorted(outputs, key=lambda v: index[v.name]):
            deps = " ".join(str(i) for i in sorted(index[d] for d in v.depends))
            SubElement(out_node, "Unknown", index=str(index[v.name]), dependencies=deps)
            init = " ".join(str(i) for i in sorted(index[d] for d in v.initial_depends))
            SubElement(init_node, "Unknown", index=str(index[v.name]), dependencies=init)
    return root
