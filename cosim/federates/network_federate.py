"""The network as a federate: packets in from the loops' endpoints, out at their arrival time.

Two kinds, driven the same way by the RTI: :class:`ChannelFederate` wraps a simple
:class:`network.Channel` (``ideal``, ``fixed``), :class:`PacketFederate` the packet-level
wireless simulator (:class:`network.Network`, its own event kernel inside). A packet handed
over at logical time (t, phase) arrives at (t_arrival, 0), or at (t, phase) itself when
nothing delays it, so a zero-delay packet is still seen within the same sampling instant
(see :mod:`cosim.federates.rti`). Logical times are integer nanoseconds; what a delivery
records (its time and delay, in the trace and the flows' statistics) stays in float seconds,
as the network computed it. Conservation holds: every packet sent is delivered, dropped with a
reason, or still in the network.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from network import Channel
from network.clock import latest, to_ns
from network.links import CHANNEL_LOSS
from network.sketch import DelaySketch

from cosim.federates.rti import RTI, Time

# trace hook: (event, time, flow, seq, delay, reason, link)
PacketHook = Callable[[str, float, str, int, float, str, str], None]


class Packet:
    """One sample on the wire: the value (a plant output, a control, or a wave) and its header."""

    __slots__ = ("flow", "seq", "sent", "value", "period", "deadline", "echo_price", "echo_violation", "echo_time")

    def __init__(self, flow: "Flow", seq: int, sent: float, value: float, period: float = 0.0) -> None:
        self.flow, self.seq, self.sent, self.value, self.period = flow, seq, sent, value, period
        # header fields the sender's node echoes about the reverse flow (cross-layer algorithm)
        self.deadline = flow.requirement  # the flow's delay requirement D_f, stamped by its source
        self.echo_price: float | None = None
        self.echo_violation: float | None = None
        self.echo_time: float | None = None  # when the echoed violation was measured


@dataclass(eq=False)
class Flow:
    """An end-to-end flow f: one direction of one loop (paper Sec. III-B: F(h) = two flows)."""

    index: int
    name: str
    loop: str
    src: str
    dst: str
    receiver: int = -1  # RTI handle of the destination federate
    sent: int = 0
    delivered: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    delays: DelaySketch = field(default_factory=DelaySketch)  # end to end, of the delivered packets (bounded)
    path: list[str] = field(default_factory=list)
    # what the cross-layer algorithm learns from headers (packet network only)
    reverse: "Flow | None" = field(default=None, repr=False)  # the loop's flow in the other direction
    mu: float = 0.0                     # delay price μ_f, set by the source, stamped in headers
    price_at_dst: float | None = None   # path price Σν_l read from the last packet at the destination
    first_at_dst: float = 0.0           # the part of it its first hop stamped
    requirement: float = math.inf       # delay requirement D_f, set by the source (cross-layer algorithm)
    delay_at_dst: float | None = None   # end-to-end delay statistic d_f measured at the destination
    violation_at_dst: float | None = None  # how far it is from D_f (see measure_delays)
    violation_time: float = -1.0        # when both were last measured
    seq_at_dst: int = -1                # highest sequence number received (gaps: lost packets)
    price_echoed: float | None = None   # the path price beyond the first hop, and the violation with
    violation_echoed: float | None = None  # its time stamp, as the source learned them from the
    violation_echo_time: float = -1.0   # reverse flow's headers
    recent_delays: deque = field(default_factory=deque, repr=False)  # (arrival, delay) at the destination
    deadline_at_dst: float = math.inf   # D_f read from the newest packet's header

    @property
    def lost(self) -> int:
        return sum(self.dropped.values())

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1


class NetworkFederate:
    """What both kinds share: the flows and their end-to-end accounting."""

    name = "network"
    kind = "ideal"  # the experiment's network.kind (or "trace"), for the report

    def __init__(self, rti: RTI, on_packet: PacketHook | None = None) -> None:
        self.rti = rti
        self.flows: list[Flow] = []
        self.on_packet = on_packet

    def add_flow(self, name: str, loop: str, src: str, dst: str, via: list[str] | None = None) -> Flow:
        """A flow from ``src`` to ``dst`` (``via``: its route, where the network has routes)."""
        flow = Flow(len(self.flows), name, loop, src, dst, path=[src, dst])
        self.flows.append(flow)
        return flow

    def _deliver(self, packet: Packet, time: Time, at: float, delay: float) -> bool:
        """Count the packet delivered at ``at`` s (logical time ``time``), ``delay`` s after it
        was sent, and pass it on; True if that changed the receiver's request."""
        flow = packet.flow
        flow.delivered += 1
        flow.delays.add(delay)
        if self.on_packet is not None:
            self.on_packet("deliver", at, flow.name, packet.seq, delay, "", "")
        return self.rti.send(flow.receiver, packet, time)

    def summary(self, duration: float) -> dict:
        """Network-wide figures beyond the flows' (links, airtime); none for simple channels."""
        return {}

    def busy_airtime(self, now: float) -> float | None:
        """Time during [0, now] some frame was on the air (None: the network has no channel)."""
        return None

    def stats(self, duration: float) -> dict:
        """The counters the report is computed from, as written to ``/network/stats``."""
        return {"t": duration, "kind": self.kind, "flows": [flow_stats(f) for f in self.flows], **self.summary(duration)}


