"""Conflict graph, independent sets and the feasible capacity region of a wireless network.

Wang et al., Sec. IV-C1. Under an interference model (the protocol model of DATA frames,
or its bidirectional form for DATA+ACK exchanges, :func:`conflict_graph`) two links
*conflict* when they cannot both transmit in the same slot. The *conflict graph* G_c has one
vertex per directed link and an edge between every conflicting pair. A set of links I
that may be active together is an *independent set* of G_c (no two of its links
adjacent). With link capacities c_l, activating I gives the rate vector

    r^I_l = c_l  if l ∈ I,   0 otherwise,

and time sharing between independent sets gives the feasible capacity region

    Λ := { Σ_I α_I r^I  :  Σ_I α_I = 1,  α_I ≥ 0 },

the convex hull of the r^I over all independent sets I (∅ included, so 0 ∈ Λ). A subset
of an independent set is independent, so Λ is downward closed in the nonnegative
orthant, and it is enough to list the *maximal* independent sets and ask for coverage
instead of equality:

    r ∈ Λ  ⇔  ∃ α ≥ 0 :  Σ_I α_I ≤ 1,  Σ_I α_I r^I ≥ r     (I maximal).

Conventions: the vertices of a conflict graph are link tuples ``(u, v)`` with an integer
node attribute ``index``; "link order" is by that index (node insertion order for a
graph without it). Every list this module returns is in a deterministic order.
"""

from __future__ import annotations

import math
from typing import Hashable, Mapping, Sequence

import networkx as nx
import numpy as np
from scipy.optimize import linprog

__all__ = [
    "INTERFERENCE_MODELS",
    "conflict_graph",
    "contenders",
    "link_order",
    "independent_sets",
    "CapacityRegion",
    "capacity_region",
    "in_capacity_region",
    "max_scaling",
    "schedule_fractions",
]

Link = tuple[Hashable, Hashable]

DEFAULT_LIMIT = 100_000
# HiGHS' default feasibility tolerances (1e-7) would blur points on the boundary of Λ
_HIGHS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


INTERFERENCE_MODELS = ("protocol", "bidirectional")


def conflict_graph(links: Sequence[Link], pos: Mapping[Hashable, Sequence[float]], interference_range: float,
                   model: str = "protocol") -> nx.Graph:
    """The conflict graph of directed ``links`` under an interference model.

    Links l1 = (u1, v1) and l2 = (u2, v2), l1 ≠ l2, with R = ``interference_range``:

    * ``model="protocol"`` (DATA frames only: a slotted MAC without ACKs, as
      :mod:`network.maxweight`) — they conflict iff they share a node,
      {u1, v1} ∩ {u2, v2} ≠ ∅ (a radio is half duplex and hears one frame at a time), or
      ‖pos[v1] − pos[u2]‖ ≤ R or ‖pos[v2] − pos[u1]‖ ≤ R (a receiver within R of the other
      transmitter is jammed);
    * ``model="bidirectional"`` (DATA u→v and ACK v→u: both ends of an 802.11 link
      transmit, and carrier sense makes transmitters within R defer to each other) — they
      conflict iff they share a node or min_{a∈{u1,v1}, b∈{u2,v2}} ‖pos[a] − pos[b]‖ ≤ R.

    Every protocol conflict is a bidirectional one. Vertices are the link tuples in the
    given order with attribute ``index`` (0, 1, …); the graph attribute ``interference``
    names the model. Distances are computed as in :class:`network.topology.Topology`
    (√Σ(Δx²)), so the two agree on ties exactly at R.
    """
    links = [tuple(l) for l in links]
    if model not in INTERFERENCE_MODELS:
        raise ValueError(f"interference model must be one of {', '.join(INTERFERENCE_MODELS)}, got {model!r}")
    if not (interference_range >= 0 and math.isfinite(interference_range)):
        raise ValueError(f"interference_range must be finite and ≥ 0, got {interference_range!r}")
    seen: set = set()
    for l in links:
        if len(l) != 2:
            raise ValueError(f"a link is a pair (u, v), got {l!r}")
        if l[0] == l[1]:
            raise ValueError(f"link {l!r} is a self-loop")
        if l in seen:
            raise ValueError(f"link {l!r} is listed twice")
        seen.add(l)
        for n in l:
            if n not in pos:
                raise ValueError(f"node {n!r} of link {l!r} has no position")

    g = nx.Graph(interference=model)
    g.add_nodes_from((l, {"index": i}) for i, l in enumerate(links))
    if len(links) < 2:
        return g
    ids = {n: k for k, n in enumerate({n: None for l in links for n in l})}
    u = np.array([ids[a] for a, _ in links])
    v = np.array([ids[b] for _, b in links])
    tx = np.array([pos[a] for a, _ in links], dtype=float).reshape(-1, 2)
    rx = np.array([pos[b] for _, b in links], dtype=float).reshape(-1, 2)

    def within(a, b):  # [i, j]: endpoint a of link i within R of endpoint b of link j
        return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)) <= interference_range

    jam = within(rx, tx)  # the receiver of link i hears the transmitter of link j
    if model == "bidirectional":  # the ACK makes the receiver a transmitter too: all four pairs
        jam = jam | within(tx, tx) | within(rx, rx)
    share = ((u[:, None] == u[None, :]) | (u[:, None] == v[None, :])
             | (v[:, None] == u[None, :]) | (v[:, None] == v[None, :]))
    c = np.triu(jam | jam.T | share, k=1)
    g.add_edges_from((links[i], links[j]) for i, j in zip(*np.nonzero(c)))
    return g


