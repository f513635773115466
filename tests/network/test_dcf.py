"""The 802.11 DCF MAC (network/dcf.py) against exact timings, Bianchi's saturation model,
the protocol model of reception, hidden terminals, retry limits, determinism and conservation."""

from __future__ import annotations

import bisect
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from network.analysis import bianchi, bianchi_tau, md1_wait, mg1_wait, single_station_throughput
from network.dcf import DCF
from network.links import CHANNEL_LOSS, DROP_REASONS, RETRY_LIMIT, Bernoulli
from network.phy80211 import CCA_TIME, DIFS, SIFS, SLOT, Timing
from network.simulator import Network
from network.topology import Topology, TopologyError, propagation_delay, random_positions

SIZE = 1000  # payload bytes of the saturation runs


# ---------------------------------------------------------------------------- helpers

def star(n: int, radius: float = 10.0) -> dict[str, tuple[float, float]]:
    """An access point 'ap' at the origin and n stations on a circle around it."""
    pos = {"ap": (0.0, 0.0)}
    for i in range(n):
        a = 2 * math.pi * i / n
        pos[f"s{i}"] = (radius * math.cos(a), radius * math.sin(a))
    return pos


def saturate(net: Network, flows, size: int = SIZE, backlog: int = 5) -> None:
    """Keep every flow's first queue backlogged: a new packet for each one delivered or dropped."""
    for f in flows:
        for _ in range(backlog):
            net.send(f, size)


def saturated_star(n: int, duration: float, seed: int = 1, warmup: float = 1.0, size: int = SIZE, radius: float = 10.0,
                   **options):
    """Payload throughput [bit/s] of n saturated stations sending to an AP, after a warm-up."""
    holder = {}

    def refill(packet, now):
        holder["net"].send(packet.flow, size)

    def on_event(event, t, packet, link, reason):
        if event == "drop":
            holder["net"].send(packet.flow, size)

    net = Network(Topology(star(n, radius), 250, 250), mac_options=options, rng=np.random.default_rng(seed),
                  on_deliver=refill, on_event=on_event)
    holder["net"] = net
    flows = [net.add_flow(f"s{i}", f"s{i}", "ap") for i in range(n)]
    saturate(net, flows, size)
    net.run(warmup)
    before = sum(f.stats.delivered for f in flows)
    net.run(warmup + duration)
    delivered = sum(f.stats.delivered for f in flows) - before
    return delivered * 8 * size / duration, net


