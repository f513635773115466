"""Conflict graph, independent sets, capacity region and max-weight sets, each against an
independent truth: hand-worked layouts, brute force over subsets, closed forms."""

from __future__ import annotations

import itertools
import math
import random
from fractions import Fraction

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import linprog

from network.conflict import (CapacityRegion, capacity_region, conflict_graph, contenders, in_capacity_region,
                              independent_sets, max_scaling, schedule_fractions)
from network.topology import grid as grid_positions
from network.maxweight_sets import MaxWeightScheduler, greedy_weight_independent_set, max_weight_independent_set

# ---------------------------------------------------------------- helpers (the truths)


def pairs(g):
    return {frozenset(e) for e in g.edges}


def brute_conflicts(links, pos, r):
    """O(L²) protocol model, written out with math.dist."""
    out = set()
    for a, b in itertools.combinations(links, 2):
        share = bool(set(a) & set(b))
        jam = math.dist(pos[a[1]], pos[b[0]]) <= r or math.dist(pos[b[1]], pos[a[0]]) <= r
        if share or jam:
            out.add(frozenset((a, b)))
    return out


def brute_bidirectional(links, pos, r):
    """O(L²) bidirectional model: a shared node, or any endpoint of one within r of any of the other."""
    return {frozenset((a, b)) for a, b in itertools.combinations(links, 2)
            if set(a) & set(b) or min(math.dist(pos[x], pos[y]) for x in a for y in b) <= r}


def random_graph(n, p, rng):
    g = nx.Graph()
    g.add_nodes_from((i, {"index": i}) for i in range(n))
    g.add_edges_from((i, j) for i, j in itertools.combinations(range(n), 2) if rng.random() < p)
    return g


def all_independent(g):
    nodes = list(g)
    return [frozenset(s) for k in range(len(nodes) + 1) for s in itertools.combinations(nodes, k)
            if not any(g.has_edge(a, b) for a, b in itertools.combinations(s, 2))]


def maximal_only(g, sets):
    return [s for s in sets if not any(s < t for t in sets)]


def key(sets, g):
    return sorted(tuple(sorted(g.nodes[l]["index"] for l in s)) for s in sets)


def brute_mwis(g, w):
    """Max Σw over independent sets, ties to the largest Σ 2^-index (exact rationals)."""
    idx = {l: g.nodes[l]["index"] for l in g}
    best = max(all_independent(g), key=lambda s: (sum(Fraction(w[l]) for l in s if w[l] > 0) if all(w[l] > 0 for l in s) else -1,
                                                  sum(Fraction(1, 2 ** idx[l]) for l in s)))
    return best


def weight(s, w):
    return sum(Fraction(w[l]) for l in s)


# ---------------------------------------------------------------- conflict graph

LINE4 = {"A": (0.0, 0.0), "B": (200.0, 0.0), "C": (400.0, 0.0), "D": (600.0, 0.0)}
# tx range 250 m: only neighbours 200 m apart are linked, both directions
LINKS4 = [("A", "B"), ("B", "A"), ("B", "C"), ("C", "B"), ("C", "D"), ("D", "C")]


def test_line_of_four_by_hand():
    # 15 pairs. All share a node except the 4 pairs of {A,B}-links with {C,D}-links:
    #   A→B, C→D: rx B – tx C = 200        → conflict at R = 250
    #   A→B, D→C: rx B – tx D = 400, rx C – tx A = 400  → free at 250, conflict at 450
    #   B→A, C→D: rx A – tx C = 400, rx D – tx B = 400  → free at 250, conflict at 450
    #   B→A, D→C: rx C – tx B = 200        → conflict at R = 250
    g = conflict_graph(LINKS4, LINE4, 250)
    assert list(g) == LINKS4 and [g.nodes[l]["index"] for l in g] == list(range(6))
    free = {frozenset({("A", "B"), ("D", "C")}), frozenset({("B", "A"), ("C", "D")})}
    everything = {frozenset(p) for p in itertools.combinations(LINKS4, 2)}
    assert pairs(g) == everything - free
    assert pairs(conflict_graph(LINKS4, LINE4, 450)) == everything  # single collision domain
    assert pairs(conflict_graph(LINKS4, LINE4, 399.999)) == everything - free
    assert pairs(conflict_graph(LINKS4, LINE4, 400)) == everything  # ≤: exactly at R conflicts
    # the maximal independent sets at 250 m: the two free pairs and the two middle links alone
    assert independent_sets(g) == [frozenset({("A", "B"), ("D", "C")}), frozenset({("B", "A"), ("C", "D")}),
                                   frozenset({("B", "C")}), frozenset({("C", "B")})]


