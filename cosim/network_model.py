"""The network model of the cross-layer problem: loops, flows, links, Λ and the link delay φ.

Wang et al., Sec. IV-D. Loops h ∈ H each have two flows F(h) (``<loop>/sensor``
plant→controller, ``<loop>/control`` back) with rate z_h = L/T_h (L = packet_bits), flow f
crosses the links L(f), link l carries the flows F(l), gets the capacity share ĉ_l from the
schedule and keeps the VLCM (virtual link capacity margin) σ_l, with link delay φ(σ_l).
Λ is written with time shares α_I over the maximal independent sets I of the conflict
graph (:mod:`network.conflict`). The problems on this model and their solvers are in
:mod:`cosim.optimization`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.optimize import nnls

from network.conflict import CapacityRegion, conflict_graph
from network.maxweight_sets import MaxWeightScheduler

__all__ = ["QueueDelay", "ProfiledDelay", "NetworkModel", "build_model", "network_model"]


# ---------------------------------------------------------------------------- link delay models
@dataclass
class QueueDelay:
    """φ(σ) = a·L/σ + b, by default (a = 1, b = 0) the M/M/1 sojourn time L/σ.

    A link served at ĉ_l bit/s (ĉ_l/L packets/s) and loaded with m_l = ĉ_l − σ_l bit/s has
    the M/M/1 sojourn time 1/(ĉ_l/L − m_l/L) = L/σ_l: a function of the margin σ_l alone,
    as the paper's eq. 21 assumes, convex and decreasing, → ∞ as σ → 0, and at an empty
    link (σ = ĉ) the packet's own service time. It counts payload bits only (no MAC/PHY
    overhead): it is a model, not the DCF. φ'(σ) = −aL/σ², φ'^{-1}(g) = √(aL/−g) (g < 0).
    """

    L: float
    a: float = 1.0
    b: float = 0.0

    def phi(self, sigma):
        return self.a * self.L / np.asarray(sigma, dtype=float) + self.b

    def dphi(self, sigma):
        return -self.a * self.L / np.asarray(sigma, dtype=float) ** 2

    def dphi_inv(self, g):
        """σ with φ'(σ) = g (g < 0); inf at g = 0."""
        g = np.asarray(g, dtype=float)
        with np.errstate(divide="ignore"):
            return np.sqrt(self.a * self.L / np.maximum(-g, 0.0))

    def inv(self, d):
        """σ with φ(σ) = d; inf when d ≤ b (no margin is enough)."""
        d = np.asarray(d, dtype=float)
        with np.errstate(divide="ignore"):
            return np.where(d > self.b, self.a * self.L / np.maximum(d - self.b, 0.0), np.inf)


@dataclass
class ProfiledDelay(QueueDelay):
    """φ(σ) = a·L/σ + b fitted to measured (σ, delay) pairs, as the paper profiles φ online.

    Weighted least squares with a, b ≥ 0 (``nnls``), weights 1/delay (relative errors:
    queueing delay noise grows with the delay), over the last ``window`` samples. The
    family keeps φ convex and decreasing whatever the data (which the double-price updates
    need, eq. 33); b absorbs the per-hop overhead that does not shrink with the margin.
    Until ``min_samples`` samples with two distinct σ arrived, a, b stay at the prior
    (the queue model). ``add`` refits each time (two parameters: cheap).
    """

    window: int = 200
    min_samples: int = 5
    samples: deque = field(default_factory=deque, repr=False)

    def add(self, sigma: float, delay: float) -> None:
        if sigma > 0 and delay > 0 and math.isfinite(sigma) and math.isfinite(delay):
            self.samples.append((float(sigma), float(delay)))
            while len(self.samples) > self.window:
                self.samples.popleft()
            self.fit()

    def fit(self) -> None:
        if len(self.samples) < self.min_samples:
            return
        s, d = np.array(self.samples).T
        if np.ptp(s) <= 1e-12 * s.max():
            return
        w = 1.0 / d
        (a, b), _ = nnls(np.column_stack([self.L / s, np.ones_like(s)]) * w[:, None], d * w)
        if a > 0:
            self.a, self.b = float(a), float(b)

    @classmethod
    def fitted(cls, L: float, sigmas: Sequence[float], delays: Sequence[float], **kw) -> "ProfiledDelay":
        p = cls(L, **kw)
        p.window = max(p.window, len(sigmas))
        for s, d in zip(sigmas, delays):
            p.add(s, d)
        return p


