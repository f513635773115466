"""Live view: the trace's channels on a Foxglove WebSocket server, while running or replaying.

``cosim run --live`` publishes every message as the trace writer writes it; ``cosim replay
TRACE.mcap --play [--rate R]`` re-publishes a recorded trace in simulated time (R× real
time). Foxglove, Lichtblick and the foxglove-sdk clients connect to ``ws://127.0.0.1:8765``
(the server binds to 127.0.0.1 only unless told otherwise) and plot any numeric field of
the JSON messages against log time — the same channels and JSON Schemas as the MCAP file.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Callable

from cosim.errors import ConfigError


class LivePublisher:
    """A Foxglove WebSocket server with the trace writer's ``channel`` / ``write`` interface."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, name: str = "cosim") -> None:
        try:
            import foxglove
        except ImportError as exc:  # an optional dependency: say how to get it
            raise ConfigError("--live/--play need the foxglove-sdk package: pip install 'ncs-cosim[live]'") from exc
        self._foxglove = foxglove
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                                capabilities=[foxglove.Capability.Time])
        except Exception as exc:  # the port is taken, typically
            raise ConfigError(f"live view: cannot serve on {host}:{port} ({exc})") from exc
        self.port = self.server.port
        self._channels: list = []

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def channel(self, topic: str, schema: dict) -> int:
        self._channels.append(self._foxglove.Channel(topic, schema=schema, message_encoding="json", context=self.context))
        return len(self._channels) - 1

    def write(self, channel: int, t: float, data: bytes) -> None:
        self._channels[channel].log(data, log_time=int(round(t * 1e9)))

    def write_json(self, channel: int, t: float, record: dict) -> None:
        self.write(channel, t, json.dumps(record).encode())

    def time(self, t: float) -> None:
        """Tell the viewers the current simulated time."""
        self.server.broadcast_time(int(round(t * 1e9)))

    def close(self) -> None:
        if self.server is None:
            return
        for ch in self._channels:
            ch.close()
        self.server.stop()
        self.server = None

    def __enter__(self) -> "LivePublisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Tee:
    """Writes every channel and message to several writers (the MCAP trace and the live view)."""

    def __init__(self, *writers) -> None:
        self.writers = writers
        self._ids: list[tuple[int, ...]] = []

    def channel(self, topic: str, schema: dict) -> int:
        self._ids.append(tuple(w.channel(topic, schema) for w in self.writers))
        return len(self._ids) - 1

    def write(self, channel: int, t: float, data: bytes) -> None:
        for w, c in zip(self.writers, self._ids[channel]):
            w.write(c, t, data)

    def write_json(self, channel: int, t: float, record: dict) -> None:
        self.write(channel, t, json.dumps(record).encode())

    def __getattr__(self, name):  # close() and the rest go to the first writer (the trace)
        return getattr(self.writers[0], name)


def play(trace: str | Path, publisher: LivePublisher, rate: float = 1.0,
         clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> int:
    """Re-publish every message of ``trace`` in log-time order, paced at ``rate``× real time
    (``math.inf``: as fast as possible). Returns the number of messages published."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    if not rate > 0:
        raise ConfigError(f"--rate {rate}: expected a positive number (1 = real time)")
    path = Path(trace)
    if not path.is_file():
        raise ConfigError(f"{path}: not found (expected an MCAP trace written by cosim run)")
    ids: dict[int, int] = {}
    count = 0
    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            start_wall = t0 = None
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                if channel.id not in ids:
                    ids[channel.id] = publisher.channel(channel.topic, json.loads(schema.data) if schema and schema.data else {})
                t = message.log_time / 1e9
                if t0 is None:
                    start_wall, t0 = clock(), t
                if math.isfinite(rate):
                    wait = start_wall + (t - t0) / rate - clock()
                    if wait > 0:
                        sleep(wait)
                publisher.write(ids[channel.id], t, message.data)
                if hasattr(publisher, "time"):
                    publisher.time(t)
                count += 1
        except McapError as exc:
            raise ConfigError(f"{path}: not a readable MCAP trace ({exc})") from exc
    return count
