"""The LTI model of a third-party FMU around its operating point: x' = A x + B u + Bw w, y = C x + D u.

The utility function (eq. 13), the wave variables' IPESH response and ``gains: auto`` need
the plant's matrices; a third-party FMU only gives its equations to a solver. Two ways, by
what the FMU offers (``linearization.method``):

* ``jacobian`` (``model_exchange``): central finite differences of the derivatives and the
  output in the states and inputs (or the FMU's directional derivatives), through the ME
  interface (setContinuousStates / get derivatives), at the initial state and the inputs'
  start values or at the steady state. The states are the FMU's continuous states, named
  by its ModelStructure.
* ``identify`` (``identification``): step the FMU (co-simulation; model exchange through
  CVode where it has no co-simulation) with ``samples`` steps of ``step`` s, the inputs a
  random ±``amplitude`` about their start values, once without (the free response) and
  once with the mirrored excitation; the excited less the free run is the forced response,
  fitted by least squares to the sampled system x(k+1) = Φ x(k) + Γ u(k) + c. Where the two
  excited runs do not answer in opposite ways (a clutch, a saturation, a dead zone at the
  operating point) no linear model holds, and it is refused. A step reads the output at
  its end with its input still applied: y(k+1) = C x(k+1) + D u(k). D is the output's jump
  when the input is set without a step. With the states named (``states:`` in the YAML) x
  is read from those variables and C fitted to y(k+1) − D u(k); otherwise an ARX model of
  y(k) − D u(k−1), its output and input orders the lowest that fit (see :func:`_fit_arx`),
  gives x in observer form. Then A = log(Φ)/h, B = F1⁻¹ Γ (F1 = ∫0^h e^{As} ds: exact for a
  held input). ``about: trajectory`` fits the samples after the first quarter: the model
  along the trajectory the plant follows, its start-up mode left out.

``auto`` takes the Jacobian where the FMU has model exchange and checks it against the
FMU's own forced response; where the Jacobian says the output does not depend on the input
or mispredicts the response by more than ``JACOBIAN_FIT`` (a hybrid plant whose mode at its
start is not the one it operates in), the model is identified along the trajectory from the
same runs, and the result's ``note`` says so.

The result is in the loop's units (``input_scale``/``output_scale`` applied to B, C, D)
and the state of the FMU's: the b blocks read x from the named variables.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm, logm

from cosim.errors import FMUError
from cosim.fmu.description import _first_line
from cosim.fmu.instance import FMUModel
from cosim.fmu.system import is_system, open_model, read_model
from cosim.control.lti import LTI
from cosim.control.ipesh import integrals


@dataclass(frozen=True)
class Linearization:
    lti: Any  # cosim.control.lti.LTI
    states: tuple[str, ...]  # FMU variables holding x; empty for a black-box (ARX) model
    method: str  # "model_exchange" | "identification" | "identification (ARX, order n)"
    residual: float  # relative RMS residual of the fit (0 for finite differences)
    operating_point: dict[str, float]  # x, u, y at which the model holds
    about: str = "start"  # where the model holds: start | steady | trajectory
    note: str = ""  # why the model is not what was asked for (said once as a warning)


_CACHE: dict[tuple, Linearization] = {}
IDENTIFICATION_TOLERANCE = 1e-10
ARX_MAX_ORDER = 6
ARX_FIT = 1e-7  # relative residual of an exact ARX fit
ZERO_POLE = 1e-6  # |z| of a sampled pole that is no mode: log below −13.8/h
# the responses to +a and −a of an input that acts both ways cancel; a clutch, a
# saturation or a dead zone at the operating point leaves this fraction or more of them
ONE_WAY = 0.3
JACOBIAN_FIT = 0.2  # the Jacobian's relative prediction error of the measured response it is informative within
TRAJECTORY_SKIP = 0.25  # the share of the samples a trajectory's fit leaves out: the start-up mode
METHODS = {"jacobian": "model_exchange", "identify": "identification"}  # the schema's names


def linearize(path: str | Path, input: str, output: str, disturbance: str | None = None,
              start_values: dict[str, Any] | None = None, states: list[str] | None = None,
              method: str = "auto", amplitude: float = 1e-3, step: float = 0.01, samples: int = 400,
              order: int | None = None, input_scale: float = 1.0, output_scale: float = 1.0,
              where: str = "", about: str = "start") -> Linearization:
    """The LTI model of the FMU at ``path`` (see the module docstring); cached per file.

    ``method: auto`` takes the Jacobian through model exchange where the FMU has it and it
    is informative; where it says the output does not depend on the input at all (a hybrid
    plant whose mode at its start decouples them: a clutch still open), the model is
    identified along the plant's trajectory instead, and ``note`` says so."""
    path = Path(path)
    where = where or path.name
    md = read_model(path, where)
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size, input, output, disturbance,
           tuple(sorted((k, repr(v)) for k, v in (start_values or {}).items())), tuple(states or ()),
           method, amplitude, step, samples, order, input_scale, output_scale, about)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    name = path.name
    asked = METHODS.get(method, method)
    use = asked
    if asked == "auto":
        use = "model_exchange" if md.modelExchange is not None and about != "trajectory" else "identification"
    note, measured = "", None
    if is_system(path) and asked == "auto" and about == "start" and not disturbance:
        composed = _compose(path, input, output, start_values, where, amplitude, step, samples, order)
        if composed is not None and (not states or tuple(states) == tuple(composed[5])):  # named: its own
            A, B, C, D, Bw, names, op, label = composed
            residual, use = 0.0, "composed"
    if use == "model_exchange":
        if md.modelExchange is None:
            raise FMUError(f"{where}.linearization.method: {name} has no model exchange interface for a Jacobian "
                           f"(use identify)")
        if about == "trajectory":
            raise FMUError(f"{where}.linearization.about: a model along the trajectory is identified, not a "
                           f"Jacobian: use method: identify or auto")
        A, B, C, D, Bw, names, op, label = _finite_differences(path, input, output, disturbance, start_values, where, about)
        residual = 0.0
        if asked == "auto" and about == "start":  # is the Jacobian informative? the FMU's own response says
            inputs = [input] + ([disturbance] if disturbance else [])
            measured = _responses(path, inputs, [output] + list(states or []), start_values, amplitude, step, samples,
                                  where, kind="CS" if md.coSimulation is not None else "ME")
            if _decoupled(A, B, C, D):
                note = (f"the Jacobian of {name} at its start says {output} does not depend on {input} (a hybrid "
                        f"plant in a mode that decouples them): identified along its trajectory instead")
            else:
                error = _prediction_error(A, np.column_stack([B, Bw]), C, D, measured, step)
                if error > JACOBIAN_FIT:
                    note = (f"the Jacobian of {name} at its start predicts {output}'s response to {input} ±{amplitude:g} "
                            f"over {samples * step:g} s with a {error:.0%} error (a hybrid or strongly nonlinear plant): "
                            f"identified along its trajectory instead")
            if note:
                use, about = "identification", "trajectory"
    if use == "identification":
        if about == "steady":
            raise FMUError(f"{where}.linearization.about: the steady state is found through model exchange "
                           f"(method: jacobian); identification holds at the start or along the trajectory")
        try:
            A, B, C, D, Bw, names, op, residual, label = _identify(
                path, input, output, disturbance, start_values, states, amplitude, step, samples, order, where,
                kind="CS" if md.coSimulation is not None else "ME",
                skip=int(TRAJECTORY_SKIP * samples) if about == "trajectory" else 0, responses=measured)
        except _NoResponse:
            if not note:
                raise
            raise FMUError(f"{where}.linearization: the plant's output does not depend on its input: {output} of "
                           f"{name} answers {input} neither in its Jacobian at its start nor in its response to "
                           f"±{amplitude:g} over {samples * step:g} s: choose an input that drives the output") from None
    B, C, D = B * input_scale, C * output_scale, D * output_scale * input_scale
    n = A.shape[0]
    x_op = np.asarray(op.get("x") or np.zeros(n), float).reshape(n) if n else np.zeros(0)
    f_op = np.asarray(op.get("dx") or np.zeros(n), float).reshape(n) if n else np.zeros(0)
    u = op.get("u") or [0.0]
    lti = LTI(A, B, C, D, Bw, np.zeros(n), x_op=x_op, u_op=float(u[0]) / input_scale,
              w_op=float(u[1]) if disturbance and len(u) > 1 else 0.0, y_op=float((op.get("y") or [0.0])[0]) * output_scale,
              f_op=f_op)
    result = Linearization(lti, tuple(names), label, float(residual), op, about, note)
    _CACHE[key] = result
    return result


