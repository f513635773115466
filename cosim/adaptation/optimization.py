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
over the active constraints), so ``kkt_residual`` certifies the optimum.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import linprog, minimize, nnls

from cosim.adaptation.network_model import NetworkModel, ProfiledDelay, QueueDelay, build_model, network_model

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


# ---------------------------------------------------------------------------- the NLPs (scaled)
_ACTIVE = 1e-5      # a scaled constraint within this of 0 counts as active in the KKT fit
_FEAS = 1e-6        # scaled constraint violation accepted as feasible (2 bit/s at 2 Mbit/s; 1 ppm of a delay)


class _NLP:
    """One problem on one set of columns, in scaled variables v = [x (H), s (L), α (K)]:
    x = z/c, s = σ/c, objective −Σ U_h(c x_h)/p0; constraints h(v) ≥ 0, all O(1):
    capacity C α − A x − s, time 1 − Σ α, delay 1 − Σφ/D_f (W1) or 1 − Σφ/T_f (W)."""

    def __init__(self, model, utilities, mode, D, cols, p0, z_min):
        self.m, self.us, self.mode, self.p0 = model, utilities, mode, p0
        self.c, self.tau = model.c, model.tau
        self.H, self.L, self.F = len(model.loops), len(model.links), len(model.flows)
        self.nS = 0 if mode == "Wl" else self.L
        self.C = np.array(cols, dtype=float).T / self.c if len(cols) else np.zeros((self.L, 0))
        self.K = self.C.shape[1]
        self.n = self.H + self.nS + self.K
        self.Df = None if D is None else D[model.flow_loop]
        # φ_l = a_l L_l/σ + b_l for every link (the queue models): one vectorised evaluation
        q = [p for p in model.phi if type(p).phi is QueueDelay.phi and type(p).dphi is QueueDelay.dphi]
        self._aL = np.array([p.a * p.L for p in q], dtype=float) if len(q) == len(model.phi) else None
        self._b = np.array([p.b for p in q], dtype=float) if self._aL is not None else None
        x_lo = z_min / self.c
        if mode == "W1":
            need = np.array([max(p.inv(d) for p, d in [(model.phi[l], self.Df[f]) for f in np.nonzero(model.R[l])[0]])
                             for l in range(self.L)]) / self.c
            s_lo = np.minimum(need * (1 + 1e-9), 1.0)
        else:
            s_lo = np.array([p.inv(1.0 / x_lo * self.tau) for p in model.phi]) / self.c
        self.lo = np.concatenate([np.full(self.H, x_lo), s_lo[:self.nS], np.zeros(self.K)])
        self.hi = np.concatenate([np.ones(self.H + self.nS), np.ones(self.K)])

    def split(self, v):
        return v[:self.H], v[self.H:self.H + self.nS], v[self.H + self.nS:]

    def f(self, v):
        x = v[:self.H]
        return -sum(float(u.U(self.c * xi)) for u, xi in zip(self.us, x)) / self.p0

    def grad(self, v):
        g = np.zeros(self.n)
        g[:self.H] = [-self.c * float(u.dU(self.c * xi)) / self.p0 for u, xi in zip(self.us, v[:self.H])]
        return g

    def _phi(self, s):  # link delays φ_l(σ_l) in seconds and dφ/ds (per unit of scaled s)
        sig = s * self.c
        if self._aL is not None:
            return self._aL / sig + self._b, -self._aL / sig ** 2 * self.c
        return (np.array([p.phi(x) for p, x in zip(self.m.phi, sig)], dtype=float),
                np.array([p.dphi(x) for p, x in zip(self.m.phi, sig)], dtype=float) * self.c)

    def cons(self, v):
        x, s, a = self.split(v)
        out = [self.C @ a - self.m.A @ x - (s if self.nS else 0.0), [1.0 - a.sum()]]
        if self.mode != "Wl":
            d = self.m.R.T @ self._phi(s)[0]
            out.append(1.0 - d / self.Df if self.mode == "W1" else 1.0 - d * self.c * x[self.m.flow_loop] / self.m.packet_bits)
        return np.concatenate(out)

    def jac(self, v):
        x, s, a = self.split(v)
        H, S = self.H, self.nS
        rows = [np.hstack([-self.m.A, -np.eye(self.L)[:, :S], self.C]),
                np.concatenate([np.zeros(H + S), -np.ones(self.K)])[None, :]]
        if self.mode != "Wl":
            phi, dphi = self._phi(s)
            J = np.zeros((self.F, self.n))
            RT = self.m.R.T
            if self.mode == "W1":
                J[:, H:H + S] = -RT * dphi[None, :] / self.Df[:, None]
            else:
                k = self.c / self.m.packet_bits
                xf = x[self.m.flow_loop]
                J[np.arange(self.F), self.m.flow_loop] = -(RT @ phi) * k
                J[:, H:H + S] = -RT * dphi[None, :] * (k * xf)[:, None]
            rows.append(J)
        return np.vstack(rows)

    def run(self, v0, maxiter=500):
        v0 = np.clip(v0, self.lo, self.hi)
        res = minimize(self.f, v0, jac=self.grad, bounds=list(zip(self.lo, self.hi)), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": self.cons, "jac": self.jac}],
                       options={"maxiter": maxiter, "ftol": 1e-12})
        v = np.clip(res.x, self.lo, self.hi)
        return v, float(max(0.0, -self.cons(v).min())), res.message

    def kkt(self, v):
        """Multipliers λ ≥ 0 of the active constraints from ∇f = Σ λ_i ∇h_i (NNLS, bounds
        included); returns (λ for cons(), relative stationarity residual)."""
        g = self.grad(v)
        h, J = self.cons(v), self.jac(v)
        act = np.nonzero(h <= _ACTIVE)[0]
        lo = np.nonzero(v - self.lo <= 1e-9 * np.maximum(1.0, np.abs(self.lo)))[0]
        hi = np.nonzero(self.hi - v <= 1e-9)[0]
        cols = [J[act].T, np.eye(self.n)[:, lo], -np.eye(self.n)[:, hi]]
        M = np.hstack(cols)
        lam_all, r = nnls(M, g, maxiter=50 * M.shape[1] + 100)
        lam = np.zeros(len(h))
        lam[act] = lam_all[:len(act)]
        return lam, float(r / max(np.linalg.norm(g), 1e-300))