def check_trace(net: Network, eps: float = 1e-9, horizon: float = 0.05) -> int:
    """Re-derive, from the MAC's frame trace alone, what the protocol model says; return frames checked.

    * a frame is decoded by its addressee iff the addressee is not transmitting and senses no
      other frame while it arrives (every frame from a node within cs range, delayed by δ);
    * every DATA/RTS that starts a frame exchange starts with the medium idle at its sender
      for at least DIFS after the last frame it sensed or sent, after its NAV, and at least
      EIFS after a frame it sensed but did not decode (unless it decoded one since).

    Frames still on the air at the end are not in the trace, so receptions are checked only
    up to a margin before the last traced frame; deferrals look back ``horizon`` seconds.
    """
    topo = net.topology
    idx, dist, hears = topo.index, topo.distance, topo.hears
    frames = sorted(net.mac.frames)
    starts = [f[0] for f in frames]
    longest = max((f[1] - f[0] for f in frames), default=0.0)
    eifs = net.mac.eifs

    def delay(a: int, b: int) -> float:
        return propagation_delay(float(dist[a, b]))

    def decoded_by(k: int, j: int) -> bool:
        t0, t1, _, src, *_ = frames[k]
        s = idx[src]
        if j == s or j not in hears[s] or dist[s, j] > topo.tx_range:
            return False
        a, b = t0 + delay(s, j), t1 + delay(s, j)
        lo = bisect.bisect_left(starts, a - longest - 1e-5)
        hi = bisect.bisect_right(starts, b + 1e-5)
        for g in range(lo, hi):
            if g == k:
                continue
            g0, g1, _, gsrc, *_ = frames[g]
            x = idx[gsrc]
            if x == j:
                if g0 < b and a < g1:
                    return False
            elif x in hears[j]:
                dg = delay(x, j)
                if g0 + dg < b and a < g1 + dg:
                    return False
        return True

    cutoff = max((f[1] for f in frames), default=0.0) - 2 * longest - 1e-3
    decoded = {}

    def decoded_at(k: int, j: int) -> bool:
        if (k, j) not in decoded:
            decoded[k, j] = decoded_by(k, j)
        return decoded[k, j]

    for k, (t0, t1, kind, src, dst, ok, nav) in enumerate(frames):
        if t1 < cutoff:
            assert decoded_at(k, idx[dst]) == ok, f"frame {frames[k]}: addressee decoded={ok}, protocol model says {not ok}"

    for k, (t0, t1, kind, src, dst, ok, nav) in enumerate(frames):
        if kind not in ("DATA", "RTS"):
            continue
        s = idx[src]
        # DATA sent SIFS after a CTS is part of the exchange, not a new access
        after_cts = any(frames[g][2] == "CTS" and frames[g][4] == src and
                        abs(frames[g][1] + delay(idx[frames[g][3]], s) + SIFS - t0) < eps
                        for g in range(max(0, k - 8), k))
        if kind == "DATA" and after_cts:
            continue
        busy_end = nav_end = 0.0
        last_ok = last_err = -1.0
        for g in range(bisect.bisect_left(starts, t0 - horizon), bisect.bisect_right(starts, t0 + eps)):
            if g == k:
                continue
            g0, g1, gkind, gsrc, gdst, gok, gnav = frames[g]
            x = idx[gsrc]
            if x == s:
                busy_end = max(busy_end, g1)
                assert g1 <= t0 + eps, f"{frames[k]} starts while its sender still sends {frames[g]}"
                continue
            if x not in hears[s]:
                continue
            dg = delay(x, s)
            assert not (g0 + dg < t0 - eps and g1 + dg > t0 + eps), f"{frames[k]} starts while {frames[g]} is sensed"
            if g1 + dg > t0 + eps:
                continue   # arrives after the start: not sensed yet
            busy_end = max(busy_end, g1 + dg)
            if dist[x, s] <= topo.tx_range and decoded_at(g, s):
                last_ok = max(last_ok, g1 + dg)
                if gdst != src:
                    nav_end = max(nav_end, g1 + dg + gnav)
            else:
                last_err = max(last_err, g1 + dg)
        assert t0 >= max(busy_end, nav_end) + DIFS - eps or (busy_end == 0.0 and nav_end == 0.0), \
            f"{frames[k]}: medium idle only {t0 - max(busy_end, nav_end):.3e} s before it"
        if last_err > last_ok:
            assert t0 >= last_err + eifs - eps, f"{frames[k]}: only {t0 - last_err:.3e} s after an undecoded frame"
    return len(frames)


# ---------------------------------------------------------------------------- analytical models

def test_bianchi_tau_is_eq7_and_the_finite_chain_converges_to_it():
    w, m = 32, 5
    for p in (0.0, 0.1, 0.3, 0.5, 0.7):
        eq7 = 2 * (1 - 2 * p) / ((1 - 2 * p) * (w + 1) + p * w * (1 - (2 * p) ** m)) if p != 0.5 else None
        if eq7 is not None:
            assert bianchi_tau(p, w, m) == pytest.approx(eq7, rel=1e-12)
        assert bianchi_tau(p, w, m, attempts=400) == pytest.approx(bianchi_tau(p, w, m), rel=1e-9)
    assert bianchi_tau(0.2, w, m, attempts=1) == pytest.approx(2 / (w + 1))
    r = bianchi(1, SIZE)
    assert r["p"] == 0.0 and r["tau"] == pytest.approx(2 / 33)
    # the fixed point holds
    for n in (2, 10, 50):
        r = bianchi(n, Timing(SIZE))
        assert r["p"] == pytest.approx(1 - (1 - r["tau"]) ** (n - 1), abs=1e-12)


