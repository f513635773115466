"""Plants and controllers made of several FMUs: an SSP system, stepped as one endpoint.

An SSP (System Structure and Parameterization 1.0, the Modelica Association's standard) is a
zip with ``SystemStructure.ssd`` and the FMUs under ``resources/``; a bare ``.ssd`` file
names its FMUs relative to its folder, and a YAML ``system:`` (components and connections)
is written as one (:func:`write_ssd`). The SSD is read with lxml and checked against the
SSP 1.0 schema that fmpy ships — fmpy's own ``read_ssd`` drops a connection's
``ssc:LinearTransformation`` and the connectors' types and units, and pairs an unconnected
input with the previous input's source.

:class:`SystemModel` has the interface of :class:`cosim.fmu.instance.FMUModel`: the loop's
input and output are the system's connectors (or any component's ``component.variable``),
and a step of h is made of fixed sub-steps (the SSD's, else ``SUBSTEP``). In each sub-step
the components go in the order of the connection graph (networkx's condensation, sorted
topologically): Gauss–Seidel, each reading what its sources have just computed; the
components of a cycle step together (Jacobi) from the values before the sub-step. A cycle
every component of which passes its input straight to its output (the FMU's ModelStructure
says so, or says nothing) is an algebraic loop, refused. Connections apply their linear
transformation (factor, offset) and convert between the connectors' units where the SSD
defines both.

:func:`describe_ssp` gives the system as fmpy's model description of one co-simulation FMU
(no state saving, any step), so the pre-run checks, ``cosim inspect`` and identification
treat it as they treat an FMU.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from cosim.errors import FMUError

SUBSTEP = 1e-3  # s: the sub-step where the SSD gives none
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
FMU_TYPE = "application/x-fmu-sharedlibrary"
UNIT_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def is_system(path: str | Path) -> bool:
    return Path(path).suffix.lower() in (".ssp", ".ssd")


@dataclass(frozen=True)
class Connector:
    name: str
    kind: str  # input | output | parameter | calculatedParameter | inout
    type: str | None  # Real, Integer, ... (None: as the FMU declares it)
    unit: str | None


@dataclass(frozen=True)
class Component:
    name: str
    path: Path  # the FMU file
    connectors: dict[str, Connector]
    parameters: dict[str, Any]


@dataclass(frozen=True)
class Connection:
    start: tuple[str | None, str]  # (component or None for the system, connector)
    end: tuple[str | None, str]
    factor: float = 1.0
    offset: float = 0.0

    def label(self) -> str:
        name = lambda e, c: c if e is None else f"{e}.{c}"  # noqa: E731
        return f"{name(*self.start)} -> {name(*self.end)}"


@dataclass(frozen=True)
class System:
    name: str
    source: Path
    connectors: dict[str, Connector]
    components: dict[str, Component]
    connections: tuple[Connection, ...]
    substep: float | None = None
    notes: tuple[str, ...] = field(default=())
    descriptions: dict[str, Any] = field(default_factory=dict, compare=False)  # each component's, read once


# ---------------------------------------------------------------- reading


def read_system(path: str | Path, where: str) -> System:
    """The system of an ``.ssp`` archive or an ``.ssd`` file, checked (FMUError, one line
    naming the file and what is wrong); cached while the file is unchanged."""
    path = Path(path).expanduser()
    try:
        st = path.stat()
    except OSError:
        raise FMUError(f"{where}: system file {str(path)!r} not found") from None
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    hit = _SYSTEMS.get(key)
    if hit is None:
        hit = _SYSTEMS[key] = _read(path, where)
        import sys

        for note in hit.notes:
            print(f"cosim: warning: {where}: {note}", file=sys.stderr)
    return hit


_SYSTEMS: dict[tuple, System] = {}


def _read(path: Path, where: str) -> System:
    from lxml import etree

    name = path.name
    if path.suffix.lower() == ".ssp":
        root_dir = _unpack(path, where)
        ssd = root_dir / "SystemStructure.ssd"
        if not ssd.is_file():
            raise FMUError(f"{where}: {name}: no SystemStructure.ssd at the archive's top level (an SSP holds it "
                           f"beside resources/)")
    else:
        ssd, root_dir = path, path.parent
    try:
        tree = etree.parse(str(ssd))
    except (OSError, etree.XMLSyntaxError) as e:
        raise FMUError(f"{where}: {name}: SystemStructure.ssd is not XML ({e})") from None
    notes = []
    problem = _schema_problem(tree)
    if problem:
        notes.append(f"{name}: SystemStructure.ssd does not follow the SSP 1.0 schema ({problem}); read without it")
    top = tree.getroot()
    if etree.QName(top).localname != "SystemStructureDescription":
        raise FMUError(f"{where}: {name}: the root element is {etree.QName(top).localname}, not "
                       f"ssd:SystemStructureDescription")
    system = top.find("ssd:System", NS)
    if system is None:
        raise FMUError(f"{where}: {name}: SystemStructure.ssd has no ssd:System")
    units = {u.get("name"): _unit(u) for u in top.findall("ssd:Units/ssc:Unit", NS)}
    connectors = _connectors(system)
    components: dict[str, Component] = {}
    for element in system.findall("ssd:Elements/*", NS):
        kind = etree.QName(element).localname
        if kind == "System":
            raise FMUError(f"{where}: {name}: system {system.get('name')!r} holds a nested system "
                           f"{element.get('name')!r}; flatten it into one system of components")
        if kind != "Component":
            continue
        cname = element.get("name")
        if element.get("type", FMU_TYPE) != FMU_TYPE:
            raise FMUError(f"{where}: {name}: component {cname!r} is of type {element.get('type')!r}; only FMUs "
                           f"({FMU_TYPE}) can be stepped")
        source = element.get("source") or ""
        fmu = _source(root_dir, ssd.parent, source, path.suffix.lower() == ".ssp", where, name, cname)
        params = {}
        for binding in element.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            params.update(_binding(binding, ssd.parent, root_dir, where, name))
        components[cname] = Component(cname, fmu, _connectors(element), params)
    for binding in system.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):  # system level: comp.var
        for pname, value in _binding(binding, ssd.parent, root_dir, where, name).items():
            comp, _, var = pname.partition(".")
            if comp not in components or not var:
                raise FMUError(f"{where}: {name}: system parameter {pname!r} names no component's variable "
                               f"(component.variable)")
            components[comp].parameters[var] = value
    connections = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        lt = c.find("ssc:LinearTransformation", NS)
        if lt is None:
            lt = c.find("ssd:LinearTransformation", NS)  # as fmpy writes it
        factor = float(lt.get("factor", 1.0)) if lt is not None else 1.0
        offset = float(lt.get("offset", 0.0)) if lt is not None else 0.0
        con = Connection((c.get("startElement"), c.get("startConnector")), (c.get("endElement"), c.get("endConnector")),
                         factor, offset)
        if c.get("suppressUnitConversion", "false") != "true":
            con = _convert_units(con, connectors, components, units, where, name)
        connections.append(con)
    sys_ = System(system.get("name") or path.stem, path, connectors, components, tuple(connections),
                  _substep(top), tuple(notes))
    _check(sys_, where)
    return sys_


def _schema_problem(tree) -> str:
    """The first problem against fmpy's SSP 1.0 XML schema ("" when valid or no schema)."""
    from lxml import etree

    try:
        import fmpy

        xsd = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
        if not xsd.is_file():
            return ""
        schema = _XSD.get(xsd) or _XSD.setdefault(xsd, etree.XMLSchema(etree.parse(str(xsd))))
    except Exception:  # no schema to check against
        return ""
    if schema.validate(tree):
        return ""
    e = schema.error_log[0]
    more = len(schema.error_log) - 1
    return f"line {e.line}: {e.message}" + (f", and {more} more" if more else "")