def _share(C, r):
    """(τ, α): the least time share Σα with C α ≥ r over the columns (an LP)."""
    res = linprog(np.ones(C.shape[1]), A_ub=-C, b_ub=-r, bounds=(0, None), method="highs")
    if res.status != 0:
        return math.inf, np.zeros(C.shape[1])
    return float(res.fun), res.x


def _feasibility(nlp: _NLP, cols: list, sets: list):
    """τ_min = min Σ α s.t. C α ≥ s, (25): the least time share that meets the delay
    requirements; W1 is infeasible when τ_min ≥ 1. Kelley's cutting planes: LPs with the
    tangents of the convex Σφ (outer approximations, so each LP value is a lower bound once
    no column prices out — eq. 31 again, on the LP's duals; new columns are appended to
    ``cols``/``sets``), and an upper bound from the LP's margins scaled to meet (25).
    Returns (τ, s): τ = inf if infeasible, else an upper bound with its margins s."""
    m, L, Df = nlp.m, nlp.L, nlp.Df
    hop = np.array([len(ls) for ls in m.flow_links])
    s_lo = nlp.lo[nlp.H:nlp.H + L]
    even = np.array([max(m.phi[l].inv(Df[f] / hop[f]) for f in np.nonzero(m.R[l])[0]) for l in range(L)]) / nlp.c
    C = np.array(cols, dtype=float).T / nlp.c
    ub, best = (_share(C, even)[0], even) if np.all(even <= 1.0) else (math.inf, None)
    even = np.clip(even, s_lo, 1.0)
    cuts_A, cuts_b = [], []

    def cut(sbar):
        phi, dphi = nlp._phi(sbar)
        for f in range(nlp.F):
            row = m.R[:, f] * dphi / Df[f]
            cuts_A.append(row)
            cuts_b.append(1.0 - (m.R[:, f] @ (phi - dphi * sbar)) / Df[f])

    cut(even)
    cut(np.ones(L))
    lb, it = 0.0, 0
    for _ in range(3000):  # LPs: up to 200 Kelley iterations plus column generation steps
        if it >= 200:
            break
        K = C.shape[1]
        A = np.vstack([np.hstack([np.eye(L), -C]), np.hstack([np.array(cuts_A), np.zeros((len(cuts_A), K))])])
        b = np.concatenate([np.zeros(L), cuts_b])
        res = linprog(np.concatenate([np.zeros(L), np.ones(K)]), A_ub=A, b_ub=b,
                      bounds=[(lo, 1.0) for lo in s_lo] + [(0, None)] * K, method="highs")
        if res.status != 0:
            return math.inf, None  # the cuts alone exclude every margin ≤ c
        new = _price_columns(m, -res.ineqlin.marginals[:L], nlp.c, sets)
        if new:
            for r, I in new:
                cols.append(r)
                sets.append(I)
            C = np.column_stack([C] + [r / nlp.c for r, _ in new])
            continue
        it += 1
        lb = max(lb, float(res.fun))
        if lb >= 1.0 - 1e-9:
            return math.inf, None
        s_lp = np.clip(res.x[:L], s_lo, 1.0)
        s1 = _meet_delays(nlp, s_lp)
        if s1 is not None:
            t1 = _share(C, s1)[0]
            if t1 < ub:
                ub, best = t1, s1
        if ub < 1.0 and ub - lb <= 0.1 * (1.0 - lb):
            break
        cut(s_lp)
    return (ub, best) if ub < 1.0 else (math.inf, None)


