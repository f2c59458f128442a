"""The per-FMU part of a native FMU: its modelDescription.xml (the pythonfmu slave's, see
pythonfmu_build.model_description) and its C data (model_data.h / model_data.c)."""

from __future__ import annotations

import copy
import hashlib
import json
import uuid
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring

import numpy as np

from maglev_lpv.interface import PLANT_FMU, REFERENCE_FMU
from maglev_lpv.metadata import package_version

from ..pythonfmu_build import model_description
from ..runtime.controllers import MAX_SENSOR_DELAY
from ..runtime.numerics import ControllerData
from ..specs import FmuSpec

C_DIR = Path(__file__).parent / "c"
COMMON_SOURCES = ("maglev_fmu.c", "maglev_numerics.c")
COMMON_HEADERS = ("maglev_fmu.h", "maglev_numerics.h")
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
DATA_SOURCE, DATA_HEADER = "model_data.c", "model_data.h"


def model_source(spec: FmuSpec) -> str:
    """The model's C source (without the extension): plant, reference or controller."""
    if spec.name == PLANT_FMU:
        return "maglev_plant"
    if spec.name == REFERENCE_FMU:
        return "maglev_reference"
    return "maglev_controller"


def source_files(spec: FmuSpec) -> tuple[str, ...]:
    """The C files the FMU's binary is compiled from (its modelDescription's SourceFiles)."""
    return (*COMMON_SOURCES, f"{model_source(spec)}.c", DATA_SOURCE)


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable of the modelDescription."""

    name: str
    vr: int
    type: str  # Real | Integer | Boolean
    causality: str
    variability: str
    start: str | None


def variables(xml: Element) -> list[Variable]:
    """The model variables of a modelDescription, value references 0..n-1 in order."""
    out = []
    for sv in xml.find("ModelVariables"):
        typed = next(iter(sv))
        out.append(
            Variable(
                sv.get("name"),
                int(sv.get("valueReference")),
                typed.tag,
                sv.get("causality"),
                sv.get("variability"),
                typed.get("start"),
            )
        )
    if [v.vr for v in out] != list(range(len(out))):
        raise ValueError("value references are not 0..n-1 in order")
    return out


def native_model_description(spec: FmuSpec, controllers_dir: Path) -> Element:
    """The pythonfmu modelDescription of `spec` for the native FMU: the same variables, units,
    ModelStructure and DefaultExperiment; no execution tool, the C sources listed."""
    xml = model_description(spec, controllers_dir)
    xml.set("generationTool", f"maglev-lpv {package_version()} (native C)")
    cosim = xml.find("CoSimulation")
    cosim.set("needsExecutionTool", "false")
    files = SubElement(cosim, "SourceFiles")
    for name in source_files(spec):
        SubElement(files, "File", name=name)
    xml.set("guid", fingerprint(xml, spec, controllers_dir))
    return xml


def fingerprint(xml: Element, spec: FmuSpec, controllers_dir: Path) -> str:
    """A GUID that fingerprints the FMU: a UUID of the SHA-256 of the modelDescription without
    its guid and generationDateAndTime, the parameters, the controller and resource files and
    the C sources. An FMU built again from the same inputs has the same GUID, hence the same C
    sources (and compiler.compile_binary's cached binaries); any other FMU has another (an
    importer that caches FMUs by GUID never mixes two)."""
    xml = copy.deepcopy(xml)
    for key in ("guid", "generationDateAndTime"):
        xml.attrib.pop(key, None)
    h = hashlib.sha256(tostring(xml))
    h.update(json.dumps(spec.parameters, sort_keys=True).encode())
    model = model_source(spec)
    sources = [C_DIR / f for f in (*COMMON_SOURCES, *COMMON_HEADERS, f"{model}.c", f"{model}.h")]
    resources = [Path(controllers_dir) / f for f in (*spec.controller_files, *spec.resource_files)]
    for f in (*sources, *resources):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return str(uuid.UUID(bytes=h.digest()[:16], version=5))


def c_double(x: float) -> str:
    """A C99 literal of the double x, exact (hexadecimal)."""
    return float(x).hex()


def c_array(name: str, values: np.ndarray | list, kind: str = "double") -> str:
    flat = np.asarray(values, dtype=float).ravel() if kind == "double" else values
    items = [c_double(v) for v in flat] if kind == "double" else [str(v) for v in flat]
    body = ",\n    ".join(", ".join(items[i : i + 4]) for i in range(0, len(items), 4))
    return f"static const {kind} {name}[{max(len(items), 1)}] = {{\n    {body or '0'}\n}};\n"


def _start_real(v: Variable) -> str:
    return c_double(float(v.start)) if v.type == "Real" and v.start is not None else "0.0"


def _start_int(v: Variable) -> str:
    if v.start is None or v.type == "Real":
        return "0"
    return "1" if v.start == "true" else "0" if v.start == "false" else str(int(v.start))


def controller_tables(spec: FmuSpec, controllers_dir: Path) -> list[ControllerData]:
    """The controller's tables as the Python runtime reads them (with the anti-windup
    projectors from runtime.numerics.slow_mode_projector)."""
    return [
        ControllerData(json.loads((Path(controllers_dir) / f).read_text()), f)
        for f in spec.controller_files
    ]


def model_data(spec: FmuSpec, controllers_dir: Path, xml: Element) -> dict[str, str]:
    """{file name: C text} of model_data.h and model_data.c for `spec` with modelDescription
    `xml`."""
    vs = variables(xml)
    source = model_source(spec)
    names = {v.name for v in vs}
    header = [
        f"/* {spec.name}: generated by maglev_lpv.fmu_src.native.generate */",
        "#ifndef MODEL_DATA_H",
        "#define MODEL_DATA_H",
        f'#define MODEL_IDENTIFIER_STRING "{spec.name}"',
        f'#define MODEL_GUID "{xml.get("guid")}"',
        f"#define NV {len(vs)}",
        *(f"#define VR_{v.name} {v.vr}" for v in vs),
    ]
    body = [
        f"/* {spec.name}: generated by maglev_lpv.fmu_src.native.generate */",
        '#include "maglev_fmu.h"',
        "",
        "const VarInfo VARS[NV] = {",
        *(
            f'    {{"{v.name}", VAR_{v.type.upper()}, CAUSALITY_{v.causality.upper()}, '
            f"{int(v.variability == 'fixed')}}},"
            for v in vs
        ),
        "};",
        "const double START_REAL[NV] = {" + ", ".join(_start_real(v) for v in vs) + "};",
        "const int START_INT[NV] = {" + ", ".join(_start_int(v) for v in vs) + "};",
    ]
    if source == "maglev_controller":
        tables = controller_tables(spec, controllers_dir)
        header += [
            f"#define NTAB {len(tables)}",
            f"#define NX_MAX {max(max(t.order for t in tables), 1)}",
            f"#define SENSOR_DELAY_MAX {MAX_SENSOR_DELAY}",
            f"#define CONTROLLER_SWITCHING {int('mode' in names)}",
        ]
        entries = []
        for k, t in enumerate(tables):
            m = t.rho.size
            body.append(f"/* {t.name} ({spec.controller_files[k]}): {m} rho entries */")
            for key, value in (
                ("rho", t.rho),
                ("A", t.A),
                ("B", t.B),
                ("C", t.C),
                ("D", t.D),
                ("P", t.P),
            ):
                body.append(c_array(f"T{k}_{key}", value))
            entries.append(
                f"    {{{t.order}, {m}, T{k}_rho, T{k}_A, T{k}_B, T{k}_C, T{k}_D, T{k}_P}},"
            )
        body += ["const ControllerTable TABLES[NTAB] = {", *entries, "};"]
    header += [f'#include "{source}.h"', "#endif", ""]
    return {DATA_HEADER: "\n".join(header), DATA_SOURCE: "\n".join(body) + "\n"}


def model_description_bytes(xml: Element) -> bytes:
    """The modelDescription.xml file content of `xml`, indented as pythonfmu writes it."""
    from xml.dom.minidom import parseString

    return parseString(tostring(xml, "UTF-8")).toprettyxml(encoding="UTF-8")