def contenders(conflict: nx.Graph) -> dict:
    """n_l: the distinct transmitting nodes (the u of each (u, v)) among l and its
    neighbours in ``conflict`` — the stations a link contends with if its neighbourhood
    were one collision domain (all saturated, all hearing each other)."""
    return {l: len({l[0], *(m[0] for m in conflict[l])}) for l in link_order(conflict)}


def link_order(conflict: nx.Graph) -> list:
    """The vertices of ``conflict`` by their ``index`` attribute (insertion order if absent)."""
    nodes = list(conflict)
    if nodes and all("index" in conflict.nodes[l] for l in nodes):
        return sorted(nodes, key=lambda l: conflict.nodes[l]["index"])
    return nodes


def independent_sets(conflict: nx.Graph, maximal: bool = True, limit: int = DEFAULT_LIMIT) -> list[frozenset]:
    """Independent sets of the conflict graph, as frozensets of links.

    ``maximal=True``: the maximal independent sets (no link can be added), i.e. the
    maximal cliques of the complement graph (Bron–Kerbosch, ``nx.find_cliques``). The
    empty graph has one, ∅. ``maximal=False``: every independent set, ∅ included
    (``nx.enumerate_all_cliques`` on the complement) — only for tiny graphs.

    Sorted by the tuple of link indices of each set. Raises ``ValueError`` once more than
    ``limit`` sets would be enumerated (their number can grow as 3^(L/3)).
    """
    order = link_order(conflict)
    idx = {l: i for i, l in enumerate(order)}
    # complement on integer labels: nx.complement drops node attributes, and ints sort
    comp = nx.complement(nx.relabel_nodes(conflict, idx, copy=True))
    if maximal:
        found = nx.find_cliques(comp) if order else iter([[]])
    else:
        found = _prepend_empty(nx.enumerate_all_cliques(comp))
    keys = []
    for s in found:
        if len(keys) >= limit:
            raise ValueError(f"more than {limit} {'maximal ' if maximal else ''}independent sets in a conflict graph "
                             f"of {len(order)} links: too many to enumerate (raise limit= if this is intended)")
        keys.append(tuple(sorted(s)))
    keys.sort()
    return [frozenset(order[i] for i in k) for k in keys]


def _prepend_empty(it):
    yield []
    yield from it


