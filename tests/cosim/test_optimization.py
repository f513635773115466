"""The model and the centralized solvers of W, W1 and W^l, and Table I, against independent truth.

Truth on the single hop (complete conflict graph, one link per flow, φ(σ) = L/σ): a flow
needs z + σ ≤ ĉ_l with σ ≥ L/D, and Σ_l ĉ_l ≤ c, so

    W^l:  max Σ U_h(z_h)  s.t.  2 Σ z_h ≤ c
    W1:   max Σ U_h(z_h)  s.t.  2 Σ (z_h + L/D_h) ≤ c
    W:    max Σ U_h(z_h)  s.t.  4 Σ z_h ≤ c     (σ = L/T = z; identical loops: T* = 12 L/c)

each solved here by bisection on the multiplier (U_h'(z_h) = k·ν).
"""

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.adaptation.delay_tuning import adjust_delay_requirements, delay_lower_bound, solve_W_both
from cosim.scenario.loading import load_experiment
from cosim.adaptation.optimization import ProfiledDelay, QueueDelay, network_model, solve_W, solve_W1, solve_Wl

ROOT = Path(__file__).resolve().parents[2]
L, C = 2080.0, 2e6


class ExpU:
    """U(z) = w (1 − e^{−z/a}): strictly concave and increasing, U'(0) = w/a finite."""

    def __init__(self, a, w=1.0):
        self.a, self.w = a, w

    def U(self, z):
        return self.w * (1 - np.exp(-z / self.a))

    def dU(self, z):
        return self.w * np.exp(-z / self.a) / self.a

    def dU_inv(self, k):
        return -self.a * math.log(k * self.a / self.w) if k < self.w / self.a else 0.0


class LogU:
    """U(z) = w log z."""

    def __init__(self, w=1.0):
        self.w = w

    def U(self, z):
        return self.w * np.log(z)

    def dU(self, z):
        return self.w / z

    def dU_inv(self, k):
        return self.w / k


MIXED = [ExpU(1e5), ExpU(2e5, 1.0), ExpU(1e5, 2.0)]


# the closed forms below are the paper's nominal model: every link at the PHY rate C
# (the default adaptation.capacity is calibrated: tests/cosim/test_network_model.py)
NOMINAL = ["adaptation.capacity=nominal"]


@pytest.fixture(scope="module")
def single():
    return network_model(load_experiment(ROOT / "experiments" / "single_hop.yaml", NOMINAL))


@pytest.fixture(scope="module")
def grid():
    return network_model(load_experiment(ROOT / "experiments" / "multi_hop_grid.yaml", NOMINAL))


@pytest.fixture(scope="module")
def loop_utilities():
    """The project's utility (eq. 13) of the single-hop experiment's loops, if it is there."""
    utility = pytest.importorskip("cosim.analysis.utilities")
    return utility.utilities(load_experiment(ROOT / "experiments" / "single_hop.yaml")[0])


def truth(utilities, k, budget):
    """argmax Σ U_h(z_h) s.t. k Σ z_h ≤ budget: U_h'(z_h) = k ν, bisection on log ν."""
    def z_of(nu):
        return np.array([min(max(u.dU_inv(k * nu), 0.0), budget / k) for u in utilities])
    lo, hi = -40.0, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if k * z_of(math.exp(mid)).sum() > budget else (lo, mid)
    return z_of(math.exp(hi))


# ------------------------------------------------------------------------- the model
def test_single_hop_model(single):
    assert len(single.links) == 6 and len(single.flows) == 6 and len(single.loops) == 3
    assert all(len(ls) == 1 for ls in single.flow_links)
    assert single.vertices.shape == (6, 6) and np.allclose(single.vertices, C * np.eye(6))
    assert single.packet_bits == L and single.c == C
    assert single.flows[:2] == ["loop1/sensor", "loop1/control"]