class _NoResponse(FMUError):
    """The output did not move with the excitation."""


def _chain(system, input: str, output: str):
    """The components from the system's input to its output when they form a chain — each
    fed by the one before through one connection, nothing else feeding them: [(component,
    its input, its output, factor, offset of the connection into it)], and the factor and
    offset onto the system's output; None otherwise (a branch, a cycle: identified whole)."""
    cons = system.connections
    if input in system.connectors:
        into = [c for c in cons if c.start == (None, input)]
        if len(into) != 1 or into[0].end[0] is None:
            return None
        comp, var, f, o = into[0].end[0], into[0].end[1], into[0].factor, into[0].offset
    else:
        comp, _, var = input.partition(".")
        f, o = 1.0, 0.0
    chain, seen = [], set()
    while True:
        if comp in seen or comp not in system.components:
            return None
        seen.add(comp)
        if any(c.end[0] == comp and c.end[1] != var for c in cons):
            return None  # another input of it is driven
        if output.partition(".")[0] == comp and output not in system.connectors:
            chain.append((comp, var, output.partition(".")[2], f, o))
            return chain, 1.0, 0.0
        out = [c for c in cons if c.start[0] == comp]
        if len(out) != 1:
            return None
        c = out[0]
        chain.append((comp, var, c.start[1], f, o))
        if c.end == (None, output):
            return chain, c.factor, c.offset
        if c.end[0] is None:
            return None
        comp, var, f, o = c.end[0], c.end[1], c.factor, c.offset


