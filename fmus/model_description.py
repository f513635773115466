"""modelDescription.xml (FMI 2.0 / 3.0) and buildDescription.xml for ``ncs_lti``.

The value-reference layout and the dimension limits are parsed from
``src/lti_core.h`` so that the C core and the XML cannot drift apart.

Variables (identical names in FMI 2 and 3, naming convention "structured",
matrix indices 1-based)::

    nx, nu, ny, nw, fault_kind     Integer/Int32 parameters (fixed)
    fault_time                     Real parameter, -1 = never
    A[i,j] B[i,j] Bw[i,j] C[i,j] D[i,j] x0[i]   Real parameters (fixed)
    u[k], w[k]                     continuous inputs (zero-order held per step)
    y[i]                           output  y = C x + D u (direct feedthrough from u)
    y_avg[i]                       output  mean of y over the last doStep
    x[i]                           output  the state
"""

from __future__ import annotations

import re
import uuid
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from xml.sax.saxutils import quoteattr

MODEL_IDENTIFIER = "ncs_lti"
SRC_DIR = Path(__file__).resolve().parent / "src"
CORE_SOURCES = ("lti_core.h", "lti_core.c")
FRONT_END = {2: "fmi2_lti.c", 3: "fmi3_lti.c"}

# namespace for name-based GUIDs (uuid5 of the content hash)
_GUID_NAMESPACE = uuid.UUID("0b4a4f6e-2d55-5c1e-9a53-6e63732d6c74")


@lru_cache(maxsize=1)
def header_constants() -> dict[str, int]:
    """All ``#define LTI_<NAME> <int>`` constants of lti_core.h."""
    text = (SRC_DIR / "lti_core.h").read_text()
    return {m[1]: int(m[2]) for m in re.finditer(r"^#define\s+LTI_(\w+)\s+(\d+)\b", text, re.M)}


def limits() -> tuple[int, int, int, int]:
    """(NX_MAX, NU_MAX, NW_MAX, NY_MAX) of the compiled core."""
    c = header_constants()
    return c["NX_MAX"], c["NU_MAX"], c["NW_MAX"], c["NY_MAX"]


@dataclass(frozen=True)
class Variable:
    name: str
    vr: int
    type: str  # "Real" or "Integer"
    causality: str
    variability: str
    start: float | int | None = None
    description: str = ""
    min: int | None = None
    max: int | None = None


@lru_cache(maxsize=1)
def variables() -> tuple[Variable, ...]:
    """The model variables in modelDescription order."""
    c = header_constants()
    nx, nu, nw, ny = limits()
    V: list[Variable] = [Variable("time", c["VR_TIME"], "Real", "independent", "continuous",
                                  description="simulation time")]
    for name, lo, hi, desc in (("nx", 0, nx, "number of states"), ("nu", 1, nu, "number of inputs u"),
                               ("ny", 1, ny, "number of outputs y"),
                               ("nw", 0, nw, "number of disturbance inputs w")):
        V.append(Variable(name, c["VR_" + name.upper()], "Integer", "parameter", "fixed", 1, desc, lo, hi))
    V.append(Variable("fault_kind", c["VR_FAULT_KIND"], "Integer", "parameter", "fixed", 0,
                      "injected fault: 0 none, 1 doStep error, 2 doStep discard, 3 NaN outputs, "
                      "4 abort process (SIGABRT), 5 getting outputs fails, 6 SIGSEGV, 7 SIGSEGV at the end of "
                      "initialization, 8 doStep asks to terminate", 0, 8))
    V.append(Variable("fault_time", c["VR_FAULT_TIME"], "Real", "parameter", "fixed", -1.0,
                      "fault applies to doSteps starting at t >= fault_time (negative: never)"))

    def matrix(name: str, rows: int, cols: int, desc: str) -> None:
        base = c["VR_" + name.upper()]
        for i in range(rows):
            for j in range(cols):
                V.append(Variable(f"{name}[{i + 1},{j + 1}]", base + i * cols + j, "Real", "parameter",
                                  "fixed", 0.0, desc))

    matrix("A", nx, nx, "state matrix")
    matrix("B", nx, nu, "input matrix")
    matrix("Bw", nx, nw, "disturbance input matrix")
    matrix("C", ny, nx, "output matrix")
    matrix("D", ny, nu, "feedthrough matrix")

    def vector(name: str, n: int, causality: str, variability: str, start, desc: str) -> None:
        base = c["VR_" + name.upper()]
        for i in range(n):
            V.append(Variable(f"{name}[{i + 1}]", base + i, "Real", causality, variability, start, desc))

    vector("x0", nx, "parameter", "fixed", 0.0, "initial state")
    vector("u", nu, "input", "continuous", 0.0, "control input (zero-order held)")
    vector("w", nw, "input", "continuous", 0.0, "disturbance input (zero-order held)")
    vector("y", ny, "output", "continuous", None, "y = C x + D u at the current time")
    vector("y_avg", ny, "output", "continuous", None, "average of y over the last communication step")
    vector("x", nx, "output", "continuous", None, "state")
    return tuple(V)


