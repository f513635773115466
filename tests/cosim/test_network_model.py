"""Which network the model describes: conflict graph per MAC, nominal or calibrated link
capacities, and the optimum each gives, against independent truth.

Truths: Bianchi's saturation throughput written out again from the 802.11b constants
(192 µs PLCP at 1 Mbit/s, 28-byte MAC header, 14-byte ACK / CTS, 20-byte RTS; Wu et al.'s
retry-limited chain); max-weight's slot, one DATA frame; the single hop's closed forms with
per-link capacities c_l (complete conflict graph, one link per flow, φ(σ) = L/σ; loop h's
flows on links s(h), c(h), k_h = 1/c_{s(h)} + 1/c_{c(h)}, Λ = {Σ_l ĉ_l/c_l ≤ 1}):

    W^l:  max Σ U_h(z_h)  s.t.  Σ_h k_h z_h ≤ 1
    W1:   max Σ U_h(z_h)  s.t.  Σ_h k_h (z_h + L/D_h) ≤ 1
    W:    max Σ U_h(z_h)  s.t.  Σ_h 2 k_h z_h ≤ 1      ((21) with one hop: L/σ ≤ L/z, so σ ≥ z)

so with equal c and identical loops W's T* = 12 L/c: the six flows' payload is 6 L/T* = c/2,
50 % of the model's capacity; and hand-counted cliques of the grid's conflict graphs.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.adaptation.delay_tuning import adjust_delay_requirements, model_summary, solve_W_both
from cosim.scenario.loading import load_experiment
from cosim.adaptation.optimization import build_model, network_model, solve_W, solve_W1, solve_Wl
from cosim.scenario.network_checks import build_topology, loop_nodes

from .test_optimization import MIXED, ExpU

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "experiments" / "single_hop.yaml"
GRID_DCF = ROOT / "experiments" / "paper" / "grid_optimal.yaml"
GRID_MW = ROOT / "experiments" / "multi_hop_grid.yaml"
L = 2080.0

# 802.11b at 2 Mbit/s, typed in from the standard (IEEE 802.11-2016 §16, ns-2's frame sizes)
SLOT, SIFS = 20e-6, 10e-6
DIFS = SIFS + 2 * SLOT
PLCP = 192e-6                         # 144 + 48 bits at 1 Mbit/s
DATA = PLCP + 8 * (28 + 260) / 2e6    # 1.344 ms
ACK = PLCP + 8 * 14 / 1e6             # 304 µs
RTS = PLCP + 8 * 20 / 1e6
CTS = PLCP + 8 * 14 / 1e6
EIFS = SIFS + ACK + DIFS


def bianchi_truth(n, w=32, m=5, attempts=7, rts=False):
    """S = P_s P_tr E[P] / E[slot] (Bianchi eq. 13) with τ(p) of a chain of ``attempts``
    stages, W_i = 2^min(i, m) w (Wu et al. 2002), p = 1 − (1 − τ)^(n−1) by bisection."""
    def tau(p):
        return sum(p ** i for i in range(attempts)) / sum(p ** i * (w * 2 ** min(i, m) + 1) / 2 for i in range(attempts))

    lo, hi = 0.0, 1.0
    for _ in range(200):  # g(p) = p − (1 − (1 − τ(p))^(n−1)) is increasing in p
        p = 0.5 * (lo + hi)
        lo, hi = (lo, p) if p - (1 - (1 - tau(p)) ** (n - 1)) > 0 else (p, hi)
    t = tau(0.5 * (lo + hi)) if n > 1 else tau(0.0)
    p_tr = 1 - (1 - t) ** n
    p_s = n * t * (1 - t) ** (n - 1) / p_tr
    t_s = (RTS + SIFS + CTS + SIFS if rts else 0.0) + DATA + SIFS + ACK + DIFS
    t_c = (RTS if rts else DATA) + EIFS
    return p_s * p_tr * L / ((1 - p_tr) * SLOT + p_tr * p_s * t_s + p_tr * (1 - p_s) * t_c)


def model_of(path, *sets, **kw):
    exp, _ = load_experiment(path, list(sets))
    return network_model(exp, **kw)


def weighted_truth(utilities, k, budget):
    """argmax Σ U_h(z_h) s.t. Σ k_h z_h ≤ budget: U_h'(z_h) = k_h ν, bisection on log ν."""
    k = np.asarray(k, dtype=float)

    def z_of(nu):
        return np.array([max(u.dU_inv(kh * nu), 0.0) for u, kh in zip(utilities, k)])
    lo, hi = -60.0, 20.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if k @ z_of(math.exp(mid)) > budget else (lo, mid)
    return z_of(math.exp(hi))