def _compose(path, input, output, start_values, where, amplitude, step, samples, order):
    """A chain's linear model from its components' (each as one FMU: the Jacobian where it
    is informative, else identified), in series: (A, B, C, D, Bw, states, op, label), or
    None when the system is not a chain."""
    from cosim.fmu.system import read_system

    system = read_system(path, where)
    found = _chain(system, input, output)
    if found is None:
        return None
    chain, g, c_out = found
    A, B, C, D = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))  # y = u so far
    x_op, f_op, names, labels, y_op, u_op, named = [], [], [], [], 0.0, None, True
    for comp, var, out, f, o in chain:
        values = dict(system.components[comp].parameters)
        values.update({n.split(".", 1)[1]: v for n, v in (start_values or {}).items() if n.split(".", 1)[0] == comp})
        lin = linearize(system.components[comp].path, var, out, start_values=values, amplitude=amplitude, step=step,
                        samples=samples, order=order, where=f"{where} ({path.name}: {comp})")
        part = lin.lti
        a, b, cc, d = (np.atleast_2d(np.asarray(m, float)) for m in (part.A, part.B[:, :1], part.C[:1], part.D[:1, :1]))
        n, m = A.shape[0], a.shape[0]
        # u_k = f·(the chain so far) + o: [x; x_k]' = [[A, 0], [f b C, a]] [x; x_k] + [B; f b D] u
        A = np.block([[A, np.zeros((n, m))], [f * b @ C, a]])
        B = np.vstack([B, f * b @ D])
        C = np.hstack([f * d @ C, cc])
        D = f * d @ D
        if u_op is None:
            u_op = (part.u_op - o) / f if f else 0.0
        x_op += list(np.ravel(part.x_op))
        f_op += list(np.ravel(part.f_op))
        named = named and len(lin.states) == m
        names += [f"{comp}.{s}" for s in lin.states]
        labels.append(f"{comp}: {lin.method}")
        y_op = part.y_op
    if not A.shape[0]:
        return None  # no dynamics anywhere: the identification says so in its words
    n_states = A.shape[0]
    states = names if named else []
    C, D = g * C, g * D
    op = {"x": x_op, "u": [u_op or 0.0], "y": [g * y_op + c_out], "dx": f_op}
    return A, B, C, D, np.zeros((n_states, 0)), states, op, "composed (" + "; ".join(labels) + ")"


def _decoupled(A, B, C, D) -> bool:
    """Whether by the model y does not depend on u at all: no feedthrough and every Markov
    parameter C Aᵏ B (k < n) zero to the rounding of the Jacobian's own entries."""
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
    b, c = B[:, :1], C[:1]
    scale = max(1.0, float(np.max(np.abs(A), initial=0.0)))
    size = float(np.max(np.abs(b), initial=0.0)) * float(np.max(np.abs(c), initial=0.0))
    if abs(D[0, 0]) > 1e-12 * max(1.0, size):
        return False
    v = b
    for k in range(A.shape[0]):
        if abs(float((c @ v)[0, 0])) > 1e-9 * size * scale ** k:
            return False
        v = A @ v
    return True


# ------------------------------------------------------------------ model exchange