def value_references() -> dict[str, int]:
    """Map variable name -> value reference (the same for FMI 2 and FMI 3)."""
    return {v.name: v.vr for v in variables()}


def _dependencies() -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """(outputs, initial_unknowns): variable name -> names of the knowns it depends on.

    At communication points only y depends on an input (through D, a fixed
    parameter); y_avg and x are computed by the last doStep.  During
    initialization y and y_avg (= y before any step) depend on x0, C, D, u and
    the dimensions; x depends on x0.
    """
    nx, nu, _, ny = limits()
    us = [f"u[{k + 1}]" for k in range(nu)]
    outputs, initial = {}, {}
    for i in range(1, ny + 1):
        outputs[f"y[{i}]"] = us
        outputs[f"y_avg[{i}]"] = []
        row = ["nx", "nu", "ny"] + [f"C[{i},{j + 1}]" for j in range(nx)] + \
              [f"D[{i},{k + 1}]" for k in range(nu)] + [f"x0[{j + 1}]" for j in range(nx)] + us
        initial[f"y[{i}]"] = row
        initial[f"y_avg[{i}]"] = row
    for i in range(1, nx + 1):
        outputs[f"x[{i}]"] = []
        initial[f"x[{i}]"] = ["nx", f"x0[{i}]"]
    return outputs, initial


def _fmt(value) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)


def _attrs(**kw) -> str:
    return "".join(f" {k}={quoteattr(str(v))}" for k, v in kw.items() if v is not None)


_LOG_CATEGORIES = (("logStatusError", "errors"), ("logStatusWarning", "warnings"),
                   ("logAll", "informational messages (only with debug logging on)"))