_XSD: dict = {}


def _unpack(path: Path, where: str) -> Path:
    """The archive unpacked once per content hash; a member that would land outside the
    folder (an absolute path, ``..``) refuses the archive."""
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()[:20]
    out = _cache_root() / digest
    if (out / ".complete").is_file():
        return out
    try:
        archive = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise FMUError(f"{where}: {path.name} is not a zip archive (an .ssp is SystemStructure.ssd and resources/ "
                       f"zipped)") from None
    with archive:
        for info in archive.infolist():
            p = PurePosixPath(info.filename.replace("\\", "/"))
            if p.is_absolute() or ".." in p.parts or (p.parts and ":" in p.parts[0]):
                raise FMUError(f"{where}: {path.name}: member {info.filename!r} would be written outside the "
                               f"archive's folder; refused")
        tmp = out.with_name(out.name + ".part")
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        archive.extractall(tmp)
        shutil.rmtree(out, ignore_errors=True)
        tmp.rename(out)
    (out / ".complete").write_text("")
    return out


def _cache_root() -> Path:
    from fmus.build import default_cache_dir

    root = default_cache_dir().parent / "systems"
    root.mkdir(parents=True, exist_ok=True)
    return root


def _source(root_dir: Path, ssd_dir: Path, source: str, archive: bool, where: str, name: str, cname: str) -> Path:
    if not source:
        raise FMUError(f"{where}: {name}: component {cname!r} has no source")
    if source.startswith("file:"):  # a URI: file:///abs/x.fmu, file:resources/x.fmu
        from urllib.parse import unquote, urlparse

        source = unquote(urlparse(source).path)
    p = (ssd_dir / source).resolve() if not Path(source).is_absolute() else Path(source)
    if archive and root_dir.resolve() not in p.parents:
        raise FMUError(f"{where}: {name}: component {cname!r} names {source!r}, outside the archive; an SSP's FMUs "
                       f"are inside it (resources/)")
    if not p.is_file():
        raise FMUError(f"{where}: {name}: component {cname!r}: its FMU {source!r} is missing")
    return p