def test_grid_model_routes_and_region(grid):
    assert len(grid.links) == 18 and all(len(ls) == 3 for ls in grid.flow_links)
    assert [grid.links[l] for l in grid.flow_links[2]] == [("n5", "n6"), ("n6", "n7"), ("n7", "n8")]
    assert grid.vertices.shape[1] == 18 and len(grid.sets) == grid.vertices.shape[0] > 18
    for I, r in zip(grid.sets, grid.vertices):  # r^I_l = c iff l ∈ I, and I independent
        assert {grid.links[i] for i in np.nonzero(r)[0]} == set(I)
        assert not any(grid.conflict.has_edge(a, b) for a in I for b in I if a != b)


def test_queue_delay_inverses():
    q = QueueDelay(L)
    s = np.array([1e3, 5e4, 1e6])
    assert np.allclose(q.phi(s), L / s)
    assert np.allclose(q.dphi_inv(q.dphi(s)), s)
    assert np.allclose(q.inv(q.phi(s)), s)


def test_profiled_delay_recovers_L_over_sigma():
    rng = np.random.default_rng(4)
    sigma = rng.uniform(2e4, 6e5, 400)
    delay = L / sigma * rng.lognormal(0.0, 0.15, sigma.size)  # 15 % multiplicative noise
    p = ProfiledDelay.fitted(L, sigma, delay)
    assert p.a == pytest.approx(1.0, rel=0.05) and p.b < 2e-4
    s = np.geomspace(3e4, 5e5, 7)
    assert np.allclose(p.phi(s), L / s, rtol=0.06)
    assert np.allclose(p.dphi(s), -L / s**2, rtol=0.06)
    assert np.allclose(p.dphi_inv(p.dphi(s)), s)
    # with a constant per-hop overhead: φ = 1.5 L/σ + 2 ms
    q = ProfiledDelay.fitted(L, sigma, (1.5 * L / sigma + 0.002) * rng.lognormal(0.0, 0.05, sigma.size))
    assert q.a == pytest.approx(1.5, rel=0.05) and q.b == pytest.approx(0.002, rel=0.1)


def test_profiled_delay_keeps_prior_until_enough_samples():
    p = ProfiledDelay(L)
    for s in (1e5, 1e5, 2e5):
        p.add(s, 3 * L / s)
    assert (p.a, p.b) == (1.0, 0.0)
    p.add(float("nan"), 1.0)
    assert len(p.samples) == 3


def test_profiled_delay_keeps_prior_while_the_margins_do_not_spread():
    """A link that a rerouting brought into a route, far below its MAC's knee, measures its
    margin ≈ its capacity at every update (network.events: the grid's n5 → n1 after n6 went
    down, σ within 0.3 %): a fit there cannot tell a·L/σ from b and gave a ≈ 1e-13, a flat φ
    whose φ' ≈ 0 unbounded the delay price's cap (eq. 33). It keeps the queue model until the
    margins spread; then it fits."""
    rng = np.random.default_rng(7)
    phi = lambda s: 1.5 * L / s + 0.001
    p = ProfiledDelay(L)
    for s in 1.04e6 * (1 + rng.uniform(-0.003, 0.003, 20)):
        p.add(s, phi(s) * rng.lognormal(0.0, 0.1))
    assert (p.a, p.b) == (1.0, 0.0)
    assert float(p.dphi(1.04e6)) == pytest.approx(-L / 1.04e6**2)
    for s in rng.uniform(2e4, 1e6, 100):
        p.add(s, phi(s) * rng.lognormal(0.0, 0.02))
    assert p.a == pytest.approx(1.5, rel=0.05) and p.b == pytest.approx(0.001, rel=0.2)


# ------------------------------------------------------------------------- W^l, W1, W on the single hop
@pytest.mark.parametrize("utilities", [[ExpU(1e5)] * 3, [LogU()] * 3], ids=["exp", "log"])
def test_W_single_hop_identical_loops_closed_form(single, utilities):
    s = solve_W(single, utilities)
    assert s.feasible and s.problem == "W"
    assert s.T == pytest.approx(np.full(3, 12 * L / C), rel=1e-3)  # 12.48 ms
    assert s.utilisation(single) == pytest.approx(0.5, rel=1e-3)
    assert s.sigma == pytest.approx(np.full(6, C / 12), rel=1e-3)  # σ = L/T
    assert s.delays == pytest.approx(s.T[single.flow_loop], rel=1e-6)  # (21) tight


