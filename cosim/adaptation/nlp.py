"""The centralized solvers' numerics: the scaled nonlinear program over columns of Λ.

:class:`_NLP` is one of W, W1, W^l (:mod:`cosim.adaptation.optimization`) on a set of
columns — the independent sets whose time shares α_I write ĉ ∈ Λ — in scaled variables
(rates as fractions of c, times in packet times τ = L/c, utility over a price scale p0).
Around it: W1's feasibility by linear programs (Kelley's cutting planes on the convex Σφ;
lower bounds of the least time share the margins need, upper bounds from margins scaled to
meet the requirement, and a strictly feasible start), the first columns, the LP phase that
picks the few columns the NLP works on when there are more than ``_WORK``, and the pricing
step that completes them (eq. 31: the max-weight independent set for the link prices).
"""

from __future__ import annotations

import math
from collections import deque
import numpy as np
from scipy.optimize import linprog, minimize, nnls

from cosim.adaptation.network_model import NetworkModel, QueueDelay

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


def _from_solution(nlp: _NLP, sol, sets):
    """The scaled start v of an earlier :class:`cosim.adaptation.optimization.Solution` on ``sets``."""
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