def _finite_differences(path, input, output, disturbance, start_values, where, about="start"):
    """A, B, C, D (and Bw) at the operating point through the ME interface: the FMU's
    directional derivatives where it provides them, else central differences.

    Every evaluation sets the states and the inputs afresh before each read, and reads the
    outputs before the derivatives — the order the FMI standard leaves open and exporters
    differ on (OpenModelica computes outputs lazily and returns stale ones after a
    derivative evaluation)."""
    inputs = [input] + ([disturbance] if disturbance else [])
    model = FMUModel(path, inputs, [output], start_values, label=f"{Path(path).stem}-linearize", where=where, kind="ME")
    name = Path(path).name
    try:
        fmu, md, n = model.fmu, model.model_description, model.n_states
        fmi2 = md.fmiVersion.startswith("2")
        names = _state_names(md, n)
        get_dx = fmu.getDerivatives if fmi2 else fmu.getContinuousStateDerivatives
        xbuf = (np.ctypeslib.ctypes.c_double * max(1, n))()
        dxbuf = (np.ctypeslib.ctypes.c_double * max(1, n))()
        if n:
            fmu.getContinuousStates(xbuf, n)
        x_start = np.array(xbuf[:n], dtype=float)
        u0 = np.array(model.current_inputs(), dtype=float)

        def put(x, u):
            if n:
                xbuf[:n] = list(x)
                fmu.setContinuousStates(xbuf, n)
            model.put_inputs(u)

        def f(x, u):
            put(x, u)
            y = np.array(model.raw_outputs()[:1], dtype=float)
            put(x, u)
            if n:
                get_dx(dxbuf, n)
            return np.array(dxbuf[:n], dtype=float), y

        x0 = x_start if about == "start" else _steady_state(f, x_start, u0, where, name)
        dx0, y0 = f(x0, u0)
        dd = _directional(model, md, n, x0, u0, put) if _provides_dd(md, model, path) else None
        if dd is not None:
            jac_x, jac_u = dd
            method = "model_exchange (directional derivatives)"
        else:
            jac_x, jac_u = _central(f, x0, u0)
            method = "model_exchange"
        put(x0, u0)
    except FMUError:
        raise
    except Exception as e:  # an FMI call failed: name the FMU and the call
        raise FMUError(f"{where}.linearization: {name}: {_first_line(e)}{model.last_log()}") from None
    finally:
        model.close()
    A, C = jac_x[:n], jac_x[n:]
    B, D = jac_u[:n, :1], jac_u[n:, :1]
    Bw = jac_u[:n, 1:2] if disturbance else np.zeros((n, 0))
    op = {"about": about, "x": x0.tolist(), "u": u0.tolist(), "y": y0.tolist(), "dx": dx0.tolist(),
          "x_start": x_start.tolist()}
    return A, B, C, D, Bw, names, op, method


def _state_names(md, n: int) -> list[str]:
    names = []
    for d in md.derivatives:
        state = d.variable.derivative
        if state is None:
            names.append(f"x[{len(names) + 1}]")
        elif getattr(state, "dimensions", None):  # an FMI 3 array of states: one name per element
            size = max(1, n - len(md.derivatives) + 1)
            names += [f"{state.name}[{i + 1}]" for i in range(size)]
        else:
            names.append(state.name)
    return names[:n]


def _central(f, x0, u0):
    """[∂(dx, y)/∂x, ∂(dx, y)/∂u] by central differences: truncation O(δ²), rounding
    O(ε/δ); δ ~ ε^(1/3) balances them."""
    n, m = len(x0), len(u0)
    ny = len(f(x0, u0)[1])
    jac_x, jac_u = np.zeros((n + ny, n)), np.zeros((n + ny, m))
    for jac, base, other, first in ((jac_x, x0, u0, True), (jac_u, u0, x0, False)):
        for j in range(len(base)):
            d = 6e-6 * max(1.0, abs(base[j]))
            e = np.zeros(len(base))
            e[j] = d
            (fp, yp), (fm, ym) = (f(base + e, other), f(base - e, other)) if first else (f(other, base + e), f(other, base - e))
            jac[:, j] = np.concatenate([fp - fm, yp - ym]) / (2 * d)
    return jac_x, jac_u


def _provides_dd(md, model, path) -> bool:
    """Directional derivatives are used when the FMU declares them and every known and
    unknown is a scalar variable (array elements would need FMI 3 seeds per element).

    FMI 3 spells the flag ``providesDirectionalDerivatives``; fmpy reads only FMI 2's
    singular name, so the FMI 3 flag is read from the model description itself."""
    me = md.modelExchange
    declared = bool(getattr(me, "providesDirectionalDerivative", False))
    if not declared and not md.fmiVersion.startswith("2"):
        import zipfile
        from xml.etree import ElementTree

        with zipfile.ZipFile(path) as archive:
            root = ElementTree.fromstring(archive.read("modelDescription.xml"))
        node = root.find("ModelExchange")
        declared = node is not None and node.get("providesDirectionalDerivatives") == "true"
    if not declared:
        return False
    scalar = all(not getattr(d.variable, "dimensions", None) for d in md.derivatives)
    return scalar and model.scalar_signals and all(d.variable.derivative is not None for d in md.derivatives)


def _directional(model, md, n, x0, u0, put):
    """The Jacobian from fmi2/fmi3GetDirectionalDerivative, one known at a time."""
    fmu = model.fmu
    states = [d.variable.derivative.valueReference for d in md.derivatives][:n]
    derivatives = [d.variable.valueReference for d in md.derivatives][:n]
    inputs = [v.valueReference for v in model.in_vars]
    unknowns = derivatives + [v.valueReference for v in model.out_vars[:1]]
    put(x0, u0)
    columns = [fmu.getDirectionalDerivative(unknowns, [vr], [1.0]) for vr in states + inputs]
    J = np.array(columns, dtype=float).T.reshape(len(unknowns), len(states) + len(inputs))
    return J[:, :n], J[:, n:]


