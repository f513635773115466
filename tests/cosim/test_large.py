"""Large scenarios: the ``generate:`` loop generator and the experiments/large files."""

from __future__ import annotations

from pathlib import Path

import networkx as nx
import pytest

from cosim.errors import ConfigError
from cosim.scenario.loading import load_experiment, parse_experiment
from cosim.scenario.network_checks import build_topology
from cosim.run import run_experiment

LARGE = Path(__file__).resolve().parents[2] / "experiments" / "large"

GRID = """
name: g
duration: 2
network:
  kind: packet
  topology: {{grid: {{rows: {rows}, cols: {cols}, spacing: 200}}}}
trace: {{level: off}}
generate:
  count: {count}
  hops: {hops}
  seed: {seed}
  sampling: {{policy: fixed, period: 0.1}}
  disturbance: {{psd: 1.0, bursts: {{every: 15, duration: 1, start: 15}}}}
  disturbed_every: 2
  stagger: 0.5
{extra}"""


def grid(rows=4, cols=4, count=8, hops=1, seed=0, extra="", overrides=()):
    return parse_experiment(GRID.format(rows=rows, cols=cols, count=count, hops=hops, seed=seed, extra=extra), "g.yaml",
                            list(overrides))[0]


def hop_distance(exp, a, b):
    return nx.shortest_path_length(build_topology(exp.network).graph, a, b)


def test_expansion_is_deterministic_and_seeded():
    a, b, c = grid(seed=3), grid(seed=3), grid(seed=4)
    assert a.model_dump() == b.model_dump()
    pairs = lambda e: [(lp.plant.node, lp.controller.node) for lp in e.loops]
    assert pairs(a) != pairs(c)


@pytest.mark.parametrize("hops", [1, 2, 3])
def test_pairs_are_at_the_hop_distance_on_distinct_nodes_with_unique_names(hops):
    exp = grid(rows=6, cols=6, count=18 if hops < 3 else 12, hops=hops)
    names = [lp.name for lp in exp.loops]
    assert names == [f"loop{i + 1}" for i in range(len(exp.loops))]
    nodes = [n for lp in exp.loops for n in (lp.plant.node, lp.controller.node)]
    assert len(set(nodes)) == len(nodes)  # per_node 1
    for lp in exp.loops:  # hop distance by networkx on the 4-neighbour grid (200 m, 250 m range)
        assert hop_distance(exp, lp.plant.node, lp.controller.node) == hops


def test_a_hop_range_and_shared_nodes():
    exp = grid(rows=3, cols=3, count=12, hops="[1, 2]", extra="  per_node: 3\n")
    uses = {}
    for lp in exp.loops:
        assert 1 <= hop_distance(exp, lp.plant.node, lp.controller.node) <= 2
        for n in (lp.plant.node, lp.controller.node):
            uses[n] = uses.get(n, 0) + 1
    assert max(uses.values()) <= 3 and sum(uses.values()) == 24


def test_disturbance_pattern():
    exp = grid(count=8)
    disturbed = [lp.plant.disturbance for lp in exp.loops]
    assert [d is not None for d in disturbed] == [False, True] * 4  # every 2nd plant
    starts = [d.bursts.start for d in disturbed if d is not None]
    assert starts == [15 % 15, 0.5, 1.0, 1.5]  # (15 + 0.5 k) mod 15


def test_overrides_reach_the_generator_and_the_generated_loops():
    exp = grid(overrides=["generate.count=4", "loops.2.sampling.period=0.05"])
    assert len(exp.loops) == 4
    assert [lp.sampling.period for lp in exp.loops] == [0.1, 0.1, 0.05, 0.1]


@pytest.mark.parametrize("kwargs, extra, message", [
    (dict(count=9, rows=4, cols=4), "", "generate.hops: cannot place 9 loops"),  # 18 endpoints > 16 nodes
    (dict(hops=7), "", "generate.hops: cannot place 8 loops"),  # 4x4 grid: at most 6 hops
    (dict(count=0), "", "g.yaml:9: generate.count: expected an integer >= 1, got 0"),
    (dict(hops="[3, 1]"), "", "generate.hops: [3, 1]: min must be <= max"),
    (dict(), "  sampling_time: 0.1\n", "unknown key 'sampling_time'"),
    (dict(), "  plant: {fmu: robot_joint, node: n1}\n", "generate.plant: node is chosen by the generator"),
    (dict(), "loops: []\n", "give either loops or generate, not both"),
])
def test_bad_generator_input_is_one_config_error_line(kwargs, extra, message):
    text = GRID.format(**{**dict(rows=4, cols=4, count=8, hops=1, seed=0), **kwargs, "extra": extra})
    with pytest.raises(ConfigError) as e:
        parse_experiment(text, "g.yaml")
    assert message in str(e.value) and "\n" not in str(e.value)


def test_generator_needs_a_packet_network():
    text = GRID.format(rows=2, cols=2, count=1, hops=1, seed=0, extra="").replace("kind: packet", "kind: ideal")
    with pytest.raises(ConfigError, match="needs network.kind: packet"):
        parse_experiment(text, "g.yaml")


@pytest.mark.parametrize("name, loops, nodes", [("grid_50_loops", 50, 100), ("random_100_loops", 100, 250)])
def test_large_files_run_and_conserve_packets(tmp_path, name, loops, nodes):
    exp, _ = load_experiment(LARGE / f"{name}.yaml", ["duration=1.5", "trace.level=off"])
    assert len(exp.loops) == loops and len({lp.name for lp in exp.loops}) == loops
    topology = build_topology(exp.network)
    assert len(topology.nodes) == nodes
    for lp in exp.loops:  # every pair routable
        assert nx.has_path(topology.graph, lp.plant.node, lp.controller.node)
    report = run_experiment(exp, tmp_path / name, progress=False, plots=False)
    assert report["status"] == "completed" and len(report["loops"]) == loops
    flows = report["network"]["flows"]
    sent = sum(f["sent"] for f in flows)
    # both ends of every loop send once per 0.1 s / 0.2 s instant from t = 0 through 1.5 s
    T = exp.loops[0].sampling.period
    assert sent == 2 * loops * (int(round(1.5 / T)))
    assert sent == sum(f["delivered"] + f["dropped"] for f in flows) + report["network"]["in_network"]


def test_a_bad_template_names_the_generator_field():
    text = GRID.format(rows=4, cols=4, count=8, hops=1, seed=0, extra="").replace("period: 0.1", "period: -1")
    with pytest.raises(ConfigError, match=r"^g.yaml:\d+: generate.sampling.period: expected a time in seconds > 0, got -1$"):
        parse_experiment(text, "g.yaml")


def test_the_network_running_ahead_changes_nothing(tmp_path, monkeypatch):
    """RTI.lookahead lets the packet network run its MAC events within one grant; granting
    each event on its own (no lookahead) must give the same report and trace, byte for byte."""
    from mcap.reader import make_reader

    from cosim.federates.rti import RTI

    def run(name):
        exp, _ = load_experiment(LARGE.parent / "single_hop.yaml", ["network.mac=dcf", "duration=8", "trace.level=packets"])
        run_experiment(exp, tmp_path / name, progress=False, plots=False)
        with open(tmp_path / name / "trace.mcap", "rb") as f:
            trace = [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=True)]
        return (tmp_path / name / "report.json").read_text(), trace

    ahead = run("ahead")
    monkeypatch.setattr(RTI, "lookahead", lambda self: (-1, False))  # (ns: nothing ahead)
    assert run("one_by_one") == ahead
