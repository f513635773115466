"""A recorded network as a federate: ``cosim run EXPERIMENT --network-from TRACE.mcap``.

The recording is a trace at level ``packets``. From its ``/network/packets`` events each
packet, identified by its flow and sequence number, has one fate: delivered at a time t
(``deliver``), dropped with a reason (``drop``), or still in the network when the
recording ended. A packet of the new run takes the fate of the recorded packet with the
same flow and sequence number, so another controller or plant meets exactly the same
network realisation.

What is assumed: the network does not react to the new run's traffic (it is replayed,
not re-simulated), and the k-th packet of a flow is sent at the same t_k as in the
recording. The second is checked before the run — every loop samples at a fixed period,
the recorded one, and the run is no longer than the recording — and again per delivered
packet (a sent time off by more than 1 ns fails the run). A run that would need packets
the recording never had (other sampling times, adaptive sampling, a longer run, other
loops) is refused with a one-line error instead of guessing their fate.
"""

from __future__ import annotations

import json
from pathlib import Path

from network.clock import to_ns

from cosim.errors import ConfigError, SimulationError
from cosim.federates.network_federate import Flow, InFlightFederate, Packet, PacketHook
from cosim.federates.rti import RTI, Time
from cosim.output.trace import PACKET_TOPIC, STATS_TOPIC, STATUS_TOPIC

# a fate: (DELIVER, t, delay, order) | (DROP, reason) | (IN_NETWORK,)
DELIVER, DROP, IN_NETWORK = 0, 1, 2
_WANTED = (b'"event":"deliver"', b'"event":"drop"', b'"event":"send"', b'"event":"enqueue"')


class RecordedNetwork:
    """The fates of a recording's packets, per flow and sequence number."""

    def __init__(self, path: Path, fates: dict[str, dict[int, tuple]], paths: dict[str, list[str]], simulated: float) -> None:
        self.path, self.fates, self.paths, self.simulated = path, fates, paths, simulated


