"""MAC ``maxweight``: slotted max-weight scheduling over the conflict graph (paper eq. 31).

Each slot activates a maximum-weight independent set of the conflict graph: the links that
may transmit together without interfering (protocol model, :mod:`network.conflict`). The
weight of a link with a packet to send is its backlog (packets queued, the classic
Tassiulas–Ephremides max-weight rule, throughput-optimal over the capacity region Λ) or
its congestion price (``weights: price``; ``link.nu``, set by the cross-layer algorithm: the
sum of the ν_k of its conflict neighbourhood, the clique price), which makes the schedule the
maximiser ĉ* = argmax_{ĉ∈Λ} Σ ν_l ĉ_l of eq. 31.

Slots are synchronised across the network while any link is backlogged; an idle network
starts a slot at the first arrival (so one link alone is an M/D/1 server). A slot lasts
one data frame: PLCP preamble and header, MAC header and payload at the data rate. There is
no contention and no ACK airtime — the schedule is collision-free by construction — but a
transmission can still be lost to the channel (the link's loss model); it is then retried
in a later slot, up to ``retry_limit`` retries, and dropped with reason ``channel loss``.
"""

from __future__ import annotations

from typing import Iterable

from .conflict import conflict_graph
from .links import CHANNEL_LOSS, RETRY_LIMIT, Link, Packet
from .maxweight_sets import MaxWeightScheduler
from .phy80211 import DATA_RATE, SHORT_RETRY_LIMIT, Timing


class MaxWeight:
    def __init__(self, network, weights: str = "backlog", slot: float | None = None, packet_size: int = 260,
                 data_rate: float = DATA_RATE, retry_limit: int = SHORT_RETRY_LIMIT) -> None:
        if weights not in ("backlog", "price"):
            raise ValueError(f"maxweight weights must be 'backlog' or 'price', got {weights!r}")
        self.net = network
        self.sim = network.sim
        self.weights = weights
        self.slot = slot if slot is not None else Timing(packet_size, data_rate).data
        self._fixed_slot, self.packet_size, self.data_rate = slot is not None, packet_size, data_rate
        self.retry_limit = retry_limit
        self.topology_changed()
        self.retry: dict[Link, Packet] = {}     # a lost packet waits here for its link's next slot
        self.on_air: list[tuple[Link, Packet]] = []
        self.busy = False
        self.slots = 0
        self.airtime = 0.0

    def topology_changed(self) -> None:
        """The conflict graph of the links that are up now (network.faults): a schedule over them."""
        net = self.net
        topo = net.topology
        up = [l for l in net.link_list if l.up]
        self.conflict = conflict_graph([(l.src, l.dst) for l in up], topo.positions, topo.cs_range)
        self.scheduler = MaxWeightScheduler(self.conflict)
        self.by_key = {(l.src, l.dst): l for l in up}
        self.links = [self.by_key[k] for k in self.scheduler.links]  # conflict-graph order
        self._memo: dict[tuple, list[Link]] = {}

    def drop_queued(self, link: Link, reason: str) -> None:
        """Routing gave up on ``link``: its queued packets, and one waiting for a retry, are dropped."""
        now = self.net.sim.now
        packet = self.retry.pop(link, None)
        if packet is not None:
            self.net.hop_dropped(link, packet, reason)
        while len(link.queue):
            self.net.queue_dropped(link, link.queue.pop(now), reason)

    def set_data_rate(self, rate: float) -> None:
        self.data_rate = rate
        if not self._fixed_slot:
            self.slot = Timing(self.packet_size, rate).data

    def enqueued(self, link: Link) -> None:
        if not self.busy:
            self._start_slot()

    def in_service(self) -> Iterable[Packet]:
        return [p for _, p in self.on_air] + list(self.retry.values())

    def _weights(self) -> list[float]:
        """w_l per link in conflict-graph order: backlog, or price ν_l of backlogged links."""
        retry = self.retry
        backlog = [len(l.queue) + (l in retry) for l in self.links]
        if self.weights == "backlog":
            return backlog
        # backlog breaks ties (and lets traffic through while all prices are still zero)
        return [l.nu + 1e-9 * b if b else 0 for l, b in zip(self.links, backlog)]

    def _start_slot(self) -> None:
        w = self._weights()
        if not any(w):
            self.busy = False
            return
        self.busy = True
        self.slots += 1
        now = self.sim.now
        net = self.net
        key = tuple(w)
        chosen = self._memo.get(key)
        if chosen is None:  # periodic traffic revisits the same backlog vectors: remember them
            # in the links' order, not the set's: a frozenset of name pairs iterates in an
            # order that depends on PYTHONHASHSEED, and so would the trace's same-time events
            chosen = self._memo[key] = sorted((self.by_key[k] for k in self.scheduler.select(w)), key=lambda l: l.index)
            if len(self._memo) > 65536:
                self._memo.clear()
        for link in chosen:
            packet = self.retry.pop(link, None) or link.queue.pop(now)
            self.on_air.append((link, packet))
            link.attempts += 1
            link.busy_time += self.slot
            net.transmitting(link, packet)
        self.airtime += self.slot
        self.sim.after(self.slot, self._end_slot)

    def _end_slot(self) -> None:
        done, self.on_air = self.on_air, []
        net = self.net
        for link, packet in done:
            if not link.up or link.loss.lost():  # (a link whose node went down or away: nobody received it)
                packet.retries += 1
                if packet.retries > self.retry_limit:
                    net.hop_dropped(link, packet, CHANNEL_LOSS if link.up else RETRY_LIMIT)
                else:
                    self.retry[link] = packet
            else:
                net.hop_done(link, packet)
        self._start_slot()
