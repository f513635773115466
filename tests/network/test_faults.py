"""Network events (network.faults): nodes down and up, moves, loss bursts, rate steps, and
routing that follows them — on both MACs, with packet conservation per flow and per hop."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from network.faults import Fault, schedule
from network.links import LINK_DOWN, Bernoulli
from network.phy80211 import Timing
from network.simulator import Network
from network.topology import Topology, grid, random_positions

SIZE = 260


def conserved(net: Network) -> bool:
    """sent = delivered + dropped + still in the network, for every flow and every hop."""
    for flow in net.flows:
        s = flow.stats
        if s.sent != s.delivered + s.lost + net.in_network(flow):
            return False
    for link in net.link_list:
        s = link.stats
        if s.sent != s.delivered + s.lost + net.queued(link):
            return False
    return sum(net.queued(link) for link in net.link_list) == net.in_network()


def periodic(net: Network, flow, period: float, until: float) -> None:
    for k in range(int(until / period)):
        net.sim.schedule(k * period, net.send, flow, SIZE)


@pytest.mark.parametrize("mac", ["dcf", "maxweight"])
def test_routes_go_around_a_node_that_is_down_and_come_back(mac):
    """3×3 grid 200 m apart: n4 → n6 through the centre n5. n5 goes down at 2 s: its
    packets are lost until routing notices (detection 1 s), then the flow goes around the
    edge (5 hops) and delivers again; n5 comes back at 6 s and the route with it at 7 s."""
    net = Network(Topology(grid(3, 3, 200.0), 250, 250), mac=mac, rng=np.random.default_rng(1))
    flow = net.add_flow("f", "n4", "n6")
    log = []
    schedule(net, [Fault(2.0, "down", node="n5"), Fault(6.0, "up", node="n5")], detection=1.0,
             on_event=lambda t, kind, detail: log.append((t, kind, detail)))
    periodic(net, flow, 0.02, 10.0)
    delivered_at = []
    net.on_deliver = lambda packet, now: delivered_at.append(now)
    net.run(11.0)
    assert [(t, k) for t, k, _ in log] == [(2.0, "down"), (3.0, "reroute"), (6.0, "up"), (7.0, "reroute")]
    assert log[1][2]["flows"] == {"f": ["n4", "n1", "n2", "n3", "n6"]}
    assert log[3][2]["flows"] == {"f": ["n4", "n5", "n6"]}
    arrivals = np.array(delivered_at)
    assert not ((arrivals > 2.05) & (arrivals < 3.0)).any()          # n5's radio is off
    assert ((arrivals > 3.1) & (arrivals < 6.0)).sum() > 100          # around the edge
    assert ((arrivals > 7.1) & (arrivals < 10.0)).sum() > 100         # back through the centre
    assert flow.stats.lost > 0 and set(flow.stats.dropped) <= {LINK_DOWN, "retry limit", "no route", "queue full"}
    assert conserved(net)


@pytest.mark.parametrize("mac", ["dcf", "maxweight"])
def test_what_a_node_had_queued_when_it_goes_down_is_dropped_as_link_down(mac):
    """n5 has 20 packets for n6 queued at once just before its radio goes off: every one
    it has not delivered by then is dropped with reason link down, at that instant."""
    net = Network(Topology(grid(3, 3, 200.0), 250, 250), mac=mac, rng=np.random.default_rng(1))
    flow = net.add_flow("f", "n5", "n6")
    schedule(net, [Fault(2.0, "down", node="n5")], detection=1.0)
    for _ in range(20):
        net.sim.schedule(1.995, net.send, flow, SIZE)
    delivered = []
    net.on_deliver = lambda packet, now: delivered.append(now)
    net.run(2.0)
    before = len(delivered)
    net.run(4.0)
    assert 0 < before < 20 and len(delivered) == before
    assert flow.stats.dropped == {LINK_DOWN: 20 - before} and conserved(net)


def test_a_node_moving_out_of_range_leaves_its_flow_without_a_route_until_it_returns():
    net = Network(Topology({"a": (0.0, 0.0), "b": (200.0, 0.0), "c": (400.0, 0.0)}, 250, 250), rng=np.random.default_rng(2))
    flow = net.add_flow("f", "a", "c")
    schedule(net, [Fault(1.0, "move", node="c", position=(2000.0, 0.0)), Fault(3.0, "move", node="c", position=(400.0, 0.0))],
             detection=0.5)
    periodic(net, flow, 0.02, 5.0)
    net.run(6.0)
    assert flow.unreachable == [[1.5, 3.5]]
    assert flow.path == ["a", "b", "c"] and flow.stats.dropped.get("no route", 0) >= 0.9 * 2.0 / 0.02
    assert conserved(net)


def test_a_loss_burst_on_every_link_costs_the_geometric_number_of_attempts():
    """One link, 50 % loss from 2 to 12 s: the attempts per packet in the burst are
    (1 − p⁷)/(1 − p) = 1.98 (DCF's retry limit truncates the series); none outside it."""
    net = Network(Topology({"a": (0.0, 0.0), "b": (100.0, 0.0)}, 250, 250), rng=np.random.default_rng(3))
    flow = net.add_flow("f", "a", "b")
    schedule(net, [Fault(2.0, "loss", loss=lambda link: Bernoulli(0.5, np.random.default_rng(7)), until=12.0)])
    periodic(net, flow, 0.02, 14.0)
    attempts = []
    net.on_event = lambda e, t, p, link, r: attempts.append(t) if e == "transmit" else None
    net.run(15.0)
    t = np.array(attempts)
    inside = ((t >= 2.0) & (t < 12.0)).sum() / (10.0 / 0.02)
    outside = ((t < 2.0) | (t >= 12.05)).sum() / (4.0 / 0.02 - 3)
    assert inside == pytest.approx((1 - 0.5 ** 7) / 0.5, rel=0.05)
    assert outside == pytest.approx(1.0, abs=0.01)
    assert conserved(net) and type(flow.route[0].loss).__name__ == "LossModel"  # the link's own model is back


@pytest.mark.parametrize("mac", ["dcf", "maxweight"])
def test_a_rate_step_changes_every_frame_and_ends(mac):
    """A lone packet each second; the data rate 2 → 1 Mbit/s from 2.5 to 4.5 s: its frame
    (DCF: DATA + SIFS + ACK; max-weight: the slot of one DATA) takes the time of its rate."""
    net = Network(Topology({"a": (0.0, 0.0), "b": (100.0, 0.0)}, 250, 250), mac=mac, rng=np.random.default_rng(4),
                  mac_options={"packet_size": SIZE} if mac == "maxweight" else None)
    flow = net.add_flow("f", "a", "b")
    schedule(net, [Fault(2.5, "rate", rate=1e6, until=4.5)])
    delays = []
    net.on_deliver = lambda packet, now: delays.append(now - packet.created)
    periodic(net, flow, 1.0, 7.0)
    net.run(8.0)
    fast, slow = Timing(SIZE, 2e6), Timing(SIZE, 1e6)
    assert slow.data - fast.data == pytest.approx(8 * (SIZE + 28) / 2e6)
    step = [d - delays[1] for d in delays]  # (the first waits DIFS: at t = 0 the medium was not idle that long yet)
    assert step[3] == pytest.approx(slow.data - fast.data, rel=1e-6) and step[4] == pytest.approx(step[3])
    assert step[5] == pytest.approx(0.0, abs=1e-9) and step[2] == pytest.approx(0.0, abs=1e-9)


events = st.lists(st.tuples(st.floats(0.0, 3.0), st.sampled_from(["down", "up", "move", "loss", "rate"]),
                            st.integers(0, 7), st.floats(-300, 900), st.floats(-300, 900)), max_size=8)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), mac=st.sampled_from(["dcf", "maxweight"]), schedule_=events,
       detection=st.sampled_from([0.0, 0.3, 1.0]))