def test_W_single_hop_real_utility(single, loop_utilities):
    s = solve_W(single, loop_utilities)
    assert s.T == pytest.approx(np.full(3, 0.01248), rel=1e-2)
    assert s.utilisation(single) == pytest.approx(0.5, rel=1e-2)


def test_W_single_hop_non_identical_against_truth(single):
    s = solve_W(single, MIXED)
    z = truth(MIXED, 4, C)
    assert s.z == pytest.approx(z, rel=1e-3)
    # KKT of the reduced problem: U_h'(z_h) equal across loops
    d = [u.dU(x) for u, x in zip(MIXED, s.z)]
    assert max(d) == pytest.approx(min(d), rel=1e-3)


@pytest.mark.parametrize("utilities", [[ExpU(1e5)] * 3, MIXED, [LogU(1.0), LogU(2.0), LogU(0.5)]], ids=["same", "mixed", "log"])
def test_Wl_single_hop_against_truth(single, utilities):
    s = solve_Wl(single, utilities)
    z = truth(utilities, 2, C)
    assert s.z == pytest.approx(z, rel=1e-4)
    assert np.all(s.sigma == 0)
    if utilities[0] is utilities[1]:
        assert s.z == pytest.approx(np.full(3, C / 6), rel=1e-6)
    assert delay_lower_bound(single, utilities) == pytest.approx(L / z, rel=1e-4)


@pytest.mark.parametrize("D", [[0.02, 0.02, 0.02], [0.015, 0.03, 0.05]])
def test_W1_single_hop_against_truth(single, D):
    s = solve_W1(single, MIXED, D)
    z = truth(MIXED, 2, C - 2 * sum(L / d for d in D))
    assert s.feasible and s.z == pytest.approx(z, rel=1e-4)
    assert s.delays == pytest.approx(np.repeat(D, 2), rel=1e-6)
    assert s.sigma == pytest.approx(L / np.repeat(D, 2), rel=1e-5)


def test_W1_infeasible_requirements(single):
    s = solve_W1(single, MIXED, 0.006)  # σ ≥ L/D per flow needs 6·L/D > c
    assert not s.feasible and np.all(np.isinf(s.T)) and "infeasible" in s.message


# ------------------------------------------------------------------------- KKT of W1 (eqs. 31–33)
def check_w1_kkt(model, utilities, s, D, tol=1e-4):
    """The solution meets (24)–(26) and the paper's optimality conditions with its prices."""
    c = model.c
    Df = np.asarray(D, dtype=float)[model.flow_loop]
    load = model.loads(s.z) + s.sigma
    alpha = np.array(list(s.alpha.values()))
    assert np.all(alpha >= 0) and alpha.sum() <= 1 + 1e-6
    rI = np.array([[c if l in I else 0.0 for l in model.links] for I in s.alpha])
    assert s.c_hat == pytest.approx(alpha @ rI, abs=1e-6 * c)
    assert np.all(load <= s.c_hat + 1e-5 * c)                        # (24)
    assert np.all(model.delays(s.sigma) <= Df * (1 + 1e-5))          # (25)
    # (32): U_h'(z_h) = κ_h = Σ_{f∈F(h)} Σ_{l∈L(f)} ν_l
    dU = np.array([u.dU(z) for u, z in zip(utilities, s.z)])
    assert model.A.T @ s.nu == pytest.approx(dU, rel=tol)
    # (33): φ'(σ_l) = −ν_l/λ_l, λ_l = Σ_{f∈F(l)} μ_f
    lam = model.R @ s.mu
    dphi = np.array([p.dphi(x) for p, x in zip(model.phi, s.sigma)])
    assert -lam * dphi == pytest.approx(s.nu, rel=1e-3, abs=1e-6 * s.nu.max())
    # (31): ĉ maximises Σ ν_l ĉ_l over Λ: every vertex is worth ≤ ρ, the used ones = ρ
    vertices = model.vertices if model.vertices is not None else rI
    assert np.max(vertices @ s.nu) <= s.rho * (1 + 1e-4)
    assert rI @ s.nu == pytest.approx(np.full(len(rI), s.rho), rel=1e-4)
    # complementary slackness
    assert np.all(s.nu * (s.c_hat - load) <= 1e-4 * s.nu.max() * c)
    assert np.all(s.mu * (Df - model.delays(s.sigma)) <= 1e-4 * max(s.mu.max(), 1e-30) * Df)


