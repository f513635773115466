"""From the experiment's ``network: {kind: packet}`` to a :class:`network.Network`.

Also the network-only study: the experiment's loops as periodic flows at a given sampling
time, without FMUs, to get delay, loss and utilisation per T (``cosim network``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from network.links import Bernoulli, GilbertElliott, LossModel
from network.sketch import DelaySketch
from network.simulator import Network
from network.topology import TopologyError

from cosim.errors import ConfigError
from cosim.scenario.experiment import Experiment, PacketNetwork
from cosim.scenario.network_checks import build_topology, check_nodes


def loss_factory(spec: PacketNetwork, seed: int, stream: int):
    loss = spec.loss
    if loss.model == "none" or (loss.model == "bernoulli" and loss.p == 0):
        return None

    def make(link) -> LossModel:
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream, 1, link.index)))
        if loss.model == "bernoulli":
            return Bernoulli(loss.p, rng)
        return GilbertElliott(loss.p_gb, loss.p_bg, loss.loss_good, loss.loss_bad, rng)

    return make


def mac_options(spec: PacketNetwork, adaptive: bool = False) -> dict[str, Any]:
    """The MAC's options; ``adaptive``: some loop adapts its sampling (the full scheme)."""
    if spec.mac == "dcf":
        d = spec.dcf
        return {"cw_min": d.cw_min, "cw_max": d.cw_max, "short_retry_limit": d.short_retry_limit,
                "long_retry_limit": d.long_retry_limit, "rts_threshold": d.rts_threshold,
                "data_rate": spec.capacity, "basic_rate": d.basic_rate, "immediate_access": d.immediate_access,
                "cca_time": d.cca_time, "capture": d.capture}
    m = spec.maxweight
    weights = m.weights
    if weights == "auto":  # the full scheme schedules on the prices (eq. 31)
        weights = "price" if adaptive else "backlog"
    return {"weights": weights, "retry_limit": m.retry_limit, "packet_size": spec.packet_size, "data_rate": spec.capacity}


def network_faults(experiment: Experiment, stream: int) -> list:
    """The experiment's ``network.events`` as :class:`network.faults.Fault` (loss bursts drawn
    from their own seeded streams, per event and link)."""
    from network.faults import Fault

    faults = []
    for i, e in enumerate(experiment.network.events):
        kind = e.kind
        if kind in ("down", "up"):
            faults.append(Fault(e.at, kind, node=getattr(e, kind)))
        elif kind == "move":
            (node, position), = e.move.items()
            faults.append(Fault(e.at, "move", node=node, position=position))
        elif kind == "capacity":
            faults.append(Fault(e.at, "rate", rate=e.capacity, until=e.until))
        else:
            ends = e.link_nodes()
            links = None if ends is None else ((ends[0], ends[1]),) + (((ends[1], ends[0]),) if ends[2] else ())
            make = loss_factory(experiment.network.model_copy(update={"loss": e.loss}), experiment.seed, stream)
            spawn = make or (lambda link: LossModel())
            faults.append(Fault(e.at, "loss", links=links, until=e.until, loss_model=(e.loss.model, e.loss.model_dump()),
                                loss=lambda link, _i=i, _make=spawn: _make(_Indexed(link, 1000 * (_i + 1) + link.index))))
    return faults


def event_instants(network: dict, duration: float) -> list[float]:
    """The instants the network changes at (``network.events``, a plain dict as the trace
    records it): each event and each end of a loss burst or rate change, sorted, within the
    run. The report's event intervals run from one to the next."""
    times = set()
    for e in network.get("events") or ():
        times.add(e["at"])
        if e.get("until") is not None:
            times.add(e["until"])
    return sorted(t for t in times if t < duration)


class _Indexed:
    """A link seen under another index: a burst's loss stream apart from the link's own."""

    def __init__(self, link, index: int) -> None:
        self.link, self.index = link, index


