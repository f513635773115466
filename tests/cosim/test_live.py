"""Live view: a Foxglove WebSocket server on 127.0.0.1 and trace playback in simulated time."""

import asyncio
import json
import math
import struct
from pathlib import Path

import pytest

from cosim.errors import ConfigError
from cosim.scenario.loading import load_experiment
from cosim.run import run_experiment

foxglove = pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from cosim.output.live import LivePublisher, Tee, play  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCHEMA = {"type": "object", "properties": {"t": {"type": "number"}, "y": {"type": "number"}}}


async def _subscribe_and_receive(url, publish, n):
    """Connect as a Foxglove client, subscribe to every advertised channel, collect n messages."""
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"  # what docs/traces.md tells viewers
        channels = {}
        while True:
            m = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if m["op"] == "advertise":
                channels.update({c["id"]: c for c in m["channels"]})
                break
        subs = [{"id": i + 1, "channelId": cid} for i, cid in enumerate(channels)]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        await asyncio.sleep(0.3)
        publish()
        got = []
        while len(got) < n:
            m = await asyncio.wait_for(ws.recv(), 5)
            if isinstance(m, bytes) and m[0] == 1:  # message data: op, subscription, log time, payload
                sub, = struct.unpack("<I", m[1:5])
                log_time, = struct.unpack("<Q", m[5:13])
                got.append((channels[subs[sub - 1]["channelId"]]["topic"], log_time, m[13:]))
        return channels, got


def test_a_viewer_receives_the_messages_with_their_schema_and_simulated_time():
    with LivePublisher(port=0) as pub:
        assert pub.url.startswith("ws://127.0.0.1:")
        ch = pub.channel("/loops/loop1", SCHEMA)

        def publish():
            for k in range(3):
                pub.write(ch, 0.0125 * k, b'{"t":%r,"y":%r}' % (0.0125 * k, float(k)))

        channels, got = asyncio.run(_subscribe_and_receive(pub.url, publish, 3))
    (adv,) = channels.values()
    assert adv["topic"] == "/loops/loop1" and adv["encoding"] == "json"
    assert json.loads(adv["schema"]) == SCHEMA and adv["schemaEncoding"] == "jsonschema"
    assert [lt for _, lt, _ in got] == [0, 12_500_000, 25_000_000]
    assert [json.loads(p)["y"] for _, _, p in got] == [0.0, 1.0, 2.0]


class Recorder:
    """The publisher interface, recording what it is given."""

    def __init__(self):
        self.topics, self.messages = [], []

    def channel(self, topic, schema):
        self.topics.append((topic, schema))
        return len(self.topics) - 1

    def write(self, channel, t, data):
        self.messages.append((self.topics[channel][0], t, data))


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", ["duration=2", "trace.level=signals"])
    out = tmp_path_factory.mktemp("live") / "run"
    run_experiment(exp, out, progress=False, plots=False)
    return out / "trace.mcap"


def test_play_republishes_the_whole_trace_in_log_time_order(trace):
    from mcap.reader import make_reader

    with open(trace, "rb") as f:
        recorded = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=True)]
    rec = Recorder()
    assert play(trace, rec, rate=math.inf) == len(recorded)
    assert [(tp, round(t * 1e9), d) for tp, t, d in rec.messages] == recorded
    assert {tp for tp, _ in rec.topics} == {tp for tp, _, _ in recorded}
    assert all(s.get("type") == "object" for _, s in rec.topics)  # the JSON Schemas went along


def test_play_paces_the_messages_at_the_requested_rate(trace):
    now = [0.0]
    waits = []

    def sleep(dt):
        waits.append(dt)
        now[0] += dt

    rec = Recorder()
    play(trace, rec, rate=4.0, clock=lambda: now[0], sleep=sleep)
    span = rec.messages[-1][1] - rec.messages[0][1]
    assert now[0] == pytest.approx(span / 4.0, rel=1e-9)  # 2 s of simulation in 0.5 s


def test_play_refuses_bad_input(tmp_path, trace):
    with pytest.raises(ConfigError, match="--rate 0: expected a positive number"):
        play(trace, Recorder(), rate=0)
    with pytest.raises(ConfigError, match="not found"):
        play(tmp_path / "none.mcap", Recorder())
    (tmp_path / "bad.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(ConfigError, match="not a readable MCAP trace"):
        play(tmp_path / "bad.mcap", Recorder())


def test_tee_writes_to_every_writer():
    a, b = Recorder(), Recorder()
    tee = Tee(a, b)
    ch = tee.channel("/x", SCHEMA)
    tee.write(ch, 1.0, b"{}")
    assert a.messages == b.messages == [("/x", 1.0, b"{}")]


def test_cosim_run_live_and_replay_play_serve_a_viewer(tmp_path, trace):
    """The CLI: `cosim replay --play` serves the trace on 127.0.0.1; `--rate` is checked."""
    import socket
    import subprocess
    import sys

    with socket.socket() as s:  # a free port on loopback
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "replay", str(trace), "--play", "--rate", "inf",
                          "--port", str(port)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert f"ws://127.0.0.1:{port}" in res.stderr and "messages published" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "cosim.cli", "replay", str(trace), "--play", "--rate", "fast"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--rate 'fast': expected a positive number" in bad.stderr
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", ["duration=1"])
    rec = Recorder()
    report = run_experiment(exp, tmp_path / "live", progress=False, plots=False, live=rec)
    assert report["status"] == "completed"
    # the viewer got what the trace got
    from mcap.reader import make_reader

    with open(tmp_path / "live" / "trace.mcap", "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages())
    assert len(rec.messages) == n and n > 0
