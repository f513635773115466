"""The double-price algorithm for W1 (Wang et al., Sec. V-B, eqs. 27–33), on the model.

Dual decomposition of W1 with the congestion price ν_l of link l (constraint 24) and the
delay price μ_f of flow f (constraint 25). Given the prices, the Lagrangian splits into

    (32)  z_h = U_h'^{-1}(κ_h),           κ_h = Σ_{f∈F(h)} Σ_{l∈L(f)} ν_l      (a loop)
    (33)  σ_l = φ_l'^{-1}(−ν_l / λ_l),    λ_l = Σ_{f∈F(l)} μ_f                 (a link)
    (31)  ĉ  = argmax_{ĉ∈Λ} Σ_l ν_l ĉ_l  (a max-weight independent set vertex)   (the MAC)

and the prices follow the projected gradient of the dual (27):

    ν_l ← [ν_l + β (y_l + σ_l − ĉ_l)]⁺,   y_l = Σ_{f∈F(l)} z_{h(f)}            (a link)
    μ_f ← [μ_f + γ_f (Σ_{l∈L(f)} φ_l(σ_l) − D_{h(f)})]⁺                         (a flow)

Each update needs only what its entity sees. Online (:mod:`cosim.adaptation.cross_layer`) the same
decisions (32, 33: ``rate_from_price``, ``margin_from_prices``) run on measured y_l, ĉ_l and
delays, the prices travelling in the packet headers, but the price steps are relative
(log-domain, :class:`cosim.adaptation.price_steps.RelativeStep`) so that they reach their values from
any start; the additive steps here are the reference iteration on the model.

Choices (paper: "sufficiently small" steps, no σ bounds):

* Prices are physical (ν_l in utility per bit/s, μ_f in utility per s). Steps are given
  dimensionless (β̂, γ̂) and scaled by :func:`step_sizes`: β = β̂ ν0/c, ν0 the price scale
  of a link (:func:`price_scale`, from W^l), and γ_f = γ̂ μ0_f/D_f, μ0_f = ν0/|φ'(σ_ref)| at
  the even split σ_ref = φ^{-1}(D_f/|L(f)|): the link step acts on violations as fractions
  of c, the flow step on relative delay violations. The defaults (β̂ = 0.05, γ̂ = 0.1)
  reach 0.1 % of the W1 optimum in ~200–2000 iterations on both scenarios
  (tests/cosim/test_double_price.py prints the counts); β̂ ≳ 0.2 leaves a bias of a few %
  in the grid's rates (the averaged σ(ν) overshoots, σ being convex in ν).
* σ_l ∈ [σ_min, σ_max], σ_min = L/(10 max D) (paper/NOTES: with μ = 0 at the start, σ → 0
  makes the modelled delay explode and μ jump; the iteration then does not converge),
  σ_max = c. z_h ∈ [z_min, z_max] = [L/10 s, c] (U'^{-1}(0) = ∞).
* ĉ jumps between vertices of Λ (31 is linear), so the primal iterates oscillate while the
  prices settle: the primal is recovered by ergodic averaging — ``History`` keeps the
  averages of z, σ and ĉ over the last half of the iterations ("suffix averages").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.adaptation.optimization import NetworkModel, _price_scale, solve_Wl

__all__ = ["BETA", "GAMMA", "link_price_update", "flow_price_update", "rate_from_price", "margin_from_prices",
           "price_scale", "step_sizes", "DoublePrice", "History", "iterate", "iterations_to"]

BETA = 0.05    # default β̂: congestion-price step per unit of violation (fraction of c)
GAMMA = 0.1    # default γ̂: delay-price step per unit of relative delay violation


def link_price_update(nu, y, sigma, c_hat, beta):
    """ν_l ← [ν_l + β (y_l + σ_l − ĉ_l)]⁺: a link raises its congestion price when its
    arrivals plus margin exceed its capacity share (the dual gradient of eq. 24)."""
    return np.maximum(0.0, np.asarray(nu, dtype=float) + beta * (np.asarray(y) + np.asarray(sigma) - np.asarray(c_hat)))


def flow_price_update(mu, delay, D, gamma, max_violation=None):
    """μ_f ← [μ_f + γ (Σ_{l∈L(f)} φ(σ_l) − D_{h(f)})]⁺ from the flow's (measured or
    modelled) end-to-end delay (the dual gradient of eq. 25).

    ``max_violation``: bound on the relative violation (d − D)/D, so that one congestion
    burst (delays of seconds) cannot wind μ_f up for minutes (anti-windup; the sign of the
    gradient is kept, so the fixed points are the same)."""
    D = np.asarray(D, dtype=float)
    violation = np.asarray(delay, dtype=float) - D
    if max_violation is not None:
        violation = np.minimum(violation, max_violation * D)
    return np.maximum(0.0, np.asarray(mu, dtype=float) + np.asarray(gamma) * violation)


def rate_from_price(utility, kappa, z_min=0.0, z_max=math.inf) -> float:
    """Eq. 32: z_h = U_h'^{-1}(κ_h) in [z_min, z_max] (z_max when κ_h ≤ 0)."""
    if not kappa > 0:
        return float(z_max)
    z = float(utility.dU_inv(float(kappa)))
    return float(min(max(z, z_min), z_max)) if math.isfinite(z) else float(z_min if z < 0 else z_max)