def _connectors(element) -> dict[str, Connector]:
    from lxml import etree

    out = {}
    for c in element.findall("ssd:Connectors/ssd:Connector", NS):
        typed = [t for t in c if isinstance(t.tag, str) and etree.QName(t).localname in TYPES]
        out[c.get("name")] = Connector(c.get("name"), c.get("kind") or "", etree.QName(typed[0]).localname if typed else None,
                                       typed[0].get("unit") if typed else None)
    return out


def _binding(binding, ssd_dir: Path, root_dir: Path, where: str, name: str) -> dict[str, Any]:
    """{parameter: value} of one ssd:ParameterBinding, inline or from its .ssv file."""
    from lxml import etree

    prefix = binding.get("prefix") or ""
    if binding.get("source"):
        src = (ssd_dir / binding.get("source")).resolve()
        if not src.is_file():
            raise FMUError(f"{where}: {name}: parameter file {binding.get('source')!r} is missing")
        try:
            sets = [etree.parse(str(src)).getroot()]
        except etree.XMLSyntaxError as e:
            raise FMUError(f"{where}: {name}: parameter file {binding.get('source')!r} is not XML ({e})") from None
    else:
        sets = binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
    out = {}
    for ps in sets:
        for p in ps.findall("ssv:Parameters/ssv:Parameter", NS):
            value = next((v for v in p if isinstance(v.tag, str)), None)
            if value is None:
                continue
            kind, text = etree.QName(value).localname, value.get("value")
            try:
                out[p.get("name").removeprefix(prefix)] = {"Real": float, "Integer": int, "Enumeration": int,
                                                           "Boolean": lambda s: s in ("true", "1"),
                                                           "String": str}.get(kind, str)(text)
            except (TypeError, ValueError):
                raise FMUError(f"{where}: {name}: parameter {p.get('name')!r}: {text!r} is not a {kind}") from None
    return out


def _unit(u) -> tuple[tuple[int, ...], float, float]:
    b = u.find("ssc:BaseUnit", NS)
    if b is None:
        return (0,) * len(UNIT_BASE), 1.0, 0.0
    return tuple(int(b.get(k, 0)) for k in UNIT_BASE), float(b.get("factor", 1.0)), float(b.get("offset", 0.0))


def _convert_units(con: Connection, connectors, components, units, where, name) -> Connection:
    """The connection with the unit conversion folded into its transformation, where both
    ends declare units the SSD defines and they differ."""
    def unit_of(end):
        comp, conn = end
        c = (connectors if comp is None else components[comp].connectors if comp in components else {}).get(conn)
        return None if c is None else c.unit

    a, b = unit_of(con.start), unit_of(con.end)
    if not a or not b or a == b or a not in units or b not in units:
        return con
    (ea, fa, oa), (eb, fb, ob) = units[a], units[b]
    if ea != eb:
        raise FMUError(f"{where}: {name}: connection {con.label()} joins {a!r} to {b!r}, which measure different "
                       f"quantities")
    # v_b = ((f_a v_a + o_a) − o_b) / f_b, after the connection's own transformation
    k, c = fa / fb, (oa - ob) / fb
    return Connection(con.start, con.end, k * con.factor, k * con.offset + c)


