"""The co-simulated loop against the discrete-time closed-loop recursion written out by hand.

Independent truth: for the robot joint (A=0, B=1, C=Cp) and the PI controller, the IPESH
recursion is x(k+1) = x(k) + T_k·input, controller output Cc·x_c + (Dc + Cc·T_k/2)·e_k —
no FMU, no RTI. The co-simulation must reproduce it for any sequence of sampling times,
with the packet-use rule of cosim.federates.loop (newest sample that arrived by the instant).
"""

from contextlib import ExitStack

import numpy as np
import pytest

from cosim.scenario.loading import parse_experiment
from cosim.federates.loop import PlantNode
from cosim.run import build, load_models, simulate

Cp, Cc, Dc = 0.3413, 32.1, 8.2


class RandomPeriods:
    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)
        self.periods = []

    def next_period(self, t, k):
        T = float(self.rng.choice([0.004, 0.0125, 0.03]))
        self.periods.append(T)
        return T


def cosimulate(network, duration=3.0):
    text = f"""
name: t
duration: {duration}
network: {network}
trace: {{level: off}}
loops:
  - name: joint
    plant: {{fmu: robot_joint}}
    controller: {{fmu: pi_controller}}
    sampling: {{policy: fixed, period: 0.01}}
    wave: {{enabled: false}}
"""
    exp, _ = parse_experiment(text)
    with ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        policy = RandomPeriods(3)
        plant = next(f for f in scenario.rti.federates if isinstance(f, PlantNode))
        plant.clock.policy = policy
        simulate(scenario, duration, progress=False)
        rec = scenario.records[0]
        return np.array(rec.t), np.array(rec.y), np.array(rec.T)


def recursion(t, T, delayed):
    """y_k of the sampled loop; ``delayed``: each side sees the other's value of instant k-1."""
    xp = xc = 0.0
    y_prev = u_prev = 0.0
    ys = []
    for tk, Tk in zip(t, T):
        y = Cp * xp
        ys.append(y)
        e = np.sin(2 * np.pi * tk) - (y_prev if delayed else y)
        u = Cc * xc + (Dc + Cc * Tk / 2) * e
        xc += Tk * e
        xp += Tk * (u_prev if delayed else u)
        y_prev, u_prev = y, u
    return np.array(ys)


@pytest.mark.parametrize("network,delayed", [("{kind: ideal}", False), ("{kind: fixed, delay: 0.0035}", True)])
def test_cosimulated_loop_equals_the_ipesh_recursion_for_any_sampling_times(network, delayed):
    t, y, T = cosimulate(network)
    assert len(set(T)) == 3  # the sampling time really changed
    assert np.allclose(np.diff(t), T[:-1], atol=1e-9)
    np.testing.assert_allclose(y, recursion(t, T, delayed), rtol=0, atol=1e-11)