def _steady_state(f, x_start, u0, where, name):
    """x with f(x, u0) = 0 near the FMU's start (scipy's hybrid Powell): the operating point
    of ``linearization.about: steady``."""
    from scipy.optimize import root

    if not len(x_start):
        return x_start
    sol = root(lambda x: f(x, u0)[0], x_start, method="hybr", options={"xtol": 1e-12})
    residual = float(np.max(np.abs(f(sol.x, u0)[0])))
    scale = max(1.0, float(np.max(np.abs(f(x_start, u0)[0]))))
    if not np.all(np.isfinite(sol.x)) or residual > 1e-8 * scale:
        raise FMUError(f"{where}.linearization.about: {name} has no steady state near its start for the inputs' start "
                       f"values (|dx/dt| = {residual:.3g} after the solve: {sol.message}); use about: start")
    return sol.x


# ------------------------------------------------------------------ identification


@dataclass(frozen=True)
class _Responses:
    """Three runs of the FMU from its start, ``N`` steps of ``h``: excited, free, mirrored."""
    u0: np.ndarray
    dU: np.ndarray  # (N, inputs): the excitation
    Y: np.ndarray  # (N + 1, 1 + states): excited
    free: np.ndarray
    mirror: np.ndarray
    d: float  # the output's jump when the input alone changes

    def forced(self):
        """The forced response from rest: the excited less the free run (an affine plant's
        exactly). The mirrored run only checks that the input acts both ways (:func:`_one_way`)."""
        return self.Y - self.free


def _responses(path, inputs, outputs, start_values, amplitude, h, N, where, kind) -> _Responses:
    rng = np.random.default_rng(12345)
    nu = len(inputs)
    excitation = amplitude * rng.choice([-1.0, 1.0], size=(N, nu))
    name = Path(path).name

    def run(sign: float):
        # a measurement: the FMU's own solver as tight as it goes (Dymola's default 1e-4 buries
        # a 1e-3 excitation's response in integration error)
        model = open_model(path, inputs, outputs, start_values, label=f"{Path(path).stem}-identify", where=where,
                         kind=kind, tolerance=IDENTIFICATION_TOLERANCE, rtol=IDENTIFICATION_TOLERANCE)
        try:
            u0 = np.array(model.current_inputs()[:nu])
            U = u0 + sign * excitation
            Y = np.zeros((N + 1, len(outputs)))
            Y[0] = list(model.y)
            for k in range(N):
                for i in range(nu):
                    model.u[i] = U[k, i]
                model.step(k * h, h)
                Y[k + 1] = list(model.y)
            y_before = model.y[0]
            model.u[0] = U[-1, 0] + amplitude
            model.set_inputs(N * h)
            return u0, Y, (model.y[0] - y_before) / amplitude
        except FMUError:
            raise
        except Exception as e:
            raise FMUError(f"{where}: identification of {name} failed: {_first_line(e)}{model.last_log()}") from None
        finally:
            model.close()

    u0, Y, d = run(1.0)
    _, free, _ = run(0.0)
    _, mirror, _ = run(-1.0)
    return _Responses(u0, excitation, Y, free, mirror, d)


def _one_way(r: _Responses, skip: int) -> float:
    """How far the responses to the excitation and its mirror are from opposite: ‖up + down‖
    / (‖up‖ + ‖down‖), 0 for an input that acts both ways in proportion (nan: no response)."""
    up, down = r.Y[skip:, 0] - r.free[skip:, 0], r.mirror[skip:, 0] - r.free[skip:, 0]
    size = np.linalg.norm(up) + np.linalg.norm(down)
    if size <= 1e-12 * max(1.0, abs(float(r.Y[0, 0]))) * np.sqrt(len(up)):
        return float("nan")
    return float(np.linalg.norm(up + down) / size)


def _prediction_error(A, B, C, D, r: _Responses, h) -> float:
    """The relative RMS error of the model's prediction of the measured forced response."""
    n, nu = A.shape[0], r.dU.shape[1]
    Bu = np.zeros((n, nu))
    Bu[:, :min(nu, B.shape[1])] = B[:, :nu]
    Phi, F1, _ = integrals(np.asarray(A, float), h)
    Gam = F1 @ Bu
    x = np.zeros(n)
    pred = np.zeros(len(r.dU) + 1)
    for k, u in enumerate(r.dU):  # y(k+1) is read with u(k) still applied
        x = Phi @ x + Gam @ u
        pred[k + 1] = float((C[:1] @ x)[0]) + float(D[0, 0]) * u[0]
    y = r.forced()[:, 0]
    return float(np.linalg.norm(pred - y) / max(np.linalg.norm(y), 1e-300))