# ------------------------------------------------------------------------- capacities per MAC
def test_single_hop_dcf_calibrated_is_bianchi_of_six_stations():
    m = model_of(SINGLE, "network.mac=dcf")
    assert (m.capacity_kind, m.interference, m.mac, m.phy_rate) == ("calibrated", "bidirectional", "dcf", 2e6)
    assert m.capacity == pytest.approx(np.full(6, bianchi_truth(6)), rel=1e-9)
    assert 1.03e6 < m.c < 1.05e6  # ≈ 1.04 Mbit/s of 260-byte payload: what DCF carries with six stations
    assert m.vertices == pytest.approx(m.c * np.eye(6))  # all in range: one link at a time


def test_dcf_calibration_follows_the_experiments_dcf_options():
    m = model_of(SINGLE, "network.mac=dcf", "network.dcf.cw_min=15", "network.dcf.short_retry_limit=4")
    assert m.capacity == pytest.approx(np.full(6, bianchi_truth(6, w=16, m=6, attempts=4)), rel=1e-9)
    rts = model_of(SINGLE, "network.mac=dcf", "network.dcf.rts_threshold=100")   # 288-byte MAC frame > 100
    assert rts.capacity == pytest.approx(np.full(6, bianchi_truth(6, rts=True)), rel=1e-9)
    basic = model_of(SINGLE, "network.mac=dcf", "network.dcf.rts_threshold=300")  # 288 ≤ 300: no RTS
    assert basic.capacity == pytest.approx(np.full(6, bianchi_truth(6)), rel=1e-9)


def test_maxweight_calibrated_is_one_payload_per_slot():
    m = model_of(SINGLE)  # experiments/single_hop.yaml runs max-weight
    assert (m.capacity_kind, m.interference, m.mac) == ("calibrated", "protocol", "maxweight")
    assert m.capacity == pytest.approx(np.full(6, L / 1.344e-3), rel=1e-12)  # 1.548 Mbit/s


def test_nominal_is_the_phy_rate_on_the_macs_graph():
    for path, sets, interference in [(SINGLE, ["network.mac=dcf"], "bidirectional"), (SINGLE, [], "protocol"),
                                     (GRID_DCF, [], "bidirectional"), (GRID_MW, [], "protocol")]:
        nominal = model_of(path, *sets, capacity="nominal")
        calibrated = model_of(path, *sets, capacity="calibrated")
        assert nominal.capacity_kind == "nominal" and np.all(nominal.capacity == 2e6)
        assert nominal.interference == calibrated.interference == interference
        assert set(map(frozenset, nominal.conflict.edges)) == set(map(frozenset, calibrated.conflict.edges))


def test_capacity_choice_comes_from_the_experiment():
    exp, _ = load_experiment(SINGLE, ["network.mac=dcf"])
    assert exp.adaptation.capacity == "calibrated" and network_model(exp).capacity_kind == "calibrated"
    assert network_model(load_experiment(SINGLE, ["adaptation.capacity=nominal"])).c == 2e6
    assert network_model(exp, capacity="nominal").c == 2e6
    assert network_model(exp, interference="protocol").interference == "protocol"
    with pytest.raises(ValueError, match="capacity"):
        network_model(exp, capacity="measured")


def test_grid_dcf_contenders_by_hand():
    # bidirectional 3×4 grid: n1→n2 hears the transmitters n1…n7 (S(7)), n2→n3 n1…n8 (S(8)),
    # n5→n6 ten, n6→n7 all twelve (tests/network/test_conflict.py counts them)
    m = model_of(GRID_DCF)
    c = dict(zip(m.links, m.capacity))
    for l, n in [(("n1", "n2"), 7), (("n2", "n3"), 8), (("n5", "n6"), 10), (("n6", "n7"), 12), (("n12", "n11"), 7)]:
        assert c[l] == pytest.approx(bianchi_truth(n), rel=1e-9), l


