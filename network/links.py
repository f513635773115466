"""Packets, flows, links with their drop-tail interface queues, and per-transmission loss.

Every packet that enters the network ends in exactly one of: delivered, dropped (with a
reason from :data:`DROP_REASONS`), or still queued / in transmission. The accounting here
is what the conservation tests check.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .sketch import DelaySketch

QUEUE_FULL, RETRY_LIMIT, CHANNEL_LOSS, NO_ROUTE = "queue full", "retry limit", "channel loss", "no route"
LINK_DOWN = "link down"  # queued on a link whose node went down or out of range (network.faults)
DROP_REASONS = (QUEUE_FULL, RETRY_LIMIT, CHANNEL_LOSS, NO_ROUTE, LINK_DOWN)


class Packet:
    """A network packet: ``size`` payload bytes of ``flow``, carrying an opaque ``payload``."""

    __slots__ = ("flow", "seq", "size", "created", "payload", "route", "hop", "enqueued", "retries", "price", "first_price",
                 "mu")

    def __init__(self, flow: "Flow", seq: int, size: int, created: float, payload: Any = None, mu: float = 0.0) -> None:
        self.flow, self.seq, self.size, self.created, self.payload = flow, seq, size, created, payload
        self.route = flow.route  # the links it follows: its flow's route when sent, or a relay's (network.faults)
        self.hop = 0          # index of the link of ``route`` being traversed
        self.enqueued = 0.0   # when it entered the current link's queue
        self.retries = 0
        # header fields of the cross-layer algorithm: the sum of the congestion prices ν_l
        # of the links crossed so far, and the flow's delay price μ_f stamped by its source
        self.price = 0.0
        self.first_price = 0.0  # the part of ``price`` the first hop stamped
        self.mu = mu


class Stats:
    """Counters shared by flows and links; the delays of the delivered packets in a
    :class:`~network.sketch.DelaySketch` (bounded memory, quantiles within 0.1 %)."""

    __slots__ = ("sent", "delivered", "dropped", "delay_sum", "delay_max", "delays")

    def __init__(self) -> None:
        self.sent = 0
        self.delivered = 0
        self.dropped: dict[str, int] = {}
        self.delay_sum = 0.0     # running sum, what the cross-layer algorithm differences
        self.delay_max = 0.0
        self.delays = DelaySketch()

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def deliver(self, delay: float) -> None:
        self.delivered += 1
        self.delay_sum += delay
        self.delays.add(delay)
        if delay > self.delay_max:
            self.delay_max = delay

    @property
    def lost(self) -> int:
        return sum(self.dropped.values())


@dataclass(eq=False)
class Flow:
    """An end-to-end flow f with its fixed route L(f) (a list of :class:`Link`)."""

    index: int
    name: str
    src: str
    dst: str
    path: list[str]
    route: list["Link"] = field(default_factory=list)
    stats: Stats = field(default_factory=Stats)
    tag: Any = None  # owner's data (the co-simulation's flow)
    via: list[str] | None = None  # the route it was given (None: shortest paths, recomputed when the network changes)
    unreachable: list[list[float]] = field(default_factory=list)  # [from, to] with no route (to: inf while it lasts)


class LossModel:
    """Decides per transmission whether the receiver gets the frame."""

    def lost(self) -> bool:
        return False


class Bernoulli(LossModel):
    """Each transmission lost independently with probability ``p``."""

    BLOCK = 4096

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        self.p, self._rng = p, rng
        self._u, self._i = rng.random(self.BLOCK), 0

    def lost(self) -> bool:
        if self._i == self.BLOCK:
            self._u, self._i = self._rng.random(self.BLOCK), 0
        x = self._u[self._i]
        self._i += 1
        return bool(x < self.p)  # (a Python bool, as annotated: the compiled DCF checks it)


class GilbertElliott(LossModel):
    """Two-state Markov (Gilbert–Elliott) bursts, stepped once per transmission.

    Good → Bad with probability ``p_gb``, Bad → Good with ``p_bg``; a transmission is lost
    with probability ``loss_good`` in Good and ``loss_bad`` in Bad. Stationary loss rate
    π_B·loss_bad + π_G·loss_good with π_B = p_gb / (p_gb + p_bg); mean burst 1/p_bg.
    """

    def __init__(self, p_gb: float, p_bg: float, loss_good: float, loss_bad: float, rng: np.random.Generator) -> None:
        self.p_gb, self.p_bg, self.loss_good, self.loss_bad = p_gb, p_bg, loss_good, loss_bad
        self._rng = rng
        self.bad = rng.random() < self.stationary_bad
        self._u, self._i = rng.random(2 * Bernoulli.BLOCK), 0

    @property
    def stationary_bad(self) -> float:
        s = self.p_gb + self.p_bg
        return self.p_gb / s if s > 0 else 0.0

    @property
    def mean_loss(self) -> float:
        pb = self.stationary_bad
        return pb * self.loss_bad + (1 - pb) * self.loss_good

    def lost(self) -> bool:
        if self._i >= len(self._u):
            self._u, self._i = self._rng.random(2 * Bernoulli.BLOCK), 0
        u1, u2 = self._u[self._i], self._u[self._i + 1]
        self._i += 2
        self.bad = (u1 >= self.p_bg) if self.bad else (u1 < self.p_gb)
        return bool(u2 < (self.loss_bad if self.bad else self.loss_good))


class DropTailQueue:
    """FIFO of bounded length; an arrival to a full queue is dropped (ns-2 DropTail, 50)."""

    __slots__ = ("limit", "_q", "max_len", "_area", "_t")

    def __init__(self, limit: int = 50) -> None:
        self.limit = limit
        self._q: deque[Packet] = deque()
        self.max_len = 0
        self._area = 0.0  # ∫ length dt, for the time-average
        self._t = 0.0

    def __len__(self) -> int:
        return len(self._q)

    def _account(self, now: float) -> None:
        self._area += len(self._q) * (now - self._t)
        self._t = now

    def push(self, packet: Packet, now: float) -> bool:
        if len(self._q) >= self.limit:
            return False
        self._account(now)
        self._q.append(packet)
        if len(self._q) > self.max_len:
            self.max_len = len(self._q)
        return True

    def head(self) -> Packet | None:
        return self._q[0] if self._q else None

    def pop(self, now: float) -> Packet:
        self._account(now)
        return self._q.popleft()

    def mean_len(self, now: float) -> float:
        self._account(now)
        return self._area / now if now > 0 else 0.0


class Link:
    """A directed wireless link l = (src, dst) with its interface queue and loss model."""

    def __init__(self, index: int, src: str, dst: str, queue_limit: int = 50, loss: LossModel | None = None) -> None:
        self.index, self.src, self.dst = index, src, dst
        self.up = True           # both nodes up and within range (network.faults)
        self.queue = DropTailQueue(queue_limit)
        self.loss = loss or LossModel()
        self.stats = Stats()     # per hop: sent = enqueued packets, delivered = hops completed
        self.busy_time = 0.0     # airtime of this link's transmissions (data frames and retries)
        self.attempts = 0        # transmission attempts
        self.price = 0.0         # the price it stamps into headers (set by the cross-layer algorithm)
        self.nu = 0.0            # its congestion price ν_l, what a max-weight schedule weighs (eq. 31)
        # what the interface queue measures for the cross-layer algorithm
        self.occupancy = 0       # packets queued or in service on this link
        self.backlogged_time = 0.0  # ∫ [occupancy > 0] dt
        self._backlogged_since = 0.0
        self.mu_seen: dict[int, float] = {}  # newest delay price μ_f seen in headers, per flow
        # Σ MAC service time (head of line → ACK, or → drop) of the packets that left service:
        # what a node measures its capacity from
        self.service_time = 0.0

    def occupy(self, now: float) -> None:
        if self.occupancy == 0:
            self._backlogged_since = now
        self.occupancy += 1

    def release(self, now: float) -> None:
        self.occupancy -= 1
        if self.occupancy == 0:
            self.backlogged_time += now - self._backlogged_since

    def backlogged_until(self, now: float) -> float:
        """∫ [occupancy > 0] dt from the start to ``now``."""
        return self.backlogged_time + (now - self._backlogged_since if self.occupancy else 0.0)

    @property
    def name(self) -> str:
        return f"{self.src}->{self.dst}"

    def __repr__(self) -> str:
        return f"Link({self.name})"
