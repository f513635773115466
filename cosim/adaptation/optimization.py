"""The network model of the cross-layer problem and its centralized reference solvers.

Wang et al., Sec. IV-D and V. Loops h ∈ H each have two flows F(h) (``<loop>/sensor``
plant→controller, ``<loop>/control`` back) with rate z_h = L/T_h (L = packet_bits), flow f
crosses the links L(f), link l carries the flows F(l), gets the capacity share ĉ_l from the
schedule and keeps the VLCM (virtual link capacity margin) σ_l, with link delay φ(σ_l).

    W   (19–22):  max Σ_h U_h(z_h)  s.t.  Σ_{f∈F(l)} z_{h(f)} ≤ ĉ_l − σ_l,
                                         Σ_{l∈L(f)} φ(σ_l) ≤ T_{h(f)} = L/z_{h(f)},  ĉ ∈ Λ
    W1  (23–26):  W with the delay bound (21) replaced by a fixed requirement D_{h(f)} (25)
    W^l (34–36):  σ = 0, no delay constraint: Σ_{f∈F(l)} z_{h(f)} ≤ ĉ_l, ĉ ∈ Λ

Λ (22, 26, 36) is written with time shares α_I over the maximal independent sets I of the
conflict graph: ĉ = Σ_I α_I r^I, Σ α_I ≤ 1, α ≥ 0 (:mod:`network.conflict`). When there
are too many sets to list, the solvers generate them (column generation): the pricing
step is eq. 31, the max-weight independent set for the link prices ν.

The model itself (delay models, :class:`NetworkModel`) is :mod:`cosim.adaptation.network_model`;
its names are re-exported here.

W1 and W^l are convex (U concave, φ convex decreasing) and are solved with SLSQP; W is not
convex in general (T_h = L/z_h in (21)) and is solved from several starts. W1 first
decides feasibility with linear programs (Kelley's cutting planes on the convex Σφ: the LP
values are lower bounds of the least time share the margins need, margins scaled to meet
(25) give upper bounds), which also gives a strictly feasible start. With more than
``_WORK`` columns, an LP phase (tangents of U and Σφ, greedy pricing) picks the few
columns the NLP works on, and exact pricing on the NLP's KKT prices completes them.
Link capacities c_l may differ (a model calibrated to the MAC, :mod:`cosim.adaptation.network_model`):
they enter only through Λ's columns r^I (r^I_l = c_l, l ∈ I). Scaling: rates are fractions
of c = max_l c_l (``model.c``), times are in units of the packet time τ = L/c, and the
utility is divided by a price scale p0 = c·U'(z_ref) so that gradients are O(1). Prices
in :class:`Solution` are in physical units: ν_l in utility per bit/s, μ_f in utility per
second, ρ per unit of time share.
Dual prices come from the KKT stationarity at the solution (non-negative least squares
over the active constraints), so ``kkt_residual`` certifies the optimum. The numerics —
the scaled NLP, the LPs, the pricing — are :mod:`cosim.adaptation.nlp`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cosim.adaptation.network_model import NetworkModel, ProfiledDelay, QueueDelay, build_model, network_model
from cosim.adaptation.nlp import _FEAS, _NLP, _WORK, _feasibility, _from_solution, _initial_columns, _lp_phase, _share, _start

__all__ = ["QueueDelay", "ProfiledDelay", "NetworkModel", "build_model", "network_model", "Solution",
           "solve_Wl", "solve_W1", "solve_W", "total_utility"]


# ---------------------------------------------------------------------------- solutions
@dataclass
class Solution:
    """A solution of W, W1 or W^l in physical units (bit/s, s). ``alpha`` maps each used
    independent set to its time share; ``nu``/``mu``/``rho`` are the KKT prices."""

    problem: str
    z: np.ndarray
    T: np.ndarray
    sigma: np.ndarray
    c_hat: np.ndarray
    alpha: dict
    utilities: np.ndarray
    total: float
    delays: np.ndarray
    D: np.ndarray | None
    nu: np.ndarray
    mu: np.ndarray
    rho: float
    kkt_residual: float
    feasible: bool
    message: str = ""

    def utilisation(self, model: NetworkModel) -> float:
        """Payload load over the PHY rate, Σ_f z_{h(f)} / ``model.phy_rate`` (the paper's
        Table II utilisation, paper/NOTES; = Σ_f z / c on a nominal model)."""
        return float(self.z[model.flow_loop].sum() / model.phy_rate)


def total_utility(utilities, z) -> float:
    return float(sum(u.U(float(x)) for u, x in zip(utilities, z)))


def _price_scale(model: NetworkModel, utilities) -> float:
    # z_ref: the share of one flow if every hop of every flow took turns on one channel
    z_ref = model.c / max(1, sum(len(ls) for ls in model.flow_links))
    p = [model.c * float(u.dU(z_ref)) for u in utilities]
    p0 = float(np.median(p))
    return p0 if math.isfinite(p0) and p0 > 0 else 1.0


def solve_Wl(model: NetworkModel, utilities, **kw) -> Solution:
    """W^l (eqs. 34–36): max Σ U_h(z_h) s.t. Σ_{f∈F(l)} z_{h(f)} ≤ ĉ_l, ĉ ∈ Λ (σ = 0)."""
    return _solve(model, utilities, "Wl", None, **kw)


def solve_W1(model: NetworkModel, utilities, D, **kw) -> Solution:
    """W1 (eqs. 23–26) with delay requirements D_h (seconds, per loop): (24)
    Σ_{f∈F(l)} z_{h(f)} ≤ ĉ_l − σ_l, (25) Σ_{l∈L(f)} φ(σ_l) ≤ D_{h(f)}, (26) ĉ ∈ Λ. Convex.
    If no margins meet (25) within Λ, returns ``feasible=False`` with z = 0, T = inf."""
    D = np.broadcast_to(np.asarray(D, dtype=float), (len(model.loops),)).copy()
    return _solve(model, utilities, "W1", D, **kw)


def solve_W(model: NetworkModel, utilities, starts: Sequence[Solution] = (), **kw) -> Solution:
    """W (eqs. 19–22) as one nonlinear program: (21) Σ_{l∈L(f)} φ(σ_l) ≤ T_{h(f)} = L/z_{h(f)}.

    Not convex: solved by SLSQP from three W1 solutions approaching the fixed point
    T_h(D) = D (see ``_w_starts``) and from ``starts`` (e.g. Table I's result,
    :func:`cosim.adaptation.delay_tuning.solve_W_both`); the best feasible point is returned."""
    return _solve(model, utilities, "W", None, starts=starts, **kw)


def _w_starts(model, utilities, z_min, n=3):
    """W1 solutions on the way to the fixed point T(D) = D, from D = 2·T^l (the single-hop
    fixed point): D doubles while W1 is infeasible, then D ← √(D·T(D))."""
    D = 2.0 * solve_Wl(model, utilities, z_min=z_min).T
    out = []
    for _ in range(20):
        s = solve_W1(model, utilities, D, z_min=z_min)
        if not s.feasible:
            D = 2.0 * D
            continue
        out.append(s)
        if len(out) >= n:
            break
        D = np.sqrt(D * s.T)
    return out


def _solve(model: NetworkModel, utilities, mode, D, starts=(), z_min=None, max_rounds=100) -> Solution:
    utilities = list(utilities)
    if len(utilities) != len(model.loops):
        raise ValueError(f"{len(utilities)} utilities for {len(model.loops)} loops")
    p0 = _price_scale(model, utilities)
    z_min = model.packet_bits / 10.0 if z_min is None else z_min  # T ≤ 10 s
    cols, sets = _initial_columns(model)
    mk = lambda work: _NLP(model, utilities, mode, D, [cols[k] for k in work], p0, z_min)
    if mode == "W1":
        tau_min, s_f = _feasibility(mk(range(len(cols))), cols, sets)
        if not tau_min < 1.0:
            return _infeasible(model, utilities, D)
    if mode == "W":
        starts = _w_starts(model, utilities, z_min) + list(starts)
        for st in starts:  # the starts' schedules must be columns
            for I in st.alpha:
                if I not in sets:
                    sets.append(I)
                    cols.append(np.array([c if l in I else 0.0 for l, c in zip(model.links, model.capacity)]))
    work = list(range(len(cols)))
    if len(cols) > _WORK:
        if mode == "W":
            idx = {I: k for k, I in enumerate(sets)}
            keep = {idx[I] for st in starts for I in st.alpha}
        else:
            keep = _lp_phase(mk(work), cols, sets)
            if mode == "W1":  # and the columns that carry the feasible margins
                C = np.array(cols).T / model.c
                keep |= {k for k in np.nonzero(_share(C, s_f)[1] > 1e-12)[0]}
        work = sorted(keep) or list(range(len(cols)))
    v_prev, f_prev = None, math.inf
    for _ in range(max_rounds):
        nlp, wsets = mk(work), [sets[k] for k in work]
        if v_prev is not None:  # a new column: warm start from the last solution (its α = 0)
            v0s = [np.concatenate([v_prev, np.zeros(nlp.n - len(v_prev))])]
        elif mode == "W1":
            v0s = [_start(nlp, s_f, _share(nlp.C, s_f)[1], tau_min)]
        elif mode == "Wl":
            v0s = [_start(nlp, np.zeros(0), np.zeros(nlp.K), 0.0)]
        else:
            v0s = [_from_solution(nlp, s, wsets) for s in starts]
            if not v0s:  # no feasible W1 on the way: margins on half the time, then rates
                tau1 = _share(nlp.C, np.ones(nlp.L))[0]
                v0s = [_start(nlp, np.full(nlp.L, 0.5 / tau1), _share(nlp.C, np.full(nlp.L, 0.5 / tau1))[1], 0.5)]
        best = None
        for v0 in v0s:
            v, viol, msg = nlp.run(v0)
            if viol <= _FEAS and (best is None or nlp.f(v) < nlp.f(best[0]) - 1e-12):
                best = (v, viol, msg)
        if best is None:
            v, viol, msg = nlp.run(v0s[0], maxiter=2000)
            best = (v, viol, msg)
        v = best[0]
        lam, resid = nlp.kkt(v)
        nu_s = lam[:nlp.L]
        r, I = model.best_vertex(nu_s)
        # eq. 31 as pricing: a vertex worth more than ρ at the prices ν would improve the
        # schedule. KKT prices need not be unique (ties in Λ): a column that did not help
        # ends the search as well.
        if I in wsets or float(nu_s @ r) / nlp.c <= lam[nlp.L] * (1 + 1e-7) + 1e-12:
            break
        if v_prev is not None and nlp.f(v) >= f_prev - 1e-10 * max(1.0, abs(f_prev)):
            break
        f_prev = nlp.f(v)
        if I not in sets:
            cols.append(r)
            sets.append(I)
        work.append(sets.index(I))
        v_prev = v
    return _solution(nlp, v, lam, resid, best[1] <= _FEAS, str(best[2]), wsets, D)


def _solution(nlp: _NLP, v, lam, resid, ok, msg, sets, D) -> Solution:
    m = nlp.m
    x, s, a = nlp.split(v)
    z = x * nlp.c
    sigma = s * nlp.c if nlp.nS else np.zeros(nlp.L)
    a = np.where(a > 1e-10, a, 0.0)
    T = m.packet_bits / z
    nu = lam[:nlp.L] * nlp.p0 / nlp.c
    if nlp.mode == "Wl":
        mu = np.zeros(nlp.F)
    else:
        mu = lam[nlp.L + 1:] * nlp.p0 / (nlp.Df if nlp.mode == "W1" else T[m.flow_loop])
    U = np.array([float(u.U(zi)) for u, zi in zip(nlp.us, z)])
    name = {"Wl": "W^l", "W1": "W1", "W": "W"}[nlp.mode]
    return Solution(name, z, T, sigma, nlp.C @ a * nlp.c, {sets[k]: float(a[k]) for k in np.nonzero(a)[0]},
                    U, float(U.sum()), m.delays(sigma) if nlp.nS else np.zeros(nlp.F), D, nu, mu,
                    float(lam[nlp.L] * nlp.p0), resid, ok, msg)


def _infeasible(model, utilities, D) -> Solution:
    H, L, F = len(model.loops), len(model.links), len(model.flows)
    return Solution("W1", np.zeros(H), np.full(H, np.inf), np.zeros(L), np.zeros(L), {}, np.full(H, np.nan), -np.inf,
                    np.full(F, np.inf), D, np.zeros(L), np.zeros(F), 0.0, np.inf, False,
                    "infeasible: no margins within Λ meet the delay requirements (25)")