def _identify(path, input, output, disturbance, start_values, states, amplitude, h, N, order, where, kind="CS", skip=0,
              responses: _Responses | None = None):
    """The sampled model from the forced response (:class:`_Responses`); where the excitation
    and its mirror do not answer in opposite ways (the input acts one way only at the
    operating point) no linear model holds. ``kind``: the interface stepped (``ME`` through
    CVode for an FMU without co-simulation); ``skip``: the samples the fit leaves out
    (``about: trajectory``: the start-up mode)."""
    inputs = [input] + ([disturbance] if disturbance else [])
    states = list(states or [])
    name = Path(path).name
    r = responses or _responses(path, inputs, [output] + states, start_values, amplitude, h, N, where, kind)
    one_way = _one_way(r, skip)
    if one_way > ONE_WAY:
        raise FMUError(f"{where}.linearization: {output} of {name} does not answer {input} ±{amplitude:g} in "
                       f"proportion (the two responses sum to {one_way:.0%} of their size, not 0: a clutch, a "
                       f"saturation or a dead zone at the operating point), so no linear model or PI holds "
                       f"there: start the input where it acts both ways (parameters) or use another input")
    u0, U, Y, Y_free = r.u0, r.u0 + r.dU, r.Y, r.free
    D = np.array([[r.d]])
    dU = r.dU
    dY = r.forced()
    y = dY[:, 0]
    op = {"x": Y_free[skip, 1:].tolist(), "u": u0.tolist(), "y": [float(Y_free[skip, 0])]}
    if states:
        X = dY[skip:, 1:]
        Phi, Gam, residual = _fit_state(X, dU[skip:])
        # y(k+1) is read with u(k) still applied: y(k+1) = C x(k+1) + D u(k)
        Cfit, cres = _lstsq(np.column_stack([X[1:], np.ones(N - skip)]), y[skip + 1:] - D[0, 0] * dU[skip:, 0])
        C = Cfit[:-1].reshape(1, -1)
        residual = max(residual, cres)
        label, names = "identification", states
    else:
        if np.max(np.abs(y)) <= 1e-12 * max(1.0, abs(float(Y[0, 0]))):
            raise _NoResponse(f"{where}.linearization.amplitude: {output} of {name} did not move in {N} steps of {h:g} s "
                           f"with {input} ±{amplitude:g} about its start (a quantized output or a dead zone): "
                           f"raise linearization.amplitude or use an output that follows the input smoothly")
        z = y.copy()
        z[1:] -= D[0, 0] * dU[:, 0]  # C x(k): the output less the feedthrough the jump measured
        if np.linalg.norm(z) <= 1e-9 * np.linalg.norm(y):
            raise _static(where, name, input, output, D[0, 0], amplitude, op["y"][0])
        a, b, residual = _fit_arx(z, dU, order, first=skip)
        Phi, Gam, C, d = _realize(a, b, where, name)
        if Phi.shape[0] == 0:
            raise _static(where, name, input, output, D[0, 0] + d[0], amplitude, op["y"][0])
        D = D + d[0]  # the feedthrough the jump did not show (an FMU that updates outputs only in a step)
        if disturbance and abs(d[1]) > 1e-6 * _markov_scale(Phi, Gam[:, 1], C, d[1])[0]:
            raise FMUError(f"{where}.disturbance: {output} of {name} follows {disturbance} directly ({d[1]:.3g} per "
                           f"unit within the step), and the model y = C x + D u has no such term: use a disturbance "
                           f"input that acts through the plant's dynamics")
        label, names = f"identification (ARX, order {Phi.shape[0]})", []
    if kind == "ME":
        label += " through model exchange"
    A, B_all = _continuous(Phi, Gam, h, where, name)
    if states:  # the drift where the model holds, from the free response's next step: x(h) − x(0) = F1 f_op
        _, F1, _ = integrals(A, h)
        op["dx"] = np.linalg.solve(F1, Y_free[skip + 1, 1:] - Y_free[skip, 1:]).tolist()
    B, Bw = B_all[:, :1], B_all[:, 1:2] if disturbance else np.zeros((A.shape[0], 0))
    return A, B, C, D, Bw, names, op, residual, label


def _start(model: FMUModel, var) -> float:
    return float(var.start) if var.start not in (None, "") else 0.0


def _lstsq(M, b):
    coef, *_ = np.linalg.lstsq(M, b, rcond=None)
    r = b - M @ coef
    scale = np.linalg.norm(b - np.mean(b, axis=0)) or 1.0
    return coef, float(np.linalg.norm(r) / scale)