def test_chain_of_five_forward_links():
    # n1…n5 200 m apart, l_k = n_k → n_{k+1}, R = 250. Shared nodes: l1-l2, l2-l3, l3-l4.
    # Interference: l1-l3 (rx n2 – tx n3 = 200), l2-l4 (rx n3 – tx n4 = 200);
    # l1-l4: rx n2 – tx n4 = 400, rx n5 – tx n1 = 800 → free. Maximal sets {l1,l4}, {l2}, {l3}.
    pos = {f"n{k}": (200.0 * (k - 1), 0.0) for k in range(1, 6)}
    links = [(f"n{k}", f"n{k + 1}") for k in range(1, 5)]
    l1, l2, l3, l4 = links
    g = conflict_graph(links, pos, 250)
    assert pairs(g) == {frozenset(p) for p in [(l1, l2), (l2, l3), (l3, l4), (l1, l3), (l2, l4)]}
    assert independent_sets(g) == [frozenset({l1, l4}), frozenset({l2}), frozenset({l3})]
    assert nx.density(conflict_graph(links, pos, 450)) == 1.0  # rx n2 – tx n4 = 400 ≤ 450


def test_half_duplex_and_shared_receiver_conflict_at_zero_range():
    pos = {"a": (0, 0), "b": (1000, 0), "c": (0, 1000), "d": (3000, 3000)}
    links = [("a", "b"), ("b", "c"), ("c", "b"), ("a", "d")]
    g = conflict_graph(links, pos, 0.0)
    # a→b / b→c: u2 == v1; b→c / c→b: reverse; a→b / c→b: same receiver; a→b / a→d: same tx
    assert pairs(g) == {frozenset(p) for p in [(links[0], links[1]), (links[0], links[2]), (links[0], links[3]),
                                               (links[1], links[2])]}


def test_conflict_graph_rejects_bad_input():
    with pytest.raises(ValueError, match="self-loop"):
        conflict_graph([("A", "A")], LINE4, 100)
    with pytest.raises(ValueError, match="twice"):
        conflict_graph([("A", "B"), ("A", "B")], LINE4, 100)
    with pytest.raises(ValueError, match="position"):
        conflict_graph([("A", "Z")], LINE4, 100)
    with pytest.raises(ValueError, match="interference_range"):
        conflict_graph([("A", "B")], LINE4, -1)


def random_layouts(seed: int, trials: int = 40):
    """(trial, positions, links in range in random order, interference range) of random layouts."""
    rng = random.Random(seed)
    for trial in range(trials):
        n = rng.randint(2, 12)
        pos = {f"v{i}": (rng.uniform(0, 800), rng.uniform(0, 800)) for i in range(n)}
        tx = rng.uniform(150, 400)
        links = [(a, b) for a in pos for b in pos if a != b and math.dist(pos[a], pos[b]) <= tx]
        rng.shuffle(links)
        yield trial, pos, links, rng.uniform(0, 2.5 * tx)


def test_conflict_graph_matches_brute_force_on_random_layouts():
    for trial, pos, links, r in random_layouts(7):
        g = conflict_graph(links, pos, r)
        assert list(g) == links
        assert pairs(g) == brute_conflicts(links, pos, r), trial


# ---------------------------------------------------------------- bidirectional (DATA + ACK)


def test_bidirectional_line_of_four_by_hand():
    # The protocol model's two free pairs at 250 m (test_line_of_four_by_hand) conflict once
    # the ACK is on the air:
    #   A→B, D→C: the receivers B and C are 200 m apart: B's ACK to A jams C's reception of D
    #   B→A, C→D: the transmitters B and C are 200 m apart: C's DATA jams B's reception of A's ACK
    everything = {frozenset(p) for p in itertools.combinations(LINKS4, 2)}
    protocol = conflict_graph(LINKS4, LINE4, 250)
    bidirectional = conflict_graph(LINKS4, LINE4, 250, model="bidirectional")
    assert frozenset({("A", "B"), ("D", "C")}) not in pairs(protocol)
    assert frozenset({("B", "A"), ("C", "D")}) not in pairs(protocol)
    assert pairs(bidirectional) == everything
    assert protocol.graph["interference"] == "protocol" and bidirectional.graph["interference"] == "bidirectional"
    assert conflict_graph(LINKS4, LINE4, 250, "protocol").edges == protocol.edges  # the default is the protocol model
    assert independent_sets(bidirectional) == [frozenset({l}) for l in LINKS4]  # one link at a time
    # below the 200 m spacing only shared nodes conflict, in both models: {A,B}-links with {C,D}-links are free
    shared = {frozenset(p) for p in itertools.combinations(LINKS4, 2) if set(p[0]) & set(p[1])}
    assert pairs(conflict_graph(LINKS4, LINE4, 199.999, "bidirectional")) == shared
    assert pairs(conflict_graph(LINKS4, LINE4, 200, "bidirectional")) == everything  # ≤: exactly at R


