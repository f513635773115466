"""Reference and disturbance against closed forms."""

import math

import numpy as np
import pytest

from cosim.scenario.experiment import Bursts, Reference
from cosim.federates.signals import ReferenceSignal, WhiteNoise


def test_reference_time_and_per_sample_forms():
    r = ReferenceSignal(Reference(period=2.0, amplitude=3.0, offset=1.0))
    assert r(0.5) == pytest.approx(1.0 + 3.0 * math.sin(math.pi / 2))
    rs = ReferenceSignal(Reference(form="per_sample", samples=80))
    assert rs(123.0, k=20) == pytest.approx(1.0)  # sin(2π·20/80), whatever t is


@pytest.mark.parametrize("t,h", [(0.0, 1.0), (14.5, 1.0), (15.2, 0.3), (15.9, 0.5), (29.0, 17.5), (3.0, 100.0)])
def test_burst_on_time_matches_a_fine_grid(t, h):
    b = Bursts(every=15, duration=1, start=15)
    noise = WhiteNoise(1.0, b, np.random.default_rng(0))
    grid = np.linspace(t, t + h, 200001)[:-1] + h / 400000
    on = ((grid >= b.start) & (((grid - b.start) % b.every) < b.duration)).mean() * h
    assert noise.on_time(t, h) == pytest.approx(on, abs=h * 2e-5)


def test_held_noise_carries_the_integrated_variance_q_tau():
    """∫w dt over a step is N(0, Q·τ): the variance of w_k·h over many steps, any h."""
    q, n = 2.5, 40000
    noise = WhiteNoise(q, None, np.random.default_rng(1))
    for h in (0.001, 0.0125, 0.2):
        x = np.array([noise.held_value(0.0, h) * h for _ in range(n)])
        # the sample variance of n normals is within 5 standard errors (sqrt(2/n)) of the truth
        assert abs(x.var() / (q * h) - 1) < 5 * math.sqrt(2 / n)


def test_noise_is_off_outside_bursts_and_deterministic_per_seed():
    b = Bursts(every=15, duration=1, start=15)
    a = WhiteNoise(1.0, b, np.random.default_rng(3))
    assert a.held_value(2.0, 0.01) == 0.0
    seq1 = [a.held_value(15.0 + 0.01 * i, 0.01) for i in range(50)]
    c = WhiteNoise(1.0, b, np.random.default_rng(3))
    assert seq1 == [c.held_value(15.0 + 0.01 * i, 0.01) for i in range(50)]