def test_pollaczek_khinchine():
    assert md1_wait(0.5, 2.0) == pytest.approx(1.0)
    assert mg1_wait(0.25, 2.0, 4.0) == pytest.approx(md1_wait(0.5, 2.0))   # deterministic S: E[S²] = S²
    assert mg1_wait(0.25, 2.0, 8.0) == pytest.approx(2 * md1_wait(0.5, 2.0))  # exponential: E[S²] = 2S²
    assert md1_wait(1.0, 1.0) == math.inf and mg1_wait(1.0, 1.0, 1.0) == math.inf


# ---------------------------------------------------------------------------- exact timing

def test_one_packet_on_an_idle_channel_takes_data_then_sifs_then_ack():
    topo = Topology({"a": (0.0, 0.0), "b": (200.0, 0.0)}, 250, 250)
    events = []
    net = Network(topo, mac_options={"trace": True}, on_event=lambda e, t, p, l, r: events.append((e, t)))
    flow = net.add_flow("f", "a", "b")
    t0 = 0.0123
    net.sim.schedule(t0, lambda: net.send(flow, SIZE))
    net.run(1.0)
    timing, delta = Timing(SIZE), propagation_delay(200.0)
    (d0, d1, kind, *_), (a0, a1, ack, *_) = net.mac.frames
    assert kind == "DATA" and ack == "ACK"
    assert d0 == t0                                            # medium idle for > DIFS: sent at once
    assert d1 == pytest.approx(t0 + timing.data, abs=1e-12)    # 192 µs PLCP + 8·1028 bits at 2 Mbit/s
    assert a0 == pytest.approx(d1 + delta + SIFS, abs=1e-12)   # received δ later, ACK a SIFS after
    assert a1 - a0 == pytest.approx(timing.ack, abs=1e-12)
    assert dict(events)["receive"] == pytest.approx(a1 + delta, abs=1e-12)  # hop done when the ACK is in
    assert flow.stats.delays.count == 1
    assert flow.stats.delays.max == pytest.approx(timing.data + SIFS + timing.ack + 2 * delta, abs=1e-12)
    link = flow.route[0]
    assert link.attempts == 1 and link.busy_time == pytest.approx(timing.data)
    assert net.mac.successes == 1 and net.mac.collisions == 0


def test_without_immediate_access_a_lone_packet_is_backed_off_like_ns2():
    topo = Topology({"a": (0.0, 0.0), "b": (200.0, 0.0)}, 250, 250)
    ks = set()
    for seed in range(30):
        net = Network(topo, mac_options={"trace": True, "immediate_access": False}, rng=np.random.default_rng(seed))
        flow = net.add_flow("f", "a", "b")
        net.sim.schedule(0.5, net.send, flow, SIZE)
        net.run(1.0)
        k = (net.mac.frames[0][0] - 0.5 - DIFS) / SLOT
        assert k == pytest.approx(round(k), abs=1e-6) and 0 <= round(k) <= 31
        ks.add(round(k))
    assert len(ks) > 10