def _substep(top) -> float | None:
    """The fixed step an SSD's DefaultExperiment gives in a tool's annotation (OSP's
    FixedStepAlgorithm baseStepSize, OMSimulator's FixedStepMaster stepSize)."""
    exp = top.find("ssd:DefaultExperiment", NS)
    if exp is None:
        return None
    for e in exp.iter():
        for attr in ("baseStepSize", "stepSize", "fixedStepSize"):
            if e.get(attr):
                try:
                    h = float(e.get(attr))
                except ValueError:
                    continue
                if math.isfinite(h) and h > 0:
                    return h
    return None


def _check(system: System, where: str) -> None:
    """Every connection joins existing connectors of matching type, output to input, each
    input fed once; every component's connectors are its FMU's variables; no algebraic loop."""
    from cosim.fmu.description import read_fmu

    name = system.source.name
    mds = system.descriptions
    mds.update({c: read_fmu(comp.path, f"{where} ({name}: {c})") for c, comp in system.components.items()})
    variables = {c: {v.name: v for v in md.modelVariables} for c, md in mds.items()}
    for c, comp in system.components.items():
        for conn in comp.connectors.values():
            var = variables[c].get(conn.name)
            if var is None:
                raise FMUError(f"{where}: {name}: component {c!r} has connector {conn.name!r}, which its FMU "
                               f"{comp.path.name} has no variable of")
            if conn.type and _fmi_type(var.type) != conn.type:
                raise FMUError(f"{where}: {name}: connector {c}.{conn.name} is declared {conn.type}, but the FMU's "
                               f"variable is {var.type}")
    fed: dict[tuple, str] = {}
    for con in system.connections:
        types = []
        for end, role in ((con.start, "start"), (con.end, "end")):
            comp, conn = end
            if comp is None:
                c = system.connectors.get(conn)
                if c is None:
                    raise FMUError(f"{where}: {name}: connection {con.label()}: the system has no connector {conn!r}")
                types.append(c.type or "Real")
                ok = c.kind in (("input", "parameter", "inout") if role == "start" else ("output", "inout"))
            else:
                if comp not in system.components:
                    raise FMUError(f"{where}: {name}: connection {con.label()}: no component {comp!r}")
                var = variables[comp].get(conn)
                if var is None:
                    raise FMUError(f"{where}: {name}: connection {con.label()}: component {comp!r} has no variable "
                                   f"{conn!r} (a dangling connector)")
                types.append(_fmi_type(var.type))
                ok = var.causality in (("output", "local") if role == "start" else ("input", "parameter"))
            if not ok:
                raise FMUError(f"{where}: {name}: connection {con.label()} runs the wrong way: from an output (or the "
                               f"system's input) to an input (or the system's output)")
        if types[0] != types[1]:
            raise FMUError(f"{where}: {name}: connection {con.label()} joins a {types[0]} to a {types[1]} (a type "
                           f"mismatch)")
        if types[0] != "Real":
            raise FMUError(f"{where}: {name}: connection {con.label()} carries a {types[0]}; the system's master "
                           f"connects Real signals")
        if con.end in fed:
            raise FMUError(f"{where}: {name}: {con.label()} and {fed[con.end]} both feed one input")
        fed[con.end] = con.label()
    _order(system, mds, where, through=lambda c, i, o: False)  # the loop verdict needs the FMUs running


def _fmi_type(t: str) -> str:
    return "Real" if t in ("Real", "Float64", "Float32") else ("Integer" if t.startswith(("Int", "UInt")) else t)


