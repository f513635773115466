"""The network over time: every flow's counters and the channel's airtime, read at fixed instants.

:class:`NetworkMonitor` is a federate that wakes every ``window`` s of simulated time (after
the network's events of that instant: it joins last, and ties go to the first joined) and
copies the cumulative counters of every flow — sent, delivered, lost, Σ delay of the
delivered — and the airtime the channel has been busy. The report's ``network.png`` draws
their differences per window (per-flow delay and loss, channel load); the same rows go to
the trace's ``/network/windows`` so that ``cosim replay`` draws the same figure. It sends
nothing, so the run is the same with or without it.
"""

from __future__ import annotations

from typing import Callable

from network.clock import to_ns

from cosim.federates.rti import Time
from cosim.federates.series import DecimatedSeries

WINDOWS_TOPIC = "/network/windows"
WINDOWS_SCHEMA = {
    "title": "cosim.NetworkWindow",
    "description": "Every flow's cumulative counters at time t (flows in /network/stats order)",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "simulated time [s]"},
        "sent": {"type": "array", "items": {"type": "integer"}},
        "delivered": {"type": "array", "items": {"type": "integer"}},
        "lost": {"type": "array", "items": {"type": "integer"}},
        "delay_sum": {"type": "array", "items": {"type": "number"}, "description": "Σ end-to-end delay of the delivered [s]"},
        "airtime": {"type": ["number", "null"], "description": "time some frame was on the air since t = 0 [s] (packet network)"},
    },
    "required": ["t", "sent", "delivered", "lost", "delay_sum", "airtime"],
}


def window_length(duration: float) -> float:
    """1 s, or for runs beyond 2000 s the duration / 2000 (≤ 2000 rows in any run)."""
    return 1.0 if duration <= 2000.0 else duration / 2000.0


class NetworkWindows:
    """The rows read so far: time, then per flow the cumulative counters (bounded memory)."""

    def __init__(self, flows: list[str]) -> None:
        self.flows = flows
        self.series = DecimatedSeries(("t", "airtime", *(f"{k}:{i}" for i in range(len(flows))
                                                         for k in ("sent", "delivered", "lost", "delay_sum"))))

    def add(self, row: dict) -> None:
        airtime = row["airtime"]
        cells = [row["t"], float("nan") if airtime is None else airtime]
        for counters in zip(row["sent"], row["delivered"], row["lost"], row["delay_sum"]):
            cells.extend(counters)
        self.series.add(*cells)

    def column(self, name: str, flow: int | None = None):
        return self.series.column(name if flow is None else f"{name}:{flow}")


class NetworkMonitor:
    """Federate: a row of :class:`NetworkWindows` at every multiple of ``window`` s."""

    name = "monitor"

    def __init__(self, network, window: float, write: Callable[[float, dict], None] | None = None) -> None:
        self.network = network
        self.window = window
        self._window = to_ns(window) if window < float("inf") else None  # [ns]: the k-th row at exactly k windows
        self.windows = NetworkWindows([f.name for f in network.flows])
        self.write = write
        self._k = 1
        self._last = -1.0

    def next_event_time(self) -> Time | None:
        return (self._k * self._window, 0) if self._window is not None else None

    def time_advance_grant(self, time: Time) -> None:
        self.snapshot(time[0] / 1e9)
        self._k += 1

    def receive(self, message, time: Time) -> None:
        raise TypeError("the network monitor takes no messages")

    def snapshot(self, t: float) -> None:
        """Read the counters now (``t``); the run calls it once more when it ends."""
        if t <= self._last:
            return  # the end of the run fell on a window's instant
        self._last = t
        flows = self.network.flows
        row = {"t": t, "sent": [f.sent for f in flows], "delivered": [f.delivered for f in flows],
               "lost": [f.lost for f in flows], "delay_sum": [f.delays.sum for f in flows],
               "airtime": self.network.busy_airtime(t)}
        self.windows.add(row)
        if self.write is not None:
            self.write(t, row)