@pytest.mark.parametrize("cca_time", [0.0, CCA_TIME])
def test_packets_reaching_an_idle_medium_together_collide_only_within_the_cca_time(cca_time):
    """Two co-located stations whose packets arrive at the same instant on an idle medium:
    sensed at once (cca_time 0), the second defers and both frames succeed; with the DSSS
    aCCATime neither can tell the other's frame in time, both send at t0 and collide."""
    topo = Topology({"a": (0.0, 0.0), "b": (0.0, 0.0), "c": (100.0, 0.0)}, 250, 250)
    net = Network(topo, mac_options={"trace": True, "cca_time": cca_time}, rng=np.random.default_rng(3))
    fa, fb = net.add_flow("fa", "a", "c"), net.add_flow("fb", "b", "c")
    t0 = 0.25
    net.sim.schedule(t0, net.send, fa, SIZE)
    net.sim.schedule(t0, net.send, fb, SIZE)
    net.run(1.0)
    starts = sorted(f[0] for f in net.mac.frames if f[2] == "DATA")
    assert fa.stats.delays.count == fb.stats.delays.count == 1  # both delivered in the end (retries)
    if cca_time:
        assert starts[:2] == [t0, t0] and net.mac.collisions == 2
    else:
        assert starts[0] == t0 and starts[1] > t0 and net.mac.collisions == 0
    # a frame that started more than the cca_time earlier is sensed: the second waits
    net = Network(topo, mac_options={"trace": True, "cca_time": cca_time}, rng=np.random.default_rng(3))
    fa, fb = net.add_flow("fa", "a", "c"), net.add_flow("fb", "b", "c")
    net.sim.schedule(t0, net.send, fa, SIZE)
    net.sim.schedule(t0 + 1.5 * CCA_TIME, net.send, fb, SIZE)
    net.run(1.0)
    assert net.mac.collisions == 0


def test_single_saturated_station_matches_difs_backoff_data_sifs_ack():
    throughput, net = saturated_star(1, duration=20.0)
    expected = single_station_throughput(SIZE, delay=propagation_delay(10.0))
    cycle = DIFS + 15.5 * SLOT + Timing(SIZE).data + SIFS + Timing(SIZE).ack
    assert expected == pytest.approx(8 * SIZE / cycle, rel=1e-4)
    assert throughput == pytest.approx(expected, rel=0.02)
    assert net.mac.collisions == 0 and net.mac.drops == 0


# ---------------------------------------------------------------------------- saturation: Bianchi

def test_saturation_throughput_matches_bianchi(capsys):
    """n stations in one collision domain, always backlogged (Bianchi 2000, basic access).

    Unlimited retries as in Bianchi's chain (short_retry_limit large); the model's T_s and T_c
    use the simulator's constants, with T_c = DATA + δ + EIFS (network/analysis.py)."""
    rows = []
    for n in (2, 5, 10, 20):
        sim, net = saturated_star(n, duration=30.0, seed=n, short_retry_limit=10**6)
        model = bianchi(n, SIZE, delay=propagation_delay(10.0))
        p_sim = net.mac.collisions / net.mac.attempts
        rows.append((n, sim, model["throughput_bps"], p_sim, model["p"]))
    with capsys.disabled():
        print("\n  n   sim [Mbit/s]  Bianchi [Mbit/s]  error    p sim   p Bianchi")
        for n, sim, model, p_sim, p_model in rows:
            print(f"{n:3d}   {sim / 1e6:10.4f}  {model / 1e6:14.4f}  {100 * (sim / model - 1):+5.2f}%   {p_sim:.3f}   {p_model:.3f}")
    for n, sim, model, p_sim, p_model in rows:
        assert sim == pytest.approx(model, rel=0.05), n       # within 5 %
        assert p_sim == pytest.approx(p_model, abs=0.03), n
    assert np.mean([abs(sim / model - 1) for _, sim, model, _, _ in rows]) < 0.015   # what it does today


def test_co_located_stations_collide_when_their_backoffs_end_together():
    """δ = 0: ties keep their order, so equal backoffs still collide (Bianchi's p)."""
    sim, net = saturated_star(5, duration=20.0, seed=3, radius=0.0, short_retry_limit=10**6)
    model = bianchi(5, SIZE)
    assert net.mac.collisions / net.mac.attempts == pytest.approx(model["p"], abs=0.02)
    assert sim == pytest.approx(model["throughput_bps"], rel=0.03)


def test_rts_cts_saturation_matches_bianchi():
    for n in (5, 20):
        sim, net = saturated_star(n, duration=20.0, seed=n, rts_threshold=0, short_retry_limit=10**6,
                                  long_retry_limit=10**6)
        model = bianchi(n, SIZE, delay=propagation_delay(10.0), access="rts")
        assert sim == pytest.approx(model["throughput_bps"], rel=0.05), n
        assert net.mac.rts_sent > net.mac.attempts  # RTS collisions, few DATA retries