# ------------------------------------------------------------------------- the optimum on each model
@pytest.mark.parametrize("sets", [["network.mac=dcf"], []], ids=["dcf", "maxweight"])
def test_W_single_hop_calibrated_is_half_the_calibrated_capacity(sets):
    m = model_of(SINGLE, *sets)
    c = m.c
    us = [ExpU(1e5)] * 3
    w = solve_W(m, us)
    assert w.T == pytest.approx(np.full(3, 12 * L / c), rel=1e-3)  # dcf 23.9 ms, max-weight 16.1 ms
    assert w.z[m.flow_loop].sum() / c == pytest.approx(0.5, rel=1e-3)
    assert w.utilisation(m) == pytest.approx(0.5 * c / 2e6, rel=1e-3)  # the paper's: over the 2 Mbit/s PHY rate
    assert solve_Wl(m, us).T == pytest.approx(np.full(3, 6 * L / c), rel=1e-6)
    W, tuned = solve_W_both(m, us)
    assert tuned.converged and tuned.D == pytest.approx(W.T, rel=6e-3)  # T − D ≤ ε = D^l/100 = T*/200


def single_hop_unequal():
    exp, _ = load_experiment(SINGLE)
    loops = [(lp.name, p, c) for lp, (p, c) in zip(exp.loops, loop_nodes(exp))]
    caps = np.array([2.0e6, 1.0e6, 1.5e6, 0.8e6, 1.2e6, 1.8e6])  # in link order: loop1 sensor, control, loop2 …
    m = build_model(build_topology(exp.network), loops, caps, L, capacity_kind="calibrated")
    return m, 1 / caps[0::2] + 1 / caps[1::2]


def test_solvers_with_unequal_capacities_against_truth():
    m, k = single_hop_unequal()
    assert m.capacity.tolist() == [2.0e6, 1.0e6, 1.5e6, 0.8e6, 1.2e6, 1.8e6] and m.phy_rate == 2e6
    assert m.vertices == pytest.approx(np.diag(m.capacity))
    assert solve_Wl(m, MIXED).z == pytest.approx(weighted_truth(MIXED, k, 1.0), rel=1e-4)
    D = np.array([0.03, 0.04, 0.035])
    w1 = solve_W1(m, MIXED, D)
    assert w1.feasible and w1.z == pytest.approx(weighted_truth(MIXED, k, 1.0 - k @ (L / D)), rel=1e-4)
    assert solve_W(m, MIXED).z == pytest.approx(weighted_truth(MIXED, 2 * k, 1.0), rel=1e-3)


def test_double_price_with_unequal_capacities_reaches_W1():
    from cosim.adaptation.double_price import iterate, iterations_to

    m, _ = single_hop_unequal()
    D = [0.03, 0.04, 0.035]
    ref = solve_W1(m, MIXED, D)
    h = iterate(m, MIXED, D, iterations=3000)
    assert iterations_to(h, ref.total, tol=1e-3) is not None
    assert h.z_avg[-1] == pytest.approx(ref.z, rel=0.02)


def test_grid_Wl_is_the_hand_counted_clique_bound():
    # Bidirectional: n6↔n7 conflict with every link, so row 1's six links with them form a
    # clique, 6 z1 + 2 z2 ≤ c (row 3 likewise), and row 2 with n2↔n3 (or n10↔n11) another,
    # 2 z1 + 6 z2 ≤ c. Identical loops: z = c/8 meets all four with equality and the KKT
    # conditions hold with positive multipliers (6a + 2b = 4a + 12b = U'), so T^l = 8 L/c.
    # The protocol graph (DATA only) has 4-cliques on the rows' paths: T^l = 4 L/c.
    m = model_of(GRID_DCF, capacity="nominal")
    for K in [[("n1", "n2"), ("n2", "n3"), ("n3", "n4"), ("n4", "n3"), ("n3", "n2"), ("n2", "n1"), ("n6", "n7"), ("n7", "n6")],
              [("n5", "n6"), ("n6", "n7"), ("n7", "n8"), ("n8", "n7"), ("n7", "n6"), ("n6", "n5"), ("n2", "n3"), ("n3", "n2")]]:
        assert all(m.conflict.has_edge(a, b) for i, a in enumerate(K) for b in K[i + 1:])
    us = [ExpU(1e5)] * 3
    assert solve_Wl(m, us).T == pytest.approx(np.full(3, 8 * L / 2e6), rel=1e-6)
    p = model_of(GRID_DCF, capacity="nominal", interference="protocol")
    assert solve_Wl(p, us).T == pytest.approx(np.full(3, 4 * L / 2e6), rel=1e-6)