def _order(system: System, mds, where: str, through=None) -> list[list[str]]:
    """The components in stepping order: groups of the connection graph's condensation,
    sorted topologically (a group of more than one is a cycle, stepped Jacobi); FMUError on
    an algebraic loop. ``through(component, input, output)``: whether the output follows the
    input within a step (default: by the FMU's ModelStructure)."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(system.components)
    for con in system.connections:
        if con.start[0] is not None and con.end[0] is not None:
            g.add_edge(con.start[0], con.end[0], start=con.start[1], end=con.end[1])
    c = nx.condensation(g)
    groups = [sorted(c.nodes[n]["members"]) for n in nx.topological_sort(c)]
    for group in groups:
        if len(group) == 1 and not g.has_edge(group[0], group[0]):
            continue
        sub = g.subgraph(group)
        # an algebraic loop: a cycle on which every component passes its input straight through
        passes = through or (lambda comp, i, o: _feeds_through(mds[comp], i, o))
        feed = nx.DiGraph()
        for a, b, data in sub.edges(data=True):
            for b2, c2, data2 in sub.out_edges(b, data=True):
                if passes(b, data["end"], data2["start"]):
                    feed.add_edge((a, b), (b, c2))
        if any(True for _ in nx.simple_cycles(feed)):
            cycle = next(iter(nx.simple_cycles(feed)))
            names = " -> ".join(e[0] for e in cycle) + f" -> {cycle[0][0]}"
            raise FMUError(f"{where}: {system.source.name}: an algebraic loop: {names} pass their inputs straight to "
                           f"their outputs (by their ModelStructure); break it with a component that has dynamics")
    return groups


def _feeds_through(md, input_name: str, output_name: str) -> bool:
    """Whether the FMU's output depends directly on the input: its ModelStructure's
    dependencies (none listed: it may depend on every input)."""
    for unknown in getattr(md, "outputs", None) or []:
        if unknown.variable is not None and unknown.variable.name == output_name:
            if unknown.dependencies is None:
                return True
            return any(d.name == input_name for d in unknown.dependencies)
    return True


def stepping_order(system: System, where: str, through=None) -> list[list[str]]:
    return _order(system, system.descriptions, where, through)


# ---------------------------------------------------------------- the system as one FMU


def describe_ssp(path: str | Path, where: str):
    """fmpy's ModelDescription of the system as one co-simulation FMU: its connectors, and
    every component's variables as ``component.variable`` (inputs that no connection feeds
    stay inputs; a connected input is the system's, not the user's)."""
    from fmpy.model_description import CoSimulation, ModelDescription, ModelVariable

    system = read_system(path, where)
    hit = _DESCRIBED.get(id(system))
    if hit is not None and hit[0] is system:
        return hit[1]
    md = ModelDescription()
    md.fmiVersion = "2.0"
    md.modelName = system.name
    md.guid = "{" + hashlib.sha256(str(system.source).encode()).hexdigest()[:32] + "}"
    md.generationTool = "SSP system (cosim)"
    cs = CoSimulation()
    cs.modelIdentifier = system.name
    cs.canHandleVariableCommunicationStepSize = True
    cs.canGetAndSetFMUstate = False
    md.coSimulation = cs
    md.modelExchange = None
    md.numberOfContinuousStates = 0
    vr = 0

    def add(name, causality, type_, start=None, description=None, unit=None):
        nonlocal vr
        vr += 1
        v = ModelVariable(name=name, valueReference=vr)
        v.causality, v.variability, v.type, v.start, v.description = causality, "continuous", type_, start, description
        v.unit = unit
        md.modelVariables.append(v)

    fed = {con.end for con in system.connections}
    for c in system.connectors.values():
        causality = {"input": "input", "output": "output", "parameter": "input", "inout": "input"}.get(c.kind, "local")
        add(c.name, causality, c.type or "Real", 0.0 if causality == "input" else None,
            f"the system's {c.kind}", c.unit)
    for cname, comp in system.components.items():
        for v in system.descriptions[cname].modelVariables:
            causality = v.causality
            if causality == "input" and (cname, v.name) in fed:
                causality = "local"
            start = comp.parameters.get(v.name, v.start)
            add(f"{cname}.{v.name}", causality, v.type, start, v.description, getattr(v, "unit", None))
    _DESCRIBED[id(system)] = (system, md)
    return md


_DESCRIBED: dict[int, tuple] = {}  # the description of each system read (read_system caches those)


class SystemModel:
    """The system's FMUs stepped together as one endpoint (the module docstring): the
    interface of :class:`cosim.fmu.instance.FMUModel` that the loops and the
    identification use."""

    def __init__(self, path, inputs, outputs, start_values=None, label=None, where="", input_scale=1.0,
                 output_scale=1.0, rtol=1e-8, kind="auto", tolerance=None, rollback=False, step_size=None,
                 stop_time=None) -> None:
        from cosim.fmu.instance import FMUModel

        if rollback:
            raise FMUError(f"{where}: a system of FMUs cannot save and restore its state")
        self.system = system = read_system(path, where)
        self.label = label or system.name
        self.kind, self.rollback, self.fmi_version = "CS", False, "2.0"
        self.input_scale, self.output_scale = float(input_scale), float(output_scale)
        self.substep = system.substep or SUBSTEP
        start_values = dict(start_values or {})
        self.input_names, self.output_names = list(inputs), list(outputs)
        # what each component reads and gives: (component, variable) per connection end
        sources = {}  # (comp, input) -> (source end, factor, offset); source end: (None, system input) or (comp, out)
        for con in system.connections:
            sources[con.end] = (con.start, con.factor, con.offset)
        self._targets = []  # loop input i -> [(comp, var, factor, offset)]
        for name in self.input_names:
            if name in system.connectors:
                self._targets.append([(e[0], e[1], f, o) for e, (s, f, o) in sources.items() if s == (None, name)
                                      and e[0] is not None])
            else:
                comp, _, var = name.partition(".")
                if comp not in system.components or not var:
                    raise FMUError(f"{where}: {system.source.name} has no input {name!r} (a system connector or "
                                   f"component.variable)")
                self._targets.append([(comp, var, 1.0, 0.0)])
        self._outs = []  # loop output j -> (comp, var, factor, offset)
        for name in self.output_names:
            if name in system.connectors:
                feed = sources.get((None, name))
                if feed is None or feed[0][0] is None:
                    raise FMUError(f"{where}: {system.source.name}: the system's output {name!r} is connected to no "
                                   f"component's output")
                self._outs.append((feed[0][0], feed[0][1], feed[1], feed[2]))
            else:
                comp, _, var = name.partition(".")
                if comp not in system.components or not var:
                    raise FMUError(f"{where}: {system.source.name} has no output {name!r} (a system connector or "
                                   f"component.variable)")
                self._outs.append((comp, var, 1.0, 0.0))
        comp_in = {c: [] for c in system.components}
        comp_out = {c: [] for c in system.components}
        for (comp, var), (src, f, o) in sources.items():
            if comp is None:
                continue
            comp_in[comp].append(var)
            if src[0] is not None and src[1] not in comp_out[src[0]]:
                comp_out[src[0]].append(src[1])
        for targets in self._targets:
            for comp, var, _, _ in targets:
                if var not in comp_in[comp]:
                    comp_in[comp].append(var)
        for comp, var, _, _ in self._outs:
            if var not in comp_out[comp]:
                comp_out[comp].append(var)
        self.models: dict[str, Any] = {}
        try:
            for c, comp in system.components.items():
                values = dict(comp.parameters)
                values.update({k.split(".", 1)[1]: v for k, v in start_values.items() if k.split(".", 1)[0] == c})
                if not comp_out[c]:  # an FMU nothing reads still steps: read its first output
                    outs = [v.name for v in system.descriptions[c].modelVariables if v.causality == "output"
                            and v.type in ("Real", "Float64")]
                    comp_out[c] = outs[:1]
                self.models[c] = FMUModel(comp.path, comp_in[c], comp_out[c], values, label=f"{self.label}.{c}",
                                          where=f"{where} ({system.source.name}: {c})", rtol=rtol, tolerance=tolerance,
                                          stop_time=stop_time)
        except BaseException:
            self.close()
            raise
        # per component, its inputs' sources: [(index in its u, source comp or None, index or loop input, f, o)]
        self._feeds = {}
        for c in system.components:
            feeds = []
            for i, var in enumerate(comp_in[c]):
                src = sources.get((c, var))
                if src is None:
                    continue
                (scomp, svar), f, o = src
                if scomp is None:
                    j = self.input_names.index(svar) if svar in self.input_names else None
                    feeds.append((i, None, j, f, o))
                else:
                    feeds.append((i, scomp, comp_out[scomp].index(svar), f, o))
            self._feeds[c] = feeds
        self._direct = {c: [] for c in system.components}  # loop inputs named component.variable
        for j, targets in enumerate(self._targets):
            for comp, var, f, o in targets:
                if (comp, var) not in sources:
                    self._direct[comp].append((comp_in[comp].index(var), j))
        self._out_index = [(comp, comp_out[comp].index(var), f, o) for comp, var, f, o in self._outs]
        self._comp_in, self._comp_out = comp_in, comp_out
        try:
            self.groups = stepping_order(system, where, self._passes_through)
        except BaseException:
            self.close()
            raise
        self.u = (ctypes.c_double * max(1, len(self.input_names)))()
        self.y = (ctypes.c_double * max(1, len(self.output_names)))()
        for j, targets in enumerate(self._targets):
            if targets:
                comp, var, f, o = targets[0]
                m = self.models[comp]
                value = m.current_inputs()[comp_in[comp].index(var)]
                self.u[j] = ((value - o) / f if f else 0.0) / (self.input_scale if j == 0 else 1.0)
        self.set_inputs(0.0)

    def _passes_through(self, c: str, input_name: str, output_name: str) -> bool:
        """Whether component c's output moves with its input within a step, measured at the
        start where its ModelStructure says it may (a generic LTI FMU declares every output
        dependent on every input, its D = 0 or not)."""
        if not _feeds_through(self.system.descriptions[c], input_name, output_name):
            return False
        m = self.models[c]
        i, j = self._comp_in[c].index(input_name), self._comp_out[c].index(output_name)
        u0 = m.current_inputs()[i]
        m.set_inputs(0.0)
        y0 = m.y[j]
        delta = 1e-3 * max(1.0, abs(u0))
        m.u[i] = u0 + delta
        m.set_inputs(0.0)
        moved = abs(m.y[j] - y0) > 1e-12 * max(1.0, abs(y0))
        m.u[i] = u0
        m.set_inputs(0.0)
        return moved

    def _loop_input(self, j: int) -> float:
        return self.u[j] * (self.input_scale if j == 0 else 1.0)

    def _feed(self, c: str, values=None) -> None:
        """Set component c's inputs from its sources (``values``: the sources' outputs to
        use instead of the current ones, for Jacobi)."""
        m = self.models[c]
        for i, scomp, k, f, o in self._feeds[c]:
            if scomp is None:
                v = self._loop_input(k) if k is not None else 0.0
            else:
                v = values[scomp][k] if values is not None and scomp in values else self.models[scomp].y[k]
            m.u[i] = f * v + o
        for i, j in self._direct[c]:
            m.u[i] = self._loop_input(j)

    def _gather(self) -> None:
        for j, (comp, k, f, o) in enumerate(self._out_index):
            v = f * self.models[comp].y[k] + o
            self.y[j] = v * (self.output_scale if j == 0 else 1.0)

    def set_inputs(self, t: float) -> None:
        for group in self.groups:
            for c in group:
                self._feed(c)
                self.models[c].set_inputs(t)
        self._gather()

    def step(self, t: float, h: float) -> None:
        n = max(1, math.ceil(h / self.substep - 1e-9))
        dt = h / n
        for s in range(n):
            ts = t + s * dt
            for group in self.groups:
                if len(group) == 1:
                    self._feed(group[0])
                    self.models[group[0]].step(ts, dt)
                    continue
                before = {c: list(self.models[c].y) for c in group}  # Jacobi within a cycle
                for c in group:
                    self._feed(c, before)
                for c in group:
                    self.models[c].step(ts, dt)
        self._gather()

    def current_inputs(self) -> list[float]:
        return list(self.u)[:len(self.input_names)]

    def probe_response(self, t, T, w, substeps=8):
        raise FMUError(f"{self.label}: a system of FMUs cannot save its state for the probe")

    def last_log(self) -> str:
        for m in self.models.values():
            line = m.last_log()
            if line:
                return line
        return ""

    def close(self) -> None:
        for m in list(getattr(self, "models", {}).values()):
            m.close()
        self.models = {}


def read_model(path, where: str = ""):
    """:func:`cosim.fmu.description.read_fmu`, or the system's description for an ``.ssp``/``.ssd``."""
    if is_system(path):
        return describe_ssp(path, where or Path(path).name)
    from cosim.fmu.description import read_fmu

    return read_fmu(path, where)


