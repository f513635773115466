"""Built-in models: the paper's plant and controller as instances of the project's LTI FMU.

``fmu:`` in an experiment is either one of these names or a path to an ``.fmu`` (a
third-party FMU: :func:`resolve` checks it before the run, :func:`with_linear_model`
gives it the LTI model the wave variables need, :func:`open_endpoint` loads either kind). A built-in
is the generic ``ncs_lti`` FMU (``fmus/``) with its matrices as start values; its
``parameters`` are the matrices ``A, B, C, D, Bw, x0`` (a scalar stands for a 1×1 matrix).

Sec. VI of the paper: robot joint Ap=0, Bp=1, Cp=0.3413 (= 1/J, J=2.93; velocity as the
integral of torque), disturbance entering with the input (Bw = Bp); passive PI controller
Ac=0, Bc=1, Cc=32.1, Dc=8.2, i.e. Gc(s) = 32.1/s + 8.2 (Fig. 4's caption swaps the gains;
see paper/NOTES.md).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import ConfigError, CosimError, FMUError, SimulationError
from cosim.scenario.experiment import Endpoint
from cosim.control.lti import LTI

BUILTIN_MODELS: dict[str, dict[str, Any]] = {
    "robot_joint": {"A": [[0.0]], "B": [[1.0]], "C": [[0.3413]], "D": [[0.0]], "Bw": [[1.0]]},
    "pi_controller": {"A": [[0.0]], "B": [[1.0]], "C": [[32.1]], "D": [[8.2]]},
    "lti": {},
}
MATRICES = ("A", "B", "C", "D", "Bw", "x0")
FAULTS = ("fault_time", "fault_kind")  # fault injection of the LTI FMU (see fmus/)


@dataclass(frozen=True)
class ResolvedEndpoint:
    """What building an FMU federate needs: the file, start values, variable names."""

    path: Path
    start_values: dict[str, Any]
    input: str
    output: str
    disturbance_input: str | None
    lti: LTI | None  # known for built-ins; for third-party FMUs set by :func:`with_linear_model`
    input_scale: float = 1.0
    output_scale: float = 1.0
    states: tuple[str, ...] = ()  # variables holding x, read as extra outputs by the b blocks
    spec: Endpoint | None = None
    where: str = ""
    role: str = "plant"
    # how the wave variables get the IPESH response C_d x(k): from the named states ("state"),
    # measured on the FMU from a saved state ("probe"), or from an observer's estimate ("observer")
    response: str = "state"
    output_timing: str = "before_step"  # a controller's u_k: read before its step, or its step average after
    interface: str = "CS"  # what runs it: "CS" (co-simulation) or "ME" (model exchange, CVode here)
    grid: float | None = None  # a fixed-step co-simulation FMU's own step (s): the loop's instants lie on its multiples
    note: str | None = None  # one line for the user when the interface or the loop's sampling is not as written
    sign: float = 1.0  # a plant's input is multiplied by it too: its gain's sign, for a passive PI (gains: auto)
    design: Any = None  # a controller's cosim.control.design.PIDesign (gains: auto)

    @property
    def step_average(self) -> bool:
        return self.output_timing == "step_average"

    @property
    def probe(self) -> bool:
        return self.response == "probe"

    @property
    def third_party(self) -> bool:
        return self.spec is not None and self.spec.fmu not in BUILTIN_MODELS


def resolve(spec: Endpoint, where: str, role: str) -> ResolvedEndpoint:
    """Turn an endpoint of the experiment into an FMU file and its start values.

    ``where`` is the field path for messages (e.g. ``loops.0.plant``); ``role`` is
    ``plant`` or ``controller``. A third-party FMU passes the pre-run checks here (FMI
    version, kind, platform binary, every named variable's causality), before anything runs.
    """
    if spec.fmu in BUILTIN_MODELS:
        lti = builtin_lti(spec, where)
        from fmus import FMUBuildError, build_fmu, lti_start_values

        try:
            path = build_fmu(spec.fmi)
        except FMUBuildError as e:
            raise FMUError(f"{where}.fmu: cannot build the built-in model {spec.fmu!r}: {e}") from None
        start = lti_start_values(lti.A, lti.B, lti.C, lti.D, lti.Bw if lti.Bw.shape[1] else None, lti.x0)
        start.update({k: v for k, v in spec.parameters.items() if k in FAULTS})
        default_out = "y[1]" if role == "plant" else "y_avg[1]"
        dist = None
        if spec.disturbance is not None:
            if not lti.Bw.shape[1]:
                raise ConfigError(f"{where}.disturbance: model {spec.fmu!r} has no disturbance input (set parameters.Bw)")
            dist = spec.disturbance.input or "w[1]"
        states = tuple(f"x[{j + 1}]" for j in range(lti.A.shape[0]))
        output = spec.output or default_out
        timing = output_timing(spec, where, role, "step_average" if output.startswith("y_avg") else "before_step")
        return ResolvedEndpoint(path, start, spec.input or "u[1]", output, dist, lti,
                                spec.input_scale, spec.output_scale, states, spec, where, role, output_timing=timing)

    path = Path(spec.fmu).expanduser() if spec.system is None else system_file(spec.system)
    if path.suffix.lower() not in (".fmu", ".ssp", ".ssd"):
        known = ", ".join(repr(n) for n in BUILTIN_MODELS)
        raise ConfigError(f"{where}.fmu: {spec.fmu!r} is neither a built-in model ({known}) nor a path to an .fmu file "
                          f"(or an .ssp / .ssd system)")
    if not path.is_file():
        raise FMUError(f"{where}.fmu: {'system' if path.suffix.lower() != '.fmu' else 'FMU'} file {str(path)!r} not found")
    if not spec.isolate:  # an isolated FMU is loaded only in its own process (same message from there)
        from cosim.fmu.system import check_loadable

        check_loadable(path, where)
    check_signals(path, where, role)
    for field in ("input", "output"):
        if getattr(spec, field) is None:
            raise ConfigError(f"{where}.{field}: required for a third-party FMU (see `cosim inspect {spec.fmu}`)")
    dist = None
    if spec.disturbance is not None:
        if spec.disturbance.input is None:
            raise ConfigError(f"{where}.disturbance.input: required for a third-party FMU (see `cosim inspect {spec.fmu}`)")
        dist = spec.disturbance.input
    check_variables(path, spec, where, dist)
    return ResolvedEndpoint(path, dict(spec.parameters), spec.input, spec.output, dist, None,
                            spec.input_scale, spec.output_scale, tuple(spec.states or ()), spec, where, role,
                            output_timing=output_timing(spec, where, role, "before_step"))


def system_file(system) -> Path:
    """A YAML ``system:`` as the SSD file it is stepped from (written once per content)."""
    from cosim.fmu.system import write_ssd

    comps = {n: {"fmu": c.fmu, "parameters": c.parameters} for n, c in system.components.items()}
    cons = [{"from": c.from_, "to": c.to, "factor": c.factor, "offset": c.offset} for c in system.connections]
    return write_ssd(comps, cons, "system", system.step, Path.cwd())


def output_timing(spec: Endpoint, where: str, role: str, default: str) -> str:
    """``spec.output_timing`` with ``auto`` resolved; a plant is always sampled before its step."""
    timing = getattr(spec, "output_timing", "auto")
    if timing == "auto":
        return default if role == "controller" else "before_step"
    if role == "plant" and timing != "before_step":
        raise ConfigError(f"{where}.output_timing: a plant's output is sampled at t_k, before its step; "
                          f"{timing} applies to controllers only")
    return timing


def check_signals(path: Path, where: str, role: str) -> None:
    """The FMU has a Real (FMI 3: Float64) input and output at all, which a loop's signals
    need; FMUError naming the field otherwise (its other inputs/outputs listed)."""
    from cosim.fmu.description import SIGNAL_TYPES
    from cosim.fmu.system import read_model as read_fmu

    md = read_fmu(path, f"{where}.fmu")
    for field, causalities in (("input", ("input",)), ("output", ("output", "local"))):
        found = [v for v in md.modelVariables if v.causality in causalities]
        if any(v.type in SIGNAL_TYPES for v in found):
            continue
        others = [v for v in found if v.causality == field]
        have = (f"its {field}s are " + ", ".join(f"{v.name} ({v.type})" for v in others[:6])
                + (" ..." if len(others) > 6 else "")) if others else f"it has no {field}s at all"
        raise FMUError(f"{where}.{field}: {path.name} has no Real {field} variable ({have}); a {role} needs one "
                       f"to {'take the loop signal' if field == 'input' else 'give the loop signal'}: re-export it with "
                       f"a Real {field} (causality {field}) or use another FMU")


def check_variables(path: Path, spec: Endpoint, where: str, disturbance: str | None) -> None:
    """input/output/disturbance/states/parameters exist with the right causality (closest
    names suggested) and the start values fit their variables; FMUError naming the field."""
    from cosim.fmu.description import SIGNAL_TYPES, _lookup, array_shape, check_start_value, element, flat_index
    from cosim.fmu.system import read_model as read_fmu

    md = read_fmu(path, f"{where}.fmu")
    variables = {v.name: v for v in md.modelVariables}
    wanted = [("input", spec.input, ("input",)), ("output", spec.output, ("output", "local"))]
    if disturbance:
        wanted.append(("disturbance.input", disturbance, ("input",)))
    wanted += [(f"states.{i}", name, ("local", "output")) for i, name in enumerate(spec.states or [])]
    structural = {n: v for n, v in spec.parameters.items() if n in variables and variables[n].causality == "structuralParameter"}
    for field, name, causalities in wanted:
        role = "input" if causalities == ("input",) else ("state" if field.startswith("states") else "output")
        var, index = element(variables, name, causalities, f"{where}.{field}", role, path.name)
        flat_index(index, array_shape(var, variables, structural), name, f"{where}.{field}", path.name)
        if var.type not in SIGNAL_TYPES:
            raise FMUError(f"{where}.{field}: {path.name}: {name!r} is {var.type}, expected a Real (FMI 2) or Float64 (FMI 3) variable")
    settable = ("parameter", "structuralParameter", "input")
    for name, value in spec.parameters.items():
        var = variables.get(name)
        if var is None:
            var = _lookup(variables, name, settable, f"{where}.parameters", "parameter", path.name)
        check_start_value(var, value, f"{where}.parameters.{name}", path.name, variables, structural)


def fmu_step(md) -> float | None:
    """The co-simulation FMU's own step in s: FMI 3 ``fixedInternalStepSize``, else the
    DefaultExperiment ``stepSize``; None when it gives neither."""
    for value in (getattr(md.coSimulation, "fixedInternalStepSize", None),
                  getattr(md.defaultExperiment, "stepSize", None) if md.defaultExperiment is not None else None):
        try:
            h = float(value)
        except (TypeError, ValueError):
            continue
        if math.isfinite(h) and h > 0:
            return h
    return None


def on_grid(x: float, h: float) -> float:
    """``x`` rounded to a whole multiple of ``h`` (at least one), in integer nanoseconds."""
    from network.clock import to_ns

    hn = to_ns(h)
    return max(1, round(to_ns(x) / hn)) * hn / 1e9


def check_sampling(ep: ResolvedEndpoint, sampling, where: str) -> ResolvedEndpoint:
    """``ep`` with the interface it runs through (``ep.interface``) for the loop's
    ``sampling`` (``where``: its field path). A co-simulation FMU that cannot vary its
    communication step gets one step size: adaptive sampling (the step changes every update)
    and a phase (the first step is T + φ) need model exchange, or its own fixed step with
    the loop's instants on that grid (``ep.grid``; the period rounded, ``ep.note`` says so).
    ConfigError, one line naming the field, when neither fits."""
    import dataclasses

    from cosim.fmu.system import read_model as read_fmu

    policy, phase = sampling.policy, sampling.phase
    asked = getattr(ep.spec, "interface", "auto") if ep.spec is not None else "auto"
    field = f"{ep.where}.interface"
    md = read_fmu(ep.path, f"{ep.where}.fmu")
    cs, me, name = md.coSimulation, md.modelExchange, ep.path.name
    if asked == "me":
        if me is None:
            raise ConfigError(f"{field}: {name} has no model exchange interface (co-simulation only); "
                              f"use interface: cs or auto")
        return dataclasses.replace(ep, interface="ME")
    if asked == "cs" and cs is None:
        raise ConfigError(f"{field}: {name} has no co-simulation interface (model exchange only); use interface: me or auto")
    if cs is None:
        return dataclasses.replace(ep, interface="ME")
    variable = policy == "adaptive" or phase not in ("aligned", 0, 0.0)
    if cs.canHandleVariableCommunicationStepSize or not ep.third_party:
        return dataclasses.replace(ep, interface="CS")
    h = fmu_step(md)
    off_grid = h is not None and (on_grid(sampling.period, h) != sampling.period
                                  or (not isinstance(phase, str) and on_grid(phase, h) != phase and phase != 0))
    if asked == "auto" and me is not None and (variable or off_grid):
        need = ("sampling.policy adaptive changes the step every update" if policy == "adaptive" else
                "sampling.phase makes the first step T + φ" if variable else
                f"sampling.period {sampling.period:g} s is not a multiple of its step {h:g} s")
        note = (f"{ep.where}: {name} runs through model exchange (interface: auto): its co-simulation cannot vary "
                f"its step (canHandleVariableCommunicationStepSize=false) and {need}")
        return dataclasses.replace(ep, interface="ME", note=note)
    where_bad = field if asked == "cs" else None
    alt = "interface: me (it offers model exchange) or " if me is not None else ""
    if policy == "adaptive":
        raise ConfigError(f"{where_bad or where + '.policy'}: {name} declares canHandleVariableCommunicationStepSize=false, "
                          f"but sampling.policy adaptive changes the step every update; use {alt}sampling.policy: fixed "
                          f"(or re-export the FMU with variable step support)")
    if h is None:
        if variable:
            raise ConfigError(f"{where_bad or where + '.phase'}: {name} declares canHandleVariableCommunicationStepSize=false "
                              f"and gives no step size of its own, but a phase makes the loop's first step T + φ; use "
                              f"{alt}sampling.phase: aligned")
        return dataclasses.replace(ep, interface="CS")
    if phase == "random":
        raise ConfigError(f"{where_bad or where + '.phase'}: {name} steps at its own fixed step {h:g} s "
                          f"(canHandleVariableCommunicationStepSize=false), but a random phase falls off that grid; use "
                          f"{alt}sampling.phase: aligned or a phase in seconds")
    note = None
    if off_grid:
        what = [f"sampling.period {sampling.period:g} s -> {on_grid(sampling.period, h):g} s"] \
            if on_grid(sampling.period, h) != sampling.period else []
        if not isinstance(phase, str) and phase != 0 and on_grid(phase, h) != phase:
            what.append(f"sampling.phase {phase:g} s -> {_phase_on_grid(phase, sampling.period, h):g} s")
        note = (f"{ep.where}: {name} steps at its own fixed step {h:g} s (canHandleVariableCommunicationStepSize=false, "
                f"no model exchange): {', '.join(what)}, a whole multiple of it")
    return dataclasses.replace(ep, interface="CS", grid=h, note=note)


def _phase_on_grid(phase: float, period: float, h: float) -> float:
    """A phase on the FMU's grid and below the rounded period."""
    T, p = on_grid(period, h), on_grid(phase, h)
    return p if p < T else T - on_grid(h, h)


def fit_sampling(experiment):
    """``experiment`` with each loop's sampling on the grid of its fixed-step FMUs
    (:func:`check_sampling`), and the notes saying what each loop's endpoints run through
    when that is not what the user would assume: ``{loop name: [line, ...]}``."""
    notes, loops = {}, []
    for i, loop in enumerate(experiment.loops):
        eps = resolve_loop(loop, f"loops.{i}")
        lines = [ep.note for ep in eps if ep.note]
        grids = sorted({ep.grid for ep in eps if ep.grid})
        if grids:
            h = grids[-1]
            if any(abs(h / g - round(h / g)) > 1e-9 for g in grids):
                raise ConfigError(f"loops.{i}.sampling.period: the plant's and the controller's fixed steps "
                                  f"({grids[0]:g} s, {grids[1]:g} s) have no common grid; use interface: me on one of them")
            s = loop.sampling
            changes = {"period": on_grid(s.period, h)}
            if not isinstance(s.phase, str) and s.phase != 0:
                changes["phase"] = _phase_on_grid(s.phase, s.period, h)
            if any(getattr(s, k) != v for k, v in changes.items()):
                loop = loop.model_copy(update={"sampling": s.model_copy(update=changes)})
        if lines:
            notes[loop.name] = lines
        loops.append(loop)
    return experiment.model_copy(update={"loops": loops}), notes


def linear_model(ep: ResolvedEndpoint):
    """The :class:`cosim.fmu.linearize.Linearization` of a third-party endpoint (cached); with
    ``isolate`` computed in a process of its own, as every other call into that FMU."""
    from cosim.fmu.linearize import linearize

    o = ep.spec.linearization
    args = dict(path=str(ep.path), input=ep.input, output=ep.output, disturbance=ep.disturbance_input,
                start_values=ep.start_values, states=list(ep.states) or None, method=o.method, amplitude=o.amplitude,
                step=o.step, samples=o.samples, order=o.order, input_scale=ep.input_scale,
                output_scale=ep.output_scale, where=ep.where, about=o.about)
    if not ep.spec.isolate:
        lin = linearize(**args)
    else:
        from cosim.fmu.isolated import call_isolated

        st = ep.path.stat()
        key = (repr(sorted(args.items())), st.st_mtime_ns, st.st_size)
        lin = _ISOLATED.get(key)
        if lin is None:
            lin = _ISOLATED[key] = call_isolated(linearize, ep.where, "linearization", **args)
    if lin.note and (ep.where, lin.note) not in _NOTED:
        _NOTED.add((ep.where, lin.note))
        print(f"cosim: warning: {ep.where}.linearization: {lin.note}", file=sys.stderr)
    return lin if ep.sign == 1.0 else _with_sign(lin, ep.sign)


def _with_sign(lin, sign: float):
    """The linearization of the plant whose input is multiplied by ``sign`` (B, D, u_op)."""
    import dataclasses

    lti = lin.lti
    flipped = dataclasses.replace(lti, B=sign * lti.B, D=sign * lti.D, u_op=sign * lti.u_op)
    return dataclasses.replace(lin, lti=flipped)


_ISOLATED: dict = {}  # isolated linearizations, as linearize caches its own
_NOTED: set = set()  # the linearization notes already said


def with_linear_model(ep: ResolvedEndpoint, why: str) -> ResolvedEndpoint:
    """``ep`` with ``lti`` from linearization, for the wave variables' b block, and how the
    IPESH response C_d x(k) is had: from the named ``states`` (``response: state``), measured
    on the FMU from a saved state (``probe``), or estimated by an observer on the identified
    model where the FMU can neither save its state nor vary its step (``observer``);
    ConfigError saying why when none applies."""
    import dataclasses

    if ep.lti is not None:
        return ep
    what = f"{ep.where}.fmu: {why} need the {ep.role}'s IPESH response C_d x(k)"
    if ep.role == "controller":
        raise ConfigError(f"{what}; a third-party controller FMU gives its output at the step's end, not the "
                          f"step average IPESH needs: use a built-in controller or wave.enabled: false")
    try:
        lin = linear_model(ep)
    except SimulationError:  # the isolated FMU's process died: a failed run, not bad input
        raise
    except CosimError as e:
        raise ConfigError(f"{what}, and its linearization failed: {e}") from None
    if not lin.states and lin.method.startswith("model_exchange"):
        raise ConfigError(f"{ep.where}.fmu: {ep.path.name} has no continuous states (its output follows its input "
                          f"directly): a sampled loop needs a plant with dynamics")
    if not lin.states:
        # a black box: the response measured on the FMU from a saved state, in sub-steps of
        # T/8; where it cannot save its state or vary its step, estimated by an observer
        from cosim.fmu.system import read_model

        cs = read_model(ep.path, f"{ep.where}.fmu").coSimulation
        can_probe = cs is not None and cs.canGetAndSetFMUstate and cs.canHandleVariableCommunicationStepSize
        return dataclasses.replace(ep, lti=lin.lti, response="probe" if can_probe else "observer")
    return dataclasses.replace(ep, lti=lin.lti, states=lin.states)


def resolve_loop(loop, where: str) -> tuple[ResolvedEndpoint, ResolvedEndpoint]:
    """One loop's plant, then its controller (``where``: the loop's field path, ``loops.0``),
    resolved and checked once — the file, its variables, its step-size capabilities against
    the loop's sampling — and cached while the loop's spec and its FMU files are unchanged.
    The run (:func:`open_endpoint`), the continuous loop and the utility function all start
    from these; :func:`lti_of` gives each one's linear model."""
    key = (where, loop.model_dump_json(), _stamps(loop))
    hit = _LOOPS.get(key)
    if hit is None:
        eps = []
        for role in ("plant", "controller"):
            ep = resolve(getattr(loop, role), f"{where}.{role}", role)
            eps.append(check_sampling(ep, loop.sampling, f"{where}.sampling"))
        if loop.controller.gains == "auto":
            eps = designed(loop, where, *eps)
        hit = _LOOPS[key] = (eps[0], eps[1])
    return hit


def designed(loop, where: str, plant: ResolvedEndpoint, controller: ResolvedEndpoint):
    """``gains: auto``: the built-in PI's gains designed from the plant's linear model
    (:func:`cosim.control.design.design_pi` at the loop's starting period), the plant's
    input scaled by its gain's sign. (plant, controller) with the design."""
    import dataclasses

    from cosim.control.design import DesignError, design_pi
    from fmus import lti_start_values

    field = f"{where}.controller.gains"
    if loop.controller.fmu != "pi_controller":
        raise ConfigError(f"{field}: auto designs the built-in pi_controller, not {loop.controller.fmu!r}")
    given = sorted(set(loop.controller.parameters) & {"A", "B", "C", "D"})
    if given:
        raise ConfigError(f"{field}: auto designs the gains; drop {where}.controller.parameters {', '.join(given)}")
    try:
        p = lti_of(plant)
    except (ConfigError, SimulationError):
        raise
    except CosimError as e:
        raise ConfigError(f"{field}: auto needs the plant's linear model, and its linearization failed: {e}") from None
    try:
        design = design_pi(p.A, p.B, p.C, p.D, loop.sampling.period)
    except DesignError as e:
        raise ConfigError(f"{field}: {e}; give the gains as {where}.controller.parameters {{C: Ki, D: Kp}}") from None
    if not loop.wave.enabled and loop.sampling.policy == "adaptive":
        from cosim.control.design import holds_up_to

        limit = holds_up_to(p.A, p.B, p.C, p.D, design, loop.sampling.max_period)
        design = dataclasses.replace(design, holds_up_to=limit)
        if limit < loop.sampling.max_period:
            import sys

            print(f"cosim: warning: {field}: without wave variables the designed gains keep the loop stable up to "
                  f"T = {limit * 1e3:.3g} ms, below {where}.sampling.max_period {loop.sampling.max_period * 1e3:.3g} ms",
                  file=sys.stderr)
    if design.sign != 1.0:
        plant = dataclasses.replace(plant, sign=design.sign, lti=None if plant.lti is None else dataclasses.replace(
            plant.lti, B=design.sign * plant.lti.B, D=design.sign * plant.lti.D, u_op=design.sign * plant.lti.u_op))
    lti = LTI(np.zeros((1, 1)), np.ones((1, 1)), np.array([[design.ki]]), np.array([[design.kp]]), np.zeros((1, 0)),
              np.zeros(1))
    start = dict(controller.start_values)
    start.update(lti_start_values(lti.A, lti.B, lti.C, lti.D, None, lti.x0))
    return plant, dataclasses.replace(controller, lti=lti, start_values=start, design=design)


def lti_of(ep: ResolvedEndpoint) -> LTI:
    """The endpoint's linear model: a built-in's matrices, a third-party FMU's linearization
    (cached by :func:`linear_model`)."""
    return ep.lti if ep.lti is not None else linear_model(ep).lti


def operating_output(ep: ResolvedEndpoint) -> float:
    """The endpoint's output at its operating point, in the loop's units: y_op of a
    third-party FMU's linearization, y = C x0 of a built-in model (its input at 0)."""
    if ep.third_party:
        return float(linear_model(ep).lti.y_op)
    return float(ep.output_scale * (np.asarray(ep.lti.C, float)[:1] @ np.asarray(ep.lti.x0, float).ravel())[0])


def _stamps(loop) -> tuple:
    """(size, mtime) of the loop's third-party FMU files: a file replaced is resolved again."""
    stamps = []
    for role in ("plant", "controller"):
        fmu = getattr(loop, role).fmu
        try:
            st = Path(fmu).expanduser().stat() if fmu and fmu not in BUILTIN_MODELS else None
        except OSError:
            st = None
        stamps.append(None if st is None else (st.st_size, st.st_mtime_ns))
    return tuple(stamps)


_LOOPS: dict[tuple, tuple[ResolvedEndpoint, ResolvedEndpoint]] = {}


def open_endpoint(loop, role: str, where: str, duration: float | None = None):
    """Load one end of a loop (resolved by :func:`resolve_loop`): (FMUModel, ResolvedEndpoint)
    — an :class:`cosim.fmu.isolated.IsolatedFMU` (same interface) when the endpoint says
    ``isolate``. ``where`` is the endpoint's field path (``loops.0.plant``).

    The model's outputs are (output, states...) with wave variables on, (output) otherwise;
    its inputs (input[, disturbance]). What :func:`cosim.run.load_models` does per endpoint.
    ``duration``: the run's, told the FMU as its stop time — with room for the last sampling
    step, which may end past the run by up to the longest period.
    """
    from cosim.fmu.system import open_model as FMUModel

    spec = getattr(loop, role)
    plant, controller = resolve_loop(loop, where.rsplit(".", 1)[0])
    ep = plant if role == "plant" else controller
    inputs = [ep.input] + ([ep.disturbance_input] if ep.disturbance_input else [])
    outputs = [ep.output]
    if loop.wave.enabled:
        ep = with_linear_model(ep, "wave variables")
        outputs += list(ep.states)
    if getattr(spec, "isolate", False):  # in a process of its own: a crash there is a failed run here
        from cosim.fmu.isolated import IsolatedFMU as FMUModel  # noqa: F811
    model = FMUModel(ep.path, inputs, outputs, ep.start_values, label=f"{loop.name}.{role}", where=where,
                     input_scale=ep.input_scale * ep.sign, output_scale=ep.output_scale, rollback=ep.probe, kind=ep.interface,
                     step_size=ep.grid if loop.sampling.phase not in ("aligned", 0, 0.0) else None,
                     stop_time=None if duration is None else duration + 2 * max(loop.sampling.period, loop.sampling.max_period))
    return model, ep


FAULT_KINDS = {0: "none", 1: "doStep returns Error", 2: "doStep returns Discard", 3: "outputs become NaN",
               4: "the process aborts (SIGABRT)", 5: "getting the outputs returns Error", 6: "the process crashes (SIGSEGV)",
               7: "the process crashes (SIGSEGV) as initialization ends", 8: "doStep asks to terminate the simulation"}


def check_fault_parameter(key: str, value: Any, where: str) -> None:
    """``fault_time`` a finite number (s; negative: never), ``fault_kind`` one of FAULT_KINDS."""
    if key == "fault_time":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ConfigError(f"{where}: expected a finite time in s (negative: never), got {value!r}")
    elif isinstance(value, bool) or not isinstance(value, int) or value not in FAULT_KINDS:
        kinds = ", ".join(f"{k} {v}" for k, v in FAULT_KINDS.items())
        raise ConfigError(f"{where}: expected one of {kinds}; got {value!r}")


def builtin_lti(spec: Endpoint, where: str) -> LTI:
    """The LTI matrices of a built-in model with the endpoint's parameters; ConfigError names the field."""
    params = dict(BUILTIN_MODELS[spec.fmu])
    for key, value in spec.parameters.items():
        if key in FAULTS:
            check_fault_parameter(key, value, f"{where}.parameters.{key}")
            continue
        if key not in MATRICES:
            import difflib

            hint = difflib.get_close_matches(key, MATRICES + FAULTS, n=1)
            expected = f"did you mean {hint[0]!r}?" if hint else f"expected one of {', '.join(MATRICES + FAULTS)}"
            raise ConfigError(f"{where}.parameters: unknown parameter {key!r} of built-in model {spec.fmu!r} ({expected})")
        params[key] = value
    for key in ("A", "B", "C"):
        if key not in params:
            raise ConfigError(f"{where}.parameters.{key}: required for model {spec.fmu!r}")
    m = {}
    for key, value in params.items():
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}.parameters.{key}: expected a number or a matrix of numbers, got {value!r}") from None
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{where}.parameters.{key}: entries must be finite numbers")
        if key == "x0":
            arr = arr.reshape(-1)
        else:
            arr = np.atleast_2d(arr) if arr.ndim < 2 else arr
            if arr.ndim != 2:
                raise ConfigError(f"{where}.parameters.{key}: expected a matrix (list of rows), got {arr.ndim} dimensions")
        m[key] = arr
    A, B, C = m["A"], m["B"], m["C"]
    n, nu, ny = A.shape[0], B.shape[1], C.shape[0]
    D = m.get("D", np.zeros((ny, nu)))
    Bw = m.get("Bw", np.zeros((n, 0)))
    x0 = m.get("x0", np.zeros(n))
    expected = {"A": (n, n), "B": (n, nu), "C": (ny, n), "D": (ny, nu), "x0": (n,)}
    shapes = {"A": A, "B": B, "C": C, "D": D, "x0": x0}
    for key, shape in expected.items():
        if shapes[key].shape != shape:
            raise ConfigError(f"{where}.parameters.{key}: expected shape {shape} for {n} states, {nu} inputs, {ny} outputs, got {shapes[key].shape}")
    if Bw.shape[0] != n:
        raise ConfigError(f"{where}.parameters.Bw: expected {n} rows, got {Bw.shape[0]}")
    if n > 8 or nu > 4 or ny > 4 or Bw.shape[1] > 4:
        raise ConfigError(f"{where}.parameters: the built-in LTI FMU holds up to 8 states and 4 inputs/outputs/disturbances, got {n}/{nu}/{ny}/{Bw.shape[1]}")
    return LTI(A, B, C, D, Bw, x0)
