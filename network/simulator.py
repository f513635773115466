"""The packet-level wireless network: topology + routes + per-link queues + a MAC + loss.

Packets of a flow enter the interface queue of the first link of the flow's route; the MAC
takes them from the queues, transmits, and reports each hop as done (the packet moves to
the next link's queue, or is delivered at the destination) or dropped with a reason.
Every packet sent is, at any time, delivered, dropped, or in some queue / on the air:
:meth:`Network.in_network` counts the last, and the tests check the sum.

A MAC is any class with ``MAC(network, **options)`` and ``enqueued(link)`` (called when a
packet was added to ``link.queue``); it schedules its own events on ``network.sim``.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable

import numpy as np

from .events import Simulator
from .links import LINK_DOWN, NO_ROUTE, QUEUE_FULL, Flow, Link, LossModel, Packet
from .topology import Topology, TopologyError

# trace hook: (event, time, packet, link, reason) with event in enqueue/transmit/receive/drop/deliver
EventHook = Callable[[str, float, Packet, "Link | None", str], None]


class Network:
    def __init__(
        self,
        topology: Topology,
        mac: str = "dcf",
        mac_options: dict[str, Any] | None = None,
        queue_limit: int = 50,
        loss: Callable[[Link], LossModel] | None = None,
        rng: np.random.Generator | None = None,
        on_event: EventHook | None = None,
        on_deliver: Callable[[Packet, float], None] | None = None,
        on_drop: Callable[[Packet, "Link | None", str], None] | None = None,
    ) -> None:
        self.topology = topology
        self.sim = Simulator()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.on_event = on_event
        self.on_deliver = on_deliver
        self.on_drop = on_drop   # (packet, link, reason): the one event an owner must count without a trace
        self.links: dict[tuple[str, str], Link] = {}
        self.link_list: list[Link] = []
        self.links_from: dict[str, list[Link]] = {n: [] for n in topology.nodes}
        self._queue_limit, self._loss = queue_limit, loss
        for u, v in topology.links():
            self._add_link(u, v)
        self.down: set[str] = set()  # nodes whose radio is off (network.faults)
        self._routes: dict[tuple[str, str], list[Link] | None] = {}  # live shortest paths, since the last reroute
        self.flows: list[Flow] = []
        self.mac = make_mac(mac, self, **(mac_options or {}))
        # a packet's MAC service starts when it reaches the head of its server's FIFO: the
        # node's (DCF: one interface queue per node, as ns-2) or the link's (max-weight)
        self._per_node = getattr(self.mac, "per_node_fifo", False)
        self._free_since: dict = {}  # server → when its last packet left service

    # ------------------------------------------------------------------ flows

    def add_flow(self, name: str, src: str, dst: str, via: Iterable[str] | None = None, strict: bool = True) -> Flow:
        """A flow along ``via`` or the shortest path; TopologyError names the nodes if none.

        With ``strict=False`` an unroutable flow is kept with an empty route and every
        packet sent on it is dropped with reason ``no route`` (for studies of random
        topologies where some pairs are disconnected).
        """
        if src == dst:
            raise TopologyError(f"flow {name!r}: source and destination are the same node {src!r}")
        try:
            path = self.topology.route(src, dst, via)
        except TopologyError:
            if strict or via is not None or src not in self.topology.index or dst not in self.topology.index:
                raise
            path = []
        flow = Flow(len(self.flows), name, src, dst, path, [self.links[(a, b)] for a, b in zip(path, path[1:])],
                    via=list(via) if via is not None else None)
        self.flows.append(flow)
        return flow

    def _add_link(self, u: str, v: str) -> Link:
        self.links[(u, v)] = link = Link(len(self.link_list), u, v, self._queue_limit)
        if self._loss is not None:
            link.loss = self._loss(link)
        self.link_list.append(link)
        self.links_from[u].append(link)
        return link

    def send(self, flow: Flow, size: int, payload: Any = None, now: float | None = None, seq: int | None = None,
             mu: float = 0.0) -> Packet:
        """Hand a packet to the network at its source (``now`` ≥ the network's clock).

        ``mu`` is the flow's delay price μ_f, carried in the header for the links to read.
        """
        if now is not None and now > self.sim.now:
            self.sim.now = now  # conservative synchronisation: nothing is pending before `now`
        stats = flow.stats
        packet = Packet(flow, stats.sent if seq is None else seq, size, self.sim.now, payload, mu)
        stats.sent += 1
        if not flow.route:
            self._drop(None, packet, NO_ROUTE)
            return packet
        self._enqueue(flow.route[0], packet)
        return packet

    # ------------------------------------------------------------------ MAC callbacks

    def _enqueue(self, link: Link, packet: Packet) -> None:
        now = self.sim.now
        link.stats.sent += 1
        packet.enqueued = now
        packet.retries = 0
        link.mu_seen[packet.flow.index] = packet.mu
        if not link.up and link.src in self.down:  # its node's radio is off
            self._drop(link, packet, LINK_DOWN)
            return
        if not link.queue.push(packet, now):
            self._drop(link, packet, QUEUE_FULL)
            return
        link.occupy(now)
        if self.on_event is not None:
            self.on_event("enqueue", now, packet, link, "")
        self.mac.enqueued(link)

    def transmitting(self, link: Link, packet: Packet) -> None:
        """The MAC starts a transmission attempt of ``packet`` on ``link`` (for the trace)."""
        if self.on_event is not None:
            self.on_event("transmit", self.sim.now, packet, link, "")

    def hop_done(self, link: Link, packet: Packet) -> None:
        """The MAC delivered ``packet`` (already popped from ``link.queue``) to ``link.dst``."""
        now = self.sim.now
        link.stats.deliver(now - packet.enqueued)
        self._served(link, packet, now)
        # the header accumulates ν_l along the route, stamped as the frame goes through (a
        # price stamped at enqueue would be as old as the packet's queueing delay)
        packet.price += link.price
        if packet.hop == 0:
            packet.first_price = link.price
        link.release(now)
        if self.on_event is not None:
            self.on_event("receive", now, packet, link, "")
        packet.hop += 1
        flow = packet.flow
        if packet.hop < len(packet.route):
            if packet.route is not flow.route:  # routes changed since it left: this relay forwards on its own
                route = self.route_from(link.dst, flow)
                if route is None:
                    self._drop(None, packet, NO_ROUTE)
                    return
                packet.route, packet.hop = route, 0
            self._enqueue(packet.route[packet.hop], packet)
            return
        flow.stats.deliver(now - packet.created)
        if self.on_deliver is not None:
            self.on_deliver(packet, now)

    def hop_dropped(self, link: Link, packet: Packet, reason: str) -> None:
        """The MAC gave up on ``packet`` (already popped from ``link.queue``)."""
        self._served(link, packet, self.sim.now)
        link.release(self.sim.now)
        self._drop(link, packet, reason)

    def _served(self, link: Link, packet: Packet, now: float) -> None:
        """Account the MAC service time of ``packet``: from when it reached the head of its
        server's FIFO (it arrived, or the packet before it left) to now."""
        server = link.src if self._per_node else link
        start = self._free_since.get(server, 0.0)
        if packet.enqueued > start:
            start = packet.enqueued
        self._free_since[server] = now
        link.service_time += now - start

    def queue_dropped(self, link: Link, packet: Packet, reason: str) -> None:
        """The MAC removed ``packet`` from ``link.queue`` without serving it (its link went down)."""
        link.release(self.sim.now)
        self._drop(link, packet, reason)

    # ------------------------------------------------------------------ a changing network (network.faults)

    def live_graph(self):
        """The link graph now: the topology's links between nodes that are up."""
        return self.topology.graph.subgraph(n for n in self.topology.nodes if n not in self.down)

    def route_from(self, node: str, flow: Flow) -> list[Link] | None:
        """The links from ``node`` to the flow's destination as routing has them now: the
        flow's route from there if it passes ``node``, else a shortest live path (None: none)."""
        for i, link in enumerate(flow.route):
            if link.src == node:
                return flow.route[i:]
        key = (node, flow.dst)
        if key not in self._routes:
            try:
                path = self._shortest(node, flow.dst)
                self._routes[key] = [self.links[(a, b)] for a, b in zip(path, path[1:])]
            except TopologyError:
                self._routes[key] = None
        return self._routes[key]

    def _shortest(self, src: str, dst: str) -> list[str]:
        import networkx as nx

        if src in self.down or dst in self.down:
            raise TopologyError(f"{src!r} or {dst!r} is down")
        g, index = self.live_graph(), self.topology.index
        try:
            return min(nx.all_shortest_paths(g, src, dst), key=lambda p: [index[n] for n in p])
        except nx.NetworkXNoPath:
            raise TopologyError(f"no route from {src!r} to {dst!r}") from None

    def reroute(self) -> list[Flow]:
        """Routing catches up with the network (after its detection delay): every flow's route
        recomputed on the live graph (a given ``via`` kept while all its links are up), packets
        queued on links that are down dropped ``link down``; the flows whose route changed."""
        now = self.sim.now
        self._routes.clear()
        changed = []
        for flow in self.flows:
            if flow.via is not None:
                route = [self.links.get((a, b)) for a, b in zip(flow.via, flow.via[1:])]
                route = route if all(l is not None and l.up for l in route) else []
            else:
                try:
                    path = self._shortest(flow.src, flow.dst)
                    route = [self.links[(a, b)] for a, b in zip(path, path[1:])]
                except TopologyError:
                    route = []
            if route != flow.route:
                flow.route = route
                flow.path = [flow.src] + [l.dst for l in route] if route else []
                changed.append(flow)
            if not route and not (flow.unreachable and flow.unreachable[-1][1] == float("inf")):
                flow.unreachable.append([now, float("inf")])
            elif route and flow.unreachable and flow.unreachable[-1][1] == float("inf"):
                flow.unreachable[-1][1] = now
        for link in self.link_list:
            if not link.up:
                self.mac.drop_queued(link, LINK_DOWN)
        return changed

    def _links_changed(self) -> None:
        """Which links are up after a node went down or up or moved; the MAC rewires."""
        g = self.topology.graph
        for u, v in g.edges:
            if (u, v) not in self.links:
                self._add_link(u, v)
        for link in self.link_list:
            link.up = g.has_edge(link.src, link.dst) and link.src not in self.down and link.dst not in self.down
        self.mac.topology_changed()

    def node_down(self, node: str) -> None:
        """``node``'s radio goes off: it neither sends nor receives; what it had queued is dropped."""
        self.down.add(node)
        self._links_changed()
        for link in self.links_from[node]:
            self.mac.drop_queued(link, LINK_DOWN)

    def node_up(self, node: str) -> None:
        self.down.discard(node)
        self._links_changed()

    def move(self, node: str, position: tuple[float, float]) -> None:
        """``node`` is at ``position`` from now on: links, who hears whom and conflicts follow."""
        positions = dict(self.topology.positions)
        positions[node] = (float(position[0]), float(position[1]))
        self.topology = Topology(positions, self.topology.tx_range, self.topology.cs_range)
        self._links_changed()

    def set_data_rate(self, rate: float) -> None:
        self.mac.set_data_rate(rate)

    def _drop(self, link: Link | None, packet: Packet, reason: str) -> None:
        if link is not None:
            link.stats.drop(reason)
        packet.flow.stats.drop(reason)
        if self.on_drop is not None:
            self.on_drop(packet, link, reason)
        if self.on_event is not None:
            self.on_event("drop", self.sim.now, packet, link, reason)

    # ------------------------------------------------------------------ running and accounting

    def next_event_time(self) -> float | None:
        return self.sim.peek()

    def run(self, until: float) -> None:
        self.sim.run(until)

    def queued(self, link: Link) -> int:
        """Packets on ``link`` now: in its queue or in the MAC's service on it (per hop:
        sent = delivered + dropped + queued)."""
        return len(link.queue) + sum(1 for p in self.mac.in_service() if p.hop < len(p.route) and p.route[p.hop] is link)

    def in_network(self, flow: Flow | None = None) -> int:
        """Packets queued or on the air (of ``flow``, or all)."""
        n = sum(1 for link in self.link_list for p in link.queue._q if flow is None or p.flow is flow)
        return n + sum(1 for p in self.mac.in_service() if flow is None or p.flow is flow)


def make_mac(kind: str, network: Network, **options: Any):
    if kind == "dcf":
        from .dcf import DCF

        return DCF(network, **options)
    if kind == "maxweight":
        from .maxweight import MaxWeight

        return MaxWeight(network, **options)
    raise ValueError(f"unknown MAC {kind!r} (expected 'dcf' or 'maxweight')")
