"""Delay bound tuning, the outer loop of the cross-layer algorithm (Wang et al., Sec. V-C, Table I).

W differs from W1 only in its delay bound: (21) Σ_{l∈L(f)} φ(σ_l) ≤ T_{h(f)} instead of
(25) ≤ D_{h(f)}. Table I searches the D_h for which the W1 optimum meets its own bound:

* the lower bound D^l_h = T_h(z^l_h) from W^l (eqs. 34–36: σ = 0, no delay constraint),
  the shortest sampling times the capacity allows;
* 0) m_h = 1, D_h = D^l_h; 1) solve W1 at D, T_h = L/z_h; stop if ∀h 0 ≤ T_h − D_h ≤ ε;
  2) if D_h < T_h − ε: D_h += a_h/m_h; 3) if D_h > T_h: D_h −= a_h/m_h (back to its last
  value) and m_h += 1; repeat.

T_h(D) decreases in D (a looser bound needs less margin and leaves more rate), so the
search converges to the fixed point T_h(D) = D (paper/NOTES). That is W's optimum on the
single hop but not in general (in the grid it is a fraction of a percent off in T):
:func:`solve_W_both` puts the centralized optimum of W (:func:`cosim.adaptation.optimization.solve_W`)
beside it. ``solve_inner`` is the W1 solve on the model by default; online it can be any
callable D → T, e.g. one that runs the double-price inner loop in the co-simulation.

:func:`model_summary` states which network a model describes (capacity kind,
interference model, c_l per link) and the optimum each problem gives on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from network.conflict import contenders

from cosim.adaptation.optimization import NetworkModel, Solution, solve_W, solve_W1, solve_Wl

__all__ = ["delay_lower_bound", "TuningStep", "TuningResult", "adjust_delay_requirements", "solve_W_both",
           "model_summary"]


def delay_lower_bound(model: NetworkModel, utilities) -> np.ndarray:
    """D^l_h = T_h(z^l_h) = L / z^l_h, z^l the solution of W^l (eqs. 34–36), per loop [s]."""
    return solve_Wl(model, utilities).T.copy()


@dataclass
class TuningStep:
    """One pass of Table I: the requirements D, the inner solution's T(D), the counters m."""

    D: np.ndarray
    T: np.ndarray
    m: np.ndarray


@dataclass
class TuningResult:
    D: np.ndarray                 # the final delay requirements [s]
    T: np.ndarray                 # T_h(D) of the last inner solve [s]
    converged: bool               # ∀h 0 ≤ T_h − D_h ≤ ε
    iterations: int               # inner solves
    lower: np.ndarray             # D^l
    history: list[TuningStep] = field(default_factory=list)
    solution: Solution | None = None  # the last W1 solution (default inner solve)


def adjust_delay_requirements(model: NetworkModel, utilities, solve_inner: Callable | None = None, a=None, eps=None,
                              max_iter: int = 1000, lower=None) -> TuningResult:
    """Table I from D = D^l (``lower``, default :func:`delay_lower_bound`).

    ``solve_inner(D) -> T`` (an array per loop, or an object with ``.T`` such as a
    :class:`Solution`; an infeasible D gives T = inf, which raises D); default: the
    centralized W1 solve. ``a``: the initial adjustment sizes a_h (default D^l_h / 2);
    ``eps``: ε per loop or one for all [s] (default D^l_h / 100).
    """
    utilities = list(utilities)
    Dl = np.asarray(delay_lower_bound(model, utilities) if lower is None else lower, dtype=float)
    n = len(Dl)
    a = np.broadcast_to(np.asarray(Dl / 2 if a is None else a, dtype=float), (n,)).copy()
    eps = np.broadcast_to(np.asarray(Dl / 100 if eps is None else eps, dtype=float), (n,)).copy()
    inner = solve_inner or (lambda D: solve_W1(model, utilities, D))
    D, m = Dl.copy(), np.ones(n, dtype=int)
    history, sol = [], None
    for k in range(1, max_iter + 1):
        out = inner(D.copy())
        sol = out if isinstance(out, Solution) else None
        T = np.asarray(getattr(out, "T", out), dtype=float)
        history.append(TuningStep(D.copy(), T.copy(), m.copy()))
        gap = T - D
        if np.all((gap >= 0) & (gap <= eps)):
            return TuningResult(D, T, True, k, Dl, history, sol)
        up = D < T - eps               # step 2): still below its sampling time
        down = D > T                   # step 3): overshot — back to the last value, smaller steps
        D = np.where(up, D + a / m, np.where(down, D - a / m, D))
        m = m + down
    return TuningResult(D, T, False, max_iter, Dl, history, sol)