def test_random_events_on_random_topologies_conserve_packets(seed, mac, schedule_, detection):
    """Hypothesis: whatever goes down, comes up, moves, loses or slows, in any order, every
    packet is delivered, dropped with a reason, or still in the network — per flow and per hop."""
    rng = np.random.default_rng(seed)
    positions = random_positions(8, 600.0, seed)
    net = Network(Topology(positions, 250, 300), mac=mac, rng=rng,
                  mac_options={"packet_size": SIZE} if mac == "maxweight" else None)
    names = list(positions)
    flows = []
    for k in range(4):
        a, b = rng.choice(len(names), size=2, replace=False)
        flows.append(net.add_flow(f"f{k}", names[a], names[b], strict=False))
    faults = []
    down: set[str] = set()
    for at, kind, node, x, y in sorted(schedule_):
        name = names[node]
        if kind == "down" and name not in down:
            down.add(name)
            faults.append(Fault(at, "down", node=name))
        elif kind == "up" and name in down:
            down.discard(name)
            faults.append(Fault(at, "up", node=name))
        elif kind == "move":
            faults.append(Fault(at, "move", node=name, position=(x, y)))
        elif kind == "loss":
            faults.append(Fault(at, "loss", links=None, until=at + 0.5,
                                loss=lambda link: Bernoulli(0.5, np.random.default_rng(link.index))))
        elif kind == "rate":
            faults.append(Fault(at, "rate", rate=1e6, until=at + 0.4))
    schedule(net, faults, detection)
    for flow in flows:
        periodic(net, flow, 0.01, 4.0)
    net.run(4.0)
    assert conserved(net)
    net.run(60.0)  # drained: nothing left but what a dead end holds
    assert conserved(net)
    assert all(not math.isnan(f.stats.delay_sum) for f in flows)