def test_bidirectional_pairs_in_the_plane_by_hand():
    # l1 = a→b and l2 = c→d, R = 250; which pair of endpoints is close decides
    R = 250.0
    cases = {  # (positions of a, b, c, d): (protocol conflict, bidirectional conflict)
        "rx1-tx2 close": (((0, 0), (200, 0), (420, 0), (620, 0)), (True, True)),      # b–c = 220
        "rx1-rx2 close": (((0, 0), (200, 0), (620, 0), (420, 0)), (False, True)),     # b–d = 220, b–c = 420
        "tx1-tx2 close": (((200, 0), (0, 0), (420, 0), (620, 0)), (False, True)),     # a–c = 220, b–c = 420
        "tx1-rx2 close": (((200, 0), (0, 0), (620, 0), (420, 0)), (True, True)),      # a–d = 220
        "side by side": (((0, 0), (200, 0), (0, 240), (200, 240)), (False, True)),    # a–c = b–d = 240, b–c = a–d = 312
        "diagonal only": (((0, 0), (200, 0), (380, 180), (580, 180)), (False, False)),  # b–c = √(180² + 180²) = 254.6
        "far": (((0, 0), (200, 0), (1000, 0), (1200, 0)), (False, False)),
    }
    for name, ((a, b, c, d), (prot, bidi)) in cases.items():
        pos = {"a": a, "b": b, "c": c, "d": d}
        links = [("a", "b"), ("c", "d")]
        assert conflict_graph(links, pos, R).number_of_edges() == prot, name
        assert conflict_graph(links, pos, R, model="bidirectional").number_of_edges() == bidi, name


def test_bidirectional_matches_brute_force_and_contains_protocol():
    for trial, pos, links, r in random_layouts(13):
        g = conflict_graph(links, pos, r, model="bidirectional")
        assert list(g) == links and [g.nodes[l]["index"] for l in g] == list(range(len(links)))
        assert pairs(g) == brute_bidirectional(links, pos, r), trial
        assert pairs(conflict_graph(links, pos, r)) <= pairs(g), trial


def test_bidirectional_paper_grid_by_hand():
    # 3×4 grid, 200 m, R = 250 m: only the 4-neighbours (200 m) are in range, the diagonals
    # (283 m) are not. The loops' routes run along the rows, both directions: 18 links.
    pos = grid_positions(3, 4, 200.0)
    rows = [[f"n{4 * r + k}" for k in range(1, 5)] for r in range(3)]
    links = [l for row in rows for l in [*zip(row, row[1:]), *zip(row[:0:-1], row[-2::-1])]]
    assert len(links) == 18
    g = conflict_graph(links, pos, 250, model="bidirectional")
    # n6→n7: its endpoints and their neighbours are {n2, n3, n5, n6, n7, n8, n10, n11}, and every
    # row link has an end among them: it conflicts with all 17 others; its contenders are all 12 nodes
    assert g.degree(("n6", "n7")) == 17 and g.degree(("n7", "n6")) == 17
    # n1→n2: ends {n1, n2}, neighbours {n5, n3, n6}: all of row 1 (5 others) and n5↔n6, n6↔n7 (4): 9;
    # transmitters n1…n4 (row 1), n5, n6, n7
    assert g.degree(("n1", "n2")) == 9
    n = contenders(g)
    assert n[("n6", "n7")] == 12 and n[("n1", "n2")] == 7 and n[("n2", "n3")] == 8 and n[("n5", "n6")] == 10
    # protocol (DATA only), n6→n7: shared node: n7→n6, n5↔n6, n7↔n8 (5); a transmitter within R
    # of its receiver n7 (n3, n11): n3→n4, n3→n2, n11→n12, n11→n10 (4); a receiver within R of
    # its transmitter n6 (n2, n10), not yet counted: n1→n2, n9→n10 (2): 11
    assert conflict_graph(links, pos, 250).degree(("n6", "n7")) == 11
    assert pairs(conflict_graph(links, pos, 250)) == brute_conflicts(links, pos, 250)