def flow_stats(flow: Flow) -> dict:
    d = flow.delays
    net_flow = getattr(flow, "net_flow", None)
    unreachable = getattr(net_flow, "unreachable", None)
    extra = {"unreachable": [[a, None if b == math.inf else b] for a, b in unreachable]} if unreachable else {}
    return {
        "name": flow.name, "loop": flow.loop, "src": flow.src, "dst": flow.dst, "path": list(flow.path),
        "sent": flow.sent, "delivered": flow.delivered, "dropped_by_reason": dict(sorted(flow.dropped.items())),
        "delay_sum": d.sum,                  # compensated (math.fsum by blocks)
        "delay_p95": d.quantile(0.95),       # within 0.1 % of numpy.percentile (network.sketch)
        "delay_max": d.max,
        **extra,  # [from, to] without a route (network.events; to null: until the end)
    }


class InFlightFederate(NetworkFederate):
    """A network that decides each packet's fate when it is sent: the delivered ones wait in
    a heap ordered by (logical arrival time, order) until their grant."""

    def __init__(self, rti: RTI, on_packet: PacketHook | None = None) -> None:
        super().__init__(rti, on_packet)
        self._in_flight: list[tuple[Time, int, Packet, float, float]] = []

    def next_event_time(self) -> Time | None:
        return self._in_flight[0][0] if self._in_flight else None

    def _arrives(self, packet: Packet, arrival: int, order: int, time: Time, at: float, delay: float) -> None:
        """``packet`` arrives at ``arrival`` ns (within the current instant if not later): at
        ``at`` s, ``delay`` s after it was sent."""
        heapq.heappush(self._in_flight, (time if arrival <= time[0] else (arrival, 0), order, packet, at, delay))

    def time_advance_grant(self, time: Time) -> None:
        queue = self._in_flight
        while queue and queue[0][0] <= time:
            _, _, packet, at, delay = heapq.heappop(queue)
            self._deliver(packet, time, at, delay)

    @property
    def in_flight(self) -> int:
        return len(self._in_flight)


class ChannelFederate(InFlightFederate):
    """``ideal`` or ``fixed``: each packet's fate is decided when it is sent."""

    def __init__(self, rti: RTI, channel: Channel, on_packet: PacketHook | None = None) -> None:
        super().__init__(rti, on_packet)
        self.channel = channel
        self._seq = 0

    def receive(self, packet: Packet, time: Time) -> None:
        flow = packet.flow
        flow.sent += 1
        arrival = self.channel.transmit(time[0], flow.index)
        if arrival is None:
            flow.drop(CHANNEL_LOSS)
            if self.on_packet is not None:
                self.on_packet("drop", time[0] / 1e9, flow.name, packet.seq, 0.0, CHANNEL_LOSS, "")
            return
        if self.on_packet is not None:
            self.on_packet("send", time[0] / 1e9, flow.name, packet.seq, 0.0, "", "")
        self._seq += 1
        self._arrives(packet, arrival, self._seq, time, arrival / 1e9, (arrival - time[0]) / 1e9)


