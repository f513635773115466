"""Discrete passivity (cosim.control.passivity): what IPESH preserves and what a plain ZOH loses.

Independent truths: closed forms on the unit circle. The IPESH joint is
0.3413 T (z + 1)/(2 (z − 1)) with Re H ≡ 0 (lossless); the ZOH joint with an end-of-step
sampler 0.3413 T/(z − 1) has Re H ≡ −0.3413 T/2; the IPESH PI controller has Re H ≡ 8.2.
"""

import math

import numpy as np
import pytest

from cosim.control.ipesh import Discrete, ipesh
from cosim.control.passivity import (check_ipesh_passivity, circle_poles, is_passive, passivity_margin, transfer, zoh)

PERIODS = np.geomspace(1e-3, 1.0, 30)
JOINT = ([[0.0]], [[1.0]], [[0.3413]], [[0.0]])
PI = ([[0.0]], [[1.0]], [[32.1]], [[8.2]])


def test_ipesh_joint_is_lossless_at_every_period():
    rows = check_ipesh_passivity(*JOINT, PERIODS)
    assert all(r["passive"] for r in rows)
    assert max(abs(r["margin"]) for r in rows) < 1e-12  # Re H ≡ 0


def test_zoh_joint_with_end_of_step_sampler_is_not_passive():
    rows = check_ipesh_passivity(*JOINT, PERIODS, method="zoh")
    assert not any(r["passive"] for r in rows)
    for r in rows:  # H + H* ≡ −0.3413 T
        assert r["margin"] == pytest.approx(-0.3413 * r["period"], rel=1e-9)


def test_ipesh_pi_controller_is_strictly_passive_at_every_period():
    rows = check_ipesh_passivity(*PI, PERIODS)
    assert all(r["passive"] for r in rows)
    for r in rows:  # H + H* ≡ 2 Dc
        assert r["margin"] == pytest.approx(16.4, rel=1e-9)


def test_zoh_pi_controller_is_passive_only_below_2Dc_over_Cc():
    for r in check_ipesh_passivity(*PI, [0.1, 0.5, 0.52, 1.0], method="zoh"):
        assert r["passive"] == (r["period"] <= 2 * 8.2 / 32.1)


def test_closed_forms_on_the_circle():
    T = 0.02
    w = np.linspace(0.01, math.pi, 50)
    z = np.exp(1j * w)
    np.testing.assert_allclose(transfer(ipesh(*JOINT, T), z)[:, 0, 0], 0.3413 * T * (z + 1) / (2 * (z - 1)), rtol=1e-12)
    np.testing.assert_allclose(transfer(zoh(*JOINT, T), z)[:, 0, 0], 0.3413 * T / (z - 1), rtol=1e-12)


def test_residue_of_the_integrator():
    T = 0.05
    (p,) = circle_poles(ipesh(*JOINT, T))
    assert p.z0 == 1
    assert p.residue[0, 0].real == pytest.approx(0.3413 * T, rel=1e-9)
    assert p.double < 1e-12


def random_positive_real(rng, n, m):
    """A + Aᵀ ≺ 0, C = Bᵀ, D + Dᵀ ⪰ 0: passive with storage ½|x|² (KYP with P = I)."""
    S = rng.standard_normal((n, n))
    L = 0.5 * rng.standard_normal((n, n))
    A = (S - S.T) - L @ L.T - 0.05 * np.eye(n)
    B = rng.standard_normal((n, m))
    G, K = rng.standard_normal((m, m)), rng.standard_normal((m, m))
    return A, B, B.T.copy(), 0.1 * G @ G.T + (K - K.T)


@pytest.mark.parametrize("seed", range(6))
def test_random_positive_real_system_stays_passive_under_ipesh(seed):
    rng = np.random.default_rng(seed)
    A, B, C, D = random_positive_real(rng, int(rng.integers(1, 6)), int(rng.integers(1, 3)))
    periods = np.geomspace(1e-3, 1.0, 8)
    assert all(r["passive"] for r in check_ipesh_passivity(A, B, C, D, periods))


def test_lossless_oscillator_stays_passive_with_poles_on_the_circle_away_from_one():
    # H(s) = s/(s² + 4): lossless; IPESH poles at e^{±2jT}
    A, B, C, D = [[0.0, 2.0], [-2.0, 0.0]], [[0.0], [1.0]], [[0.0, 1.0]], [[0.0]]
    for T in (0.01, 0.3, 1.0, 1.5):
        d = ipesh(A, B, C, D, T)
        (p,) = circle_poles(d)
        assert abs(abs(p.z0) - 1) < 1e-12 and p.K[0, 0].real > 0
        assert is_passive(d)


@pytest.mark.parametrize("T", [0.001, 0.05, 0.5])
def test_non_passive_system_is_detected(T):
    # H(s) = 1/(s+1)²: Re H(jω) = (1 − ω²)/(1 + ω²)² < 0 for ω > 1
    A, B, C, D = [[-1.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]]
    d = ipesh(A, B, C, D, T)
    assert not is_passive(d)
    assert passivity_margin(d) < -0.2  # 2 min Re H(jω) = −1/4 at ω = √3, for small T


def test_unstable_and_double_pole_are_not_passive():
    assert not is_passive(Discrete(np.array([[1.01]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[10.0]])))
    # double integrator: a double pole at z = 1
    d = ipesh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[1.0]], 0.1)
    assert not is_passive(d)
    # a negative residue at z = 1
    assert not is_passive(Discrete(np.eye(1), np.array([[-0.1]]), np.array([[1.0]]), np.array([[1.0]])))