def test_saturation_with_the_retry_limit_matches_the_finite_chain():
    sim, net = saturated_star(20, duration=20.0, seed=7)   # ns-2 default: at most 7 transmissions
    model = bianchi(20, SIZE, retry_limit=7, delay=propagation_delay(10.0))
    assert sim == pytest.approx(model["throughput_bps"], rel=0.05)
    assert net.mac.drops > 0


# ---------------------------------------------------------------------------- hidden terminals

def hidden_pair(cs_range: float, rts_threshold=None, duration: float = 10.0, seed: int = 1):
    """A—B—C 200 m apart, A→B and C→B saturated; A and C hear each other only if cs_range ≥ 400 m."""
    holder = {}

    def on_event(event, t, packet, link, reason):
        if event == "drop":
            holder["net"].send(packet.flow, SIZE)

    topo = Topology({"A": (0.0, 0.0), "B": (200.0, 0.0), "C": (400.0, 0.0)}, 250, cs_range)
    net = Network(topo, mac_options={"rts_threshold": rts_threshold, "trace": True}, rng=np.random.default_rng(seed),
                  on_deliver=lambda p, now: net.send(p.flow, SIZE), on_event=on_event)
    holder["net"] = net
    flows = [net.add_flow("a", "A", "B"), net.add_flow("c", "C", "B")]
    saturate(net, flows)
    net.run(duration)
    return sum(f.stats.delivered for f in flows) * 8 * SIZE / duration, net


@pytest.mark.parametrize("offset, first_survives", [(100e-6, True), (2e-6, False)])
def test_with_capture_a_receiver_keeps_the_frame_whose_preamble_it_had(offset, first_survives):
    """A and C, hidden from each other, send to B: C's frame starts arriving ``offset`` after
    A's. Without capture both are lost; with it B keeps A's if it had detected A's preamble
    (4 µs, ns-3's preamble detection period) — not if the two arrive within it."""
    topo = Topology({"A": (0.0, 0.0), "B": (200.0, 0.0), "C": (400.0, 0.0)}, 250, 250)
    for capture in (False, True):
        net = Network(topo, mac_options={"trace": True, "capture": capture}, rng=np.random.default_rng(1))
        fa, fc = net.add_flow("a", "A", "B"), net.add_flow("c", "C", "B")
        net.sim.schedule(0.1, net.send, fa, SIZE)
        net.sim.schedule(0.1 + offset, net.send, fc, SIZE)
        net.run(1.0)
        first = [f for f in net.mac.frames if f[2] == "DATA"][:2]
        assert [f[3] for f in first] == ["A", "C"] and first[1][0] - first[0][0] == pytest.approx(offset)
        assert [f[5] for f in first] == [capture and first_survives, False]
        if capture and first_survives:  # C's retry finds B free: both delivered, one retry in all
            assert fa.stats.delivered == fc.stats.delivered == 1 and len(net.mac.frames) == 5