@pytest.mark.parametrize("D", [0.03, [0.02, 0.04, 0.03]])
def test_W1_grid_kkt(grid, D):
    s = solve_W1(grid, MIXED, D)
    assert s.feasible and s.kkt_residual < 1e-6
    check_w1_kkt(grid, MIXED, s, np.broadcast_to(D, (3,)))


def test_W1_single_hop_kkt_real_utility(single, loop_utilities):
    s = solve_W1(single, loop_utilities, [0.02, 0.03, 0.025])
    check_w1_kkt(single, loop_utilities, s, [0.02, 0.03, 0.025])


def test_W1_no_feasible_direction_improves(grid):
    """Perturbation: feasible points near the optimum (z scaled down, its schedule kept) never beat it."""
    D = np.full(3, 0.03)
    s = solve_W1(grid, MIXED, D)
    rng = np.random.default_rng(1)
    for _ in range(50):
        # move rate between loops, then shrink until (24) holds on the same ĉ and σ
        z = s.z * (1 + 0.05 * rng.standard_normal(3))
        theta = np.min((s.c_hat - s.sigma)[grid.A.sum(1) > 0] / np.maximum(grid.loads(z), 1e-9)[grid.A.sum(1) > 0])
        z = z * min(theta, 1.0)
        assert sum(u.U(x) for u, x in zip(MIXED, z)) <= s.total + 1e-9


# ------------------------------------------------------------------------- W in the grid, Table I
def test_W_grid_is_feasible_and_beats_its_starts(grid, loop_utilities):
    us = [loop_utilities[0]] * 3
    s = solve_W(grid, us)
    assert s.feasible
    assert np.all(s.delays <= s.T[grid.flow_loop] * (1 + 1e-5))      # (21)
    assert np.all(grid.loads(s.z) + s.sigma <= s.c_hat + 1e-5 * C)
    # no W1 fixed point does better: W1 at D = T* gives T(D) ≈ D with the same utility
    w1 = solve_W1(grid, us, s.T)
    assert w1.total == pytest.approx(s.total, rel=1e-6)


@pytest.mark.parametrize("utilities", [[ExpU(1e5)] * 3, MIXED], ids=["same", "mixed"])
def test_table_one_converges_to_W_on_single_hop(single, utilities):
    W, tuned = solve_W_both(single, utilities)
    assert tuned.converged
    gap = tuned.T - tuned.D
    assert np.all(gap >= 0) and np.all(gap <= tuned.lower / 100)  # 0 ≤ T_h − D_h ≤ ε
    assert tuned.D == pytest.approx(W.T, rel=1e-2) and tuned.T == pytest.approx(W.T, rel=1e-2)
    assert tuned.history[0].D == pytest.approx(tuned.lower) and np.all(np.isinf(tuned.history[0].T))
    # the counters only grow, by one on each overshoot
    ms = np.array([h.m for h in tuned.history])
    assert np.all(np.diff(ms, axis=0) >= 0) and ms[0].tolist() == [1, 1, 1]


def test_table_one_with_a_callable_inner_loop(single):
    calls = []

    def inner(D):
        calls.append(D)
        return solve_W1(single, MIXED, D).T

    tuned = adjust_delay_requirements(single, MIXED, inner, eps=2e-4)
    assert tuned.converged and len(calls) == tuned.iterations and tuned.solution is None
    assert np.all((tuned.T - tuned.D >= 0) & (tuned.T - tuned.D <= 2e-4))