def solve_W_both(model: NetworkModel, utilities, **tuning) -> tuple[Solution, TuningResult]:
    """W two ways: Table I's fixed point (``adjust_delay_requirements``) and the direct
    nonlinear program (``solve_W``), the latter also started from Table I's W1 solution."""
    utilities = list(utilities)
    tuned = adjust_delay_requirements(model, utilities, **tuning)
    starts = [tuned.solution] if tuned.solution is not None and tuned.solution.feasible else []
    return solve_W(model, utilities, starts=starts), tuned


def _num(x) -> float | None:
    """A float for JSON: None for inf / nan (strict JSON has neither)."""
    x = float(x)
    return x if math.isfinite(x) else None


def model_summary(model: NetworkModel, utilities, table_one: bool = True, **tuning) -> dict:
    """Which network ``model`` describes and the optimum each problem gives on it (JSON-ready).

    Keys: ``capacity`` (``nominal`` | ``calibrated``), ``interference`` (``protocol`` |
    ``bidirectional``), ``mac``, ``phy_rate`` and ``packet_bits``; ``links`` {"u->v": c_l
    [bit/s]} and, calibrated to DCF, ``contenders`` {"u->v": n_l} (the stations of S(n_l));
    per loop {name: value}: ``Wl`` T [s] (W^l, the lower bound D^l); ``W`` T and ``delay``
    (its modelled Σφ, the larger of the loop's two flows; = T where (21) is tight), from
    :func:`solve_W_both`; ``table_I`` D and T(D) with ``converged`` and ``iterations``
    (``table_one=False``: W alone, no Table I — the grid's Table I takes ~80 W1 solves).
    Utilisation of W's optimum: ``utilisation`` Σ_f z_{h(f)} / phy_rate (the paper's
    Table II definition) and ``utilisation_of_capacity`` Σ_f z_{h(f)} / c (c = max c_l; on
    the single hop the share of the model's channel: 0.5 at W's optimum with φ = L/σ).
    ``tuning``: keyword arguments of :func:`adjust_delay_requirements`.
    """
    utilities = list(utilities)
    name = lambda l: f"{l[0]}->{l[1]}"
    per_loop = lambda x: {h: _num(v) for h, v in zip(model.loops, x)}
    wl = solve_Wl(model, utilities)
    if table_one:
        tuning.setdefault("lower", wl.T.copy())  # D^l is W^l's T: solved once
        w, tuned = solve_W_both(model, utilities, **tuning)
    else:
        w, tuned = solve_W(model, utilities), None
    # a loop's delay: the slower of its two flows
    delay = [max(w.delays[f] for f in np.nonzero(model.flow_loop == h)[0]) for h in range(len(model.loops))]
    out = {
        "capacity": model.capacity_kind,
        "interference": model.interference,
        "mac": model.mac,
        "phy_rate": _num(model.phy_rate),
        "packet_bits": _num(model.packet_bits),
        "links": {name(l): _num(c) for l, c in zip(model.links, model.capacity)},
    }
    if model.mac == "dcf" and model.capacity_kind == "calibrated":
        n = contenders(model.conflict)
        out["contenders"] = {name(l): n[l] for l in model.links}
    out["loops"] = list(model.loops)
    out["Wl"] = {"T": per_loop(wl.T), "feasible": bool(wl.feasible)}
    out["W"] = {"T": per_loop(w.T), "delay": per_loop(delay), "feasible": bool(w.feasible),
                "utilisation": _num(w.utilisation(model)),
                "utilisation_of_capacity": _num(w.z[model.flow_loop].sum() / model.c)}
    if tuned is not None:
        out["table_I"] = {"D": per_loop(tuned.D), "T": per_loop(tuned.T), "converged": bool(tuned.converged),
                          "iterations": int(tuned.iterations)}
    return out