class HeaderFederate(NetworkFederate):
    """A packet network whose headers carry the cross-layer algorithm's fields: a hop's
    price added as the frame goes through (the network does that), the source's μ_f and
    D_f, and what a node echoes about the reverse flow — and, at each destination, what it
    measures of its flow (:meth:`measure_delays`). The Python network and ns-3 share it."""

    delay_quantile: float | None = None  # the destinations measure this quantile of the delay instead of its mean

    def measure_delays(self, now: float, window: float) -> None:
        """Each destination's view of its flow over the last ``window`` s, stamped ``now``:
        d_f, the ``delay_quantile`` of the delays of the packets that arrived in the window
        (a lost packet — a gap in the sequence numbers — counts as a delay beyond any bound)
        or, with ``delay_quantile`` None, their mean (eq. 21); and the violation d_f / D_f
        echoed to the source for its delay price, D_f as the newest header carried it."""
        q = self.delay_quantile
        for flow in self.flows:
            recent = flow.recent_delays
            while recent and recent[0][0] <= now - window:
                recent.popleft()
            if not recent:
                continue
            if q is None:
                finite = [x for _, x in recent if x != math.inf]
                if not finite:
                    continue
                flow.delay_at_dst = sum(finite) / len(finite)
            else:
                d = sorted(x for _, x in recent)
                flow.delay_at_dst = d[min(len(d) - 1, int(math.ceil(q * len(d))) - 1)]  # the empirical q-quantile
            flow.violation_at_dst = flow.delay_at_dst / flow.deadline_at_dst
            flow.violation_time = now

    def _stamp_echo(self, packet: Packet) -> None:
        """The sending node is the reverse flow's destination: it echoes what it saw there
        (the path price beyond the first hop, which the source knows itself, and the
        measured delay violation with its time stamp)."""
        reverse = packet.flow.reverse
        if reverse is not None and reverse.price_at_dst is not None:
            packet.echo_price = reverse.price_at_dst - reverse.first_at_dst
            packet.echo_violation, packet.echo_time = reverse.violation_at_dst, reverse.violation_time

    def _read_headers(self, packet: Packet, now: float, price: float, first_price: float) -> None:
        """The destination reads a delivered packet: the path price Σν_l (and its first
        hop's part), its delay (a gap in the sequence numbers: lost packets), D_f, and the
        echo about the reverse flow for that flow's source."""
        flow = packet.flow
        flow.price_at_dst, flow.first_at_dst = price, first_price
        missing = packet.seq - flow.seq_at_dst - 1
        if missing > 0:  # lost packets: delays beyond any bound
            flow.recent_delays.extend([(now, math.inf)] * min(missing, 1000))
        flow.recent_delays.append((now, now - packet.sent))
        flow.deadline_at_dst = packet.deadline
        if packet.seq > flow.seq_at_dst:
            flow.seq_at_dst = packet.seq
        reverse = flow.reverse
        if reverse is not None and packet.echo_price is not None:
            reverse.price_echoed = packet.echo_price
            reverse.violation_echoed, reverse.violation_echo_time = packet.echo_violation, packet.echo_time


