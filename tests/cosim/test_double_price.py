"""The double-price algorithm (eqs. 29–33) on the model against the centralized W1 optimum."""

import math

import numpy as np
import pytest

from cosim.adaptation.double_price import (BETA, GAMMA, DoublePrice, flow_price_update, iterate, iterations_to,
                                link_price_update, margin_from_prices, rate_from_price, step_sizes)
from cosim.adaptation.optimization import QueueDelay, solve_W1

from .test_optimization import MIXED, ExpU, grid, loop_utilities, single  # noqa: F401  (fixtures)

L, C = 2080.0, 2e6


# ------------------------------------------------------------------------- per-entity updates
def test_link_price_update_projects_on_zero():
    assert link_price_update(1.0, 3.0, 1.0, 2.0, 0.5) == pytest.approx(2.0)    # 1 + 0.5 (3 + 1 − 2)
    assert link_price_update(1.0, 0.0, 0.0, 10.0, 0.5) == 0.0                  # [1 − 5]⁺
    assert np.allclose(link_price_update([0.0, 2.0], [1, 1], [0, 0], [2, 0], 1.0), [0.0, 3.0])


def test_flow_price_update():
    assert flow_price_update(0.0, 0.03, 0.02, 10.0) == pytest.approx(0.1)
    assert flow_price_update(0.05, 0.01, 0.02, 10.0) == 0.0


def test_rate_from_price():
    u = ExpU(1e5)
    assert rate_from_price(u, 0.0, 10.0, C) == C                     # no price: as fast as allowed
    k = u.dU(3e5)
    assert rate_from_price(u, k, 10.0, C) == pytest.approx(3e5)       # eq. 32
    assert rate_from_price(u, 1.0, 10.0, C) == 10.0                  # U' < κ everywhere: the floor


def test_margin_from_prices():
    q = QueueDelay(L)
    nu, lam = 2e-7, 0.5
    assert margin_from_prices(q, nu, lam, 1.0, C) == pytest.approx(math.sqrt(L * lam / nu))  # eq. 33
    assert margin_from_prices(q, nu, 0.0, 7.0, C) == 7.0      # no delay price: the floor
    assert margin_from_prices(q, 0.0, lam, 7.0, C) == C       # no congestion price: the cap
    assert margin_from_prices(q, 1e3, lam, 7.0, C) == 7.0


def test_step_sizes_and_floor(single):
    dp = DoublePrice(single, MIXED, [0.02, 0.03, 0.04])
    assert dp.sigma_min == pytest.approx(L / (10 * 0.04))     # σ ≥ L/(10 max D)
    beta, gamma = step_sizes(single, MIXED, [0.02, 0.03, 0.04], BETA, GAMMA)
    assert dp.beta == pytest.approx(beta) and dp.gamma == pytest.approx(gamma)
    bt, gt = dp.normalised_steps()
    assert bt == pytest.approx(beta * C**2) and gt == pytest.approx(gamma * np.repeat([0.02, 0.03, 0.04], 2) ** 2)


def test_step_is_the_per_entity_updates(grid):
    """One model step = loops' rates, links' margins, the MWIS schedule, then the price updates."""
    D = 0.03
    a, b = DoublePrice(grid, MIXED, D), DoublePrice(grid, MIXED, D)
    for _ in range(30):
        a.step()
    b.nu, b.mu = a.nu.copy(), a.mu.copy()
    z, sigma, c_hat = b.rates(), b.margins(), b.schedule()
    assert np.allclose(grid.A.T @ b.nu, b.kappa()) and np.allclose(grid.R @ b.mu, b.lam())
    b.update_links(grid.loads(z), sigma, c_hat)
    b.update_flows(grid.delays(sigma))
    z2, s2, c2 = a.step()
    assert np.allclose(z, z2) and np.allclose(sigma, s2) and np.allclose(c_hat, c2)
    assert np.allclose(a.nu, b.nu) and np.allclose(a.mu, b.mu)
    assert any(np.allclose(c_hat, r) for r in grid.vertices)  # eq. 31 picks a vertex of Λ


# ------------------------------------------------------------------------- convergence to W1
def converge(model, utilities, D, beta, gamma, n):
    ref = solve_W1(model, utilities, D)
    h = iterate(model, utilities, D, beta, gamma, n)
    k = iterations_to(h, ref.total, tol=1e-3)
    rate_err = np.abs(h.z_avg / ref.z - 1).max(axis=1)
    bad = np.nonzero(rate_err > 0.01)[0]
    k_rate = int(bad[-1]) + 1 if len(bad) else 0
    print(f"β̂={beta} γ̂={gamma}: utility within 0.1 % from iteration {k}, rates within 1 % from {k_rate}; "
          f"final ΔU/U = {h.utility_avg[-1] / ref.total - 1:.1e}, max rate error {rate_err[-1]:.1e}")
    return ref, h, k, k_rate


@pytest.mark.parametrize("beta,gamma", [(0.02, 0.05), (BETA, GAMMA), (0.1, 0.1)])
def test_converges_on_single_hop(single, beta, gamma):
    ref, h, k, k_rate = converge(single, MIXED, [0.02, 0.03, 0.025], beta, gamma, 5000)
    assert k is not None and k < 4000 and k_rate < 5000
    assert abs(h.utility_avg[-1] / ref.total - 1) < 1e-3
    assert h.cap_violation_avg[-1] < 1e-3 and h.delay_violation_avg[-1] < 1e-3
    nu_avg = h.nu[len(h.nu) // 2:].mean(axis=0)
    assert nu_avg == pytest.approx(ref.nu, rel=0.1)  # the prices settle at the KKT prices


@pytest.mark.parametrize("beta,gamma", [(0.02, 0.05), (BETA, GAMMA), (0.1, 0.1)])
def test_converges_on_grid(grid, beta, gamma):
    ref, h, k, _ = converge(grid, MIXED, 0.03, beta, gamma, 4000)
    assert k is not None and k < 3000
    assert abs(h.utility_avg[-1] / ref.total - 1) < 1e-3
    assert h.cap_violation_avg[-1] < 1e-3 and h.delay_violation_avg[-1] < 1e-3


def test_converges_with_the_real_utility(grid, loop_utilities):
    us = [loop_utilities[0]] * 3
    ref, h, k, k_rate = converge(grid, us, 0.03, BETA, GAMMA, 3000)
    assert k is not None and k_rate < 3000
    assert h.z_avg[-1] == pytest.approx(ref.z, rel=0.01)


def test_iterations_to():
    class H:
        utility_avg = np.array([0.5, 0.99, 1.0, 0.9, 1.0, 1.0])
        cap_violation_avg = delay_violation_avg = np.zeros(6)
    assert iterations_to(H, 1.0, tol=1e-2) == 4
    H.utility_avg = np.zeros(6)
    assert iterations_to(H, 1.0) is None


def test_without_the_sigma_floor_it_does_not_converge(single):
    """paper/NOTES: with μ = 0 at the start σ → 0, the modelled delay explodes, μ jumps and the
    iteration does not recover; with σ ≥ L/(10 max D) it converges."""
    D = [0.02, 0.03, 0.025]
    ref = solve_W1(single, MIXED, D)
    errors = []
    for floor in (None, 1.0):
        dp = DoublePrice(single, MIXED, D)
        if floor is not None:
            dp.sigma_min = floor
        h = iterate(single, MIXED, D, iterations=3000, state=dp)
        errors.append(np.abs(h.z_avg[-1] / ref.z - 1).max())
    assert errors[0] < 0.01 < 0.3 < errors[1]
