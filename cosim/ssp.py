"""SSP 1.0 export of one closed loop: `maglev-lpv export-ssp SCENARIO.toml --fmus DIR --out X.ssp`.

Archive layout:
    SystemStructure.ssd      system "closed_loop": components reference, controller, plant
                             (cosim.topology.SSP_COMPONENTS) with their input/output connectors and
                             units, the four connections, OMSimulator's annotation (system type
                             and fixed step), Units, DefaultExperiment (0..stop time; the
                             communication step in two more annotations, SSP 1.0 has no field for
                             it: our own, and the Open Simulation Platform's FixedStepAlgorithm
                             that libcosim reads)
    resources/<Model>.fmu    the three FMUs
    resources/<component>.ssv  the scenario's parameter values [SI] of that component, all in one
                             parameter set named after the scenario (e.g. paper_ramp_nominal)
The parameter set is bound per component (names relative to the component): ecos reads only
component-level bindings. Importers: ecos applies the set when asked for it by name
(`--parameterSet NAME`, `init(parameter_set=NAME)`); fmpy.ssp.simulate_ssp ignores the bindings
of the SSD, pass fmpy_parameter_set(ssp) to it instead.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
from fmpy import read_model_description

from maglev_lpv.errors import FmuError, ParameterError
from maglev_lpv.interface import CONTROLLER_FMUS

from .fmi import archive_resource_json, check_archive
from .scenario import Scenario
from .topology import CONNECTIONS, PLANT, SIGNALS, component_models, scenario_parameters
from .trajectory import Trajectory

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "mlv": "https://maglev-lpv/ssp-annotations",
    # libcosim's SSP 1.0 reader matches the literal prefixes ssd:, ssc:, ssv: and osp:
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    # OMSimulator's reader (pugixml) matches the literal prefixes ssd:, ssc: and oms:
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)
STEP_ANNOTATION = "org.maglev-lpv.communication"
OSP_ANNOTATION = "com.opensimulationplatform"
"""Annotation type of the OSP's algorithm choice: libcosim takes its fixed step from it (without
it, libcosimpy's CosimExecution.from_ssp_file(path) with no step size crashes)."""
OMS_ANNOTATION = "org.openmodelica"
"""Annotation type of OMSimulator's settings. OMSimulator takes the type of a system only from
<oms:Annotations><oms:SimulationInformation> in the first ssc:Annotation of the system's
ssd:Annotations, if that one has this type (without it the import fails: "Unable to add
System"); a FixedStepMaster there makes it a weakly coupled (co-simulation) system stepped with
the master algorithm named by its description, "oms-ma" for the fixed step stepSize [s]."""
OMS_FIXED_STEP_MASTER = "oms-ma"
OMS_RELATIVE_TOLERANCE = 1e-4
"""relativeTolerance of the FixedStepMaster: OMSimulator's default; its schema requires one."""
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _q(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


def _el(parent: ET.Element | None, tag: str, **attrib: str) -> ET.Element:
    return ET.Element(_q(tag), attrib) if parent is None else ET.SubElement(parent, _q(tag), attrib)


def _units(parent: ET.Element, tag: str, used: set[str], descriptions: list) -> None:
    """<tag> with one ssc:Unit per used unit name, base-unit exponents from the FMUs."""
    if not used:
        return
    units = _el(parent, tag)
    for name in sorted(used):
        unit = next(u for md in descriptions for u in md.unitDefinitions if u.name == name)
        exps = {
            b: str(getattr(unit.baseUnit, b)) for b in BASE_UNITS if getattr(unit.baseUnit, b, 0)
        }
        _el(_el(units, "ssc:Unit", name=name), "ssc:BaseUnit", **exps)


def _decimal(value: float) -> str:
    """`value` as an xs:decimal literal (no exponent), the shortest that reads back as `value`."""
    return np.format_float_positional(float(value), unique=True, trim="0")


def _literal(kind: str, value: float | bool | int) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    return repr(int(value)) if kind == "Integer" else repr(float(value))


def _ssv(name: str, values: dict[str, float | bool | int], variables: dict, md) -> bytes:
    """An ssv:ParameterSet document `name` with `values` typed and united from the FMU."""
    root = _el(None, "ssv:ParameterSet", version="1.0", name=name)
    params = _el(root, "ssv:Parameters")
    used = set()
    for key, value in values.items():
        v = variables[key]
        attrib = {"value": _literal(v.type, value)}
        if v.type == "Real" and v.unit:
            attrib["unit"] = v.unit
            used.add(v.unit)
        _el(_el(params, "ssv:Parameter", name=key), f"ssv:{v.type}", **attrib)
    _units(root, "ssv:Units", used, [md])
    return ET.tostring(root, xml_declaration=True, encoding="UTF-8")


def export_ssp(scenario: Scenario, fmus: Path, out: Path, controller: str | None = None) -> Path:
    """Write the closed loop of `controller` (default: the scenario's first) as an SSP archive.

    `fmus`: folder with the built .fmu files; parameter values [SI] from the scenario
    (cosim.topology.scenario_parameters), the plant constants it does not set from the plant
    FMU (the design's). Returns the archive path.
    """
    controller = controller or scenario.controllers[0]
    if controller not in CONTROLLER_FMUS:
        raise ParameterError(
            f"controller {controller!r} is invalid: allowed {', '.join(CONTROLLER_FMUS)}"
        )
    models = component_models(controller)
    paths = {c: Path(fmus) / f"{m}.fmu" for c, m in models.items()}
    for path in paths.values():
        if not path.is_file():
            raise FmuError(f"FMU not found: {path} (run `maglev-lpv build-fmus`)")
        check_archive(path)  # what the SSP packs must be safe for its importers to unpack
    # the plant constants the scenario does not set are the plant FMU's (the design's), as in
    # the runs of cosim.run
    scenario = scenario.on_plant(archive_resource_json(paths[PLANT], "parameters.json") or {})
    descriptions = {c: read_model_description(str(p)) for c, p in paths.items()}
    variables = {c: {v.name: v for v in md.modelVariables} for c, md in descriptions.items()}
    values = scenario_parameters(scenario, controller)
    for c, params in values.items():
        unknown = [
            k
            for k in params
            if variables[c].get(k) is None or variables[c][k].causality != "parameter"
        ]
        if unknown:
            raise FmuError(f"{models[c]}.fmu has no parameter(s) {', '.join(unknown)}")

    root = _el(
        None,
        "ssd:SystemStructureDescription",
        version="1.0",
        name=f"{scenario.name}_{controller}",
        generationTool="maglev-lpv cosim.ssp",
        description=scenario.description or scenario.name,
    )
    system = _el(
        root,
        "ssd:System",
        name="closed_loop",
        description=f"SlewReference -> {models['controller']} -> MagLevPlant",
    )
    elements = _el(system, "ssd:Elements")
    used_units: set[str] = set()
    files: dict[str, bytes] = {}
    for c, md in descriptions.items():
        comp = _el(
            elements,
            "ssd:Component",
            name=c,
            type="application/x-fmu-sharedlibrary",
            source=f"resources/{models[c]}.fmu",
        )
        connectors = _el(comp, "ssd:Connectors")
        for v in md.modelVariables:
            if v.causality in ("input", "output") and v.type == "Real":
                con = _el(connectors, "ssd:Connector", name=v.name, kind=v.causality)
                _el(con, "ssc:Real", **({"unit": v.unit} if v.unit else {}))
                used_units |= {v.unit} if v.unit else set()
        if values[c]:
            source = f"resources/{c}.ssv"
            bindings = _el(comp, "ssd:ParameterBindings")
            _el(bindings, "ssd:ParameterBinding", source=source)
            files[source] = _ssv(scenario.name, values[c], variables[c], md)
    connections = _el(system, "ssd:Connections")
    for src, out_var, sink, in_var in CONNECTIONS:
        _el(
            connections,
            "ssd:Connection",
            startElement=src,
            startConnector=out_var,
            endElement=sink,
            endConnector=in_var,
        )
    # OMSimulator: first (only) annotation of the system, see OMS_ANNOTATION
    oms = _el(_el(system, "ssd:Annotations"), "ssc:Annotation", type=OMS_ANNOTATION)
    _el(
        _el(_el(oms, "oms:Annotations"), "oms:SimulationInformation"),
        "oms:FixedStepMaster",
        description=OMS_FIXED_STEP_MASTER,
        stepSize=_decimal(scenario.step),
        relativeTolerance=_decimal(OMS_RELATIVE_TOLERANCE),
    )
    _units(root, "ssd:Units", used_units, list(descriptions.values()))
    experiment = _el(
        root, "ssd:DefaultExperiment", startTime="0.0", stopTime=repr(scenario.stop_time)
    )
    annotations = _el(experiment, "ssd:Annotations")
    _el(
        _el(annotations, "ssc:Annotation", type=STEP_ANNOTATION),
        "mlv:FixedStep",
        stepSize=repr(scenario.step),
        description="communication step [s] = controller sample time",
    )
    # libcosim: <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize=.../></osp:Algorithm>; it keeps
    # time in integer nanoseconds (the step is truncated to a whole number of them)
    osp = _el(_el(annotations, "ssc:Annotation", type=OSP_ANNOTATION), "osp:Algorithm")
    _el(osp, "osp:FixedStepAlgorithm", baseStepSize=repr(scenario.step))

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(
            "SystemStructure.ssd", ET.tostring(root, xml_declaration=True, encoding="UTF-8")
        )
        for c, path in paths.items():
            zf.write(path, f"resources/{models[c]}.fmu")
        for name, data in files.items():
            zf.writestr(name, data)
    return out


def _ssd(ssp: Path) -> ET.Element:
    with zipfile.ZipFile(ssp) as zf:
        return ET.fromstring(zf.read("SystemStructure.ssd"))


def ssp_step(ssp: Path) -> float:
    """The communication step [s] stored in the archive's DefaultExperiment annotation."""
    return float(_ssd(ssp).find(".//mlv:FixedStep", NS).get("stepSize"))


def osp_base_step(ssp: Path) -> float | None:
    """The base step [s] of the archive's OSP FixedStepAlgorithm annotation (what libcosim runs
    with), None without one."""
    path = f"ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']"
    algorithm = _ssd(ssp).find(f"{path}/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    return None if algorithm is None else float(algorithm.get("baseStepSize"))


def oms_step(ssp: Path) -> float | None:
    """The stepSize [s] of the archive's OMSimulator FixedStepMaster, found as OMSimulator finds
    it (the first annotation of the root system), None without one."""
    first = _ssd(ssp).find("ssd:System/ssd:Annotations/ssc:Annotation", NS)
    if first is None or first.get("type") != OMS_ANNOTATION:
        return None
    master = first.find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    return None if master is None else float(master.get("stepSize"))


def fmpy_parameter_set(ssp: Path):
    """The SSD's parameter bindings as the parameter_set argument of fmpy.ssp.simulate_ssp.

    fmpy.ssp does not apply the bindings itself; it wants names "<component>.<variable>" and
    sets Booleans as `value != 0.0`, so a "false" string would become true: values are
    converted to numbers here (Boolean → 1.0/0.0).
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    ssd = read_ssd(str(ssp))
    parameters = []
    for comp in ssd.system.elements:
        for binding in comp.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    value = float(p.value == "true") if p.type == "Boolean" else float(p.value)
                    parameters.append(
                        Parameter(name=f"{comp.name}.{p.name}", type=p.type, value=value)
                    )
    return ParameterSet(name=ssd.name, parameters=parameters)


def fmpy_ssp_trajectory(result) -> Trajectory:
    """fmpy.ssp.simulate_ssp's result for an exported closed loop as a Jacobi trajectory
    (cosim.topology), rows k = 1..N−1.

    fmpy.ssp steps every component with the connector values, then transfers the outputs to
    the inputs, and labels the row with the time t_i the step started at: row i holds the
    outputs at t_i+1 and the inputs for the next step, except outputs with direct feedthrough
    (τ_applied = sat(τ_cmd)), read before their new input was set, which are one row late.
    All its connectors start at 0 (no initialization of the loop): the first step of the
    controller sees θ_final = 0, so ρ at t_1 is |θ_0 − 0| instead of |θ_0 − θ_final|.
    """
    t = result["time"][:-1] + (result["time"][1] - result["time"][0])

    def col(component: str, name: str) -> np.ndarray:
        return result[f"{component}.{name}"]

    signals = {n: col(c, v)[:-1] for n, (c, v) in SIGNALS.items()}
    signals["tau_applied"] = col(PLANT, "tau_applied")[1:]
    return Trajectory(time=t, **signals)
