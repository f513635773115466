"""The slotted max-weight MAC against queueing theory and the capacity region Λ."""

import numpy as np
import pytest

from network.conflict import conflict_graph, in_capacity_region, max_scaling
from network.phy80211 import Timing
from network.simulator import Network
from network.topology import Topology
from network.traffic import periodic, poisson

SLOT = Timing(260).data  # one 260-byte data frame at 2 Mbit/s: 1344 µs


@pytest.mark.parametrize("rho", [0.3, 0.6])
def test_single_link_is_md1_pollaczek_khinchine(rho):
    """Poisson arrivals, deterministic service S: mean wait ρS / (2(1 − ρ)) (M/D/1, P-K).

    ρ = 0.9 needs ~10^7 packets for a 1 % estimate: benchmarks/validate_network.py runs it.
    """
    waits = []
    for seed in range(3):
        net = Network(Topology({"a": (0, 0), "b": (100, 0)}, 250, 250), mac="maxweight", queue_limit=10**6)
        f = net.add_flow("f", "a", "b")
        poisson(net, f, rho / SLOT, 260, np.random.default_rng(seed), until=200)
        net.run(260)
        assert f.stats.delivered == f.stats.sent  # nothing lost, nothing left
        waits.append(f.stats.delays.mean - SLOT)  # sojourn = wait + one slot of service
    assert np.mean(waits) == pytest.approx(rho * SLOT / (2 * (1 - rho)), rel=0.03)


def path_network(queue_limit=10**6):
    """Links l1 = b→a, l2 = b→c, l3 = c→d on a line 200 m apart (ranges 250 m):
    l2 shares b with l1 and c with l3; l1 and l3 are 400 m from each other's transmitter.
    Conflict graph l1 – l2 – l3, so Λ = {r1 + r2 ≤ 1, r2 + r3 ≤ 1} packets per slot."""
    pos = {"a": (0, 0), "b": (200, 0), "c": (400, 0), "d": (600, 0)}
    net = Network(Topology(pos, 250, 250), mac="maxweight", queue_limit=queue_limit)
    flows = [net.add_flow("f1", "b", "a"), net.add_flow("f2", "b", "c"), net.add_flow("f3", "c", "d")]
    conflict = conflict_graph([("b", "a"), ("b", "c"), ("c", "d")], pos, 250)
    return net, flows, conflict


def backlog(net):
    return sum(len(l.queue) for l in net.link_list)


@pytest.mark.parametrize("rates,inside", [((0.45, 0.45, 0.45), True), ((0.55, 0.5, 0.55), False)])
def test_rates_inside_capacity_region_keep_queues_bounded_outside_they_grow(rates, inside):
    net, flows, conflict = path_network()
    per_second = [r / SLOT for r in rates]
    assert in_capacity_region(per_second, conflict, 1 / SLOT) is inside  # the LP agrees with the closed form
    assert (max(rates[0] + rates[1], rates[1] + rates[2]) < 1) is inside
    for i, (f, lam) in enumerate(zip(flows, per_second)):
        poisson(net, f, lam, 260, np.random.default_rng(10 + i))
    samples = []
    for t in range(10, 81, 10):
        net.run(float(t))
        samples.append(backlog(net))
    growth = (samples[-1] - samples[3]) / (80 - 40)  # packets per second
    excess = (max(rates[0] + rates[1], rates[1] + rates[2]) - 1) / SLOT
    if inside:
        assert max(samples) < 200 and abs(growth) < 1.0
    else:
        assert growth > 0.5 * excess  # the backlog grows at (a good part of) the excess rate
    assert max_scaling(per_second, conflict, 1 / SLOT) == pytest.approx(1 / max(rates[0] + rates[1], rates[1] + rates[2]), rel=1e-6)


def test_single_hop_saturates_at_one_packet_per_slot():
    """Six periodic flows on a complete conflict graph: fine below 6 packets per T, not above."""
    for T, stable in ((6.2 * SLOT, True), (5.8 * SLOT, False)):
        pos = {f"n{i}": (10.0 * i, 0.0) for i in range(6)}
        net = Network(Topology(pos, 250, 250), mac="maxweight", queue_limit=10**6)
        for i in range(6):
            periodic(net, net.add_flow(f"f{i}", f"n{i}", f"n{(i + 1) % 6}"), T, 260, until=60)
        net.run(60)
        assert (net.in_network() < 10) is stable
