"""The run-time infrastructure: HLA-style conservative time management.

Each federate announces the logical time of its next event — a *time-advance request*
(TAR). The RTI grants the smallest outstanding request (a *time-advance grant*, TAG); the
granted federate processes its events at that time and may send timestamp-ordered (TSO)
messages to other federates, which the RTI delivers at once and which may change the
receiver's request. Grants never decrease and a message can never be stamped before the
current grant, so no federate ever runs ahead of, or receives a message in, its past.

Logical time is a pair ``(t, phase)`` ordered lexicographically, t in integer nanoseconds:
an arrival t_k + d and the sampling instant t_k + T with d = T are then the same time, where
float seconds put the arrival an ulp either side of the instant and a sample on time was
used one period late (float seconds only at the edges, :mod:`network.clock`). The phase
orders the zero-delay cascade of one sampling instant — the plant senses, the controller computes,
the plant actuates — the way superdense time does in other co-simulation engines, so an
``ideal`` network needs no special case. Ties at equal logical time go to the federate
that joined first: deterministic.

A federate with many internal events (the packet network: one per MAC frame) need not be
granted each one: during a grant, :meth:`RTI.lookahead` tells it up to where every event of
its own would be granted to it next anyway — no other federate acts before, so no message
can reach it sooner — and it may run them within the one grant.

The RTI knows federates only through :class:`Federate`; it is kept as small as simpy's core.
"""

from __future__ import annotations

import heapq
from typing import Any, Protocol

from network.clock import CausalityError  # noqa: F401 — acting in the past of a grant (the ns-3 glue's too)

Time = tuple[int, int]  # (nanoseconds, phase)


class Federate(Protocol):
    """What the RTI needs of a federate."""

    name: str

    def next_event_time(self) -> Time | None:
        """The time-advance request: logical time of the next event, or None if idle."""

    def time_advance_grant(self, time: Time) -> None:
        """Process every event at ``time`` (the RTI's grant)."""

    def receive(self, message: Any, time: Time) -> None:
        """Accept a TSO message stamped ``time`` (>= the current grant)."""


def _not_integer(time: Time) -> bool:
    return type(time[0]) is not int


class RTI:
    def __init__(self) -> None:
        self.now: Time = (0, 0)
        self._federates: list[Federate] = []
        self._request: list[Time | None] = []
        self._queue: list[tuple[Time, int]] = []  # (requested time, federate handle)
        self._stop = False
        self._until = 0             # of the current run() [ns]
        self._granted = -1          # handle of the federate inside its grant

    def join(self, federate: Federate) -> int:
        """Add a federate; returns its handle, used to address messages to it."""
        self._federates.append(federate)
        self._request.append(None)
        return len(self._federates) - 1

    @property
    def federates(self) -> tuple[Federate, ...]:
        return tuple(self._federates)

    def send(self, handle: int, message: Any, time: Time | None = None) -> bool:
        """Deliver a TSO message to federate ``handle``, stamped ``time`` (default: now);
        True if that changed the receiver's time-advance request."""
        if time is None:
            time = self.now
        elif _not_integer(time):
            raise TypeError(f"message to {self._federates[handle].name} stamped {time}: logical time is integer nanoseconds")
        elif time < self.now:
            raise CausalityError(f"message to {self._federates[handle].name} stamped {time} before grant {self.now}")
        self._federates[handle].receive(message, time)
        return self.refresh(handle)

    def refresh(self, handle: int) -> bool:
        """Re-read a federate's time-advance request (after it received something); True if it changed."""
        time = self._federates[handle].next_event_time()
        if time != self._request[handle]:
            if time is not None and _not_integer(time):
                raise TypeError(f"{self._federates[handle].name} requested {time}: logical time is integer nanoseconds")
            if time is not None and time < self.now:
                raise CausalityError(f"{self._federates[handle].name} requested {time} before grant {self.now}")
            self._request[handle] = time
            if time is not None:
                heapq.heappush(self._queue, (time, handle))
            return True
        return False

    def lookahead(self) -> tuple[int, bool]:
        """During a grant: (limit, inclusive) such that every event of the granted federate at
        (t, 0) with t < limit (t <= limit if ``inclusive``) would be its next grant anyway —
        before the smallest other request (ties to the lower handle) and before ``until``."""
        queue, request = self._queue, self._request
        while queue and request[queue[0][1]] != queue[0][0]:
            heapq.heappop(queue)  # stale
        if queue:
            (t, phase), h = queue[0]
            if t < self._until:
                return t, (0, self._granted) < (phase, h)
        return self._until, False

    def ran_ahead(self, time: Time) -> None:
        """The granted federate ran its events through ``time`` (within :meth:`lookahead`): the
        RTI's clock follows, so a run stopped now reports the instant its federates reached."""
        if time > self.now:
            self.now = time

    def request_stop(self) -> None:
        """Stop :meth:`run` after the current grant (safe from a signal handler)."""
        self._stop = True

    @property
    def stopped(self) -> bool:
        return self._stop

    def run(self, until: int) -> Time:
        """Grant requests in time order while the smallest is before ``until`` (nanoseconds).

        Calling it again with a later ``until`` continues where it stopped. Returns early,
        between two grants, once :meth:`request_stop` was called.
        """
        if type(until) is not int:
            raise TypeError(f"run until {until!r}: logical time is integer nanoseconds")
        self._until = until
        for handle in range(len(self._federates)):
            self.refresh(handle)
        queue, request, federates = self._queue, self._request, self._federates
        pop, push = heapq.heappop, heapq.heappush
        while queue and not self._stop:
            time, handle = queue[0]
            if request[handle] != time:  # stale: the federate has requested another time since
                pop(queue)
                continue
            if time[0] >= until:
                break
            pop(queue)
            self.now = time
            request[handle] = None
            federate = federates[handle]
            self._granted = handle
            federate.time_advance_grant(time)
            nxt = federate.next_event_time()
            if nxt is not None:
                if nxt <= time:
                    raise CausalityError(f"{federate.name} requested {nxt} after being granted {time}")
                if _not_integer(nxt):
                    raise TypeError(f"{federate.name} requested {nxt}: logical time is integer nanoseconds")
                request[handle] = nxt
                push(queue, (nxt, handle))
        return self.now
