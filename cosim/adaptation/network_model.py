"""The network model of the cross-layer problem: loops, flows, links, Λ and the link delay φ.

Wang et al., Sec. IV-D. Loops h ∈ H each have two flows F(h) (``<loop>/sensor``
plant→controller, ``<loop>/control`` back) with rate z_h = L/T_h (L = packet_bits), flow f
crosses the links L(f), link l carries the flows F(l), gets the capacity share ĉ_l from the
schedule and keeps the VLCM (virtual link capacity margin) σ_l, with link delay φ(σ_l).
Λ is written with time shares α_I over the maximal independent sets I of the conflict
graph (:mod:`network.conflict`). The problems on this model and their solvers are in
:mod:`cosim.adaptation.optimization`.

Which network the model describes (:func:`network_model`, :func:`link_capacities`): the
conflict graph follows the MAC that runs — DCF: ``bidirectional`` (DATA u→v and ACK v→u,
both ends transmit); max-weight: ``protocol`` (DATA only, as the MAC's own schedule) —
and the link capacities c_l are, by ``adaptation.capacity``,

* ``nominal``: c_l = the PHY rate (``network.capacity``), time-shared: the paper's model;
* ``calibrated`` to the MAC: DCF: c_l = S(n_l), Bianchi's saturation payload throughput
  (:func:`network.analysis.dcf_capacity`, the experiment's ``network.dcf`` options) of
  n_l stations, n_l = the distinct transmitters among l and its conflict-graph neighbours.
  That treats l's neighbourhood as one collision domain of saturated stations all hearing
  each other: on the single hop that is Bianchi's own setting (n = 6: c_l = 1.043 Mbit/s
  of 260-byte payload; six links time-sharing it carry what DCF carries saturated); in
  multi-hop networks an approximation (hidden terminals collide more than it counts, and
  neighbours of l that do not hear each other contend less).
  Max-weight: c_l = 8·packet_size / slot, the slot being one DATA frame
  (:func:`network.analysis.slot_capacity`: 2080 bit / 1.344 ms = 1.548 Mbit/s).

Neither counts channel loss (``network.loss``) or retries: a lossy channel carries less.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import nnls

from network.analysis import dcf_capacity, slot_capacity
from network.conflict import INTERFERENCE_MODELS, CapacityRegion, conflict_graph, contenders, link_order
from network.maxweight_sets import MaxWeightScheduler

__all__ = ["CAPACITY_KINDS", "QueueDelay", "ProfiledDelay", "NetworkModel", "build_model", "network_model",
           "link_capacities", "link_attempts"]

CAPACITY_KINDS = ("nominal", "calibrated")
# the conflict graph of the MAC that runs: DCF's frames are DATA+ACK exchanges, max-weight's slots carry DATA only
MAC_INTERFERENCE = {"dcf": "bidirectional", "maxweight": "protocol"}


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


MIN_SPREAD = 0.01  # ProfiledDelay fits φ only to margins that differ by more than this part


@dataclass
class ProfiledDelay(QueueDelay):
    """φ(σ) = a·L/σ + b fitted to measured (σ, delay) pairs, as the paper profiles φ online.

    Weighted least squares with a, b ≥ 0 (``nnls``), weights 1/delay (relative errors:
    queueing delay noise grows with the delay), over the last ``window`` samples. The
    family keeps φ convex and decreasing whatever the data (which the double-price updates
    need, eq. 33); b absorbs the per-hop overhead that does not shrink with the margin.
    Until ``min_samples`` samples arrived whose σ spread over more than ``MIN_SPREAD`` of
    the largest, a, b stay at the prior (the queue model): over a narrower range a·L/σ and b
    cannot be told apart. (A link a rerouting brought into a route, far below its MAC's knee,
    measures σ ≈ ĉ_l at every update; fitted anyway, nnls gave a = 1e-13 — a flat φ whose
    φ' ≈ 0 lifted its flows' delay-price cap to 1e15 and μ_f to 1e12–1e13 for an update.)
    ``add`` refits each time (two parameters: cheap).
    """

    window: int = 200
    min_samples: int = 5
    samples: deque = field(default_factory=deque, repr=False)
    # the samples as two rows of floats, the newest at column _end − 1: ``fit`` reads a view
    # instead of converting the deque at every update (the same numbers, the same fit)
    _rows: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _end: int = field(default=0, init=False, repr=False, compare=False)

    def add(self, sigma: float, delay: float) -> None:
        if sigma > 0 and delay > 0 and math.isfinite(sigma) and math.isfinite(delay):
            self.samples.append((float(sigma), float(delay)))
            while len(self.samples) > self.window:
                self.samples.popleft()
            self._push(float(sigma), float(delay))
            self.fit()

    def _push(self, sigma: float, delay: float) -> None:
        rows, end, n = self._rows, self._end, len(self.samples)
        if rows is None or rows.shape[1] < 2 * n:  # first sample, or a wider window
            self._rows = np.empty((2, 2 * max(self.window, n)))
            self._rows[:, :n] = np.array(self.samples).T
            self._end = n
            return
        if end == rows.shape[1]:  # full: the n − 1 kept move to the front
            rows[:, :n - 1] = rows[:, end - n + 1:end]
            end = n - 1
        rows[0, end], rows[1, end] = sigma, delay
        self._end = end + 1

    def fit(self) -> None:
        n = len(self.samples)
        if n < self.min_samples:
            return
        if self._rows is not None and self._end >= n:
            s, d = self._rows[:, self._end - n:self._end]
        else:
            s, d = np.array(self.samples).T
        top = s.max()
        if top - s.min() <= MIN_SPREAD * top:  # (np.ptp, without its ~10 µs of overhead: refitted at every update)
            return
        w = 1.0 / d
        A = np.empty((len(s), 2))  # the floats of column_stack([L/s, 1]) · w, without its copies
        np.divide(self.L, s, out=A[:, 0])
        A[:, 0] *= w
        A[:, 1] = w
        (a, b), _ = nnls(A, d * w)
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

    Which network: ``capacity`` holds c_l per link [bit/s] (unequal when calibrated),
    ``capacity_kind`` says ``nominal`` or ``calibrated``, ``interference`` the conflict
    graph's model (``protocol`` or ``bidirectional``), ``mac`` the MAC it was calibrated
    to (None: none given) and ``phy_rate`` the channel's data rate (default: c), the
    denominator of the paper's utilisation.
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
    capacity_kind: str = "nominal"
    interference: str = "protocol"
    mac: str | None = None
    phy_rate: float | None = None

    def __post_init__(self) -> None:
        self.flow_loop = np.asarray(self.flow_loop, dtype=int)
        self.capacity = np.asarray(self.capacity, dtype=float)
        if self.phy_rate is None:
            self.phy_rate = self.c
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


def build_model(topology, loops: Sequence[tuple[str, str, str]], capacity, packet_bits: float,
                routes: dict | None = None, delay=None, max_vertices: int = 5000, exact_limit: int = 60, *,
                interference: str = "protocol", capacity_kind: str = "nominal", mac: str | None = None,
                phy_rate: float | None = None) -> NetworkModel:
    """The model of ``loops`` = [(name, plant node, controller node)] on a ``Topology``.

    Flows and routes as :mod:`cosim.federates.packet_network` builds them (shortest paths unless
    ``routes[<loop>/<sensor|control>]`` gives the nodes); only links some flow uses enter
    the conflict graph (``interference`` model, range ``topology.cs_range``), as Λ
    restricted to them is all the problem sees. ``capacity``: c_l [bit/s] — one number for
    every link, a mapping link → c_l, a sequence in link order (the order links are first
    used, loop by loop, sensor flow then control flow), or a callable (links, conflict
    graph) → one of these (capacities that depend on the graph, :func:`link_capacities`).
    ``capacity_kind``, ``mac`` and ``phy_rate`` are recorded on the model. ``delay``: a
    callable link → delay model (default ``QueueDelay(packet_bits)``). Λ's vertices are
    listed if there are ≤ ``max_vertices``.
    """
    if capacity_kind not in CAPACITY_KINDS:
        raise ValueError(f"capacity_kind must be one of {', '.join(CAPACITY_KINDS)}, got {capacity_kind!r}")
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
    conflict = conflict_graph(links, topology.positions, topology.cs_range, model=interference)
    if callable(capacity):
        capacity = capacity(list(links), conflict)
    if isinstance(capacity, Mapping):
        cap = np.array([float(capacity[l]) for l in links])
    else:  # a number, or one per link in link order
        cap = np.broadcast_to(np.asarray(capacity, dtype=float), (len(links),)).copy()
    if not np.all(np.isfinite(cap) & (cap > 0)):
        raise ValueError(f"link capacities must be finite and > 0, got {cap.tolist()}")
    try:
        region = CapacityRegion(conflict, cap, limit=max_vertices)
        vertices, sets = region.vertices, region.sets
    except ValueError:
        vertices = sets = None
    phi = [delay(l) if delay else QueueDelay(float(packet_bits)) for l in links]
    return NetworkModel(names, flows, flow_loop, flow_links, links, cap, float(packet_bits), conflict, vertices, sets, phi,
                        MaxWeightScheduler(conflict, exact_limit), capacity_kind, interference, mac,
                        None if phy_rate is None else float(phy_rate))


def link_capacities(spec, conflict, kind: str = "calibrated") -> np.ndarray:
    """c_l [bit/s] per link of ``conflict`` (link order) for a ``PacketNetwork`` spec (module docstring).

    ``nominal``: the PHY rate ``spec.capacity``. ``calibrated``, mac ``dcf``:
    S(n_l) = :func:`network.analysis.dcf_capacity` with n_l = :func:`network.conflict.contenders`
    (pass the bidirectional graph) and the spec's ``dcf`` options; mac ``maxweight``: one
    payload per DATA-frame slot, :func:`network.analysis.slot_capacity`.
    """
    if kind not in CAPACITY_KINDS:
        raise ValueError(f"capacity must be one of {', '.join(CAPACITY_KINDS)}, got {kind!r}")
    links = link_order(conflict)
    if kind == "nominal":
        return np.full(len(links), float(spec.capacity))
    if spec.mac == "maxweight":
        return np.full(len(links), slot_capacity(spec.packet_size, spec.capacity))
    if spec.mac != "dcf":
        raise ValueError(f"no calibrated capacity for mac {spec.mac!r}")
    d, n = spec.dcf, contenders(conflict)
    memo: dict[int, float] = {}  # S(n) depends on n alone: one Brent solve per distinct n
    for k in set(n.values()):
        memo[k] = dcf_capacity(k, spec.packet_size, cw_min=d.cw_min, cw_max=d.cw_max, retry_limit=d.short_retry_limit,
                               data_rate=spec.capacity, basic_rate=d.basic_rate, rts_threshold=d.rts_threshold)
    return np.array([memo[n[l]] for l in links])


def link_attempts(spec, conflict) -> np.ndarray:
    """Per link of ``conflict``, the DATA attempts per delivered packet beyond which c_l shrinks
    (c_l · a/attempts): a collision-free schedule (max-weight) carries one packet per attempt,
    so every extra attempt is airtime the channel took (loss, interference). On DCF none
    (inf): a sender cannot tell a collision from a loss, and the collisions of packets sent
    together overlap and cost little air — ns-3 takes 2.08 attempts per packet on the single
    hop at T = 20 ms, aligned, and still carries up to its knee; c_l (Bianchi's) already
    counts saturated collisions, and the delay price sees what the channel loses."""
    return np.full(len(link_order(conflict)), 1.0 if spec.mac == "maxweight" else math.inf)


def network_model(experiment, delay=None, capacity: str | None = None, **kw) -> NetworkModel:
    """The model of a packet-network experiment (an ``Experiment`` or ``load_experiment``'s tuple).

    It describes the MAC that runs (``network.mac``): its conflict graph
    (``MAC_INTERFERENCE``: DCF bidirectional, max-weight protocol; ``interference=`` in
    ``kw`` overrides it) and, by ``capacity`` (None: ``experiment.adaptation.capacity``),
    ``nominal`` or ``calibrated`` link capacities (:func:`link_capacities`) on that same graph.
    """
    from cosim.scenario.network_checks import build_topology, loop_nodes

    if isinstance(experiment, tuple):
        experiment = experiment[0]
    spec = experiment.network
    kind = experiment.adaptation.capacity if capacity is None else capacity
    if kind not in CAPACITY_KINDS:
        raise ValueError(f"capacity must be one of {', '.join(CAPACITY_KINDS)}, got {kind!r}")
    kw.setdefault("interference", MAC_INTERFERENCE[spec.mac])
    if kw["interference"] not in INTERFERENCE_MODELS:
        raise ValueError(f"interference must be one of {', '.join(INTERFERENCE_MODELS)}, got {kw['interference']!r}")
    loops = [(lp.name, p, c) for lp, (p, c) in zip(experiment.loops, loop_nodes(experiment))]
    return build_model(build_topology(spec), loops, lambda links, g: link_capacities(spec, g, kind), 8 * spec.packet_size,
                       spec.routes, delay, capacity_kind=kind, mac=spec.mac, phy_rate=spec.capacity, **kw)