def build_network(experiment: Experiment, stream: int) -> Network:
    """The network of a packet-network experiment; ConfigError names what does not fit."""
    spec = experiment.network
    topology = build_topology(spec)
    check_nodes(experiment, topology)
    rng = np.random.default_rng(np.random.SeedSequence(experiment.seed, spawn_key=(stream, 0)))
    adaptive = any(lp.sampling.policy == "adaptive" for lp in experiment.loops)
    return Network(topology, spec.mac, mac_options(spec, adaptive), spec.queue_limit, loss_factory(spec, experiment.seed, stream), rng)


def add_loop_flows(federate, experiment: Experiment, i: int):
    """The two flows F(h) of loop i on the packet federate, with their routes checked."""
    loop = experiment.loops[i]
    routes = experiment.network.routes
    flows = []
    for name, src, dst in ((f"{loop.name}/sensor", loop.plant.node, loop.controller.node),
                           (f"{loop.name}/control", loop.controller.node, loop.plant.node)):
        try:
            flows.append(federate.add_flow(name, loop.name, src, dst, routes.get(name)))
        except TopologyError as e:
            field = f"network.routes.{name}" if name in routes else f"loops.{i}"
            raise ConfigError(f"{field}: {e}") from None
    flows[0].reverse, flows[1].reverse = flows[1], flows[0]
    return flows


def network_study(experiment: Experiment, periods: list[float], duration: float | None = None) -> list[dict[str, Any]]:
    """Every loop of the experiment as two periodic flows at sampling time T, network alone.

    Both flows of a loop send at the loop's instants — t = 0, then φ + k·T with the loop's
    ``sampling.phase`` φ — as the co-simulation's plant and controller do; one row per T with the paper's utilisation (payload load over
    capacity), the MAC's airtime, and end-to-end delay and loss over all flows.
    """
    from network.report import network_summary
    from network.traffic import periodic

    from cosim.federates.sampling import loop_phase

    from cosim.federates.streams import STREAM_NETWORK

    spec = experiment.network
    if spec.kind != "packet":
        raise ConfigError("network.kind: a network study needs kind: packet")
    duration = duration or experiment.duration
    rows = []
    for T in periods:
        network = build_network(experiment, STREAM_NETWORK)
        flows = []
        for i, loop in enumerate(experiment.loops):
            for name, src, dst in ((f"{loop.name}/sensor", loop.plant.node, loop.controller.node),
                                   (f"{loop.name}/control", loop.controller.node, loop.plant.node)):
                try:
                    flow = network.add_flow(name, src, dst, spec.routes.get(name))
                except TopologyError as e:
                    raise ConfigError(f"loops.{i}: {e}") from None
                phase = loop_phase(loop.sampling.phase, T, experiment.seed, i)
                if phase:
                    network.send(flow, spec.packet_size)  # t = 0, the loop's first instant
                periodic(network, flow, T, spec.packet_size, start=T + phase if phase else 0.0, until=duration)
                flows.append(flow)
        network.run(duration)
        delays = DelaySketch()
        for f in flows:
            delays.merge(f.stats.delays)
        sent = sum(f.stats.sent for f in flows)
        lost = sum(f.stats.lost for f in flows)
        summary = network_summary(network, duration)
        rows.append({
            "period": T,
            "utilization": len(flows) * 8 * spec.packet_size / T / spec.capacity,
            "airtime": summary["airtime"],
            "delay_mean": delays.mean,
            "delay_p95": delays.quantile(0.95),
            "delay_max": delays.max,
            "loss": lost / sent if sent else None,
            "sent": sent,
            "delivered": sum(f.stats.delivered for f in flows),
            "in_network": summary["in_network"],
            "flows": {f.name: {"delay_mean": f.stats.delays.mean,
                               "loss": f.stats.lost / f.stats.sent if f.stats.sent else None} for f in flows},
        })
    return rows