def margin_from_prices(phi, nu, lam, sigma_min, sigma_max) -> float:
    """Eq. 33: σ_l = φ'^{-1}(−ν_l/λ_l) in [σ_min, σ_max]; σ_max when ν_l = 0 < λ_l (a
    margin is free), σ_min when λ_l = 0 (it buys nothing)."""
    if not lam > 0:
        return float(sigma_min)
    if not nu > 0:
        return float(sigma_max)
    return float(min(max(float(phi.dphi_inv(-nu / lam)), sigma_min), sigma_max))


def price_scale(model: NetworkModel, utilities) -> float:
    """ν0 = median_h U_h'(z_ref,h) / |L(F(h))|: a link's congestion price where each loop h
    sends z_ref,h = z^l_h / (1 + hops_h) (W^l's rate shared with an even-split margin of
    hops·z per link, exactly W's optimum on the single hop) and spreads κ_h over its links."""
    zl = solve_Wl(model, utilities).z
    hops = np.array([np.mean([len(model.flow_links[f]) for f in np.nonzero(model.flow_loop == h)[0]])
                     for h in range(len(model.loops))])
    nlinks = np.array([np.count_nonzero(model.A[:, h]) for h in range(len(model.loops))])
    p = [float(u.dU(z)) / n for u, z, n in zip(utilities, zl / (1.0 + hops), nlinks)]
    nu0 = float(np.median(p))
    return nu0 if math.isfinite(nu0) and nu0 > 0 else _price_scale(model, utilities) / model.c


def step_sizes(model: NetworkModel, utilities, D, beta: float = BETA, gamma: float = GAMMA, nu0: float | None = None):
    """(β, γ_f per flow) in physical units from the dimensionless β̂, γ̂ (module docstring);
    ``nu0``: the price scale, by default :func:`price_scale`."""
    D = np.broadcast_to(np.asarray(D, dtype=float), (len(model.loops),))
    nu0 = price_scale(model, utilities) if nu0 is None else nu0
    Df = D[model.flow_loop]
    mu0 = np.array([nu0 / abs(float(model.phi[ls[0]].dphi(model.phi[ls[0]].inv(Df[f] / len(ls)))))
                    for f, ls in enumerate(model.flow_links)])
    return beta * nu0 / model.c, gamma * mu0 / Df


class DoublePrice:
    """The prices and bounds of one network, with the per-entity steps of the algorithm.

    ``nu`` (per link, utility per bit/s) and ``mu`` (per flow, utility per s) are the
    state. Online, call ``rates()`` / ``margins()`` for the loops' and links' decisions,
    ``update_links(y, sigma, c_hat)`` with the measured link rates and
    ``update_flows(delay)`` with the measured flow delays; ``step()`` does one iteration
    on the model itself (every quantity from the model, Jacobi order: all from the prices
    of the previous iteration).
    """

    def __init__(self, model: NetworkModel, utilities, D, beta: float = BETA, gamma: float = GAMMA,
                 z_min: float | None = None, z_max: float | None = None, sigma_max: float | None = None,
                 nu0: float | None = None):
        self.model, self.utilities = model, list(utilities)
        self.beta_hat, self.gamma_hat = beta, gamma
        self.z_min = model.packet_bits / 10.0 if z_min is None else z_min
        self.z_max = model.c if z_max is None else z_max
        self.sigma_max = model.c if sigma_max is None else sigma_max
        self.nu = np.zeros(len(model.links))
        self.mu = np.zeros(len(model.flows))
        self.nu0 = price_scale(model, self.utilities) if nu0 is None else nu0
        self.set_delay_requirements(D)

    def set_delay_requirements(self, D) -> None:
        """New D_h (Table I's outer loop): rescales γ_f and the floor σ_min = L/(10 max D)."""
        self.D = np.broadcast_to(np.asarray(D, dtype=float), (len(self.model.loops),)).copy()
        self.beta, self.gamma = step_sizes(self.model, self.utilities, self.D, self.beta_hat, self.gamma_hat, self.nu0)
        self.sigma_min = self.model.packet_bits / (10.0 * self.D.max())

    def normalised_steps(self) -> tuple[float, np.ndarray]:
        """The steps for prices kept as ν̃_l = c·ν_l (utility per fraction of c) and
        μ̃_f = D_f·μ_f, with violations (y + σ − ĉ)/c and d_f/D_f − 1 (the form
        :mod:`cosim.adaptation.cross_layer` uses): β̃ = β c², γ̃_f = γ_f D_f²."""
        Df = self.D[self.model.flow_loop]
        return self.beta * self.model.c ** 2, self.gamma * Df ** 2

    def kappa(self) -> np.ndarray:
        """κ_h = Σ_{f∈F(h)} Σ_{l∈L(f)} ν_l (the price sum both flows' packets collect)."""
        return self.model.A.T @ self.nu

    def lam(self) -> np.ndarray:
        """λ_l = Σ_{f∈F(l)} μ_f."""
        return self.model.R @ self.mu

    def rates(self) -> np.ndarray:
        return np.array([rate_from_price(u, k, self.z_min, self.z_max) for u, k in zip(self.utilities, self.kappa())])

    def margins(self) -> np.ndarray:
        return np.array([margin_from_prices(p, n, l, self.sigma_min, self.sigma_max)
                         for p, n, l in zip(self.model.phi, self.nu, self.lam())])

    def schedule(self) -> np.ndarray:
        return self.model.best_vertex(self.nu)[0]

    def update_links(self, y, sigma, c_hat) -> None:
        self.nu = link_price_update(self.nu, y, sigma, c_hat, self.beta)

    def update_flows(self, delay) -> None:
        self.mu = flow_price_update(self.mu, delay, self.D[self.model.flow_loop], self.gamma)

    def step(self):
        """One iteration on the model: decisions from the current prices, then new prices."""
        z, sigma, c_hat = self.rates(), self.margins(), self.schedule()
        self.update_links(self.model.loads(z), sigma, c_hat)
        self.update_flows(self.model.delays(sigma))
        return z, sigma, c_hat