def _fit_state(X, U):
    """Φ, Γ of x(k+1) = Φ x(k) + Γ u(k) + c by least squares."""
    N, n = U.shape[0], X.shape[1]
    M = np.column_stack([X[:-1], U, np.ones(N)])
    coef, residual = _lstsq(M, X[1:])
    return coef[:n].T, coef[n:n + U.shape[1]].T, residual


def _fit_arx(y, U, order, first=0):
    """The output's sampled model from the forced response (from rest) by least squares,

        y(k) = Σ_{i=1}^{na} a_i y(k−i) + Σ_{i=1}^{nb} b_i u(k−i) + c,    1 ≤ nb ≤ na + 1,

    y = b(q)/a(q) u with a(q) = 1 − Σ a_i q⁻ⁱ, b(q) = Σ b_i q⁻ⁱ (q⁻¹ the delay of a step).
    ``y`` is the output less the feedthrough the jump measured, C x(k), so the held-input
    samples of the plant have nb ≤ na; nb = na + 1 holds a feedthrough the jump missed (the
    step's reading D u(k) is D q⁻¹ u in this form).

    The orders are the data's: na the lowest, then nb the lowest at it, whose relative
    residual ρ = ‖r‖ / ‖y − ȳ‖ is at most ``ARX_FIT`` (an exact fit to the precision of the
    tightened solver); when none is (a nonlinear or noisy FMU, whose ρ falls slowly as the
    extra terms fit the nonlinearity), the lowest within a factor 10 of the best ρ over
    na ≤ ``ARX_MAX_ORDER``. ``order`` fixes na; nb is still the data's.

    ``first``: the first sample fitted (the regressors may reach before it).

    Returns a (na,), b (nb, number of inputs) and ρ.
    """
    N, nu = U.shape

    def fit(na, nb):
        rows = np.arange(max(na, nb, first), N + 1)
        cols = [y[rows - i] for i in range(1, na + 1)] + [U[rows - i, j] for j in range(nu) for i in range(1, nb + 1)]
        M = np.column_stack(cols + [np.ones(len(rows))])
        coef, residual = _lstsq(M, y[rows])
        return na, coef[:na], coef[na:na + nu * nb].reshape(nu, nb).T, residual

    fits = []
    for na in ([order] if order else range(1, ARX_MAX_ORDER + 1)):
        for nb in range(1, na + 2):
            fits.append(fit(na, nb))
            if fits[-1][3] <= ARX_FIT:
                return fits[-1][1], fits[-1][2], fits[-1][3]
    best = min(f[3] for f in fits)
    _, a, b, residual = next(f for f in fits if f[3] <= 10 * best)
    return a, b, residual


def _realize(a, b, where, name):
    """(Φ, Γ, C, d) of b(q)/a(q) (see :func:`_fit_arx`) in observer form, in the step's
    reading x(k+1) = Φ x(k) + Γ u(k), y(k+1) = C x(k+1) + d u(k).

    In z, b(q)/a(q) = N(z)/P(z) with P(z) = zⁿ − Σ a_i zⁿ⁻ⁱ, N(z) = Σ b_i zⁿ⁻ⁱ,
    n = max(na, nb). Trailing a_i below ``ZERO_POLE`` put m roots of P at z ≈ 0 — the padding
    of a to nb = na + 1 puts one there, an ``order`` above the plant's more — which are no
    modes of a continuous plant (their log is below −13.8/h). With P ≈ z^m Q, Q(0) ≠ 0,

        N/P = Σ_{k<m} s_k z^{k−m} + R(z)/Q(z),    s_k the Taylor coefficients of N/Q at 0,

    s_{m−1} z⁻¹ is the feedthrough d and the model keeps R/Q, of order n − m; dropping the
    small a_i changes the response by O(ZERO_POLE). An s_k with k < m − 1 would be a delay
    of m − k steps, which x' = A x + B u cannot hold (FMUError).
    """
    a, b = np.asarray(a, float), np.atleast_2d(np.asarray(b, float))
    nu = b.shape[1]
    n = max(len(a), b.shape[0])
    a = np.r_[a, np.zeros(n - len(a))]
    b = np.vstack([b, np.zeros((n - b.shape[0], nu))])
    d = np.zeros(nu)
    m = 0
    while m < n and abs(a[n - 1 - m]) <= ZERO_POLE:
        m += 1
    if not m:
        return (*_observer(a, b), d)
    scale = _markov_scale(*_observer(a, b), d)
    Q = np.r_[1.0, -a[:n - m]][::-1]  # ascending powers of z
    kept = np.zeros((n - m, nu))
    for j in range(nu):
        N = b[::-1, j]
        s = np.zeros(m)
        for k in range(m):
            s[k] = (N[k] - sum(Q[i] * s[k - i] for i in range(1, min(k, len(Q) - 1) + 1))) / Q[0]
        late = np.flatnonzero(np.abs(s[:-1]) > 1e-6 * scale[j])
        if len(late):
            raise FMUError(f"{where}.linearization: the output of {name} answers its input {m - late[0]} steps of "
                           f"linearization.step later: a delay, which an LTI model x' = A x + B u cannot hold")
        kept[:, j] = (N - np.convolve(s, Q)[:n])[m:][::-1]
        d[j] = s[-1]
    return (*_observer(a[:n - m], kept), d)


