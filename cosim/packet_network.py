"""From the experiment's ``network: {kind: packet}`` to a :class:`network.Network`.

Also the network-only study: the experiment's loops as periodic flows at a given sampling
time, without FMUs, to get delay, loss and utilisation per T (``cosim network``).
"""

from __future__ import annotations

import difflib
from typing import Any

import networkx as nx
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


def mac_options(spec: PacketNetwork, adaptive: bool = False) -> dict[str, Any]:
    """The MAC's options; ``adaptive``: some loop adapts its sampling (the full scheme)."""
    if spec.mac == "dcf":
        d = spec.dcf
        return {"cw_min": d.cw_min, "cw_max": d.cw_max, "short_retry_limit": d.short_retry_limit,
                "long_retry_limit": d.long_retry_limit, "rts_threshold": d.rts_threshold,
                "data_rate": spec.capacity, "basic_rate": d.basic_rate, "immediate_access": d.immediate_access}
    m = spec.maxweight
    weights = m.weights
    if weights == "auto":  # the full scheme schedules on the prices (eq. 31)
        weights = "price" if adaptive else "backlog"
    return {"weights": weights, "retry_limit": m.retry_limit, "packet_size": spec.packet_size, "data_rate": spec.capacity}


def build_network(experiment: Experiment, stream: int) -> Network:
    """The network of a packet-network experiment; ConfigError names what does not fit."""
    spec = experiment.network
    topology = build_topology(spec)
    check_nodes(experiment, topology)
    rng = np.random.default_rng(np.random.SeedSequence(experiment.seed, spawn_key=(stream, 0)))
    adaptive = any(lp.sampling.policy == "adaptive" for lp in experiment.loops)
    return Network(topology, spec.mac, mac_options(spec, adaptive), spec.queue_limit, loss_factory(spec, experiment.seed, stream), rng)


def loop_nodes(experiment: Experiment) -> list[tuple[str, str]]:
    """(plant node, controller node) of every loop; both required on a packet network."""
    problem = _endpoint_problem(experiment)
    if problem is not None:
        raise ConfigError(f"{'.'.join(map(str, problem[0]))}: {problem[1]}")
    return [(loop.plant.node, loop.controller.node) for loop in experiment.loops]


def _endpoint_problem(experiment: Experiment):
    for i, loop in enumerate(experiment.loops):
        for role in ("plant", "controller"):
            if getattr(loop, role).node is None:
                return ("loops", i, role, "node"), "required on a packet network (a node of network.topology)", ("loops", i, role)
        if loop.plant.node == loop.controller.node:
            return ("loops", i), f"plant and controller are both on node {loop.plant.node!r}; put them on two nodes", \
                ("loops", i, "controller", "node")
    return None


def node_count(spec: PacketNetwork) -> int:
    """How many nodes the topology has, without building it."""
    t = spec.topology
    if t.nodes is not None:
        return len(t.nodes)
    if t.line is not None:
        return t.line.n
    if t.grid is not None:
        return t.grid.rows * t.grid.cols
    return t.random.n


def _names(spec: PacketNetwork):
    """(is_node(name), the first names for a message) without building the topology."""
    t = spec.topology
    if t.nodes is not None:
        names = list(t.nodes)
        return names.__contains__, names[:12], len(names)
    n = node_count(spec)

    def is_node(name: str) -> bool:  # n1 ... n{n}, as network.topology's generators name them
        digits = name[1:]
        return name[:1] == "n" and digits.isascii() and digits.isdigit() and digits[0] != "0" and int(digits) <= n

    return is_node, [f"n{i + 1}" for i in range(min(n, 12))], n


def name_problem(experiment: Experiment):
    """The first loop endpoint or route naming a node or flow that does not exist, as
    (field path, message, path of the YAML line) — or None. Needs no geometry."""
    spec = experiment.network
    if spec.kind != "packet":
        return None
    problem = _endpoint_problem(experiment)
    if problem is not None:
        return problem
    is_node, first, n = _names(spec)
    shown = ", ".join(first) + (" ..." if n > 12 else "")
    for i, loop in enumerate(experiment.loops):
        for role in ("plant", "controller"):
            node = getattr(loop, role).node
            if not is_node(node):
                return ("loops", i, role, "node"), f"{node!r} is not a node of network.topology (nodes: {shown})", None
    flows = {}
    for loop in experiment.loops:
        flows[f"{loop.name}/sensor"] = (loop.plant.node, loop.controller.node)
        flows[f"{loop.name}/control"] = (loop.controller.node, loop.plant.node)
    for name, path in spec.routes.items():
        at = ("network", "routes", name)
        if name not in flows:
            names = list(flows)
            hint = difflib.get_close_matches(name, names, n=1)
            listed = ", ".join(names[:6]) + (" ..." if len(names) > 6 else "")
            return at, ("no such flow " + (f"(did you mean {hint[0]!r}?)" if hint else
                        f"(flows are <loop>/sensor and <loop>/control: {listed})")), None
        for node in path:
            if not is_node(node):
                return at, f"{node!r} is not a node of network.topology (nodes: {shown})", None
        src, dst = flows[name]
        if path[0] != src or path[-1] != dst:
            return at, f"route {path} must start at {src!r} and end at {dst!r} (the flow's ends)", None
    return None


def network_problem(experiment: Experiment, topology: Topology | None = None):
    """What the geometry rules out, as :func:`name_problem`: a node out of range of every
    other node (any of an explicit topology, or one a loop uses), a route over a missing
    link, a plant and controller that are not connected. Builds the topology if not given."""
    spec = experiment.network
    if spec.kind != "packet":
        return None
    problem = name_problem(experiment)
    if problem is not None:
        return problem
    if topology is None:
        try:
            topology = build_topology(spec)
        except TopologyError as e:
            return ("network", "topology"), str(e), None
    used = {n for lp in experiment.loops for n in (lp.plant.node, lp.controller.node)}
    explicit = spec.topology.nodes is not None
    for node in topology.isolated():
        if explicit or node in used:
            x, y = topology.positions[node]
            return (("network", "topology"), f"node {node!r} at ({x:g}, {y:g}) is out of range of every other node "
                    f"(tx_range {topology.tx_range:g} m)", ("network", "topology", "nodes", node) if explicit else None)
    component = {}
    for k, nodes in enumerate(nx.strongly_connected_components(topology.graph)):
        for n in nodes:
            component[n] = k
    for i, loop in enumerate(experiment.loops):
        for name, src, dst in ((f"{loop.name}/sensor", loop.plant.node, loop.controller.node),
                               (f"{loop.name}/control", loop.controller.node, loop.plant.node)):
            via = spec.routes.get(name)
            if via is None and component[src] == component[dst]:
                continue
            try:
                topology.route(src, dst, via)
            except TopologyError as e:
                at = ("network", "routes", name) if via is not None else ("loops", i)
                return at, str(e), None
    return None


def check_nodes(experiment: Experiment, topology: Topology) -> None:
    problem = network_problem(experiment, topology)
    if problem is not None:
        raise ConfigError(f"{'.'.join(map(str, problem[0]))}: {problem[1]}")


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

    from .sampling import loop_phase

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
