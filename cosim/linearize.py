"""The LTI model of a third-party FMU around its operating point: x' = A x + B u + Bw w, y = C x + D u.

The utility function (eq. 13) and the wave variables' IPESH response need the plant's
matrices; a third-party FMU only gives its equations to a solver. Two ways, by what the
FMU offers:

* ``model_exchange``: central finite differences of the derivatives and the output in the
  states and inputs, through the ME interface (setContinuousStates / get derivatives), at
  the initial state and the inputs' start values. The states are the FMU's continuous
  states, named by its ModelStructure.
* ``identification`` (co-simulation only): step the FMU with ``samples`` steps of
  ``step`` s, each input a random ±``amplitude`` around its start value, and fit by least
  squares the sampled system x(k+1) = Φ x(k) + Γ u(k) + c. With the states named
  (``states:`` in the YAML) x is read from those variables; otherwise an ARX model of the
  output of the lowest order that fits (or ``order``) gives x in observer form. Then
  A = log(Φ)/h, B = F1⁻¹ Γ (F1 = ∫0^h e^{As} ds: exact for a held input); C from
  y(k) = C x(k) + c, D from the output's jump when the input is set without a step.

The result is in the loop's units (``input_scale``/``output_scale`` applied to B, C, D)
and the state of the FMU's: the b blocks read x from the named variables.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import logm

from .errors import FMUError
from .fmu import FMUModel, read_fmu
from .ipesh import integrals


@dataclass(frozen=True)
class Linearization:
    lti: Any  # cosim.models.LTI
    states: tuple[str, ...]  # FMU variables holding x; empty for a black-box (ARX) model
    method: str  # "model_exchange" | "identification" | "identification (ARX, order n)"
    residual: float  # relative RMS residual of the fit (0 for finite differences)
    operating_point: dict[str, float]  # x, u, y at which the model holds


_CACHE: dict[tuple, Linearization] = {}


def linearize(path: str | Path, input: str, output: str, disturbance: str | None = None,
              start_values: dict[str, Any] | None = None, states: list[str] | None = None,
              method: str = "auto", amplitude: float = 1e-3, step: float = 0.01, samples: int = 400,
              order: int | None = None, input_scale: float = 1.0, output_scale: float = 1.0,
              where: str = "") -> Linearization:
    """The LTI model of the FMU at ``path`` (see the module docstring); cached per file."""
    path = Path(path)
    where = where or path.name
    md = read_fmu(path, where)
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size, input, output, disturbance,
           tuple(sorted((k, repr(v)) for k, v in (start_values or {}).items())), tuple(states or ()),
           method, amplitude, step, samples, order, input_scale, output_scale)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    if method == "auto":
        method = "model_exchange" if md.modelExchange is not None else "identification"
    if method == "model_exchange":
        if md.modelExchange is None:
            raise FMUError(f"{where}.linearization.method: {path.name} has no model exchange interface "
                           f"(use identification)")
        A, B, C, D, Bw, names, op = _finite_differences(path, input, output, disturbance, start_values, where)
        residual, label = 0.0, "model_exchange"
    else:
        if md.coSimulation is None:
            raise FMUError(f"{where}.linearization.method: {path.name} has no co-simulation interface "
                           f"(use model_exchange)")
        A, B, C, D, Bw, names, op, residual, label = _identify(
            path, input, output, disturbance, start_values, states, amplitude, step, samples, order, where)
    from .models import LTI

    B, C, D = B * input_scale, C * output_scale, D * output_scale * input_scale
    lti = LTI(A, B, C, D, Bw, np.zeros(A.shape[0]))
    result = Linearization(lti, tuple(names), label, float(residual), op)
    _CACHE[key] = result
    return result


# ------------------------------------------------------------------ model exchange


def _finite_differences(path, input, output, disturbance, start_values, where):
    inputs = [input] + ([disturbance] if disturbance else [])
    model = FMUModel(path, inputs, [output], start_values, label=f"{Path(path).stem}-linearize", where=where, kind="ME")
    try:
        fmu, md, n = model._slave, model.model_description, model.n_states
        fmi2 = md.fmiVersion.startswith("2")
        names = [d.variable.derivative.name if d.variable.derivative is not None else f"x[{i + 1}]"
                 for i, d in enumerate(md.derivatives)][:n]
        set_u = fmu.setReal if fmi2 else fmu.setFloat64
        get = fmu.getReal if fmi2 else fmu.getFloat64
        get_dx = fmu.getDerivatives if fmi2 else fmu.getContinuousStateDerivatives
        in_vr = [v.valueReference for v in model.in_vars]
        out_vr = [v.valueReference for v in model.out_vars]
        xbuf = (np.ctypeslib.ctypes.c_double * max(1, n))()
        dxbuf = (np.ctypeslib.ctypes.c_double * max(1, n))()
        if n:
            fmu.getContinuousStates(xbuf, n)
        x0 = np.array(xbuf[:n], dtype=float)
        u0 = np.array(get(in_vr), dtype=float)

        def f(x, u):
            if n:
                xbuf[:n] = list(x)
                fmu.setContinuousStates(xbuf, n)
            set_u(in_vr, list(u))
            if n:
                get_dx(dxbuf, n)
            return np.array(dxbuf[:n], dtype=float), np.array(get(out_vr), dtype=float)

        dx0, y0 = f(x0, u0)
        # central differences: truncation O(δ²), rounding O(ε/δ); δ ~ ε^(1/3) balances them
        jac_x = np.zeros((n + 1, n))
        for j in range(n):
            d = 6e-6 * max(1.0, abs(x0[j]))
            e = np.zeros(n)
            e[j] = d
            (fp, yp), (fm, ym) = f(x0 + e, u0), f(x0 - e, u0)
            jac_x[:, j] = np.concatenate([fp - fm, yp - ym]) / (2 * d)
        jac_u = np.zeros((n + 1, len(inputs)))
        for j in range(len(inputs)):
            d = 6e-6 * max(1.0, abs(u0[j]))
            e = np.zeros(len(inputs))
            e[j] = d
            (fp, yp), (fm, ym) = f(x0, u0 + e), f(x0, u0 - e)
            jac_u[:, j] = np.concatenate([fp - fm, yp - ym]) / (2 * d)
        f(x0, u0)
    finally:
        model.close()
    A, C = jac_x[:n], jac_x[n:]
    B, D = jac_u[:n, :1], jac_u[n:, :1]
    Bw = jac_u[:n, 1:2] if disturbance else np.zeros((n, 0))
    op = {"x": x0.tolist(), "u": u0.tolist(), "y": y0.tolist(), "dx": dx0.tolist()}
    return A, B, C, D, Bw, names, op


# ------------------------------------------------------------------ identification


def _identify(path, input, output, disturbance, start_values, states, amplitude, h, N, order, where):
    inputs = [input] + ([disturbance] if disturbance else [])
    states = list(states or [])
    model = FMUModel(path, inputs, [output] + states, start_values, label=f"{Path(path).stem}-identify", where=where, kind="CS")
    nu = len(inputs)
    rng = np.random.default_rng(12345)
    try:
        u0 = np.array([_start(model, v) for v in model.in_vars])
        U = u0 + amplitude * rng.choice([-1.0, 1.0], size=(N, nu))
        Y = np.zeros((N + 1, 1 + len(states)))
        Y[0] = list(model.y)
        for k in range(N):
            for i in range(nu):
                model.u[i] = U[k, i]
            model.step(k * h, h)
            Y[k + 1] = list(model.y)
        # feedthrough: the output's jump when the input alone changes
        y_before = model.y[0]
        model.u[0] = U[-1, 0] + amplitude
        model.set_inputs(N * h)
        D = np.array([[(model.y[0] - y_before) / amplitude]])
    except FMUError:
        raise
    except Exception as e:
        raise FMUError(f"{where}: identification of {Path(path).name} failed: {e}") from None
    finally:
        model.close()
    y = Y[:, 0]
    op = {"x": Y[0, 1:].tolist(), "u": u0.tolist(), "y": [float(Y[0, 0])]}
    if states:
        X = Y[:, 1:]
        Phi, Gam, residual = _fit_state(X, U)
        # y(k+1) is read with u(k) still applied: y(k+1) = C x(k+1) + D u(k) + c
        Cfit, cres = _lstsq(np.column_stack([X[1:], np.ones(N)]), y[1:] - D[0, 0] * U[:, 0])
        C = Cfit[:-1].reshape(1, -1)
        residual = max(residual, cres)
        label, names = "identification", states
    else:
        Phi, Gam, C, residual, n = _fit_arx(y, U, order)
        label, names = f"identification (ARX, order {n})", []
    A, B_all = _continuous(Phi, Gam, h, where, Path(path).name)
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


def _fit_arx(y, U, order):
    """y(k) = Σ a_i y(k−i) + Σ b_i u(k−i) + c, realized in observer canonical form."""
    N, nu = U.shape
    fits = []
    for n in ([order] if order else range(1, 7)):
        rows = range(n, N + 1)
        cols = [[y[k - i] for k in rows] for i in range(1, n + 1)]
        cols += [[U[k - i, j] for k in rows] for j in range(nu) for i in range(1, n + 1)]
        M = np.column_stack(cols + [np.ones(len(rows))])
        coef, residual = _lstsq(M, y[n:])
        fits.append((n, coef, residual))
        if order is None and residual < 1e-7:
            break
    best = min(r for _, _, r in fits)
    # the lowest order within a factor 10 of the best fit (more only fits the nonlinearity)
    n, coef, residual = next(f for f in fits if f[2] <= max(10 * best, 1e-7))
    a = coef[:n]
    Phi = np.zeros((n, n))
    Phi[:, 0] = a
    Phi[: n - 1, 1:] = np.eye(n - 1)
    Gam = np.column_stack([coef[n + j * n: n + (j + 1) * n] for j in range(nu)])
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return Phi, Gam, C, residual, n


def _continuous(Phi, Gam, h, where, name):
    """A = log(Φ)/h, B = F1⁻¹ Γ; FMUError if Φ has no real logarithm (step too long)."""
    L = logm(Phi)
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