def test_contenders_by_hand():
    # LINE4 at 250 m, protocol: A→B does not conflict with D→C, so its transmitters are A, B, C
    # (A→B itself, B→A, B→C, C→B, C→D); bidirectional: every link hears every other, all 4
    assert contenders(conflict_graph(LINKS4, LINE4, 250))[("A", "B")] == 3
    assert set(contenders(conflict_graph(LINKS4, LINE4, 250, "bidirectional")).values()) == {4}
    assert contenders(conflict_graph([("A", "B")], LINE4, 250)) == {("A", "B"): 1}


def test_conflict_graph_rejects_an_unknown_model():
    with pytest.raises(ValueError, match="interference model"):
        conflict_graph(LINKS4, LINE4, 250, model="physical")


# ---------------------------------------------------------------- independent sets


def test_independent_sets_match_brute_force():
    rng = random.Random(11)
    for trial in range(60):
        g = random_graph(rng.randint(0, 10), rng.random(), rng)
        everyone = all_independent(g)
        assert key(independent_sets(g), g) == key(maximal_only(g, everyone), g), trial
        assert key(independent_sets(g, maximal=False), g) == key(everyone, g), trial


def test_independent_sets_order_follows_index_and_limit_guards():
    g = nx.Graph()
    g.add_nodes_from([("z", {"index": 0}), ("a", {"index": 1}), ("m", {"index": 2})])
    g.add_edge("z", "a")
    assert independent_sets(g) == [frozenset({"z", "m"}), frozenset({"a", "m"})]
    assert independent_sets(g, maximal=False) == [frozenset(), frozenset({"z"}), frozenset({"z", "m"}),
                                                   frozenset({"a"}), frozenset({"a", "m"}), frozenset({"m"})]
    perfect_matching = nx.Graph([(2 * k, 2 * k + 1) for k in range(4)])  # 2^4 = 16 maximal sets
    assert len(independent_sets(perfect_matching)) == 16
    with pytest.raises(ValueError, match="more than 10"):
        independent_sets(perfect_matching, limit=10)


# ---------------------------------------------------------------- max-weight independent set


def test_mwis_matches_brute_force_with_float_weights():
    rng = random.Random(3)
    for trial in range(150):
        g = random_graph(rng.randint(1, 10), rng.random(), rng)
        w = {l: rng.uniform(-0.3, 1.0) * 10 ** rng.randint(-3, 3) for l in g}
        best = brute_mwis(g, w)
        got = max_weight_independent_set(g, w)
        assert weight(got, w) == weight(best, w), trial
        assert got == best, trial  # same tie-break rule, so the same set


def test_mwis_ties_are_broken_towards_low_indices():
    rng = random.Random(5)
    for trial in range(100):
        g = random_graph(rng.randint(1, 9), rng.random(), rng)
        w = [rng.choice([0, 1, 1, 2]) for _ in g]
        s = MaxWeightScheduler(g)
        assert s.select(w) == brute_mwis(g, dict(enumerate(w))) == s.select(w), trial
        assert s.select({i: x for i, x in enumerate(w)}) == s.select(w)


def test_mwis_splits_components_and_uses_greedy_above_the_limit():
    rng = random.Random(9)
    for trial in range(10):
        g = nx.disjoint_union_all([random_graph(5, 0.4, rng) for _ in range(3)])
        nx.set_node_attributes(g, {l: l for l in g}, "index")
        w = {l: rng.random() for l in g}
        s = MaxWeightScheduler(g, exact_limit=5)
        assert s.select(w) == brute_mwis(g, w) and s.last_exact
    big = random_graph(200, 0.05, rng)
    w = [rng.random() for _ in big]
    s = MaxWeightScheduler(big)
    got = s.select(w)
    assert not s.last_exact and got == greedy_weight_independent_set(big, w)
    assert not any(big.has_edge(a, b) for a, b in itertools.combinations(got, 2))