def open_trace(path: str | Path, what: str):
    """(file, reader) of an MCAP trace; ConfigError naming ``what`` (the option or argument)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} {path}: no such trace file")
    f = open(path, "rb")
    try:
        return f, make_reader(f)
    except (McapError, OSError, ValueError) as e:
        f.close()
        raise ConfigError(f"{what} {path}: not an MCAP trace ({e})") from None


def recorded_experiment(reader, path: Path, what: str) -> dict:
    """The experiment as it was run (overrides applied), as its JSON dump in the trace's metadata.

    Read as plain data, not re-validated: a trace stays readable when the experiment
    schema gains fields; only the few keys the report and the checks need are used.
    """
    meta = next((m.metadata for m in reader.iter_metadata() if m.name == "experiment"), None)
    if meta is None or "resolved" not in meta:
        raise ConfigError(f"{what} {path}: no 'experiment.resolved' metadata; not a trace written by this version of cosim run")
    try:
        resolved = json.loads(meta["resolved"])
        for lp in resolved["loops"]:  # the keys used later, checked once here
            lp["name"], lp["sampling"]["policy"], lp["sampling"]["period"]
        resolved["name"], resolved["reference"]["period"], resolved["network"]["capacity"]
    except (ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{what} {path}: metadata experiment.resolved is not an experiment's JSON ({type(e).__name__}: {e})") from None
    return resolved


def load_recorded_network(path: str | Path, experiment) -> RecordedNetwork:
    """Read the recording and check it fits ``experiment``; ConfigError says what does not."""
    what = "--network-from"
    path = Path(path)
    f, reader = open_trace(path, what)
    with f:
        recorded = recorded_experiment(reader, path, what)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()} if summary is not None else None
        if topics is not None and PACKET_TOPIC not in topics:
            raise ConfigError(f"{what} {path}: no packet events ({PACKET_TOPIC}); record the run with trace.level=packets")
        _check_loops(experiment, recorded, path)
        fates: dict[str, dict[int, tuple]] = {}
        paths: dict[str, list[str]] = {}
        simulated = None
        order = 0
        try:
            for _, channel, message in reader.iter_messages(topics=[PACKET_TOPIC, STATS_TOPIC, STATUS_TOPIC], log_time_order=False):
                data = message.data
                if channel.topic == PACKET_TOPIC:
                    if not any(w in data for w in _WANTED):  # per-hop transmit/receive: not needed
                        continue
                    e = json.loads(data)
                    flow = fates.setdefault(e["flow"], {})
                    event = e["event"]
                    if event == "deliver":
                        flow[e["seq"]] = (DELIVER, e["t"], e["delay"], order)
                        order += 1
                    elif event == "drop":
                        flow[e["seq"]] = (DROP, e["reason"])
                    else:  # send / first-hop enqueue: sent; later hops must not undo a fate
                        flow.setdefault(e["seq"], (IN_NETWORK,))
                elif channel.topic == STATS_TOPIC:
                    paths = {fl["name"]: fl["path"] for fl in json.loads(data)["flows"]}
                else:
                    simulated = json.loads(data)["simulated"]
        except Exception as e:  # a truncated file: what was read is not the whole recording
            raise ConfigError(f"{what} {path}: unreadable trace ({type(e).__name__}: {e})") from None
    if not fates:
        raise ConfigError(f"{what} {path}: no packet events ({PACKET_TOPIC}); record the run with trace.level=packets")
    if simulated is None:
        raise ConfigError(f"{what} {path}: the recording has no {STATUS_TOPIC} (the run did not end); "
                          "its last packets' fates are unknown")
    wanted = [f"{lp.name}/{d}" for lp in experiment.loops for d in ("sensor", "control")]
    for i, name in enumerate(wanted):
        if name not in fates:
            raise ConfigError(f"{what} {path}: no recorded packets of flow {name!r} (loops.{i // 2}); "
                              f"recorded flows: {', '.join(sorted(fates))}")
    extra = sorted(set(fates) - set(wanted))
    if extra:
        raise ConfigError(f"{what} {path}: recorded flow {extra[0]!r} has no loop in the experiment "
                          f"(its flows: {', '.join(wanted)}); a recorded network replays all its loops")
    if experiment.duration > simulated + 1e-9:
        raise ConfigError(f"duration: {experiment.duration:g} s is longer than the recorded network's {simulated:g} s ({path})")
    return RecordedNetwork(path, fates, paths, simulated)


def _check_loops(experiment, recorded, path: Path) -> None:
    """Same sampling instants as the recording: fixed, at the recorded periods."""
    by_name = {lp["name"]: lp["sampling"] for lp in recorded["loops"]}
    for i, loop in enumerate(experiment.loops):
        if loop.sampling.policy != "fixed":
            raise ConfigError(f"loops.{i}.sampling.policy: {loop.sampling.policy} sampling needs the live network's prices; "
                              f"with --network-from use policy: fixed at the recorded period")
        rec = by_name.get(loop.name)
        if rec is None:
            continue  # reported as a missing flow, with the recorded ones listed
        if rec["policy"] != "fixed":
            raise ConfigError(f"--network-from {path}: loop {loop.name!r} was recorded with {rec['policy']} sampling; "
                              "packets are matched by flow and sequence number, so the recording needs fixed sampling times")
        if loop.sampling.period != rec["period"]:
            raise ConfigError(f"loops.{i}.sampling.period: {loop.sampling.period:g} s differs from the recorded "
                              f"{rec['period']:g} s ({path}); packets are matched by flow and sequence number, "
                              "so the sampling times must be the recorded ones")


class TraceNetworkFederate(InFlightFederate):
    """The recorded network: same interface as :class:`~cosim.federates.network_federate.ChannelFederate`.

    A packet's fate is decided when it is sent, from the recording; a delivered one arrives
    at its recorded time, (t, 0) with t to the nearest ns (:func:`network.clock.to_ns`, as the
    recorded network stamped it), or within the same instant for a zero delay — the logical
    time the recorded network delivered it at, so the same endpoints see the same run, and
    with its recorded delay.
    """

    kind = "trace"

    def __init__(self, rti: RTI, recorded: RecordedNetwork, on_packet: PacketHook | None = None) -> None:
        super().__init__(rti, on_packet)
        self.recorded = recorded
        self._fates: list[dict[int, tuple]] = []
        self._never = 0  # still in the network when the recording ended: never delivered

    def add_flow(self, name: str, loop: str, src: str, dst: str) -> Flow:
        flow = super().add_flow(name, loop, src, dst)
        flow.path = list(self.recorded.paths.get(name, flow.path))
        self._fates.append(self.recorded.fates[name])
        return flow

    def receive(self, packet: Packet, time: Time) -> None:
        flow = packet.flow
        flow.sent += 1
        fate = self._fates[flow.index].get(packet.seq)
        if fate is None:
            raise SimulationError(f"network: packet {packet.seq} of flow {flow.name!r} (sent at t={time[0] / 1e9:.6g} s) "
                                  f"is not in the recording {self.recorded.path}")
        if fate[0] == DROP:
            flow.drop(fate[1])
            if self.on_packet is not None:
                self.on_packet("drop", time[0] / 1e9, flow.name, packet.seq, 0.0, fate[1], "")
            return
        if self.on_packet is not None:
            self.on_packet("send", time[0] / 1e9, flow.name, packet.seq, 0.0, "", "")
        if fate[0] == IN_NETWORK:
            self._never += 1
            return
        _, t, delay, order = fate
        if abs(packet.sent + delay - t) > 1e-9 * max(1.0, t):
            raise SimulationError(f"network: packet {packet.seq} of flow {flow.name!r} sent at t={packet.sent:.9g} s, "
                                  f"recorded at {t - delay:.9g} s ({self.recorded.path}); the sampling times differ")
        self._arrives(packet, to_ns(t), order, time, t, delay)

    @property
    def in_flight(self) -> int:
        return super().in_flight + self._never

    def summary(self, duration: float) -> dict:
        return {"in_network": self.in_flight, "network_from": str(self.recorded.path)}