class PacketFederate(HeaderFederate):
    """The packet-level wireless network (:class:`network.Network`) as a federate.

    Its next event is the next event of its own kernel; a grant at t runs that kernel
    through t and on through every later event that would have been its next grant anyway
    (:meth:`cosim.federates.rti.RTI.lookahead`), and every packet that reached its destination goes
    to the receiving endpoint stamped with the grant its arrival event would have had.
    Packets from the endpoints are sent into the network at their grant time.

    The kernel's clock is float seconds; a kernel event at t belongs to logical time
    ``to_ns(t)`` (:mod:`network.clock`), so "through n" is through ``latest(n)``. A packet
    whose MAC airtimes add up to a sampling instant ends an ulp either side of it; rounded,
    it is at the instant, and the network (joined first) delivers it before the endpoints act.
    """

    kind = "packet"

    def __init__(self, rti: RTI, network, packet_size: int, on_packet: PacketHook | None = None) -> None:
        super().__init__(rti, on_packet)
        self.network = network
        self.packet_size = packet_size
        self._grant: Time = (0, 0)
        network.on_deliver = self._delivered
        network.on_drop = self._dropped
        network.on_event = self._event if on_packet is not None else None

    def add_flow(self, name: str, loop: str, src: str, dst: str, via: list[str] | None = None) -> Flow:
        flow = super().add_flow(name, loop, src, dst)
        net_flow = self.network.add_flow(name, src, dst, via)
        net_flow.tag = flow
        flow.net_flow = net_flow
        flow.path = net_flow.path
        return flow

    def next_event_time(self) -> Time | None:
        t = self.network.next_event_time()
        if t is None:
            return None
        n = to_ns(t)
        now = self.rti.now
        return (n, 0) if n > now[0] else now

    def receive(self, packet: Packet, time: Time) -> None:
        packet.flow.sent += 1
        self._stamp_echo(packet)
        flow = packet.flow
        self.network.send(flow.net_flow, self.packet_size, packet, now=time[0] / 1e9, seq=packet.seq, mu=flow.mu)

    def time_advance_grant(self, time: Time) -> None:
        self._grant = time
        n = time[0]
        sim = self.network.sim
        self.network.run(n / 1e9)  # the clock at the instant: a packet sent in it enters at t as the endpoints stamp it
        edge = latest(n)
        while True:  # and the events after it that round to it: all of logical time n is this grant's
            sim.run_ahead(edge, True)
            if not sim.halted:
                break
        # then every later event of the network's kernel that would be its next grant anyway
        # (RTI.lookahead): one grant instead of one per MAC event, the same order of events
        limit, inclusive = self.rti.lookahead()
        sim.run_ahead(latest(limit if inclusive else limit - 1), True)
        reached = to_ns(sim.now)
        if reached > n:
            self.rti.ran_ahead((reached, 0))

    def _delivered(self, net_packet, now: float) -> None:
        packet = net_packet.payload
        self._read_headers(packet, now, net_packet.price, net_packet.first_price)
        grant = self._grant
        n = to_ns(now)
        if n != grant[0]:  # run ahead: the grant this event would have had
            grant = (n, 0)
        if self._deliver(packet, grant, now, now - packet.sent):  # the receiver's request moved: RTI.lookahead may have shrunk
            self.network.sim.halted = True

    def _dropped(self, net_packet, link, reason) -> None:
        net_packet.flow.tag.drop(reason)

    def _event(self, event, now, net_packet, link, reason) -> None:
        flow = net_packet.flow.tag
        delay = now - net_packet.created if event == "receive" else 0.0
        self.on_packet(event, now, flow.name, net_packet.seq, delay, reason, link.name if link is not None else "")

    @property
    def in_flight(self) -> int:
        return self.network.in_network()

    def busy_airtime(self, now: float) -> float | None:
        mac = self.network.mac
        return mac.airtime_fraction(now) * now if hasattr(mac, "airtime_fraction") else mac.airtime

    events: list[dict] | None = None  # network.events as they happened, with the flows' losses by then

    def schedule_events(self, faults: list, detection: float, write=None) -> None:
        """Put the experiment's network events on the network's kernel; each change (and each
        rerouting) is logged with every flow's packets lost by then, and written by ``write``."""
        from network.faults import schedule

        self.events = []

        def on_event(t: float, kind: str, detail: dict) -> None:
            row = {"t": t, "kind": kind, **detail, "lost": [f.lost for f in self.flows]}
            self.events.append(row)
            if write is not None:
                write(t, row)

        schedule(self.network, faults, detection, on_event)

    def summary(self, duration: float) -> dict:
        from network.report import network_summary

        summary = network_summary(self.network, duration)
        if self.events is not None:
            summary["events"] = self.events
        return summary
