"""The resource budget of an experiment: refuse up front what would need absurd time or memory.

:func:`estimate` predicts, from the experiment alone (no FMU loaded, no topology built),
the sampling instants, packet transmissions (per hop), nodes and links, and from them the
wall time, the peak memory and the trace size of a run. :func:`check` refuses an
experiment beyond :data:`MAX_WALL`, :data:`MAX_MEMORY` or :data:`MAX_TRACE` with one
:class:`~cosim.errors.ConfigError` line giving the estimate (``cosim run --force`` runs it
anyway), and :func:`long_run_notice` is the line ``cosim run`` prints before a run of
more than about a minute. The loader calls :func:`check`
(:func:`cosim.scenario.loading.parse_experiment`), so ``cosim run``, ``cosim network`` and
every sweep variant are checked before anything is loaded or written.

The costs are the project's measured ones (docs/performance.md, "Scale", 2-core
machine): ≈ 28 µs per sampling instant of one loop over the ideal network (two FMU steps,
wave blocks, RTI, trace), ≈ 50–80 µs per packet and hop on the packet network, ≈ 40 ms and
≈ 1 MB per loop to set up (two FMU instances, IPESH models), ≈ 125 MB and ≈ 0.5 s for the
process and a small scenario, ≈ 75 bytes of trace per instant. They are estimates to
catch absurd inputs (factors of 100 and more), not predictions to the second; an adaptive
loop is counted at its initial period (its sampling time moves within [min_period,
max_period] as the network allows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from cosim.errors import ConfigError
from cosim.scenario.experiment import PACKET_LEVEL

MAX_WALL = 24 * 3600.0      # s of estimated wall time
MAX_MEMORY = 16e9           # bytes of estimated peak memory
MAX_TRACE = 100e9           # bytes of estimated trace.mcap

BASE_WALL = 0.5             # s: imports excluded; report, utilities, a small scenario
BASE_MEMORY = 125e6         # bytes: the interpreter with numpy, networkx, fmpy, one small run
PER_LOOP_WALL = 0.04        # s: two FMU instances, wave/IPESH models, federates
PER_LOOP_MEMORY = 1e6       # bytes
PER_INSTANT = 28e-6         # s: one loop, one sampling instant, ideal network, trace on
PER_PACKET_HOP = 60e-6      # s: one packet over one hop on the packet network (MAC events)
PER_PRICE_UPDATE = 10e-6    # s: one link or flow price update of the cross-layer algorithm
PER_PAIR_WALL = 30e-9       # s per node pair building the topology (distances, link mask)
PER_PAIR_MEMORY = 32.0      # bytes per node pair at the peak of building the distance matrix
PER_LINK_WALL = 5e-6        # s per directed link (networkx edges, MAC interfaces)
PER_LINK_MEMORY = 1500.0    # bytes per directed link
PER_NODE_MEMORY = 1000.0    # bytes per node
PER_CONFLICT_PAIR_WALL = 1e-6     # s per pair of links: max-weight's conflict graph and its complement
PER_CONFLICT_PAIR_MEMORY = 100.0  # bytes per pair of links
TRACE_PER_INSTANT = 75.0    # bytes of trace.mcap per loop and instant (level signals)
TRACE_PER_PACKET_HOP = 120.0  # bytes more per packet and hop at level packets
LONG_RUN = 60.0             # s of estimated wall time from which a run says so before it starts


@dataclass
class Estimate:
    """What a run of the experiment needs, with the parts of the wall time and the memory."""

    loops: int = 0
    nodes: int = 0
    links: float = 0.0
    instants: float = 0.0
    packet_hops: float = 0.0
    wall: dict[str, float] = field(default_factory=dict)
    memory: dict[str, float] = field(default_factory=dict)
    trace: float = 0.0

    @property
    def wall_time(self) -> float:
        return sum(self.wall.values())

    @property
    def peak_memory(self) -> float:
        return sum(self.memory.values())

    def summary(self) -> str:
        parts = [f"≈ {self.instants:.2g} sampling instants"] if self.instants else []
        if self.packet_hops:
            parts.append(f"≈ {self.packet_hops:.2g} packet transmissions")
        if self.nodes:
            parts.append(f"{self.nodes:.3g} nodes, ≈ {self.links:.2g} links")
        return ", ".join(parts)


def _f(x: float) -> float:
    try:
        return float(x)
    except OverflowError:  # an integer beyond a double
        return math.inf


# ---------------------------------------------------------------- the topology


def _degree(spec, n: int) -> float:
    """Mean number of neighbours within tx_range, without building the topology."""
    t, r = spec.topology, spec.tx_range
    if n < 2:
        return 0.0
    if t.line is not None:
        return min(n - 1, 2 * math.floor(min(r / t.line.spacing, n)))
    if t.grid is not None:
        g = t.grid
        k = min(math.floor(min(r / g.spacing, 1e9)), max(g.rows, g.cols))
        if k > 300:
            return min(n - 1, math.pi * k * k)
        count = sum(1 for dx in range(-k, k + 1) for dy in range(-k, k + 1)
                    if (dx or dy) and abs(dx) < g.cols and abs(dy) < g.rows and math.hypot(dx, dy) * g.spacing <= r)
        return min(n - 1, count)
    if t.random is not None:
        w, h = (t.random.area, t.random.area) if isinstance(t.random.area, (int, float)) else t.random.area
        return (n - 1) * min(1.0, math.pi * r * r / (w * h))
    xy = list(t.nodes.values())
    if n <= 2000:
        import numpy as np

        a = np.asarray(xy, dtype=float)
        d2 = ((a[:, None, :] - a[None, :, :]) ** 2).sum(-1)
        return float(((d2 <= r * r).sum() - n) / n)
    xs, ys = [p[0] for p in xy], [p[1] for p in xy]
    area = max(max(xs) - min(xs), r) * max(max(ys) - min(ys), r)
    return (n - 1) * min(1.0, math.pi * r * r / area)


def topology_estimate(spec, est: Estimate | None = None) -> Estimate:
    """Nodes, links, and the time and memory of building the topology (and max-weight's
    conflict graph) of a ``network: {kind: packet}``."""
    from cosim.scenario.network_checks import node_count

    est = est or Estimate()
    n = node_count(spec)
    est.nodes = n
    nf = _f(n)
    est.links = nf * _degree(spec, n) if nf < 1e8 else nf * nf
    pairs = nf * nf
    est.wall["topology"] = pairs * PER_PAIR_WALL + est.links * PER_LINK_WALL
    est.memory["topology"] = pairs * PER_PAIR_MEMORY + nf * PER_NODE_MEMORY + est.links * PER_LINK_MEMORY
    if spec.mac == "maxweight":
        est.wall["conflict graph"] = est.links ** 2 * PER_CONFLICT_PAIR_WALL
        est.memory["conflict graph"] = est.links ** 2 * PER_CONFLICT_PAIR_MEMORY
    return est


# ---------------------------------------------------------------- the experiment


def _hops(spec, experiment) -> list[tuple[float, float]]:
    """Per loop, the hops of its sensor and control flows: the route given, else the
    straight-line distance over tx_range (at least 1; a lower bound of the shortest path)."""
    loops = experiment.loops
    if spec.kind not in PACKET_LEVEL:
        return [(0.0, 0.0)] * len(loops)
    t, r = spec.topology, spec.tx_range
    pos = None
    if t.nodes is not None:
        pos = t.nodes.get
    elif t.line is not None:
        pos = lambda name: ((int(name[1:]) - 1) * t.line.spacing, 0.0)
    elif t.grid is not None:
        pos = lambda name: (((int(name[1:]) - 1) % t.grid.cols) * t.grid.spacing,
                            -((int(name[1:]) - 1) // t.grid.cols) * t.grid.spacing)
    elif t.random.n <= 10**5:
        from network.topology import random_positions

        pos = random_positions(t.random.n, t.random.area, t.random.seed).get
    hops = []
    for lp in loops:
        pair = []
        for name, a, b in ((f"{lp.name}/sensor", lp.plant.node, lp.controller.node),
                           (f"{lp.name}/control", lp.controller.node, lp.plant.node)):
            if name in spec.routes:
                pair.append(float(len(spec.routes[name]) - 1))
                continue
            try:
                (xa, ya), (xb, yb) = pos(a), pos(b)
                pair.append(max(1.0, math.ceil(math.hypot(xa - xb, ya - yb) / r)))
            except (TypeError, ValueError):  # no positions at hand
                pair.append(1.0)
        hops.append(tuple(pair))
    return hops


def estimate(experiment) -> Estimate:
    """The estimate of a run of ``experiment`` (a validated :class:`~cosim.scenario.experiment.Experiment`)."""
    spec = experiment.network
    duration = experiment.duration
    est = Estimate(loops=len(experiment.loops))
    if spec.kind in PACKET_LEVEL:
        topology_estimate(spec, est)
    hops = _hops(spec, experiment)
    adaptive = False
    for lp, (up, down) in zip(experiment.loops, hops):
        instants = duration / lp.sampling.period
        est.instants += instants
        est.packet_hops += instants * (up + down)
        adaptive |= lp.sampling.policy == "adaptive"
    est.wall["base"] = BASE_WALL
    est.wall["loops"] = est.loops * PER_LOOP_WALL
    est.wall["sampling instants"] = est.instants * PER_INSTANT
    est.wall["packets"] = est.packet_hops * PER_PACKET_HOP
    if adaptive:
        flows_and_links = 2 * est.loops + sum(u + d for u, d in hops)
        est.wall["price updates"] = duration / experiment.adaptation.update_period * flows_and_links * PER_PRICE_UPDATE
    est.memory["base"] = BASE_MEMORY
    est.memory["loops"] = est.loops * PER_LOOP_MEMORY
    level = experiment.trace.level
    if level != "off":
        est.trace = est.instants * TRACE_PER_INSTANT
        if level == "packets":
            est.trace += max(est.packet_hops, 2 * est.instants) * TRACE_PER_PACKET_HOP
    return est


# ---------------------------------------------------------------- the check


def _bytes(x: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if x >= size:
            return f"{x / size:.2g} {unit}"
    return f"{x / 1e3:.2g} kB"


def _duration(s: float) -> str:
    if s >= 86400 * 365:
        return f"{s / (86400 * 365):.2g} years"
    if s > 3 * 86400:
        return f"{s / 86400:.2g} days"
    if s >= 3600:
        return f"{s / 3600:.2g} h"
    return f"{s / 60:.2g} min" if s >= 60 else f"{s:.2g} s"


def _biggest(parts: dict[str, float]) -> str:
    return max(parts, key=lambda k: parts[k])


_FIELD = {  # the field to name for the part of the estimate that dominates
    "sampling instants": ("duration",), "packets": ("duration",), "price updates": ("adaptation", "update_period"),
    "loops": ("loops",), "topology": ("network", "topology"), "conflict graph": ("network", "topology"),
    "base": ("duration",),
}

FORCE_HINT = "pass --force to run anyway"


def problem(est: Estimate) -> tuple[tuple, str] | None:
    """(field path, message) if the estimate exceeds a limit (memory first: a run beyond it
    cannot even finish slowly), else None."""
    wall, memory = est.wall_time, est.peak_memory
    if memory > MAX_MEMORY:
        part = _biggest(est.memory)
        what = {"loops": f"≈ {PER_LOOP_MEMORY / 1e6:.0f} MB for each of {est.loops} loops",
                "topology": f"the distance matrix of {est.nodes:.3g} nodes ({PER_PAIR_MEMORY:.0f} bytes per node pair)",
                "conflict graph": f"max-weight's conflict graph of ≈ {est.links:.2g} links"}.get(part, part)
        return _FIELD.get(part, ()), (f"needs ≈ {_bytes(memory)} of memory, mostly {what} (limit {_bytes(MAX_MEMORY)}); "
                                      f"{FORCE_HINT}")
    if wall > MAX_WALL:
        part = _biggest(est.wall)
        what = {"sampling instants": f"≈ {PER_INSTANT * 1e6:.0f} µs per instant",
                "packets": f"≈ {PER_PACKET_HOP * 1e6:.0f} µs per packet and hop",
                "loops": f"≈ {PER_LOOP_WALL * 1e3:.0f} ms to set up each of {est.loops} loops",
                "topology": f"building a topology of {est.nodes:.3g} nodes (n² node pairs)",
                "conflict graph": f"max-weight's conflict graph of ≈ {est.links:.2g} links (pairs of links)",
                "price updates": "the cross-layer price updates"}.get(part, part)
        return _FIELD.get(part, ()), (f"needs {est.summary()}: ≈ {_duration(wall)} wall, mostly {what} "
                                      f"(limit {_duration(MAX_WALL)}); {FORCE_HINT}")
    if est.trace > MAX_TRACE:
        return ("trace", "level"), (f"needs {est.summary()}: a trace of ≈ {_bytes(est.trace)} (limit {_bytes(MAX_TRACE)}); "
                                    f"set trace.level lower or {FORCE_HINT}")
    return None


def long_run_notice(est: Estimate) -> str | None:
    """One line for a run estimated to take more than about a minute (:data:`LONG_RUN`),
    None for a shorter one."""
    wall = est.wall_time
    if wall <= LONG_RUN:
        return None
    return (f"this run is estimated at ≈ {_duration(wall)} wall ({est.summary()}; mostly {_biggest(est.wall)}); "
            f"Ctrl-C stops it with a partial report")


def check(experiment, filename: str = "<string>", root: Any = None, overrides=()) -> Estimate:
    """Raise a ConfigError line (file:line: field: the estimate) if a run of ``experiment``
    would exceed the limits; return the estimate otherwise."""
    est = estimate(experiment)
    found = problem(est)
    if found is not None:
        from cosim.scenario.locations import locate

        raise ConfigError(locate(filename, root, *found, overrides=overrides))
    return est


def check_topology(spec, filename: str = "<string>", root: Any = None, overrides=()) -> Estimate:
    """As :func:`check`, for the topology alone (before ``generate:`` builds it)."""
    est = topology_estimate(spec)
    est.wall["base"], est.memory["base"] = BASE_WALL, BASE_MEMORY
    found = problem(est)
    if found is not None:
        from cosim.scenario.locations import locate

        raise ConfigError(locate(filename, root, *found, overrides=overrides))
    return est
