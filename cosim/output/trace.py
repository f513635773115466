"""MCAP traces: JSON messages on JSON Schema channels, written as the run goes.

One channel per loop (``/loops/<name>``: r, y, error, u, w, T at every sampling instant),
the cross-layer algorithm's ``/adaptation/*`` (adaptive runs), at trace level ``packets``
one for packet events (``/network/packets``), and once when the run ends — completed,
failed or interrupted — ``/network/stats`` (the flows' and links' counters) and
``/run/status``: with the loops' samples, what ``cosim replay`` needs to recompute the
report exactly (:mod:`cosim.output.replay`). Any numeric field
plots directly against log time in Foxglove, Lichtblick or PlotJuggler, and the ``mcap``
Python reader decodes them with its JSON decoder. The experiment YAML, the seed and the
package versions are in the file's metadata. Messages are formatted with ``bytes %``
rather than ``json.dumps`` (2.5× cheaper, measured); the fields are plain finite floats.
Chunks of 256 kB: a killed run's file is readable up to its last whole chunk (≈ 2.5 s of
the single-hop run), and the writer's chunk index — one entry per chunk, kept in memory
for the file's summary — grows by ≈ 0.6 MB per simulated hour of that run.
"""

from __future__ import annotations

import json
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import BinaryIO

from mcap.decoder import DecoderFactory
from mcap.writer import CompressionType, Writer

LOOP_TOPIC = "/loops/{}"
PACKET_TOPIC = "/network/packets"

LOOP_SCHEMA = {
    "title": "cosim.LoopSample",
    "description": "One sampling instant t_k of a loop, as seen at the plant",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "simulated time t_k [s]"},
        "k": {"type": "integer", "description": "sampling instant index"},
        "r": {"type": "number", "description": "reference r(t_k)"},
        "y": {"type": "number", "description": "plant output y(t_k)"},
        "error": {"type": "number", "description": "tracking error r - y"},
        "u": {"type": "number", "description": "plant input held over [t_k, t_k+T_k)"},
        "w": {"type": "number", "description": "disturbance held over [t_k, t_k+T_k)"},
        "T": {"type": "number", "description": "sampling time T_k [s]"},
        "age": {"type": "number", "description": "age of the newest control sample used [s] (-1: none yet)"},
    },
    "required": ["t", "k", "r", "y", "error", "u", "w", "T", "age"],
}
LOOP_FORMAT = b'{"t":%r,"k":%d,"r":%r,"y":%r,"error":%r,"u":%r,"w":%r,"T":%r,"age":%r}'

PACKET_SCHEMA = {
    "title": "cosim.PacketEvent",
    "description": "A packet event: handed to the network (send), per hop (enqueue, transmit, receive), drop, or delivered end to end",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "simulated time of the event [s]"},
        "event": {"type": "string", "enum": ["send", "enqueue", "transmit", "receive", "drop", "deliver"]},
        "flow": {"type": "string"},
        "seq": {"type": "integer"},
        "delay": {"type": "number", "description": "delay since the packet was sent, on receive and deliver [s]"},
        "reason": {"type": "string", "description": "why a packet was dropped (queue full, retry limit, channel loss, no route)"},
        "link": {"type": "string", "description": "the link of a per-hop event, 'src->dst'"},
    },
    "required": ["t", "event", "flow", "seq", "delay", "reason", "link"],
}
PACKET_FORMAT = b'{"t":%r,"event":"%s","flow":"%s","seq":%d,"delay":%r,"reason":"%s","link":"%s"}'

EVENTS_TOPIC = "/network/events"
EVENTS_SCHEMA = {
    "title": "cosim.NetworkEvent",
    "description": "A change of the network (network.events) or a rerouting after one, as it happened",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "kind": {"enum": ["down", "up", "move", "loss", "loss end", "rate", "reroute"]},
        "node": {"type": "string"}, "position": {"type": "array"},
        "links": {"type": ["array", "null"], "description": "loss: the links of the burst (null: every link)"},
        "until": {"type": ["number", "null"]}, "rate": {"type": ["number", "null"]},
        "flows": {"type": "object", "description": "reroute: the flows whose path changed, with their new paths"},
        "unreachable": {"type": "array", "description": "reroute: the flows left without a route"},
        "lost": {"type": "array", "items": {"type": "integer"}, "description": "packets each flow had lost by then"},
    },
    "required": ["t", "kind", "lost"],
}
STATS_TOPIC = "/network/stats"
STATUS_TOPIC = "/run/status"