def render(fmi_version: int, guid: str) -> str:
    """modelDescription.xml text for FMI ``fmi_version`` (2 or 3)."""
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version must be 2 or 3, not {fmi_version!r}")
    V = variables()
    index = {v.name: k + 1 for k, v in enumerate(V)}  # FMI 2 refers to 1-based indices
    by_name = {v.name: v for v in V}
    outputs, initial = _dependencies()
    desc = "Continuous LTI plant x' = A x + B u + Bw w, y = C x + D u, exact zero-order-hold steps"
    L = ['<?xml version="1.0" encoding="UTF-8"?>']
    if fmi_version == 2:
        L.append(f"<fmiModelDescription{_attrs(fmiVersion='2.0', modelName=MODEL_IDENTIFIER, guid=guid, description=desc, generationTool='ncs-cosim fmus.build', variableNamingConvention='structured', numberOfEventIndicators=0)}>")
        L.append(f"  <CoSimulation{_attrs(modelIdentifier=MODEL_IDENTIFIER, needsExecutionTool='false', canHandleVariableCommunicationStepSize='true', canInterpolateInputs='false', maxOutputDerivativeOrder=0, canRunAsynchronuously='false', canBeInstantiatedOnlyOncePerProcess='false', canNotUseMemoryManagementFunctions='false', canGetAndSetFMUstate='true', canSerializeFMUstate='true', providesDirectionalDerivative='false')}>")
        L.append("    <SourceFiles>")
        L += [f'      <File name="{f}"/>' for f in ("lti_core.c", FRONT_END[2])]
        L.append("    </SourceFiles>")
        L.append("  </CoSimulation>")
    else:
        L.append(f"<fmiModelDescription{_attrs(fmiVersion='3.0', modelName=MODEL_IDENTIFIER, instantiationToken=guid, description=desc, generationTool='ncs-cosim fmus.build', variableNamingConvention='structured')}>")
        L.append(f"  <CoSimulation{_attrs(modelIdentifier=MODEL_IDENTIFIER, needsExecutionTool='false', canBeInstantiatedOnlyOncePerProcess='false', canGetAndSetFMUState='true', canSerializeFMUState='true', providesDirectionalDerivatives='false', providesAdjointDerivatives='false', canHandleVariableCommunicationStepSize='true', maxOutputDerivativeOrder=0, providesIntermediateUpdate='false', mightReturnEarlyFromDoStep='false', canReturnEarlyAfterIntermediateUpdate='false', hasEventMode='false')}/>")
    L.append("  <LogCategories>")
    L += [f"    <Category{_attrs(name=n, description=d)}/>" for n, d in _LOG_CATEGORIES]
    L.append("  </LogCategories>")
    L.append('  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.01"/>')

    L.append("  <ModelVariables>")
    for v in V:
        initial_attr = "calculated" if v.causality == "output" else None
        if fmi_version == 2:
            L.append(f"    <ScalarVariable{_attrs(name=v.name, valueReference=v.vr, description=v.description or None, causality=v.causality, variability=v.variability, initial=initial_attr)}>")
            start = None if v.start is None else _fmt(v.start)
            L.append(f"      <{v.type}{_attrs(start=start, min=v.min, max=v.max)}/>")
            L.append("    </ScalarVariable>")
        else:
            tag = {"Real": "Float64", "Integer": "Int32"}[v.type]
            start = None if v.start is None else _fmt(v.start)
            L.append(f"    <{tag}{_attrs(name=v.name, valueReference=v.vr, description=v.description or None, causality=v.causality, variability=v.variability, initial=initial_attr, min=v.min, max=v.max, start=start)}/>")
    L.append("  </ModelVariables>")

    def deps(names: list[str], kind: str | None) -> dict:
        if fmi_version == 2:
            refs = sorted(index[n] for n in names)
        else:
            refs = sorted(by_name[n].vr for n in names)
        out = {"dependencies": " ".join(map(str, refs))}
        if kind and refs:
            out["dependenciesKind"] = " ".join([kind] * len(refs))
        return out

    # unknowns are listed in ModelVariables order, as both standards require
    L.append("  <ModelStructure>")
    if fmi_version == 2:
        L.append("    <Outputs>")
        L += [f"      <Unknown{_attrs(index=index[n], **deps(outputs[n], 'fixed'))}/>"
              for n in sorted(outputs, key=index.__getitem__)]
        L.append("    </Outputs>")
        L.append("    <InitialUnknowns>")
        L += [f"      <Unknown{_attrs(index=index[n], **deps(initial[n], None))}/>"
              for n in sorted(initial, key=index.__getitem__)]
        L.append("    </InitialUnknowns>")
    else:
        L += [f"    <Output{_attrs(valueReference=by_name[n].vr, **deps(outputs[n], 'fixed'))}/>"
              for n in sorted(outputs, key=index.__getitem__)]
        L += [f"    <InitialUnknown{_attrs(valueReference=by_name[n].vr, **deps(initial[n], None))}/>"
              for n in sorted(initial, key=index.__getitem__)]
    L.append("  </ModelStructure>")
    L.append("</fmiModelDescription>")
    return "\n".join(L) + "\n"


def render_build_description() -> str:
    """FMI 3 sources/buildDescription.xml."""
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiBuildDescription fmiVersion="3.0">',
        f'  <BuildConfiguration modelIdentifier="{MODEL_IDENTIFIER}">',
        '    <SourceFileSet language="C99">',
        '      <SourceFile name="lti_core.c"/>',
        f'      <SourceFile name="{FRONT_END[3]}"/>',
        '    </SourceFileSet>',
        '    <Library name="m"/>',
        '  </BuildConfiguration>',
        '</fmiBuildDescription>',
        '',
    ])


def guid_for(content_digest: str) -> str:
    """Name-based GUID ``{...}`` derived from a content hash."""
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, content_digest)) + "}"