@pytest.mark.parametrize("where", ["in range", "sensed only"])
def test_with_capture_eifs_follows_only_a_frame_whose_preamble_was_detected(where):
    """A and B send to C at the same instant (within the CCA time): their frames collide, and neither preamble is
    detected anywhere (both arrive within 4 µs). D's packet arrives 60 µs after the collision:
    without capture D defers EIFS from the frame it could not decode (the protocol model,
    ns-2); with capture it saw only energy, as ns-3's PHY does, so DIFS has passed and it sends
    at once. ``sensed only``: D beyond the transmission range of A and B, within their carrier
    sense (a frame too weak to decode: energy, no EIFS, with capture)."""
    d = (0.0, 100.0) if where == "in range" else (0.0, 300.0)
    topo = Topology({"A": (0.0, 0.0), "B": (10.0, 0.0), "C": (5.0, 50.0), "D": d, "E": (d[0], d[1] + 10.0)},
                    250, 250 if where == "in range" else 400)
    timing = Timing(SIZE)
    for capture in (False, True):
        net = Network(topo, mac_options={"trace": True, "capture": capture, "cca_time": CCA_TIME},
                      rng=np.random.default_rng(5))
        fa, fb, fd = net.add_flow("a", "A", "C"), net.add_flow("b", "B", "C"), net.add_flow("d", "D", "E")
        t0 = 0.1
        net.sim.schedule(t0, net.send, fa, SIZE)
        net.sim.schedule(t0, net.send, fb, SIZE)
        heard_end = t0 + timing.data + max(propagation_delay(float(topo.distance[topo.index[x], topo.index["D"]]))
                                           for x in "AB")
        arrival = heard_end + 60e-6
        net.sim.schedule(arrival, net.send, fd, SIZE)
        net.run(1.0)
        first = sorted(f for f in net.mac.frames if f[2] == "DATA")
        assert [f[0] for f in first[:2]] == [t0, t0] and not first[0][5] and not first[1][5]
        d_start = next(f[0] for f in first if f[3] == "D")
        if capture:
            assert d_start == pytest.approx(arrival, abs=1e-12)     # idle for DIFS already
        else:
            assert d_start == pytest.approx(heard_end + timing.eifs, abs=1e-9)   # EIFS, then at once
        assert fd.stats.delivered == 1


def test_hidden_terminals_collide_and_rts_cts_helps():
    hidden, net_h = hidden_pair(250)
    sensed, net_s = hidden_pair(450)
    rts, net_r = hidden_pair(250, rts_threshold=0)
    mh, ms = net_h.mac, net_s.mac
    assert 0 not in net_h.topology.hears[2] and 0 in net_s.topology.hears[2]
    assert mh.collisions / mh.attempts > 0.5            # most DATA frames collide at B
    assert ms.collisions / ms.attempts < 0.1
    assert hidden < 0.4 * sensed
    assert sum(f.stats.dropped.get(RETRY_LIMIT, 0) for f in net_h.flows) > 0   # packets reach the retry limit
    assert rts > 2 * hidden                             # RTS/CTS: collisions are short RTS frames
    assert net_r.mac.collisions / net_r.mac.rts_sent > 0.1
    assert check_trace(net_h) and check_trace(net_r) and check_trace(net_s)


# ---------------------------------------------------------------------------- retries and loss

def lossy_link(p: float, packets: int, options: dict, period: float = 0.02, seed: int = 3, size: int = SIZE):
    """One link a→b with Bernoulli(p) loss, a packet every ``period`` (no queue builds up)."""
    topo = Topology({"a": (0.0, 0.0), "b": (100.0, 0.0)}, 250, 250)
    net = Network(topo, mac_options=options, rng=np.random.default_rng(seed),
                  loss=lambda link: Bernoulli(p, np.random.default_rng(seed + 10 + link.index)))
    flow = net.add_flow("f", "a", "b")
    for k in range(packets):
        net.sim.schedule(k * period, net.send, flow, size)
    net.run(packets * period + 10.0)
    assert net.in_network() == 0 and not flow.stats.dropped.get("queue full")
    return net, flow


@pytest.mark.parametrize("options, attempts", [({}, 7), ({"short_retry_limit": 4}, 4),
                                               ({"rts_threshold": 0}, 4), ({"rts_threshold": 0, "long_retry_limit": 2}, 2)])
def test_a_dead_link_drops_every_packet_after_the_retry_limit(options, attempts):
    """ns-2 semantics: a count reaching the limit drops, so limit L allows L transmissions
    (short limit: frames without RTS; long limit: DATA after a CTS)."""
    net, flow = lossy_link(1.0, 30, options)
    link = flow.route[0]
    assert flow.stats.delivered == 0
    assert flow.stats.dropped == {CHANNEL_LOSS: 30}
    assert link.attempts == 30 * attempts
    assert net.mac.channel_losses == 30 * attempts and net.mac.collisions == 0