def test_grid_middle_loop_gets_the_largest_delay_under_bidirectional():
    us = [ExpU(1e5)] * 3
    m = model_of(GRID_DCF, capacity="nominal")
    w = solve_W(m, us)
    assert w.feasible and w.T[0] == pytest.approx(w.T[2], rel=1e-6) and w.T[1] > 1.1 * w.T[0]
    assert w.delays == pytest.approx(w.T[m.flow_loop], rel=1e-5)  # (21) tight: delay = T
    # Table I from just below W's optimum (a full run takes ~80 W1 solves): its D keep the order
    tuned = adjust_delay_requirements(m, us, lower=0.97 * w.T, a=5e-4, eps=2e-4)
    assert tuned.converged and tuned.D[1] > 1.1 * tuned.D[0] and tuned.D[0] == pytest.approx(tuned.D[2])
    assert tuned.D == pytest.approx(w.T, rel=0.03)  # the fixed point T(D) = D is not W's optimum in the grid
    # DATA only (the protocol graph), the three loops are alike
    wp = solve_W(model_of(GRID_DCF, capacity="nominal", interference="protocol"), us)
    assert wp.T == pytest.approx(np.full(3, wp.T[0]), rel=1e-4)


# ------------------------------------------------------------------------- the summary
def test_model_summary_says_which_network_and_its_optimum():
    us = [ExpU(1e5)] * 3
    m = model_of(SINGLE, "network.mac=dcf")
    s = model_summary(m, us)
    json.dumps(s, allow_nan=False)  # strict JSON
    assert (s["capacity"], s["interference"], s["mac"]) == ("calibrated", "bidirectional", "dcf")
    assert list(s["links"]) == ["n1->n4", "n4->n1", "n2->n5", "n5->n2", "n3->n6", "n6->n3"]
    assert s["links"]["n1->n4"] == pytest.approx(bianchi_truth(6), rel=1e-9) and set(s["contenders"].values()) == {6}
    T = 12 * L / m.c
    for key in ("W", "table_I"):
        assert list(s[key]["T"]) == ["loop1", "loop2", "loop3"]
        assert list(s[key]["T"].values()) == pytest.approx([T] * 3, rel=6e-3)
    assert list(s["table_I"]["D"].values()) == pytest.approx([T] * 3, rel=6e-3) and s["table_I"]["converged"]
    assert list(s["W"]["delay"].values()) == pytest.approx([T] * 3, rel=1e-3)
    assert list(s["Wl"]["T"].values()) == pytest.approx([T / 2] * 3, rel=1e-6)
    assert s["W"]["utilisation_of_capacity"] == pytest.approx(0.5, rel=1e-3)
    assert s["W"]["utilisation"] == pytest.approx(0.5 * m.c / 2e6, rel=1e-3)
    n = model_summary(model_of(SINGLE, "network.mac=dcf", capacity="nominal"), us, table_one=False)
    assert n["capacity"] == "nominal" and "contenders" not in n and "table_I" not in n
    assert set(n["links"].values()) == {2e6} and n["W"]["utilisation"] == pytest.approx(0.5, rel=1e-3)


def test_cosim_utility_json_with_the_model(capsys):
    from cosim.cli import main

    assert main(["utility", str(SINGLE), "--set", "network.mac=dcf", "--periods", "0.0125", "--json", "--model"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["loop1", "loop2", "loop3", "network_model"] and out["loop1"][0]["period"] == 0.0125
    nm = out["network_model"]
    assert nm["default"] == "calibrated" and nm["nominal"]["capacity"] == "nominal"
    assert nm["calibrated"]["links"]["n1->n4"] == pytest.approx(bianchi_truth(6), rel=1e-9)
    assert nm["nominal"]["W"]["T"]["loop1"] == pytest.approx(12 * L / 2e6, rel=1e-2)
