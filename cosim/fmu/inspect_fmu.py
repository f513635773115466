"""``cosim inspect MODEL.fmu``: what a user needs to put a third-party FMU in an experiment.

FMI version, interfaces (co-simulation / model exchange) with their step-size
capabilities, the platform binaries, the variables (name, causality, variability, type,
start, unit, description) and a ready-to-paste YAML endpoint.
"""

from __future__ import annotations

from pathlib import Path

from cosim.fmu.description import SIGNAL_TYPES

ORDER = {"input": 0, "output": 1, "parameter": 2, "structuralParameter": 3, "calculatedParameter": 4, "local": 5,
         "independent": 6}


def describe(path: str | Path) -> dict:
    """The facts :func:`format_text` prints, as a dict (also ``cosim inspect --json``)."""
    path = Path(path)
    from cosim.fmu.system import read_model

    md = read_model(path, str(path))
    kinds = {}
    if md.coSimulation is not None:
        cs = md.coSimulation
        kinds["co-simulation"] = {
            "modelIdentifier": cs.modelIdentifier,
            "canHandleVariableCommunicationStepSize": bool(cs.canHandleVariableCommunicationStepSize),
            "fixedInternalStepSize": getattr(cs, "fixedInternalStepSize", None),
            "canGetAndSetFMUstate": bool(getattr(cs, "canGetAndSetFMUstate", False)),
            "providesDirectionalDerivative": bool(getattr(cs, "providesDirectionalDerivative", False)),
        }
    if md.modelExchange is not None:
        me = md.modelExchange
        kinds["model exchange"] = {
            "modelIdentifier": me.modelIdentifier,
            "states": md.numberOfContinuousStates,
            "eventIndicators": md.numberOfEventIndicators,
            "providesDirectionalDerivative": bool(getattr(me, "providesDirectionalDerivative", False)),
        }
    import zipfile

    with zipfile.ZipFile(path) as archive:
        platforms = sorted({n.split("/")[1] for n in archive.namelist() if n.startswith("binaries/") and n.count("/") >= 2
                            and n.split("/")[1]})
    variables = []
    by_name = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:
        unit = getattr(v, "unit", None) or (getattr(v.declaredType, "unit", None) if getattr(v, "declaredType", None) else None)
        shape = _shape(v, by_name)
        start = v.start
        if shape and isinstance(start, str):  # FMI 3 arrays: "1 0 0 0 1 0" → nested lists of numbers
            start = _array_start(start, [d if isinstance(d, int) else None for d in shape])
        variables.append({"name": v.name, "causality": v.causality, "variability": v.variability, "type": v.type,
                          "start": start, "unit": unit, "description": v.description or "", "shape": shape})
    variables.sort(key=lambda r: ORDER.get(r["causality"], 9))
    states = [d.variable.derivative.name for d in md.derivatives if d.variable.derivative is not None]
    return {"file": str(path), "fmiVersion": md.fmiVersion, "modelName": md.modelName,
            "generationTool": md.generationTool, "description": md.description, "interfaces": kinds,
            "platforms": platforms, "states": states, "variables": variables}


def _shape(v, by_name: dict) -> list:
    """An FMI 3 array's dimensions: sizes, or the structural parameter's name (its start
    value after it: "n=3"); [] for a scalar."""
    out = []
    for d in getattr(v, "dimensions", None) or []:
        if d.start is not None:
            out.append(int(d.start))
        else:
            p = next((x for x in by_name.values() if x.valueReference == d.valueReference), None)
            out.append(int(p.start) if p is not None and p.start not in (None, "") else (p.name if p is not None else "?"))
    return out


def _array_start(text: str, shape: list) -> object:
    try:
        values = [float(x) if any(c in x for c in ".eEnN") else int(x) for x in text.split()]
    except ValueError:
        return text
    if len(shape) == 2 and shape[1] and len(values) == (shape[0] or 0) * shape[1]:
        return [values[i * shape[1]:(i + 1) * shape[1]] for i in range(shape[0])]
    return values


def _yaml_value(value) -> str:
    import json

    return json.dumps(value) if isinstance(value, list) else str(value)


def yaml_snippet(info: dict) -> str:
    """A loop's endpoints for the experiment YAML: the plant (first real input/output,
    parameters at their start) and the built-in PI with ``gains: auto``."""
    reals = [v for v in info["variables"] if v["type"] in SIGNAL_TYPES]
    first = lambda v: v["name"] + ("[" + ",".join("1" for _ in v["shape"]) + "]" if v.get("shape") else "")
    inputs = [first(v) for v in reals if v["causality"] == "input"]
    outputs = [first(v) for v in reals if v["causality"] == "output"]
    params = [v for v in info["variables"] if v["causality"] in ("parameter", "structuralParameter") and v["variability"] != "constant"]
    q = lambda name: f"'{name}'" if any(c in name for c in "[]{}:,#'\" ") else name
    lines = ["plant:", f"  fmu: {info['file']}", f"  input: {q(inputs[0]) if inputs else '<no real input>'}",
             f"  output: {q(outputs[0]) if outputs else '<no real output>'}"]
    if params:
        lines.append("  parameters:")
        for v in params:
            start = _yaml_value(v["start"]) if v["start"] not in (None, "") else "<value>"
            note = "   # structural: sets array sizes" if v["causality"] == "structuralParameter" else ""
            lines.append(f"    {q(v['name'])}: {start}{note}")
    if len(inputs) > 1:
        lines.append(f"  disturbance: {{psd: 1.0, input: {q(inputs[1])}}}   # optional")
    if info["states"] and "co-simulation" in info["interfaces"] and "model exchange" not in info["interfaces"]:
        lines.append(f"  states: [{', '.join(q(s) for s in info['states'])}]")
    lines.append("controller: {fmu: pi_controller, gains: auto}   # a passive PI designed for this plant")
    return "\n".join(lines)


def format_text(info: dict) -> str:
    out = [f"{info['file']}: FMI {info['fmiVersion']}, model {info['modelName']!r}"
           + (f" ({info['generationTool']})" if info["generationTool"] else "")]
    if info["description"]:
        out.append(f"  {info['description']}")
    for kind, caps in info["interfaces"].items():
        out.append(f"{kind}: " + ", ".join(f"{k}={v}" for k, v in caps.items() if v is not None))
    cs = info["interfaces"].get("co-simulation")
    if cs is not None and not cs["canHandleVariableCommunicationStepSize"]:
        if "model exchange" in info["interfaces"]:
            out.append("  fixed communication step only: adaptive sampling or a phase runs it through model exchange "
                       "(interface: auto)")
        else:
            out.append("  fixed communication step only: use sampling.policy: fixed")
    if cs is None:
        out.append("  model exchange only: cosim integrates it with CVode")
    out.append(f"platforms: {', '.join(info['platforms']) or 'none (source only)'}")
    if info["states"]:
        out.append(f"states: {', '.join(info['states'])}")
    rows = [(v["name"], v["causality"] or "", v["variability"] or "", v["type"],
             "x".join(str(d) for d in v.get("shape") or []) or "-",
             "" if v["start"] is None else _yaml_value(v["start"]), v["unit"] or "", v["description"]) for v in info["variables"]]
    head = ("name", "causality", "variability", "type", "shape", "start", "unit", "description")
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(7)]
    out.append("variables:")
    for r in [head] + rows:
        out.append("  " + "  ".join(c.ljust(w) for c, w in zip(r[:7], widths)) + "  " + r[7])
    out.append("YAML endpoint:")
    out += ["  " + line for line in yaml_snippet(info).splitlines()]
    return "\n".join(out)
