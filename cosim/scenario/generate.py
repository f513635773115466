"""``generate:``: many loops placed on the packet network's topology, expanded into
``loops`` before validation (so ``report.json`` and replays see plain loops)."""

from __future__ import annotations

import yaml
from pydantic import ValidationError

from cosim.errors import ConfigError
from cosim.scenario.describe import describe as _describe
from cosim.scenario.experiment import _NETWORK_KINDS, _GeneratorInput


def expand_loops(raw: dict, filename: str = "<string>", root: yaml.Node | None = None, overrides=(),
                 force: bool = False) -> None:
    """Replace ``raw["generate"]`` by the loops it describes (in ``raw["loops"]``), in place.

    The generator builds the topology: unless ``force``, one beyond :mod:`cosim.scenario.budget`'s
    memory limit is refused first."""
    import numpy as np

    if raw.get("loops") is not None:
        raise ConfigError(f"{filename}: generate: give either loops or generate, not both")
    kind = raw["network"].get("kind") if isinstance(raw.get("network"), dict) else None
    if isinstance(kind, str) and kind in _NETWORK_KINDS - {"packet"}:
        raise ConfigError(f"{filename}: generate: places loops on a topology: needs network.kind: packet (got {kind!r})")
    try:
        given = _GeneratorInput.model_validate(raw)
    except ValidationError as e:
        raise ConfigError(_describe(e, filename, root, raw, overrides, model=_GeneratorInput)) from None
    gen, net = given.generate, given.network
    from network.topology import Topology, TopologyError

    from cosim.scenario import budget

    if not force:
        budget.check_topology(net, filename, root, overrides)

    from cosim.scenario.network_checks import positions

    try:
        topology = Topology(positions(net), net.tx_range, net.cs_range)
    except TopologyError as e:
        raise ConfigError(f"{filename}: network.topology: {e}") from None
    lo, hi = (gen.hops, gen.hops) if isinstance(gen.hops, int) else gen.hops
    pairs = _place(topology, gen.count, lo, hi, gen.per_node, np.random.default_rng(gen.seed))
    if pairs is None:
        raise ConfigError(f"{filename}: generate.hops: cannot place {gen.count} loops with plant and controller "
                          f"{lo if lo == hi else f'{lo}-{hi}'} hop(s) apart on the {len(topology.nodes)} nodes of "
                          f"network.topology at most {gen.per_node} endpoint(s) per node")
    template = {key: getattr(gen, key).model_dump(mode="json", exclude_unset=True)
                for key in ("plant", "controller", "sampling", "wave")}
    loops = []
    for i, (p, c) in enumerate(pairs):
        loop = {"name": f"{gen.prefix}{i + 1}", "plant": {**template["plant"], "node": p},
                "controller": {**template["controller"], "node": c}, "sampling": dict(template["sampling"])}
        if template["wave"]:
            loop["wave"] = dict(template["wave"])
        d = gen.disturbance
        if d is not None and (i + 1) % gen.disturbed_every == 0:
            dist = d.model_dump(mode="json", exclude_unset=True)
            if gen.stagger and d.bursts is not None:
                shift = gen.stagger * ((i + 1) // gen.disturbed_every - 1)
                dist["bursts"] = {**dist["bursts"], "start": round((d.bursts.start + shift) % d.bursts.every, 9)}
            loop["plant"]["disturbance"] = dist
        loops.append(loop)
    del raw["generate"]
    raw["loops"] = loops


def _place(topology, count: int, lo: int, hi: int, per_node: int, rng) -> list[tuple[str, str]] | None:
    """``count`` (plant, controller) pairs lo…hi hops apart, each node in at most ``per_node``.

    Randomised greedy, most constrained first: the node with the fewest free partners is
    paired next, with a random partner among those with the fewest partners themselves
    (a perfect pairing of a grid is then found at once); up to 50 tries from ``rng``.
    """
    import networkx as nx

    nodes = topology.nodes
    index = topology.index
    hop = dict(nx.all_pairs_shortest_path_length(topology.graph, cutoff=hi))
    partners = {n: [m for m, d in hop[n].items() if lo <= d <= hi] for n in nodes}
    for _ in range(50):
        free = {n: per_node for n in nodes if partners[n]}
        order = {n: r for n, r in zip(nodes, rng.permutation(len(nodes)))}
        pairs = []
        while len(pairs) < count:
            open_ = [n for n in free if free[n] and any(free.get(m) and m != n for m in partners[n])]
            if not open_:
                break
            degree = {n: sum(1 for m in partners[n] if free.get(m) and m != n) for n in open_}
            a = min(open_, key=lambda n: (degree[n], order[n]))
            b = min((m for m in partners[a] if free.get(m) and m != a), key=lambda m: (degree.get(m, 0), order[m]))
            a, b = (a, b) if rng.random() < 0.5 else (b, a)  # which end is the plant
            pairs.append((a, b))
            free[a] -= 1
            free[b] -= 1
        if len(pairs) == count:
            # loops in node order of their plant: neighbouring loops get neighbouring names
            return sorted(pairs, key=lambda p: (index[p[0]], index[p[1]]))
    return None


# ---------------------------------------------------------------- loading