def check_loadable(path, where: str) -> None:
    """:func:`cosim.fmu.instance.check_loadable`, for a system each of its FMUs."""
    from cosim.fmu.instance import check_loadable as check_fmu

    if not is_system(path):
        return check_fmu(Path(path), where)
    system = read_system(path, f"{where}.fmu")
    for name, comp in system.components.items():
        check_fmu(comp.path, f"{where} ({Path(path).name}: {name})")


def open_model(path, *args, **kwargs):
    """An FMUModel, or a SystemModel for an ``.ssp``/``.ssd`` (the same interface)."""
    if is_system(path):
        return SystemModel(path, *args, **kwargs)
    from cosim.fmu.instance import FMUModel

    return FMUModel(path, *args, **kwargs)


# ---------------------------------------------------------------- YAML systems


def write_ssd(components: dict[str, dict], connections: list, name: str, substep: float | None, base: Path) -> Path:
    """A YAML ``system:`` as an SSD file in the cache (content-addressed: the same system,
    the same file; a changed FMU file, a new one), sources absolute."""
    from lxml import etree

    root = etree.Element(f"{{{NS['ssd']}}}SystemStructureDescription", name=name, version="1.0", nsmap=NS)
    system = etree.SubElement(root, f"{{{NS['ssd']}}}System", name=name)
    elements = etree.SubElement(system, f"{{{NS['ssd']}}}Elements")
    stamps = []
    for cname, spec in components.items():
        fmu = Path(spec["fmu"]).expanduser()
        fmu = fmu if fmu.is_absolute() else (base / fmu)
        try:
            st = fmu.stat()
            stamps.append(f"{fmu}:{st.st_size}:{st.st_mtime_ns}")
        except OSError:
            stamps.append(f"{fmu}:missing")
        comp = etree.SubElement(elements, f"{{{NS['ssd']}}}Component", name=cname, source=str(fmu), type=FMU_TYPE)
        params = spec.get("parameters") or {}
        if params:
            pb = etree.SubElement(etree.SubElement(comp, f"{{{NS['ssd']}}}ParameterBindings"), f"{{{NS['ssd']}}}ParameterBinding")
            ps = etree.SubElement(etree.SubElement(pb, f"{{{NS['ssd']}}}ParameterValues"), f"{{{NS['ssv']}}}ParameterSet",
                                  version="1.0", name="parameters")
            plist = etree.SubElement(ps, f"{{{NS['ssv']}}}Parameters")
            for pname, value in params.items():
                p = etree.SubElement(plist, f"{{{NS['ssv']}}}Parameter", name=pname)
                kind = "Boolean" if isinstance(value, bool) else "Integer" if isinstance(value, int) else \
                    "Real" if isinstance(value, float) else "String"
                text = str(value).lower() if isinstance(value, bool) else repr(value) if kind == "Real" else str(value)
                etree.SubElement(p, f"{{{NS['ssv']}}}{kind}", value=text)
    cons = etree.SubElement(system, f"{{{NS['ssd']}}}Connections")
    for c in connections:
        (sc, _, sv), (ec, _, ev) = c["from"].partition("."), c["to"].partition(".")
        con = etree.SubElement(cons, f"{{{NS['ssd']}}}Connection", startElement=sc, startConnector=sv,
                               endElement=ec, endConnector=ev)
        if c.get("factor", 1.0) != 1.0 or c.get("offset", 0.0) != 0.0:
            etree.SubElement(con, f"{{{NS['ssc']}}}LinearTransformation", factor=repr(float(c.get("factor", 1.0))),
                             offset=repr(float(c.get("offset", 0.0))))
    if substep:
        exp = etree.SubElement(root, f"{{{NS['ssd']}}}DefaultExperiment")
        ann = etree.SubElement(etree.SubElement(exp, f"{{{NS['ssd']}}}Annotations"), f"{{{NS['ssc']}}}Annotation",
                               type="org.ncs-cosim")
        etree.SubElement(ann, "FixedStep", stepSize=repr(float(substep)))
    text = etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8")
    text += f"<!-- {' '.join(stamps)} -->\n".encode()
    digest = hashlib.sha256(text).hexdigest()[:20]
    out = _cache_root() / f"yaml-{digest}"
    out.mkdir(parents=True, exist_ok=True)
    ssd = out / "SystemStructure.ssd"
    if not ssd.is_file():
        ssd.write_bytes(text)
    return ssd