def test_delivery_ratio_with_retries_is_one_minus_p_to_the_attempts():
    p, limit, n = 0.5, 3, 4000
    net, flow = lossy_link(p, n, {"short_retry_limit": limit}, period=0.01, size=200)
    ratio = flow.stats.delivered / n
    expected = 1 - p ** limit
    assert ratio == pytest.approx(expected, abs=4 * math.sqrt(expected * (1 - expected) / n))
    assert flow.stats.delivered + flow.stats.dropped.get(CHANNEL_LOSS, 0) == n
    # attempts per packet: truncated geometric
    mean_attempts = sum(p ** k for k in range(limit))
    assert flow.route[0].attempts / n == pytest.approx(mean_attempts, rel=0.03)


def test_contention_window_doubles_on_every_failure():
    """With a dead link the gaps between attempts grow: backoff from CW = 31, 63, 127, …"""
    net, flow = lossy_link(1.0, 400, {"trace": True, "short_retry_limit": 5}, period=0.2)
    frames = [f for f in net.mac.frames if f[2] == "DATA"]
    gaps = np.array([[frames[5 * i + k + 1][0] - frames[5 * i + k][1] for k in range(4)] for i in range(400)])
    eifs = net.mac.eifs
    slots = (gaps - eifs) / SLOT            # a failed sender resumes EIFS after its frame, then backs off
    assert np.allclose(slots, np.round(slots), atol=1e-6)
    slots = np.round(slots)
    for k, cw in enumerate((63, 127, 255, 511)):
        assert slots[:, k].min() >= 0 and slots[:, k].max() <= cw
        assert slots[:, k].mean() == pytest.approx(cw / 2, rel=0.15)


# ---------------------------------------------------------------------------- service order and forwarding

def test_a_node_serves_its_links_in_arrival_order():
    topo = Topology({"a": (0.0, 0.0), "b": (100.0, 0.0), "c": (0.0, 100.0)}, 250, 250)
    net = Network(topo)
    fb, fc = net.add_flow("b", "a", "b"), net.add_flow("c", "a", "c")
    order = []
    net.on_deliver = lambda packet, now: order.append(packet.flow.name)
    pattern = ["b", "c", "c", "b", "c", "b", "b", "c"]
    for name in pattern:
        net.send(fb if name == "b" else fc, SIZE)
    net.run(1.0)
    assert order == pattern


def test_a_forwarded_packet_backs_off_after_the_ack_it_sent():
    """On a chain a→b→c, b's DATA starts DIFS + k slots (0 ≤ k ≤ 31) after b's ACK to a: the
    packet reached b's MAC while the medium was busy, so b runs the backoff procedure."""
    topo = Topology({"a": (0.0, 0.0), "b": (200.0, 0.0), "c": (400.0, 0.0)}, 250, 250)
    ks = []
    for seed in range(40):
        net = Network(topo, mac_options={"trace": True}, rng=np.random.default_rng(seed))
        flow = net.add_flow("f", "a", "c")
        net.send(flow, SIZE)
        net.run(1.0)
        assert flow.stats.delivered == 1
        (_, _, k1, *_), (_, ack_end, k2, *_), (b_start, _, k3, src, *_), _ = net.mac.frames
        assert (k1, k2, k3, src) == ("DATA", "ACK", "DATA", "b")
        k = (b_start - ack_end - DIFS) / SLOT
        assert k == pytest.approx(round(k), abs=1e-6)
        ks.append(round(k))
    assert 0 <= min(ks) and max(ks) <= 31 and len(set(ks)) > 10


# ---------------------------------------------------------------------------- determinism, conservation, protocol model

