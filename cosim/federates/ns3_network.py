"""The experiment's packet network on ns-3 (:mod:`network.ns3`): the network study of
``cosim network --backend ns3``, side by side with the Python network's, and
:class:`Ns3Federate`, the network of ``network.kind: ns3`` in ``cosim run``.

The same topology, ranges, data and basic rates, packet size, queue limit, DCF parameters
and routes (the Python network's shortest paths, or the experiment's ``routes``) as
``kind: packet`` with ``mac: dcf``; the loops' instants and phases as
:func:`cosim.federates.packet_network.network_study` sends them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from network.clock import to_ns

from cosim.errors import ConfigError
from cosim.federates.network_federate import Flow, HeaderFederate, Packet, PacketHook
from cosim.federates.rti import RTI, Time
from cosim.scenario.experiment import PACKET_LEVEL, Experiment
from cosim.scenario.network_checks import build_topology, check_nodes, positions

EXTRA = "ns-3 is not installed: pip install -e '.[ns3]' (PyPI ns3 3.44)"


def ns3_network(experiment: Experiment, seed: int):
    """An :class:`network.ns3.Ns3Network` of the experiment; ConfigError where it does not fit."""
    spec = experiment.network
    if spec.kind not in PACKET_LEVEL or spec.mac != "dcf":
        raise ConfigError("network: the ns-3 backend runs kind: packet with mac: dcf (802.11b DCF)")
    loss = spec.loss
    lossy = loss.model != "none" and not (loss.model == "bernoulli" and loss.p == 0)
    try:
        from network.ns3 import Ns3Network
    except ImportError:
        raise ConfigError(EXTRA) from None
    d = spec.dcf
    try:
        return Ns3Network(positions(spec), spec.tx_range, spec.capacity, d.basic_rate, spec.queue_limit, d.cw_min, d.cw_max,
                          d.short_retry_limit, d.long_retry_limit, d.rts_threshold, seed, cs_range=spec.cs_range,
                          loss=(loss.model, loss.model_dump()) if lossy else None)
    except ImportError:
        raise ConfigError(EXTRA) from None
    except ValueError as e:
        raise ConfigError(f"network.capacity: {e}") from None


def check_routes(experiment: Experiment) -> None:
    """Every loop's flows routable on the experiment's topology (ConfigError naming the field)."""
    from network.topology import TopologyError

    spec = experiment.network
    topology = build_topology(spec)
    check_nodes(experiment, topology)
    for i, loop in enumerate(experiment.loops):
        for name, src, dst in ((f"{loop.name}/sensor", loop.plant.node, loop.controller.node),
                               (f"{loop.name}/control", loop.controller.node, loop.plant.node)):
            try:
                topology.route(src, dst, spec.routes.get(name))
            except TopologyError as e:
                raise ConfigError(f"{f'network.routes.{name}' if name in spec.routes else f'loops.{i}'}: {e}") from None


def ns3_network_study(experiment: Experiment, periods: list[float], duration: float | None = None) -> list[dict[str, Any]]:
    """:func:`cosim.federates.packet_network.network_study` on ns-3: the same rows."""
    from cosim.federates.sampling import loop_phase

    spec = experiment.network
    topology = build_topology(spec)
    check_nodes(experiment, topology)
    duration = duration or experiment.duration
    rows = []
    for T in periods:
        net = ns3_network(experiment, experiment.seed)
        try:
            flows = []
            for i, loop in enumerate(experiment.loops):
                phase = loop_phase(loop.sampling.phase, T, experiment.seed, i)
                for name, src, dst in ((f"{loop.name}/sensor", loop.plant.node, loop.controller.node),
                                       (f"{loop.name}/control", loop.controller.node, loop.plant.node)):
                    flow = net.add_flow(name, topology.route(src, dst, spec.routes.get(name)))
                    if phase:
                        net.send_at(0, flow, 0, spec.packet_size)  # t = 0, the loop's first instant
                    # the instants as a SamplingClock makes them: integer ns, T + φ then every T
                    start = to_ns(T) + to_ns(phase) if phase else 0
                    net.send_periodic(flow, start, to_ns(T), to_ns(duration), spec.packet_size, seq0=1 if phase else 0)
                    flows.append(flow)
            net.run(to_ns(duration))
            fates = net.fates()
            airtime = net.airtime(duration)
            in_network = net.in_network
        finally:
            net.close()
        delays = np.array([(at - sent) / 1e9 for _, _, sent, at, reason, *_ in fates if reason is None])
        per_flow = {f.index: {"delivered": [], "lost": 0} for f in flows}
        for index, _, sent, at, reason, *_ in fates:
            if reason is None:
                per_flow[index]["delivered"].append((at - sent) / 1e9)
            else:
                per_flow[index]["lost"] += 1
        sent = len(fates) + in_network
        lost = sum(v["lost"] for v in per_flow.values())
        rows.append({
            "period": T,
            "utilization": len(flows) * 8 * spec.packet_size / T / spec.capacity,
            "airtime": airtime,
            "delay_mean": float(delays.mean()) if delays.size else None,
            "delay_p95": float(np.percentile(delays, 95)) if delays.size else None,
            "delay_max": float(delays.max()) if delays.size else None,
            "loss": lost / sent if sent else None,
            "sent": sent,
            "delivered": int(delays.size),
            "in_network": in_network,
            "flows": {f.name: {"delay_mean": float(np.mean(v["delivered"])) if v["delivered"] else None,
                               "loss": v["lost"] / (len(v["delivered"]) + v["lost"]) if v["delivered"] or v["lost"] else None}
                      for f in flows for v in (per_flow[f.index],)},
        })
    return rows


class Ns3Federate(HeaderFederate):
    """ns-3 as the RTI's network federate, driven as :class:`~cosim.federates.network_federate.PacketFederate`
    drives the Python network: its request is the time of ns-3's next event; a grant runs
    ns-3 on through every event that would be its next grant anyway (:meth:`RTI.lookahead`),
    halting after each packet whose fate is settled — a delivery goes to the receiving endpoint
    stamped with its arrival (the receiver's request may move, and the lookahead with it), a
    drop is counted with its reason. A loop's packet enters ns-3 at its sampling instant.

    The cross-layer algorithm reads the same counters off ns-3's links (:class:`network.ns3.Ns3Link`:
    packets offered, hops delivered with their delays, MAC service time, the μ_f in the
    headers) and sets the prices they stamp; the header a packet carries through ns-3 — the
    sum of the prices of the hops it went through, μ_f, D_f, the echo — is per-packet state
    of the glue keyed by ns-3's packet uid, which every copy of the packet along its path
    keeps: no bytes on the air, as in the Python network."""

    kind = "ns3"

    def __init__(self, rti: RTI, experiment, on_packet: PacketHook | None = None) -> None:
        super().__init__(rti, on_packet)
        spec = experiment.network
        check_routes(experiment)
        self.topology = build_topology(spec)
        self.routes = spec.routes
        self.network = self.net = ns3_network(experiment, experiment.seed)
        self.net.topology = self.topology  # as the network is now (network events move it)
        self.packet_size = spec.packet_size
        self.capacity = spec.capacity
        self._flows: dict[int, Flow] = {}      # by ns-3 flow index
        self._packets: dict[int, Packet] = {}  # in ns-3, by the id ns-3 carries
        self._id = 0

    def add_flow(self, name: str, loop: str, src: str, dst: str, via: list[str] | None = None) -> Flow:
        flow = super().add_flow(name, loop, src, dst)
        ns3_flow = self.net.add_flow(name, self.topology.route(src, dst, via if via is not None else self.routes.get(name)))
        flow.path = ns3_flow.path
        flow.net_flow = ns3_flow
        self._flows[ns3_flow.index] = flow
        return flow

    events: list[dict] | None = None  # network.events as they happened, with the flows' losses by then

    def schedule_events(self, faults: list, detection: float, write=None) -> None:
        """network.events on ns-3: downs, ups and moves at their times (in ns-3's scheduler);
        ``detection`` s later routing takes the paths the Python network's routing would
        (shortest on the live graph, ties by node order; a given route kept while its links
        are up), and every node's static routes are rewritten. Logged as the Python network
        logs them (``PacketFederate.schedule_events``)."""
        import networkx as nx

        from network.topology import Topology

        positions, down = dict(self.topology.positions), set()
        base = self.topology
        # the rows keep the experiment's times [s]; ns-3 and the order get them in ns
        timeline = sorted([(to_ns(f.at), 0, i, f.at, f) for i, f in enumerate(faults)] +
                          [(to_ns(f.until), 0, i, f.until, None) for i, f in enumerate(faults) if f.until is not None] +
                          [(to_ns(f.at + detection), 1, i, f.at + detection, f) for i, f in enumerate(faults)
                           if f.kind in ("down", "up", "move")],
                          key=lambda x: x[:3])
        current = {flow.index: list(flow.path) for flow in self.flows}
        self.events, self._rows, self._write = [], [], write
        for at, reroute, i, t, f in timeline:
            if f is None:  # the end of a loss burst or of a rate change
                f = faults[i]
                row = ({"t": t, "kind": "loss end", "links": self._link_names(f.links)} if f.kind == "loss" else
                       {"t": t, "kind": "rate", "rate": self.capacity, "until": None})
                if f.kind == "rate":
                    self.net.rate_at(at, self.capacity)
                self._rows.append((at, row, None, None))
                continue
            if f.kind == "loss":
                self.net.burst_at(at, to_ns(f.until), list(f.links) if f.links is not None else None, f.loss_model)
                self._rows.append((at, {"t": t, "kind": "loss", "links": self._link_names(f.links), "until": f.until}, None, None))
                continue
            if f.kind == "rate":
                self.net.rate_at(at, f.rate)
                self._rows.append((at, {"t": t, "kind": "rate", "rate": f.rate, "until": f.until}, None, None))
                continue
            if not reroute:
                if f.kind == "down":
                    down.add(f.node)
                elif f.kind == "up":
                    down.discard(f.node)
                else:
                    positions[f.node] = tuple(f.position)
                self.net.at(at, f.kind, f.node, f.position)
                row = {"t": t, "kind": f.kind, "node": f.node}
                if f.kind == "move":
                    row["position"] = list(f.position)
                self._rows.append((at, row, None, (dict(positions), set(down))))
                continue
            g = Topology(positions, base.tx_range, base.cs_range).graph
            live = g.subgraph(n for n in g.nodes if n not in down)
            changed = {}
            for flow in self.flows:
                via = self.routes.get(flow.name)
                if via is not None:
                    path = list(via) if all(live.has_edge(a, b) for a, b in zip(via, via[1:])) else []
                else:
                    try:
                        path = min(nx.all_shortest_paths(live, flow.src, flow.dst), key=lambda p: [base.index[n] for n in p])
                    except (nx.NetworkXNoPath, nx.NodeNotFound):
                        path = []
                if path != current[flow.index]:
                    current[flow.index] = changed[flow] = path
            self.net.reroute_at(at, {flow.net_flow: path for flow, path in changed.items()})
            row = {"t": t, "kind": "reroute", "flows": {flow.name: path for flow, path in changed.items()},
                   "unreachable": sorted(flow.name for flow in self.flows if not current[flow.index])}
            self._rows.append((at, row, changed, None))

    def _link_names(self, links) -> list[str] | None:
        """A burst's links as the Python network names them (those of its topology), None: every link."""
        if links is None:
            return None
        graph = self.topology.graph
        return [f"{a}->{b}" for a, b in links if graph.has_edge(a, b)]

    def _events_due(self, now: int) -> None:
        """The logged events up to ``now`` [ns]: routes of the Python side follow, losses snapshot."""
        from network.topology import Topology

        while self._rows and self._rows[0][0] <= now:
            _, row, changed, state = self._rows.pop(0)
            t = row["t"]
            if state is not None:  # the Python mirror of the network (for the cross-layer's conflicts)
                positions, down = state
                base = self.net.topology
                self.net.topology = Topology(positions, base.tx_range, base.cs_range)
                for link in self.net.link_list:
                    link.up = self.net.topology.graph.has_edge(link.src, link.dst) and not {link.src, link.dst} & down
            for flow, path in (changed or {}).items():
                flow.net_flow.route = [self.net.link(a, b) for a, b in zip(path, path[1:])]
                flow.path = flow.net_flow.path = path
            for flow in self.flows:
                gaps = flow.net_flow.unreachable
                if changed is not None and not flow.net_flow.route and not (gaps and gaps[-1][1] == math.inf):
                    gaps.append([t, math.inf])
                elif flow.net_flow.route and gaps and gaps[-1][1] == math.inf:
                    gaps[-1][1] = t
            row = {**row, "lost": [f.lost for f in self.flows]}
            self.events.append(row)
            if self._write is not None:
                self._write(t, row)

    def next_event_time(self) -> Time | None:
        t = self.net.next_event_time() if self._packets else None
        due = self._rows[0][0] if self.events is not None and self._rows else None
        if t is None or (due is not None and due < t):
            t = due
        if t is None:
            return None  # nothing of ours in ns-3: its own events (none after the start) can wait
        now = self.rti.now
        return (t, 0) if t > now[0] else now

    def receive(self, packet: Packet, time: Time) -> None:
        flow = packet.flow
        flow.sent += 1
        self._stamp_echo(packet)
        self._id += 1
        self._packets[self._id] = packet
        if self.on_packet is not None:
            self.on_packet("send", time[0] / 1e9, flow.name, packet.seq, 0.0, "", "")
        self.net.send_at(time[0], flow.net_flow, self._id, self.packet_size, flow.mu)  # (ns-3's time: the grant's ns)

    def time_advance_grant(self, time: Time) -> None:
        while True:
            limit, inclusive = self.rti.lookahead()
            halted = self.net.run_ahead(limit, inclusive)  # ns-3's clock stays within the lookahead
            for index, ident, sent, at, reason, price, first_price in self.net.take_fates():
                packet = self._packets.pop(ident)
                flow = self._flows[index]
                if reason is None:
                    self._read_headers(packet, at / 1e9, price, first_price)
                    self._deliver(packet, (at, 0) if at > time[0] else time, at / 1e9, (at - sent) / 1e9)
                else:
                    flow.drop(reason)
                    if self.on_packet is not None:
                        self.on_packet("drop", at / 1e9, flow.name, packet.seq, 0.0, reason, "")
            if not halted:
                break
        if self.events is not None:
            self._events_due(time[0])
        now = self.net.now
        if now > time[0]:
            self.rti.ran_ahead((now, 0))

    @property
    def in_network(self) -> int:
        return len(self._packets)

    def summary(self, duration: float) -> dict:
        links = []
        for link in self.net.link_list:
            st = link.stats
            if st.sent:  # the fields of network.report.link_summary ns-3's counters give
                links.append({"name": link.name, "sent": st.sent, "delivered": st.delivered, "dropped": sum(st.dropped.values()),
                              "dropped_by_reason": dict(sorted(st.dropped.items())),
                              "delay_mean": st.delay_sum / st.delivered if st.delivered else None, "price": link.price})
        summary = {"mac": "dcf (ns-3)", "airtime": self.net.airtime(duration) if duration > 0 else None, "links": links,
                   "in_network": self.in_network}
        if self.events is not None:
            self._events_due(to_ns(duration))
            summary["events"] = self.events
        return summary

    def busy_airtime(self, now: float) -> float | None:
        return self.net.airtime(now) * now if now > 0 else 0.0

    def close(self) -> None:
        self.net.close()