def test_mwis_cheap_paths():
    k5 = nx.complete_graph(5)
    assert max_weight_independent_set(k5, [1, 3, 2, 3, 0]) == {1}  # single hop: heaviest, low index
    g = nx.path_graph(4)
    assert max_weight_independent_set(g, [0, -1, 2.5, 0]) == {2}
    assert max_weight_independent_set(g, [0, 0, 0, 0]) == frozenset()
    assert max_weight_independent_set(g, [1, 1, 1, 1]) == {0, 2}
    with pytest.raises(ValueError):
        max_weight_independent_set(g, [1, 1, math.nan, 1])
    with pytest.raises(ValueError):
        max_weight_independent_set(g, {"x": 1})


def interference_degree(g):
    """κ = max_l α(N(l)), brute force."""
    return max([max(len(s) for s in all_independent(g.subgraph(g[l]))) for l in g] + [0])


def test_greedy_by_hand():
    p3, p4 = nx.path_graph(3), nx.path_graph(4)
    assert greedy_weight_independent_set(p3, [2, 3, 2]) == {1}  # heaviest first: 3 < optimum 4
    assert max_weight_independent_set(p3, [2, 3, 2]) == {0, 2}
    assert greedy_weight_independent_set(p4, [1, 1, 1, 1]) == {0, 2}  # ties: lowest index first
    assert MaxWeightScheduler(p4, exact_limit=0).select([1, 1, 1, 1]) == {0, 2}


def test_greedy_is_independent_maximal_and_within_its_bound():
    rng = random.Random(13)
    for trial in range(150):
        g = random_graph(rng.randint(1, 10), rng.random(), rng)
        w = {l: rng.uniform(-0.2, 1.0) for l in g}
        got = greedy_weight_independent_set(g, w)
        assert not any(g.has_edge(a, b) for a, b in itertools.combinations(got, 2))
        assert all(w[l] > 0 for l in got)
        # maximal among positive links: every other positive link conflicts with a chosen one
        assert all(any(g.has_edge(l, m) for m in got) for l in g if w[l] > 0 and l not in got)
        opt = weight(brute_mwis(g, w), w)
        kappa = interference_degree(g)
        delta = max((d for _, d in g.degree), default=0)
        assert kappa <= max(delta, 1)
        assert weight(got, w) * max(kappa, 1) >= opt, trial


# ---------------------------------------------------------------- capacity region


def test_single_hop_region_is_the_simplex():
    links = [("a", "b"), ("b", "c"), ("c", "a"), ("a", "c")]
    g = conflict_graph(links, {"a": (0, 0), "b": (100, 0), "c": (0, 100)}, 500)
    cap = {links[0]: 1.0, links[1]: 2.0, links[2]: 4.0, links[3]: 0.5}
    region = capacity_region(g, cap)
    assert len(region.sets) == 4 and np.allclose(region.vertices, np.diag([1.0, 2.0, 4.0, 0.5]))
    rng = np.random.default_rng(1)
    for _ in range(60):
        r = rng.uniform(0, 1, 4) * [cap[l] for l in links] * rng.uniform(0, 0.6)
        load = sum(r[i] / cap[l] for i, l in enumerate(links))  # Σ r_l / c_l
        if abs(load - 1) < 1e-3:
            continue
        assert region.contains(r) == (load < 1)
        assert in_capacity_region(dict(zip(links, r)), g, cap) == (load < 1)
        assert max_scaling(r, g, cap) == pytest.approx(1 / load, rel=1e-9)


def test_per_link_capacities_as_a_sequence():
    # l1 – l2 – l3 a path of conflicts, c = (1, 2, 4): Λ = {r1/1 + r2/2 ≤ 1, r2/2 + r3/4 ≤ 1}
    g = nx.Graph([("l1", "l2"), ("l2", "l3")])
    nx.set_node_attributes(g, {"l1": 0, "l2": 1, "l3": 2}, "index")
    region = CapacityRegion(g, np.array([1.0, 2.0, 4.0]))
    assert np.allclose(region.capacity, [1, 2, 4])
    assert np.allclose(region.vertices, [[1, 0, 4], [0, 2, 0]])
    assert region.vertices.tolist() == CapacityRegion(g, {"l1": 1.0, "l2": 2.0, "l3": 4.0}).vertices.tolist()
    assert region.time_share([0.5, 1.0, 0.0])[0] == pytest.approx(1.0)
    assert region.max_scaling([0.25, 0.5, 3.0]) == pytest.approx(1 / (0.25 + 0.75))
    with pytest.raises(ValueError, match="3 links"):
        CapacityRegion(g, [1.0, 2.0])


