"""Topology: node positions, ranges, the directed link graph and fixed shortest-path routes.

Nodes have positions in metres. A directed link (u, v) exists when v is within the
transmission range of u (≤, Euclidean, equal ranges make every link bidirectional). The
interference (carrier-sense) range decides who hears whom for carrier sense and
collisions, and which links conflict (:mod:`network.conflict`). Routes are fixed
shortest paths by hop count (networkx), ties broken by node order, so they are
deterministic; a flow may give its own route.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import networkx as nx
import numpy as np


class TopologyError(ValueError):
    """A topology or route that cannot work: names the nodes involved."""


def line(n: int, spacing: float, prefix: str = "n") -> dict[str, tuple[float, float]]:
    """n nodes on the x axis, ``spacing`` metres apart: n1 … nn."""
    return {f"{prefix}{i + 1}": (i * spacing, 0.0) for i in range(n)}


def grid(rows: int, cols: int, spacing: float, prefix: str = "n") -> dict[str, tuple[float, float]]:
    """rows × cols nodes, row-major: n1 is the top-left corner (0, 0), n{cols} the top-right."""
    return {f"{prefix}{r * cols + c + 1}": (c * spacing, -r * spacing) for r in range(rows) for c in range(cols)}


def random_positions(n: int, area: float | Sequence[float], seed: int, prefix: str = "n") -> dict[str, tuple[float, float]]:
    """n nodes uniform in a rectangle ``area`` (a side, or (width, height)), from ``seed``."""
    w, h = (area, area) if isinstance(area, (int, float)) else area
    xy = np.random.default_rng(seed).uniform(0.0, 1.0, size=(n, 2)) * (w, h)
    return {f"{prefix}{i + 1}": (float(x), float(y)) for i, (x, y) in enumerate(xy)}


@dataclass
class Topology:
    """Positions and ranges; ``graph`` is the directed link graph (node attribute ``pos``)."""

    positions: dict[str, tuple[float, float]]
    tx_range: float
    cs_range: float

    def __post_init__(self) -> None:
        if self.cs_range < self.tx_range:
            raise TopologyError(f"interference range {self.cs_range} m is shorter than the transmission range {self.tx_range} m")
        self.nodes = list(self.positions)
        self.index = {n: i for i, n in enumerate(self.nodes)}
        xy = np.array([self.positions[n] for n in self.nodes], dtype=float).reshape(-1, 2)
        self.distance = np.sqrt(((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1))
        g = nx.DiGraph()
        for n in self.nodes:
            g.add_node(n, pos=self.positions[n])
        # the links in row-major order of (i, j), as a double loop over the nodes would add them
        off_diagonal = ~np.eye(len(self.nodes), dtype=bool)
        nodes = self.nodes
        ii, jj = np.nonzero((self.distance <= self.tx_range) & off_diagonal)
        g.add_edges_from((nodes[i], nodes[j], {"distance": float(d)})
                         for i, j, d in zip(ii.tolist(), jj.tolist(), self.distance[ii, jj].tolist()))
        self.graph = g
        # who hears whom (carrier sense and interference), as index sets
        hears = (self.distance <= self.cs_range) & off_diagonal
        self.hears = [frozenset(np.flatnonzero(row).tolist()) for row in hears]

    def links(self) -> list[tuple[str, str]]:
        return list(self.graph.edges)

    def dist(self, a: str, b: str) -> float:
        return float(self.distance[self.index[a], self.index[b]])

    def isolated(self) -> list[str]:
        """Nodes with no neighbour in transmission range."""
        return [n for n in self.nodes if self.graph.out_degree(n) == 0]

    def route(self, src: str, dst: str, via: Iterable[str] | None = None) -> list[str]:
        """The node path of a flow: the given one (checked hop by hop) or a shortest path."""
        for n in (src, dst):
            if n not in self.index:
                raise TopologyError(f"node {n!r} is not in the topology (nodes: {', '.join(self.nodes[:12])}{' ...' if len(self.nodes) > 12 else ''})")
        if via is not None:
            path = list(via)
            if path[0] != src or path[-1] != dst:
                raise TopologyError(f"route {path} must start at {src!r} and end at {dst!r}")
            for a, b in zip(path, path[1:]):
                if not self.graph.has_edge(a, b):
                    raise TopologyError(f"route {src!r} -> {dst!r}: no link {a!r} -> {b!r} ({self.dist(a, b):.0f} m apart, range {self.tx_range:g} m)")
            return path
        try:
            # deterministic among equal-length paths: lexicographically smallest by node order
            paths = nx.all_shortest_paths(self.graph, src, dst)
            return min(paths, key=lambda p: [self.index[n] for n in p])
        except nx.NetworkXNoPath:
            raise TopologyError(f"no route from {src!r} to {dst!r}: they are not connected within the {self.tx_range:g} m transmission range") from None

    def hop_distance(self, path: Sequence[str]) -> float:
        return sum(self.dist(a, b) for a, b in zip(path, path[1:]))


def propagation_delay(distance: float) -> float:
    """Free-space propagation at the speed of light [s]."""
    return distance / 299_792_458.0
