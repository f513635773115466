"""From the experiment's ``network: {kind: packet}`` to a :class:`network.Network`.

Also the network-only study: the experiment's loops as periodic flows at a given sampling
time, without FMUs, to get delay, loss and utilisation per T (``cosim network``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from network import topology as topo
from network.links import Bernoulli, GilbertElliott, LossModel
from network.sketch import DelaySketch
from network.simulator import Network
from network.topology import Topology, TopologyError

from .errors import ConfigError
from .experiment import Experiment, PacketNetwork


def positions(spec: PacketNetwork) -> dict[str, tuple[float, float]]:
    t = spec.topology
    if t.nodes is not None:
        return {name: (float(x), float(y)) for name, (x, y) in t.nodes.items()}
    if t.line is not None:
        return topo.line(t.line.n, t.line.spacing)
    if t.grid is not None:
        return topo.grid(t.grid.rows, t.grid.cols, t.grid.spacing)
    return topo.random_positions(t.random.n, t.random.area, t.random.seed)


def build_topology(spec: PacketNetwork) -> Topology:
    return Topology(positions(spec), spec.tx_range, spec.cs_range)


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


def mac_options(spec: PacketNetwork) -> dict[str, Any]:
    if spec.mac == "dcf":
        d = spec.dcf
        return {"cw_min": d.cw_min, "cw_max": d.cw_max, "short_retry_limit": d.short_retry_limit,
                "long_retry_limit": d.long_retry_limit, "rts_threshold": d.rts_threshold,
                "data_rate": spec.capacity, "basic_rate": d.basic_rate, "immediate_access": d.immediate_access}
    m = spec.maxweight
    return {"weights": m.weights, "retry_limit": m.retry_limit, "packet_size": spec.packet_size, "data_rate": spec.capacity}


def build_network(experiment: Experiment, stream: int) -> Network:
    """The network of a packet-network experiment; ConfigError names what does not fit."""
    spec = experiment.network
    topology = build_topology(spec)
    check_nodes(experiment, topology)
    rng = np.random.default_rng(np.random.SeedSequence(experiment.seed, spawn_key=(stream, 0)))
    return Network(topology, spec.mac, mac_options(spec), spec.queue_limit, loss_factory(spec, experiment.seed, stream), rng)


def loop_nodes(experiment: Experiment) -> list[tuple[str, str]]:
    """(plant node, controller node) of every loop; both required on a packet network."""
    pairs = []
    for i, loop in enumerate(experiment.loops):
        for role in ("plant", "controller"):
            if getattr(loop, role).node is None:
                raise ConfigError(f"loops.{i}.{role}.node: required on a packet network (a node of network.topology)")
        if loop.plant.node == loop.controller.node:
            raise ConfigError(f"loops.{i}: plant and controller are both on node {loop.plant.node!r}; put them on two nodes")
        pairs.append((loop.plant.node, loop.controller.node))
    return pairs


def check_nodes(experiment: Experiment, topology: Topology) -> None:
    used: dict[str, str] = {}
    for i, (p, c) in enumerate(loop_nodes(experiment)):
        used.setdefault(p, f"loops.{i}.plant.node")
        used.setdefault(c, f"loops.{i}.controller.node")
    names = topology.nodes
    shown = ", ".join(names[:12]) + (" ..." if len(names) > 12 else "")
    for node, field in used.items():
        if node not in topology.index:
            raise ConfigError(f"{field}: {node!r} is not a node of network.topology (nodes: {shown})")
    explicit = experiment.network.topology.nodes is not None
    for node in topology.isolated():
        if explicit or node in used:
            x, y = topology.positions[node]
            raise ConfigError(f"network.topology: node {node!r} at ({x:g}, {y:g}) is out of range of every other node "
                              f"(tx_range {topology.tx_range:g} m)")
    for name, path in experiment.network.routes.items():
        if not any(name in (f"{lp.name}/sensor", f"{lp.name}/control") for lp in experiment.loops):
            flows = ", ".join(f"{lp.name}/sensor, {lp.name}/control" for lp in experiment.loops[:3])
            raise ConfigError(f"network.routes.{name}: no such flow (flows are <loop>/sensor and <loop>/control: {flows} ...)")
        for node in path:
            if node not in topology.index:
                raise ConfigError(f"network.routes.{name}: {node!r} is not a node of network.topology")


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

    Both flows of a loop send at the loop's instants t_k = k·T (as the co-simulation's plant
    and controller do); one row per T with the paper's utilisation (payload load over
    capacity), the MAC's airtime, and end-to-end delay and loss over all flows.
    """
    from network.report import network_summary
    from network.traffic import periodic

    from .run import STREAM_NETWORK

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
                periodic(network, flow, T, spec.packet_size, until=duration)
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