_DELAYS = {"type": ["number", "null"]}
STATS_SCHEMA = {
    "title": "cosim.NetworkStats",
    "description": "The network's counters when the run ended (one message, at t = simulated time)",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "simulated time [s]"},
        "kind": {"type": "string", "enum": ["ideal", "fixed", "packet", "ns3", "trace"]},
        "flows": {"type": "array", "items": {
            "type": "object",
            "properties": {
                "name": {"type": "string"}, "loop": {"type": "string"}, "src": {"type": "string"},
                "dst": {"type": "string"}, "path": {"type": "array", "items": {"type": "string"}},
                "sent": {"type": "integer"}, "delivered": {"type": "integer"},
                "dropped_by_reason": {"type": "object", "additionalProperties": {"type": "integer"}},
                "delay_sum": {"type": "number", "description": "exact (fsum) sum of the delivered packets' delays [s]"},
                "delay_p95": _DELAYS, "delay_max": _DELAYS,
            },
            "required": ["name", "loop", "src", "dst", "path", "sent", "delivered", "dropped_by_reason",
                         "delay_sum", "delay_p95", "delay_max"],
        }},
        "mac": {"type": "string", "description": "packet network: the MAC"},
        "airtime": {"type": ["number", "null"], "description": "packet network: fraction of time the channel was busy"},
        "in_network": {"type": "integer", "description": "packets still in the network"},
        "links": {"type": "array", "description": "packet network: links that carried traffic, as in report.json",
                  "items": {"type": "object"}},
        "network_from": {"type": "string", "description": "trace network: the recording it replays"},
    },
    "required": ["t", "kind", "flows"],
}
STATUS_SCHEMA = {
    "title": "cosim.RunStatus",
    "description": "How the run ended (one message, at t = simulated time)",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "simulated time [s]"},
        "status": {"type": "string", "enum": ["completed", "failed", "interrupted"]},
        "error": {"type": ["string", "null"]},
        "simulated": {"type": "number", "description": "simulated time reached [s]"},
        "adaptation": {"type": ["object", "null"], "description": "final state of the cross-layer algorithm, as in report.json"},
        "models": {"type": "object", "description": "per loop, the linear model and operating point of a third-party plant, as in report.json"},
    },
    "required": ["t", "status", "error", "simulated", "adaptation"],
}

LEVELS = ("off", "signals", "packets")


class JsonDecoderFactory(DecoderFactory):
    """Decodes this trace's messages for ``mcap.reader.make_reader(f, decoder_factories=[...])``
    (mcap 1.6 ships no JSON decoder; JSON needs nothing beyond ``json.loads``)."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def package_versions() -> dict[str, str]:
    versions = {}
    for name in ("ncs-cosim", "fmpy", "mcap", "numpy", "scipy", "pydantic"):
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "unknown"
    return versions


class TraceWriter:
    """An open MCAP file. Use as a context manager, or call :meth:`close` (idempotent)."""

    def __init__(self, path: str | Path, metadata: dict[str, dict[str, str]], chunk_size: int = 256 * 1024) -> None:
        self.path = Path(path)
        self._file: BinaryIO = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="ncs-cosim")
        for name, record in metadata.items():
            self._writer.add_metadata(name, {k: str(v) for k, v in record.items()})
        self._schemas: dict[str, int] = {}
        self.count = 0
        self.closed = False

    def channel(self, topic: str, schema: dict) -> int:
        title = schema["title"]
        if title not in self._schemas:
            self._schemas[title] = self._writer.register_schema(
                name=title, encoding="jsonschema", data=json.dumps(schema).encode()
            )
        return self._writer.register_channel(topic=topic, message_encoding="json", schema_id=self._schemas[title])

    def write(self, channel: int, t: float, data: bytes) -> None:
        ns = round(t * 1e9)  # network.clock's rule: an instant's float gives back its own nanosecond
        self._writer.add_message(channel, ns, data, ns)
        self.count += 1

    def write_json(self, channel: int, t: float, record: dict) -> None:
        """A message written once (end of run): json.dumps, exact for floats (repr)."""
        self.write(channel, t, json.dumps(record).encode())

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def __enter__(self) -> "TraceWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
