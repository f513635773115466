"""The co-simulated loop against the discrete-time closed-loop recursion written out by hand.

Independent truth: for the robot joint (A=0, B=1, C=Cp) and the PI controller, the IPESH
recursion is x(k+1) = x(k) + T_k·input, controller output Cc·x_c + (Dc + Cc·T_k/2)·e_k —
no FMU, no RTI. The co-simulation must reproduce it for any sequence of sampling times,
with the packet-use rule of cosim.federates.loop (newest sample that arrived by the instant);
and a sample that arrives exactly at an instant is used at it.
"""

import json
from contextlib import ExitStack

import numpy as np
import pytest

from network.clock import to_ns
from cosim.output.trace import LOOP_TOPIC
from cosim.scenario.loading import parse_experiment
from cosim.federates.loop import ControllerNode, PlantNode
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


class MemoryTrace:
    """What a run writes to its trace, kept as (topic, record) pairs."""

    def __init__(self):
        self.records = []

    def channel(self, topic, schema):
        return topic

    def write(self, channel, t, data):
        self.records.append((channel, json.loads(data)))

    def write_json(self, channel, t, row):
        pass


def samples_used(network, period, instants, level="signals", nodes=("", "")):
    """One loop at fixed sampling time ``period`` for ``instants`` instants over ``network``:
    per instant k, the age [ns] of the control the plant used (its trace's ``age``, -1: none
    yet) and the sequence number of the newest sample the controller had received (-1: none)
    when it computed; and the trace's records."""
    plant_node, controller_node = nodes
    text = f"""
name: t
duration: {instants * period!r}
network: {network}
trace: {{level: {level}}}
loops:
  - name: joint
    plant: {{fmu: robot_joint{plant_node}}}
    controller: {{fmu: pi_controller{controller_node}}}
    sampling: {{policy: fixed, period: {period!r}}}
    wave: {{enabled: false}}
"""
    exp, _ = parse_experiment(text)
    trace = MemoryTrace()
    used = []
    with ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), trace)
        controller = next(f for f in scenario.rti.federates if isinstance(f, ControllerNode))
        newest = [-1]
        receive, grant = controller.receive, controller.time_advance_grant

        def received(packet, time):
            newest[0] = max(newest[0], packet.seq)
            receive(packet, time)

        def granted(time):
            used.append(newest[0])
            grant(time)

        controller.receive, controller.time_advance_grant = received, granted
        simulate(scenario, exp.duration, progress=False)
    ages = [to_ns(r["age"]) if r["age"] >= 0 else -1 for topic, r in trace.records if topic == LOOP_TOPIC.format("joint")]
    return ages, used, trace.records


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("period", [0.01, 0.0037])
def test_a_fixed_delay_of_k_periods_is_used_exactly_k_periods_later(period, k):
    """delay = k·T: every sample arrives at an instant (t_k + k·T) and is used at it, on both
    directions — in float seconds 17 to 113 of the 500 per direction arrived an ulp after
    their instant and were used a period later."""
    T = to_ns(period)
    assert to_ns(k * period) == k * T
    n = 500
    ages, used, _ = samples_used(f"{{kind: fixed, delay: {k * period!r}}}", period, n)
    assert len(ages) == len(used) == n
    assert ages == [-1] * k + [k * T] * (n - k)  # the plant: N of N controls at exactly k·T
    assert used == [-1] * k + list(range(n - k))  # the controller: sample j at instant j + k