def random_run(seed: int, n: int = 6, flows: int = 4, until: float = 2.0, rts=None, loss: float = 0.1,
               tx: float = 250.0, cs: float = 400.0, rate: float = 60.0, queue: int = 50, trace: bool = False,
               mac_seed: int | None = None, on_deliver=None):
    """Random positions, random flows with Poisson traffic generated through sim.schedule."""
    rng = np.random.default_rng(seed)
    topo = Topology(random_positions(n, 500, seed), tx, cs)
    net = Network(topo, mac_options={"rts_threshold": rts, "trace": trace}, queue_limit=queue,
                  rng=np.random.default_rng(seed + 1 if mac_seed is None else mac_seed), on_deliver=on_deliver,
                  loss=(lambda link: Bernoulli(loss, np.random.default_rng(seed + 100 + link.index))) if loss else None)
    made = []
    for i in range(flows):
        a, b = rng.choice(n, 2, replace=False)
        try:
            made.append(net.add_flow(f"f{i}", topo.nodes[a], topo.nodes[b]))
        except TopologyError:
            continue
    for f in made:
        t = float(rng.exponential(1 / rate))
        while t < until:
            net.sim.schedule(t, net.send, f, int(rng.integers(50, 1500)))
            t += float(rng.exponential(1 / rate))
    net.run(until)
    return net, made


def delivery_times(mac_seed: int) -> list:
    """(flow, seq, delivery time) of every packet of one random scenario; only the MAC's seed varies."""
    log = []
    random_run(5, n=7, flows=5, until=2.0, rate=100.0, mac_seed=mac_seed,
               on_deliver=lambda packet, now: log.append((packet.flow.name, packet.seq, now)))
    return log


def test_same_seed_same_run_different_seed_different_run():
    a, b, c = delivery_times(11), delivery_times(11), delivery_times(12)
    assert len(a) > 100 and a == b
    assert a != c
    assert {(f, q) for f, q, _ in a} & {(f, q) for f, q, _ in c}   # same packets, other times


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), n=st.integers(2, 8), rts=st.sampled_from([None, 0, 500]),
       loss=st.sampled_from([0.0, 0.2]), cs=st.floats(250, 500), queue=st.sampled_from([1, 5, 50]),
       rate=st.floats(5, 300))
def test_conservation_on_random_topologies(seed, n, rts, loss, cs, queue, rate):
    net, flows = random_run(seed, n=n, flows=5, until=1.5, rts=rts, loss=loss, cs=cs, rate=rate, queue=queue)
    for f in flows:
        assert set(f.stats.dropped) <= set(DROP_REASONS)
        assert f.stats.sent == f.stats.delivered + f.stats.lost + net.in_network(f), f.name
    for link in net.link_list:
        here = len(link.queue) + sum(1 for p in net.mac.in_service() if p.flow.route[p.hop] is link)
        assert link.stats.sent == link.stats.delivered + link.stats.lost + here
    mac = net.mac
    assert mac.successes == sum(l.stats.delivered for l in net.link_list)
    assert mac.attempts == sum(l.attempts for l in net.link_list)
    assert 0.0 <= mac.airtime_fraction(1.5) <= 1.0


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), n=st.integers(3, 8), rts=st.sampled_from([None, 0]), cs=st.floats(250, 500))
def test_receptions_and_deferrals_follow_the_protocol_model(seed, n, rts, cs):
    net, flows = random_run(seed, n=n, flows=6, until=1.0, rts=rts, loss=0.1, cs=cs, rate=200.0, trace=True)
    check_trace(net)


def test_airtime_accounting_single_collision_domain():
    throughput, net = saturated_star(3, duration=10.0, warmup=0.0)
    mac = net.mac
    frames_air = sum(l.busy_time for l in net.link_list) + mac.successes * mac.ack_air
    assert mac.airtime == pytest.approx(frames_air, rel=1e-6)   # basic access: DATA attempts + ACKs
    # collisions overlap: the union is less than the sum, and the idle part is the backoff slots and IFSs
    frac = mac.airtime_fraction(10.0)
    assert frac < mac.airtime / 10.0
    assert 0.8 < frac < 0.99


def test_bad_options_are_refused():
    topo = Topology({"a": (0.0, 0.0), "b": (100.0, 0.0)}, 250, 250)
    with pytest.raises(ValueError, match="cw_min"):
        Network(topo, mac_options={"cw_min": 64, "cw_max": 32})
    with pytest.raises(TypeError):
        Network(topo, mac_options={"cwmin": 31})
    assert isinstance(Network(topo).mac, DCF)
