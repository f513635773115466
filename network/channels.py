"""The two simple networks users compare against: ``ideal`` and ``fixed``.

A channel answers one question per packet: when does it arrive, if at all. The
packet-level simulator answers the same question through its own events (MAC, queues), so
the co-simulation's network federate drives both the same way. Times are integer
nanoseconds (:mod:`network.clock`): a delay of k·T lands on the k-th sampling instant exactly.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .clock import to_ns


class Channel(Protocol):
    def transmit(self, t: int, flow: int) -> int | None:
        """Arrival time [ns] of a packet of ``flow`` sent at ``t`` [ns], or None if it is lost."""


class IdealChannel:
    """No delay, no loss: isolates the discretization error."""

    def transmit(self, t: int, flow: int) -> int | None:
        return t


class FixedChannel:
    """Constant ``delay`` [s] (to the nearest ns); each packet lost independently with
    probability ``loss`` (Bernoulli)."""

    BLOCK = 4096

    def __init__(self, delay: float, loss: float, rng: np.random.Generator) -> None:
        if delay < 0 or not 0 <= loss < 1:
            raise ValueError(f"need delay >= 0 and 0 <= loss < 1, got delay={delay}, loss={loss}")
        self.delay, self.loss = delay, loss
        self._delay = to_ns(delay)
        self._rng = rng
        self._u = rng.random(self.BLOCK)
        self._i = 0

    def transmit(self, t: int, flow: int) -> int | None:
        if self.loss:
            if self._i == self.BLOCK:
                self._u, self._i = self._rng.random(self.BLOCK), 0
            lost = self._u[self._i] < self.loss
            self._i += 1
            if lost:
                return None
        return t + self._delay
