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
    probe: bool = False  # wave variables measure the IPESH response on the FMU (its state unknown)
    output_timing: str = "before_step"  # a controller's u_k: read before its step, or its step average after

    @property
    def step_average(self) -> bool:
        return self.output_timing == "step_average"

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

    path = Path(spec.fmu).expanduser()
    if path.suffix.lower() != ".fmu":
        known = ", ".join(repr(n) for n in BUILTIN_MODELS)
        raise ConfigError(f"{where}.fmu: {spec.fmu!r} is neither a built-in model ({known}) nor a path to an .fmu file")
    if not path.is_file():
        raise FMUError(f"{where}.fmu: FMU file {str(path)!r} not found")
    if not spec.isolate:  # an isolated FMU is loaded only in its own process (same message from there)
        from cosim.fmu.instance import check_loadable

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
    from cosim.fmu.description import SIGNAL_TYPES, read_fmu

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
    from cosim.fmu.description import SIGNAL_TYPES, _lookup, array_shape, check_start_value, element, flat_index, read_fmu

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


def check_sampling(ep: ResolvedEndpoint, policy: str, where: str, phase=0.0) -> None:
    """A co-simulation FMU that cannot vary its communication step gets one step size: refuse
    adaptive sampling (the step changes every update) and a phase (the first step is T + φ).
    ``where`` is the loop's ``sampling`` field path."""
    if not ep.third_party or (policy != "adaptive" and phase in ("aligned", 0, 0.0)):
        return
    from cosim.fmu.description import read_fmu

    md = read_fmu(ep.path, f"{ep.where}.fmu")
    cs = md.coSimulation
    if cs is None or cs.canHandleVariableCommunicationStepSize:
        return
    if policy == "adaptive":
        raise ConfigError(f"{where}.policy: {ep.path.name} declares canHandleVariableCommunicationStepSize=false, but "
                          f"sampling.policy adaptive changes the step every update; use sampling.policy: fixed "
                          f"(or re-export the FMU with variable step support)")
    raise ConfigError(f"{where}.phase: {ep.path.name} declares canHandleVariableCommunicationStepSize=false, but a "
                      f"phase makes the loop's first step T + φ; use sampling.phase: aligned")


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
        return linearize(**args)
    from cosim.fmu.isolated import call_isolated

    st = ep.path.stat()
    key = (repr(sorted(args.items())), st.st_mtime_ns, st.st_size)
    hit = _ISOLATED.get(key)
    if hit is None:
        hit = _ISOLATED[key] = call_isolated(linearize, ep.where, "linearization", **args)
    return hit


_ISOLATED: dict = {}  # isolated linearizations, as linearize caches its own


def with_linear_model(ep: ResolvedEndpoint, why: str) -> ResolvedEndpoint:
    """``ep`` with ``lti`` (and ``states``) from linearization, for the wave variables' b
    block; ConfigError saying why when the model's state cannot be read."""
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
        # a black box: the response is measured on the FMU itself, from a saved FMU state
        from cosim.fmu.description import read_fmu

        cs = read_fmu(ep.path, f"{ep.where}.fmu").coSimulation
        if cs is None or not cs.canGetAndSetFMUstate:
            raise ConfigError(f"{what}: {ep.path.name} is co-simulation only, its states are unknown (identified as a "
                              f"black box) and it cannot save its state (canGetAndSetFMUstate=false) to measure the "
                              f"response; name them in {ep.where}.states, or set wave.enabled: false")
        if not cs.canHandleVariableCommunicationStepSize:
            raise ConfigError(f"{what}: {ep.path.name} is a black box (its states are unknown) whose response is measured "
                              f"in sub-steps of T/8, but it declares canHandleVariableCommunicationStepSize=false; name "
                              f"its states in {ep.where}.states, or set wave.enabled: false")
        return dataclasses.replace(ep, lti=lin.lti, probe=True)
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
            check_sampling(ep, loop.sampling.policy, f"{where}.sampling", loop.sampling.phase)
            eps.append(ep)
        hit = _LOOPS[key] = (eps[0], eps[1])
    return hit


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
            st = Path(fmu).expanduser().stat() if fmu not in BUILTIN_MODELS else None
        except OSError:
            st = None
        stamps.append(None if st is None else (st.st_size, st.st_mtime_ns))
    return tuple(stamps)


_LOOPS: dict[tuple, tuple[ResolvedEndpoint, ResolvedEndpoint]] = {}


def open_endpoint(loop, role: str, where: str):
    """Load one end of a loop (resolved by :func:`resolve_loop`): (FMUModel, ResolvedEndpoint)
    — an :class:`cosim.fmu.isolated.IsolatedFMU` (same interface) when the endpoint says
    ``isolate``. ``where`` is the endpoint's field path (``loops.0.plant``).

    The model's outputs are (output, states...) with wave variables on, (output) otherwise;
    its inputs (input[, disturbance]). What :func:`cosim.run.load_models` does per endpoint.
    """
    from cosim.fmu.instance import FMUModel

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
                     input_scale=ep.input_scale, output_scale=ep.output_scale, rollback=ep.probe)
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