def _observer(a, b):
    """Φ = [a | I; 0], Γ = b, C = e₁: x₁(k) = y(k) of y(k) = Σ a_i y(k−i) + Σ b_i u(k−i)."""
    n = len(a)
    Phi = np.zeros((n, n))
    if n:
        Phi[:, 0] = a
        Phi[: n - 1, 1:] = np.eye(n - 1)
    C = np.zeros((1, n))
    if n:
        C[0, 0] = 1.0
    b = np.array(b, float)
    return Phi, b.reshape(n, b.shape[-1] if b.ndim == 2 else -1) if b.size else np.zeros((n, 1)), C


def _markov_scale(Phi, Gam, C, d):
    """max |h_k| of the impulse response h_1 = d + C Γ, h_k = C Φ^{k−1} Γ (k ≤ 2n + 2), per input."""
    Gam = np.asarray(Gam, float).reshape(Phi.shape[0], -1)
    x, h = Gam.copy(), np.abs(np.atleast_1d(d) + (C @ Gam).ravel())
    for _ in range(2 * Phi.shape[0] + 1):
        x = Phi @ x
        h = np.maximum(h, np.abs((C @ x).ravel()))
    return np.maximum(h, 1e-300)


def _static(where, name, input, output, D, amplitude=1.0, y_scale=1.0):
    if abs(D) * amplitude <= 1e-9 * max(1.0, abs(y_scale)):  # what is left is the solver's rounding
        return _NoResponse(f"{where}.linearization: {output} of {name} does not respond to {input} ±{amplitude:g} where "
                        f"the model would hold (a hybrid plant in a mode that decouples them, or an input that "
                        f"acts elsewhere): use another input or output")
    return FMUError(f"{where}.linearization: {output} of {name} follows {input} with no dynamics "
                    f"(y = {D:.6g} u within the step): a sampled loop needs a plant with dynamics")


def _continuous(Phi, Gam, h, where, name):
    """A = log(Φ)/h, B = F1⁻¹ Γ (F1 = ∫0^h e^{As} ds): the continuous model whose samples
    under a held input are x(k+1) = Φ x(k) + Γ u(k).

    A real A exists when no eigenvalue of Φ lies on the closed negative real axis; else an
    FMUError saying which (z = 0: a state x(k+1) does not depend on; z < 0: a step longer
    than the plant's fastest oscillation)."""
    lam = np.linalg.eigvals(Phi)
    axis = lam[(lam.real <= 0) & (np.abs(lam.imag) <= 1e-9 * np.maximum(np.abs(lam), 1e-300))]
    if np.any(np.abs(axis) <= ZERO_POLE):
        raise FMUError(f"{where}.linearization: the sampled model of {name} has a pole at z = 0 (a state that does "
                       f"not move with the input, or a mode much faster than the step): name states that move, "
                       f"or shorten linearization.step")
    if len(axis):
        raise FMUError(f"{where}.linearization: the sampled model of {name} has no real logarithm "
                       f"(a pole on the negative real axis): shorten linearization.step")
    with warnings.catch_warnings():  # the accuracy is checked here instead
        warnings.simplefilter("ignore")
        L = logm(Phi)
    if not np.all(np.isfinite(L)) or np.max(np.abs(np.real(expm(L)) - Phi)) > 1e-8 * max(1.0, np.max(np.abs(Phi))):
        raise FMUError(f"{where}.linearization: the sampled model of {name} (poles z = {np.round(lam, 6).tolist()}) "
                       f"has no accurate logarithm: try another linearization.step")
    if np.iscomplexobj(L):
        if np.max(np.abs(L.imag)) > 1e-8 * max(1.0, np.max(np.abs(L.real))):
            raise FMUError(f"{where}.linearization: the sampled model of {name} has no real logarithm "
                           f"(a pole on the negative real axis): shorten linearization.step")
        L = L.real
    A = L / h
    _, F1, _ = integrals(A, h)
    return A, np.linalg.solve(F1, Gam)


def max_relative_error(M, ref) -> float:
    """max |M − ref| / max(|ref|) (for reports and tests)."""
    M, ref = np.asarray(M, float), np.asarray(ref, float)
    return float(np.max(np.abs(M - ref)) / max(np.max(np.abs(ref)), 1e-300))