def _meet_delays(nlp: _NLP, s):
    """θ·s with the least θ ≥ 1 (bisection) such that every flow meets (25); None if even s = 1 fails."""
    ok = lambda t: np.all(nlp.m.R.T @ nlp._phi(np.minimum(t * s, 1.0))[0] <= nlp.Df)
    if ok(1.0):
        return s
    hi = 1.0 / max(s.min(), 1e-12)
    if not ok(hi):
        return None
    lo = 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return np.minimum(hi * s, 1.0)


def _start(nlp: _NLP, s, a_s, tau_s):
    """A strictly feasible point: margins s on shares a_s, then equal rates on half the time left."""
    _, a_x = _share(nlp.C, nlp.m.A @ np.ones(nlp.H))
    theta = 0.5 * (1.0 - tau_s) / max(a_x.sum(), 1e-12)
    x = np.maximum(np.full(nlp.H, theta), nlp.lo[:nlp.H])
    return np.concatenate([x, s[:nlp.nS], a_s + theta * a_x])


def _from_solution(nlp: _NLP, sol: Solution, sets):
    idx = {I: k for k, I in enumerate(sets)}
    a = np.zeros(nlp.K)
    for I, w in sol.alpha.items():
        if I in idx:
            a[idx[I]] = w
    return np.concatenate([np.maximum(sol.z / nlp.c, nlp.lo[:nlp.H]), (sol.sigma / nlp.c)[:nlp.nS], a])


def _initial_columns(model: NetworkModel):
    if model.vertices is not None:
        return [r for r in model.vertices], list(model.sets)
    cols, sets = [], []
    for i, l in enumerate(model.links):  # singletons keep every restricted problem feasible
        r = np.zeros(len(model.links))
        r[i] = model.capacity[i]
        cols.append(r)
        sets.append(frozenset([l]))
    r, I = model.best_vertex(np.ones(len(model.links)))
    if I not in sets:
        cols.append(r)
        sets.append(I)
    return cols, sets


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


_WORK = 64  # more columns than this: the NLP works on a subset (LP phase, then pricing)


def _price_columns(m: NetworkModel, nu, rho, sets, extra: int = 4, exact: bool = True) -> list:
    """Vertices r^I with Σ ν_l r^I_l > ρ (eq. 31 as pricing), not yet in ``sets``: a heavy
    one and up to ``extra`` more, each with one more of its heaviest links weighted 0
    (diversity: fewer LPs when Λ has many vertices). Greedy sets first; the exact
    max-weight set (slow on large conflict graphs) only when greedy finds nothing."""
    nu = np.asarray(nu, dtype=float)
    good = lambda r, I: I not in seen and nu @ r > rho * (1 + 1e-9) + 1e-12
    for oracle in (m.greedy_vertex, m.best_vertex) if exact else (m.greedy_vertex,):
        out, seen = [], set(sets)
        r, I = oracle(nu)
        if not good(r, I):
            continue
        out.append((r, I))
        seen.add(I)
        for i in sorted((m.links.index(l) for l in I), key=lambda i: -nu[i] * m.capacity[i])[:extra]:
            w = nu.copy()
            w[i] = 0.0
            r2, I2 = oracle(w)
            if good(r2, I2):
                out.append((r2, I2))
                seen.add(I2)
        return out
    return []


