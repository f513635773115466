"""The network's discrete-event core: one clock, one heap, deterministic tie-breaking.

As small as simpy's core, but callback-based (no generators) because the MACs schedule
millions of tiny events: an event is ``[time, seq, callback, args]`` on a heap; equal times
run in the order they were scheduled (``seq``), so a run is deterministic. Cancelling marks
the entry dead in place (lazy deletion), which keeps cancel O(1) for backoff timers; an
event that will never be cancelled can be a plain list (:meth:`Simulator.call_at`), three
times cheaper to make than an :class:`Event`.
"""

from __future__ import annotations

from heapq import heappop, heappush
from itertools import count
from typing import Any, Callable

from mypy_extensions import mypyc_attr


@mypyc_attr(native_class=False)  # (compiled: a list subclass stays a Python class)
class Event(list):
    """A scheduled callback: ``[time, seq, callback, args]``; ``callback is None`` once cancelled."""

    __slots__ = ()

    @property
    def time(self) -> float:
        return self[0]

    def cancel(self) -> None:
        self[2] = None

    @property
    def pending(self) -> bool:
        return self[2] is not None


class Simulator:
    def __init__(self) -> None:
        self.now = 0.0
        self._heap: list[list[Any]] = []  # Events, and plain lists from call_at
        self._seq = count()
        self.halted = False  # set by a callback to end the current run_ahead() after it

    def schedule(self, time: float, callback: Callable[..., Any], *args: Any) -> Event:
        """Run ``callback(*args)`` at ``time`` (not before now)."""
        if time < self.now:
            raise ValueError(f"cannot schedule at {time!r} before now ({self.now!r})")
        event = Event((time, next(self._seq), callback, args))
        heappush(self._heap, event)
        return event

    def call_at(self, time: float, callback: Callable[..., Any], *args: Any) -> None:
        """Like :meth:`schedule`, for an event that is never cancelled (no handle)."""
        if time < self.now:
            raise ValueError(f"cannot schedule at {time!r} before now ({self.now!r})")
        heappush(self._heap, [time, next(self._seq), callback, args])

    def after(self, delay: float, callback: Callable[..., Any], *args: Any) -> Event:
        return self.schedule(self.now + delay, callback, *args)

    def peek(self) -> float | None:
        """Time of the next live event, or None."""
        heap = self._heap
        while heap and heap[0][2] is None:
            heappop(heap)
        return heap[0][0] if heap else None

    def run(self, until: float, inclusive: bool = True) -> None:
        """Run every event with time <= ``until`` (< if not ``inclusive``); the clock ends at ``until``."""
        heap, pop = self._heap, heappop
        while heap:
            event = heap[0]
            t = event[0]
            if t > until or (t == until and not inclusive):
                break
            pop(heap)
            callback = event[2]
            if callback is None:
                continue
            self.now = t
            event[2] = None
            callback(*event[3])
        if until > self.now:
            self.now = until

    def run_ahead(self, until: float, inclusive: bool) -> None:
        """Like :meth:`run`, but the clock stays at the last event run, and a callback may end
        the run after itself by setting :attr:`halted` (its caller's horizon moved)."""
        heap, pop = self._heap, heappop
        self.halted = False
        while heap:
            event = heap[0]
            t = event[0]
            if t > until or (t == until and not inclusive):
                break
            pop(heap)
            callback = event[2]
            if callback is None:
                continue
            self.now = t
            event[2] = None
            callback(*event[3])
            if self.halted:
                break