# ---------------------------------------------------------------------------- the model
@dataclass
class NetworkModel:
    """Loops, flows, links, capacities, Λ and the link delay models of one network.

    ``flow_loop[f]`` = index of h(f); ``flow_links[f]`` = indices of L(f) in hop order;
    ``vertices`` (K × L, bit/s) and ``sets`` list Λ's vertices r^I over the maximal
    independent sets, or are None when there are too many (the solvers then generate
    them with ``scheduler``). Derived: ``R`` (L × F, l ∈ L(f)), ``A`` (L × H, number of
    flows of h on l: link loads y = A z, loop prices κ = Aᵀ ν).
    """

    loops: list[str]
    flows: list[str]
    flow_loop: np.ndarray
    flow_links: list[list[int]]
    links: list[tuple]
    capacity: np.ndarray
    packet_bits: float
    conflict: Any
    vertices: np.ndarray | None
    sets: list[frozenset] | None
    phi: list
    scheduler: MaxWeightScheduler | None = None

    def __post_init__(self) -> None:
        self.flow_loop = np.asarray(self.flow_loop, dtype=int)
        self.capacity = np.asarray(self.capacity, dtype=float)
        self.R = np.zeros((len(self.links), len(self.flows)))
        for f, ls in enumerate(self.flow_links):
            self.R[ls, f] = 1.0
        G = np.zeros((len(self.flows), len(self.loops)))
        G[np.arange(len(self.flows)), self.flow_loop] = 1.0
        self.A = self.R @ G
        if self.scheduler is None:
            self.scheduler = MaxWeightScheduler(self.conflict)
        self._sched_pos = np.array([self.links.index(l) for l in self.scheduler.links], dtype=int)

    @property
    def c(self) -> float:
        """The normalising capacity (the largest link capacity)."""
        return float(self.capacity.max())

    @property
    def tau(self) -> float:
        """The packet time L/c: the unit of time of the scaled problems."""
        return self.packet_bits / self.c

    def loads(self, z) -> np.ndarray:
        return self.A @ np.asarray(z, dtype=float)

    def link_delays(self, sigma) -> np.ndarray:
        """φ_l(σ_l) per link (last axis: links)."""
        sigma = np.asarray(sigma, dtype=float)
        return np.stack([p.phi(sigma[..., l]) for l, p in enumerate(self.phi)], axis=-1)

    def delays(self, sigma) -> np.ndarray:
        """Σ_{l∈L(f)} φ_l(σ_l) per flow (last axis: flows)."""
        return self.link_delays(sigma) @ self.R

    def best_vertex(self, nu) -> tuple[np.ndarray, frozenset]:
        """Eq. 31: ĉ = argmax_{ĉ∈Λ} Σ ν_l ĉ_l, a vertex r^I (MWIS for weights ν_l c_l)."""
        nu = np.asarray(nu, dtype=float)
        if self.vertices is not None:
            k = int(np.argmax(self.vertices @ nu))
            return self.vertices[k].copy(), self.sets[k]
        return self._vertex(self.scheduler.select(list((nu * self.capacity)[self._sched_pos])))

    def greedy_vertex(self, nu) -> tuple[np.ndarray, frozenset]:
        """A heavy vertex fast: the greedy independent set for weights ν_l c_l (or the exact
        one when Λ's vertices are listed)."""
        if self.vertices is not None:
            return self.best_vertex(nu)
        return self._vertex(self.scheduler.greedy(list((np.asarray(nu, dtype=float) * self.capacity)[self._sched_pos])))

    def _vertex(self, chosen: frozenset) -> tuple[np.ndarray, frozenset]:
        return np.array([self.capacity[i] if l in chosen else 0.0 for i, l in enumerate(self.links)]), chosen


def build_model(topology, loops: Sequence[tuple[str, str, str]], capacity: float, packet_bits: float,
                routes: dict | None = None, delay=None, max_vertices: int = 5000, exact_limit: int = 60) -> NetworkModel:
    """The model of ``loops`` = [(name, plant node, controller node)] on a ``Topology``.

    Flows and routes as :mod:`cosim.packet_network` builds them (shortest paths unless
    ``routes[<loop>/<sensor|control>]`` gives the nodes); only links some flow uses enter
    the conflict graph (interference range = ``topology.cs_range``), as Λ restricted to
    them is all the problem sees. ``delay``: a callable link → delay model (default
    ``QueueDelay(packet_bits)``). Λ's vertices are listed if there are ≤ ``max_vertices``.
    """
    routes = routes or {}
    names, flows, flow_loop, flow_links, links = [], [], [], [], []
    index: dict[tuple, int] = {}
    for h, (name, plant, ctrl) in enumerate(loops):
        names.append(name)
        for kind, src, dst in (("sensor", plant, ctrl), ("control", ctrl, plant)):
            path = topology.route(src, dst, routes.get(f"{name}/{kind}"))
            ls = []
            for l in zip(path, path[1:]):
                if l not in index:
                    index[l] = len(links)
                    links.append(l)
                ls.append(index[l])
            flows.append(f"{name}/{kind}")
            flow_loop.append(h)
            flow_links.append(ls)
    conflict = conflict_graph(links, topology.positions, topology.cs_range)
    try:
        region = CapacityRegion(conflict, capacity, limit=max_vertices)
        vertices, sets = region.vertices, region.sets
    except ValueError:
        vertices = sets = None
    phi = [delay(l) if delay else QueueDelay(float(packet_bits)) for l in links]
    return NetworkModel(names, flows, flow_loop, flow_links, links, np.full(len(links), float(capacity)), float(packet_bits),
                        conflict, vertices, sets, phi, MaxWeightScheduler(conflict, exact_limit))


def network_model(experiment, delay=None, **kw) -> NetworkModel:
    """The model of a packet-network experiment (an ``Experiment`` or ``load_experiment``'s tuple)."""
    from .packet_network import build_topology, loop_nodes

    if isinstance(experiment, tuple):
        experiment = experiment[0]
    spec = experiment.network
    loops = [(lp.name, p, c) for lp, (p, c) in zip(experiment.loops, loop_nodes(experiment))]
    return build_model(build_topology(spec), loops, spec.capacity, 8 * spec.packet_size, spec.routes, delay, **kw)