def _lp_phase(nlp: _NLP, cols: list, sets: list, iters: int = 40) -> set:
    """Kelley's cutting planes for W^l / W1 as LPs (tangents of each U_h and of each flow's
    Σφ), with column generation: returns the indices of the columns the LPs used, a
    small working set for the NLP. Each LP is an outer approximation of the problem."""
    m, H, S, L = nlp.m, nlp.H, nlp.nS, nlp.L
    lo, c = nlp.lo, nlp.c
    ucuts, dcuts = [], []

    def cut_u(x):
        for h, (u, xi) in enumerate(zip(nlp.us, x)):
            g = c * float(u.dU(c * xi)) / nlp.p0
            ucuts.append((h, g, float(u.U(c * xi)) / nlp.p0 - g * xi))

    def cut_d(sv):
        phi, dphi = nlp._phi(sv)
        for f in range(nlp.F):
            dcuts.append((m.R[:, f] * dphi / nlp.Df[f], 1.0 - (m.R[:, f] @ (phi - dphi * sv)) / nlp.Df[f]))

    for xv in (1.0, 0.3, 0.1, 0.03, 0.01, 0.001):
        cut_u(np.full(H, max(xv, lo[0])))
    if S:
        cut_d(np.clip(np.full(L, 0.3), lo[H:H + S], 1.0))
    C = np.array(cols, dtype=float).T / c
    recent: deque = deque(maxlen=3)
    it = 0
    for _ in range(iters + 2000):  # LPs: Kelley iterations plus column generation steps
        if it >= iters:
            break
        K = C.shape[1]
        n = 2 * H + S + K  # [x, t, s, α]
        rows, b = [], []
        cap = np.hstack([m.A, np.zeros((L, H)), np.eye(L)[:, :S], -C])
        rows.append(cap)
        b.append(np.zeros(L))
        rows.append(np.concatenate([np.zeros(2 * H + S), np.ones(K)])[None])
        b.append([1.0])
        for h, g, k in ucuts:
            r = np.zeros(n)
            r[h], r[H + h] = -g, 1.0
            rows.append(r[None])
            b.append([k])
        for a, k in dcuts:
            r = np.zeros(n)
            r[2 * H:2 * H + S] = a
            rows.append(r[None])
            b.append([k])
        bounds = [(lo[h], 1.0) for h in range(H)] + [(None, None)] * H + [(lo[H + l], 1.0) for l in range(S)] + [(0, None)] * K
        res = linprog(np.concatenate([np.zeros(H), -np.ones(H), np.zeros(S + K)]), A_ub=np.vstack(rows),
                      b_ub=np.concatenate(b), bounds=bounds, method="highs")
        if res.status != 0:
            break
        y = -res.ineqlin.marginals
        new = _price_columns(m, y[:L], y[L] * c, sets, exact=False)  # only picks columns: the NLP prices exactly
        if new:
            for r, I in new:
                cols.append(r)
                sets.append(I)
            C = np.column_stack([C] + [r / c for r, _ in new])
            continue
        it += 1
        x, t, sv, a = res.x[:H], res.x[H:2 * H], res.x[2 * H:2 * H + S], res.x[2 * H + S:]
        recent.append({k for k in np.nonzero(a > 1e-9)[0]})  # the last few LPs' schedules
        Ux = -nlp.f(np.concatenate([x, np.zeros(nlp.n - H)]))
        dviol = float(np.max(m.R.T @ nlp._phi(sv)[0] / nlp.Df - 1.0)) if S else 0.0
        if t.sum() - Ux <= 1e-5 * max(abs(Ux), 1e-12) and dviol <= 1e-4:
            break
        cut_u(x)
        if S:
            cut_d(np.clip(sv, lo[H:H + S], 1.0))
    return set().union(*recent)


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
