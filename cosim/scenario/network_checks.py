"""The packet network's topology and the checks the experiment needs of it before anything
is built: node names, routes, ranges, connectivity. Below :mod:`cosim.federates.packet_network` (the
network simulator's assembly) so that the experiment's semantic checks need no simulator.
"""

from __future__ import annotations

import difflib

import networkx as nx

from network import topology as topo
from network.topology import Topology, TopologyError

from cosim.errors import ConfigError
from cosim.scenario.experiment import PACKET_LEVEL, Experiment, PacketNetwork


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
    if spec.kind not in PACKET_LEVEL:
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
    return event_problem(experiment, is_node, shown)


def event_problem(experiment: Experiment, is_node, shown: str):
    """The first ``network.events`` entry that names no node, falls outside the run, or
    contradicts another (a node down twice, up while up; loss bursts or rate changes that
    overlap on the same links), as :func:`name_problem`."""
    events = experiment.network.events
    down: set[str] = set()
    bursts: list[tuple[int, float, float, frozenset | None]] = []
    rates: list[tuple[int, float, float]] = []
    for i, e in sorted(enumerate(events), key=lambda ie: (ie[1].at, ie[0])):
        at = ("network", "events", i)
        kind = e.kind
        if e.at >= experiment.duration:
            return at + ("at",), f"{e.at:g} s is not within the run (duration {experiment.duration:g} s)", None
        nodes = {"down": [e.down], "up": [e.up], "move": list(e.move or ())}.get(kind, [])
        ends = e.link_nodes()
        if ends is not None:
            nodes = list(ends[:2])
        for node in nodes:
            if not is_node(node):
                field = "link" if ends is not None else kind
                return at + (field,), f"{node!r} is not a node of network.topology (nodes: {shown})", None
        if kind == "down":
            if e.down in down:
                return at + ("down",), f"{e.down!r} is already down at {e.at:g} s (bring it up first)", None
            down.add(e.down)
        elif kind == "up":
            if e.up not in down:
                return at + ("up",), f"{e.up!r} is not down at {e.at:g} s (an up event follows its down)", None
            down.discard(e.up)
        elif kind == "loss":
            links = None if ends is None else frozenset([(ends[0], ends[1])] + ([(ends[1], ends[0])] if ends[2] else []))
            for j, a, b, other in bursts:
                if a < e.until and e.at < b and (links is None or other is None or links & other):
                    return at + ("at",), (f"this loss burst [{e.at:g}, {e.until:g}] s overlaps network.events.{j}'s "
                                          f"[{a:g}, {b:g}] s on the same links"), None
            bursts.append((i, e.at, e.until, links))
        elif kind == "capacity":
            for j, a, b in rates:
                if e.at < b:
                    return at + ("at",), (f"this capacity change at {e.at:g} s falls within network.events.{j}'s, "
                                          f"which lasts until {b:g} s"), None
            rates.append((i, e.at, e.until if e.until is not None else e.at))  # (a step for good: a later one replaces it)
    return None


def network_problem(experiment: Experiment, topology: Topology | None = None):
    """What the geometry rules out, as :func:`name_problem`: a node out of range of every
    other node (any of an explicit topology, or one a loop uses), a route over a missing
    link, a plant and controller that are not connected. Builds the topology if not given."""
    spec = experiment.network
    if spec.kind not in PACKET_LEVEL:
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