@dataclass
class History:
    """Per iteration k (rows): prices, decisions, Σ U_h(z_h), and the worst relative
    violations of (24) (max_l (y_l + σ_l − ĉ_l)/c) and (25) (max_f (d_f − D_f)/D_f); the
    ``*_avg`` rows are the same for the ergodic averages over iterations ⌊k/2⌋…k."""

    nu: np.ndarray
    mu: np.ndarray
    z: np.ndarray
    sigma: np.ndarray
    c_hat: np.ndarray
    utility: np.ndarray
    cap_violation: np.ndarray
    delay_violation: np.ndarray
    z_avg: np.ndarray
    sigma_avg: np.ndarray
    c_hat_avg: np.ndarray
    utility_avg: np.ndarray
    cap_violation_avg: np.ndarray
    delay_violation_avg: np.ndarray


def _suffix_average(x: np.ndarray) -> np.ndarray:
    s = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    k = np.arange(1, len(x) + 1)
    lo = k // 2
    return (s[k] - s[lo]) / (k - lo)[:, None]


def iterate(model: NetworkModel, utilities, D, beta: float = BETA, gamma: float = GAMMA, iterations: int = 5000,
            state: DoublePrice | None = None, **kw) -> History:
    """Run ``iterations`` model iterations of the double-price algorithm for W1 at delay
    requirements ``D`` (seconds, per loop or one for all), from zero prices (or ``state``)."""
    dp = state or DoublePrice(model, utilities, D, beta, gamma, **kw)
    n = iterations
    rec = {k: [] for k in ("nu", "mu", "z", "sigma", "c_hat")}
    for _ in range(n):
        rec["nu"].append(dp.nu)
        rec["mu"].append(dp.mu)
        z, s, c = dp.step()
        rec["z"].append(z)
        rec["sigma"].append(s)
        rec["c_hat"].append(c)
    a = {k: np.array(v) for k, v in rec.items()}
    Df = dp.D[model.flow_loop]

    def measures(z, s, c):
        U = np.array([[float(u.U(x)) for u, x in zip(dp.utilities, row)] for row in z]).sum(axis=1)
        cap = ((z @ model.A.T + s - c) / model.c).max(axis=1)
        return U, cap, ((model.delays(s) - Df) / Df).max(axis=1)

    avg = {k: _suffix_average(a[k]) for k in ("z", "sigma", "c_hat")}
    U, cap, dv = measures(a["z"], a["sigma"], a["c_hat"])
    Ua, capa, dva = measures(avg["z"], avg["sigma"], avg["c_hat"])
    return History(a["nu"], a["mu"], a["z"], a["sigma"], a["c_hat"], U, cap, dv,
                   avg["z"], avg["sigma"], avg["c_hat"], Ua, capa, dva)


def iterations_to(history: History, target: float, tol: float = 1e-3, violation: float = 1e-2, averaged: bool = True):
    """The first iteration from which Σ U stays within ``tol`` (relative) of ``target``
    and both constraint violations stay ≤ ``violation``; None if it never settles."""
    U = history.utility_avg if averaged else history.utility
    cv = history.cap_violation_avg if averaged else history.cap_violation
    dv = history.delay_violation_avg if averaged else history.delay_violation
    ok = (np.abs(U - target) <= tol * abs(target)) & (cv <= violation) & (dv <= violation)
    bad = np.nonzero(~ok)[0]
    if len(bad) == 0:
        return 0
    k = int(bad[-1]) + 1
    return k if k < len(ok) else None