def test_three_link_path_region_closed_form():
    g = nx.Graph([("l1", "l2"), ("l2", "l3")])
    nx.set_node_attributes(g, {"l1": 0, "l2": 1, "l3": 2}, "index")
    c = 3.0
    region = CapacityRegion(g, c)
    assert region.sets == [frozenset({"l1", "l3"}), frozenset({"l2"})]
    rng = np.random.default_rng(2)
    checked = 0
    for _ in range(200):
        r1, r2, r3 = rng.uniform(0, 1.3 * c, 3) * rng.uniform(0, 1)
        worst = max(r1 + r2, r2 + r3) / c  # Λ = {r1 + r2 ≤ c, r2 + r3 ≤ c}
        if abs(worst - 1) < 1e-3:
            continue
        checked += 1
        assert region.contains([r1, r2, r3]) == (worst < 1)
        assert region.max_scaling([r1, r2, r3]) == pytest.approx(1 / worst, rel=1e-9)
        if worst < 1:
            alpha = region.schedule_fractions({"l1": r1, "l2": r2, "l3": r3})
            assert sum(alpha.values()) <= 1 + 1e-9
            served = sum(a * region.vertices[region.sets.index(s)] for s, a in alpha.items())
            assert np.all(served >= np.array([r1, r2, r3]) - 1e-9)
        else:
            with pytest.raises(ValueError, match="outside"):
                schedule_fractions([r1, r2, r3], g, c)
    assert checked > 150


def test_region_edge_cases():
    g = nx.path_graph(3)
    assert max_scaling([0, 0, 0], g, 1.0) == math.inf
    assert in_capacity_region([0, 0, 0], g, 1.0)
    assert max_scaling([1, 0, 0], g, {0: 0.0, 1: 1.0, 2: 1.0}) == 0.0  # a dead link carries nothing
    assert not in_capacity_region([1e-6, 0, 0], g, {0: 0.0, 1: 1.0, 2: 1.0})
    with pytest.raises(ValueError, match="≥ 0"):
        in_capacity_region([-1, 0, 0], g, 1.0)
    with pytest.raises(ValueError, match="not in the conflict graph"):
        in_capacity_region({7: 1.0}, g, 1.0)
    with pytest.raises(ValueError, match="no capacity"):
        capacity_region(g, {0: 1.0})


def direct_max_theta(g, cap, p):
    """max θ s.t. Σ_I α_I r^I ≥ θ p, Σ α_I = 1 over *all* independent sets (∅ included).
    Solved for p / max p (θ scales as 1 / p), so HiGHS' absolute tolerances stay relative."""
    s = p.max()
    p = p / s
    sets = all_independent(g)
    order = sorted(g, key=lambda l: g.nodes[l]["index"])
    V = np.array([[cap[l] if l in s else 0.0 for l in order] for s in sets])  # K × L
    # variables (α_1..α_K, θ): maximise θ
    cost = np.r_[np.zeros(len(sets)), -1.0]
    a_ub = np.c_[-V.T, p]
    a_eq = np.r_[np.ones(len(sets)), 0.0][None, :]
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(len(order)), A_eq=a_eq, b_eq=[1.0],
                  bounds=(0, None), method="highs")
    return -res.fun / s


@st.composite
def graph_caps_alpha(draw):
    n = draw(st.integers(1, 7))
    edges = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=15))
    g = nx.Graph()
    g.add_nodes_from((i, {"index": i}) for i in range(n))
    g.add_edges_from((a, b) for a, b in edges if a != b)
    cap = {i: draw(st.floats(0.1, 100.0)) for i in range(n)}
    k = len(independent_sets(g))
    alpha = draw(st.lists(st.floats(0.0, 1.0), min_size=k, max_size=k))
    total = draw(st.floats(0.0, 1.0))
    return g, cap, alpha, total


@settings(max_examples=150, deadline=None)
@given(graph_caps_alpha())
def test_time_sharing_points_are_inside_and_scaled_ones_outside(case):
    g, cap, alpha, total = case
    region = capacity_region(g, cap)
    a = np.array(alpha)
    a = a / a.sum() * total if a.sum() > 0 else a  # Σ α ≤ 1
    p = a @ region.vertices  # Σ α_I r^I
    assert region.contains(p)
    theta = region.max_scaling(p)
    assert theta >= 1 - 1e-9
    if p.sum() > 1e-6:
        assert theta == pytest.approx(direct_max_theta(g, cap, p), rel=1e-6)
        assert region.contains(theta * p, tol=1e-7)
        assert not region.contains(1.05 * theta * p)