class CapacityRegion:
    """Λ of a conflict graph with link capacities, as its vertices r^I (I maximal).

    ``links`` are in link order, ``sets`` the maximal independent sets (order of
    :func:`independent_sets`), ``vertices[k, l] = r^{sets[k]}_l`` (shape K × L) and
    ``capacity[l] = c_l``. ``capacity`` is one c for every link, a mapping link → c_l ≥ 0,
    or a sequence of c_l in link order (unequal capacities: a calibrated network model).

    The LPs work in the normalised variables x_l = r_l / c_l, where each r^I is the 0/1
    incidence vector 1_I, which keeps HiGHS well conditioned for any rate unit. All three
    queries solve one LP, the *time share* needed to serve ``rates``:

        τ(r) = min { Σ_I β_I  :  Σ_I β_I r^I ≥ r,  β ≥ 0 }

    (the weighted fractional chromatic number of G_c with weights r_l / c_l). Then
    r ∈ Λ ⇔ τ(r) ≤ 1, and max { θ : θ r ∈ Λ } = 1 / τ(r), since θ r ∈ Λ with shares α is
    the same as β = α / θ serving r.
    """

    def __init__(self, conflict: nx.Graph, capacity: float | Mapping[Hashable, float] | Sequence[float], limit: int = DEFAULT_LIMIT):
        self.links = link_order(conflict)
        self.index = {l: i for i, l in enumerate(self.links)}
        if isinstance(capacity, Mapping):
            missing = [l for l in self.links if l not in capacity]
            if missing:
                raise ValueError(f"no capacity for link(s) {missing[:5]}")
            cap = np.array([float(capacity[l]) for l in self.links])
        elif np.ndim(capacity) == 0:
            cap = np.full(len(self.links), float(capacity))
        else:
            cap = np.asarray(capacity, dtype=float).reshape(-1)
            if cap.size != len(self.links):
                raise ValueError(f"{cap.size} capacities for {len(self.links)} links")
        if not np.all(np.isfinite(cap) & (cap >= 0)):
            raise ValueError(f"capacities must be finite and ≥ 0, got {cap.tolist()}")
        self.capacity = cap
        self.sets = independent_sets(conflict, maximal=True, limit=limit)
        self.incidence = np.zeros((len(self.sets), len(self.links)))
        for k, s in enumerate(self.sets):
            self.incidence[k, [self.index[l] for l in s]] = 1.0
        self.vertices = self.incidence * cap

    def __repr__(self) -> str:
        return f"CapacityRegion({len(self.links)} links, {len(self.sets)} maximal independent sets)"

    def _vector(self, rates) -> np.ndarray:
        """Rates as a vector in link order, from a mapping (missing links: 0) or a sequence."""
        if isinstance(rates, Mapping):
            extra = [l for l in rates if l not in self.index]
            if extra:
                raise ValueError(f"rate given for link(s) not in the conflict graph: {extra[:5]}")
            r = np.array([float(rates.get(l, 0.0)) for l in self.links])
        else:
            r = np.asarray(rates, dtype=float).reshape(-1)
            if r.size != len(self.links):
                raise ValueError(f"{r.size} rates for {len(self.links)} links")
        if not np.all(np.isfinite(r) & (r >= 0)):
            raise ValueError(f"rates must be finite and ≥ 0, got {r.tolist()}")
        return r

    def time_share(self, rates) -> tuple[float, np.ndarray | None]:
        """(τ(r), β): the least total time share serving ``rates`` and the shares β per
        set in ``sets``; (inf, None) when a link with rate > 0 has capacity 0."""
        r = self._vector(rates)
        need = r > 0
        if np.any(need & (self.capacity == 0)):
            return math.inf, None
        if not need.any():
            return 0.0, np.zeros(len(self.sets))
        x = r[need] / self.capacity[need]
        # τ is homogeneous, τ(s x) = s τ(x): solve at max x = 1 so that HiGHS' absolute
        # tolerances are relative to the largest load (tiny rates would fall below them)
        scale = float(x.max())
        a = self.incidence[:, need].T
        # every link is in some maximal set, so the LP is always feasible and bounded
        res = linprog(np.ones(len(self.sets)), A_ub=-a, b_ub=-x / scale, bounds=(0, None), method="highs", options=_HIGHS)
        if res.status != 0:
            raise RuntimeError(f"HiGHS failed on the capacity-region LP: {res.message}")
        beta = np.where(res.x > 1e-12, res.x, 0.0) * scale
        return float(res.fun) * scale, beta

    def contains(self, rates, tol: float = 1e-9) -> bool:
        """r ∈ Λ, i.e. τ(r) ≤ 1 + tol."""
        return self.time_share(rates)[0] <= 1.0 + tol

    def max_scaling(self, rates) -> float:
        """θ* = max { θ ≥ 0 : θ r ∈ Λ } = 1 / τ(r); inf for r = 0, 0 if r needs a dead link."""
        tau = self.time_share(rates)[0]
        return math.inf if tau == 0 else 1.0 / tau

    def schedule_fractions(self, rates, tol: float = 1e-9) -> dict[frozenset, float]:
        """Time shares α_I (I maximal, α_I > 0, in ``sets`` order) with Σ α_I ≤ 1 and
        Σ α_I r^I ≥ rates; the rest of the time, 1 − Σ α_I, may idle. Uses the least
        total share τ(r). Raises ``ValueError`` if ``rates`` ∉ Λ."""
        tau, beta = self.time_share(rates)
        if not tau <= 1.0 + tol:
            raise ValueError(f"rates are outside the capacity region: they need {tau:.6g} of the time (> 1)")
        return {s: float(b) for s, b in zip(self.sets, beta) if b > 0}


def capacity_region(conflict: nx.Graph, capacity: float | Mapping[Hashable, float] | Sequence[float], limit: int = DEFAULT_LIMIT) -> CapacityRegion:
    """Λ of ``conflict`` with capacities ``capacity`` (see :class:`CapacityRegion`)."""
    return CapacityRegion(conflict, capacity, limit)


def in_capacity_region(rates, conflict: nx.Graph, capacity, tol: float = 1e-9) -> bool:
    """Whether ``rates`` (mapping link → r_l or a sequence in link order) lies in Λ:
    ∃ α ≥ 0, Σ α_I ≤ 1, Σ α_I r^I ≥ rates (an LP, HiGHS)."""
    return CapacityRegion(conflict, capacity).contains(rates, tol)


def max_scaling(rates, conflict: nx.Graph, capacity) -> float:
    """The largest θ with θ · rates ∈ Λ (by LP, HiGHS): θ* = 1 / τ(rates)."""
    return CapacityRegion(conflict, capacity).max_scaling(rates)


def schedule_fractions(rates, conflict: nx.Graph, capacity, tol: float = 1e-9) -> dict[frozenset, float]:
    """Time shares α_I of maximal independent sets that serve feasible ``rates``."""
    return CapacityRegion(conflict, capacity).schedule_fractions(rates, tol)
