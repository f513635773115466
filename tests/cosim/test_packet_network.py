"""The co-simulation over the packet-level network: wiring, accounting, errors."""

import json
from pathlib import Path

import pytest

from cosim.errors import ConfigError
from cosim.scenario.loading import load_experiment, parse_experiment
from cosim.federates.packet_network import network_study
from cosim.run import run_experiment

from .test_run import messages

ROOT = Path(__file__).resolve().parents[2]
SINGLE_HOP = (ROOT / "experiments" / "single_hop.yaml").read_text()
GRID = (ROOT / "experiments" / "multi_hop_grid.yaml").read_text()
FIXED = [f"loops.{i}.sampling.policy=fixed" for i in range(3)]  # the bundled scenarios adapt T by default


@pytest.mark.parametrize("mac", ["maxweight", "dcf"])
def test_single_hop_run_accounts_for_every_packet(tmp_path, mac):
    exp, _ = parse_experiment(SINGLE_HOP, "single_hop.yaml", [f"network.mac={mac}", "duration=4", "trace.level=packets"] + FIXED)
    report = run_experiment(exp, tmp_path / "r", source_text=SINGLE_HOP, progress=False, plots=False)
    net = report["network"]
    in_network = net["in_network"]
    assert sum(f["sent"] for f in net["flows"]) == sum(f["delivered"] + f["dropped"] for f in net["flows"]) + in_network
    assert net["utilization"] == pytest.approx(6 * 2080 / 0.0125 / 2e6, rel=2e-3)
    assert 0 < net["airtime"] <= 1 and net["links"]
    for f in net["flows"]:
        assert f["delay_mean"] > 0 and len(f["path"]) == 2  # one hop, and the network takes time
    events = [json.loads(d) for topic, _, d in messages(tmp_path / "r" / "trace.mcap") if topic == "/network/packets"]
    kinds = {e["event"] for e in events}
    assert {"enqueue", "transmit", "receive", "deliver"} <= kinds
    assert sum(e["event"] == "deliver" for e in events) == sum(f["delivered"] for f in net["flows"])


def test_grid_routes_are_the_shortest_paths_across(tmp_path):
    exp, _ = parse_experiment(GRID, "grid.yaml", ["network.mac=maxweight", "duration=2", "trace.level=off"])
    report = run_experiment(exp, tmp_path / "g", progress=False, plots=False)
    paths = {f["name"]: f["path"] for f in report["network"]["flows"]}
    assert paths["loop2/sensor"] == ["n5", "n6", "n7", "n8"] and paths["loop2/control"] == ["n8", "n7", "n6", "n5"]
    assert all(len(p) == 4 for p in paths.values())


@pytest.mark.parametrize("edit,expected", [
    (("node: n1}", "node: n9}"), "loops.0.plant.node: 'n9' is not a node of network.topology (nodes: n1, n2, n3, n4, n5, n6)"),
    (("n6: [100, 50]", "n6: [900, 50]"), "network.topology: node 'n6' at (900, 50) is out of range of every other node"),
    (("controller: {fmu: pi_controller, node: n4}", "controller: {fmu: pi_controller, node: n1}"), "loops.0: plant and controller are both on node 'n1'"),
    (("cs_range: 250 ", "cs_range: 100 "), "cs_range (100 m) must be >= tx_range (250 m)"),
    (("mac: maxweight", "mac: csma"), "network.mac: expected 'dcf' or 'maxweight', got 'csma'"),
    (("queue_limit: 50", "queue_limit: 0"), "network.queue_limit: expected an integer >= 1"),
])
def test_bad_packet_network_inputs_name_the_field(tmp_path, edit, expected):
    assert edit[0] in SINGLE_HOP
    text = SINGLE_HOP.replace(*edit, 1)
    with pytest.raises(ConfigError) as info:
        exp, _ = parse_experiment(text, "single_hop.yaml", ["duration=1"])
        run_experiment(exp, tmp_path / "x", progress=False)
    assert expected in str(info.value)
    assert not (tmp_path / "x").exists()


def test_unroutable_pair_names_the_two_nodes(tmp_path):
    text = GRID.replace("grid: {rows: 3, cols: 4, spacing: 200}", "nodes: {n1: [0, 0], n2: [200, 0], n4: [600, 0], n5: [800, 0], n8: [1000, 0], n9: [0, 200], n12: [200, 200]}")
    exp, _ = parse_experiment(text, "grid.yaml", ["duration=1"])
    with pytest.raises(ConfigError, match="loops.0: no route from 'n1' to 'n4'"):
        run_experiment(exp, tmp_path / "x", progress=False)


def test_network_study_shows_the_maxweight_saturation_at_six_slots():
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", ["network.mac=maxweight"])
    rows = network_study(exp, [0.0125, 0.0075], duration=5)
    below, above = rows
    assert below["loss"] == 0 and below["in_network"] == 0 and below["delay_max"] < 0.0125
    assert above["delay_mean"] > 10 * below["delay_mean"]  # beyond 6 × 1.344 ms per T the queues grow


def test_cosim_network_cli_prints_one_row_per_period(tmp_path, capsys):
    from cosim.cli import main

    from .test_run import cli

    # the rows through cosim.cli.main in this process; the refusal (exit 2, stderr) in a subprocess
    assert main(["network", str(ROOT / "experiments" / "single_hop.yaml"), "--set", "network.mac=maxweight",
                 "--periods", "0.02,0.01", "--duration", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["period"] for r in rows] == [0.02, 0.01]
    assert rows[1]["utilization"] == pytest.approx(2 * rows[0]["utilization"])
    bad = cli("network", str(ROOT / "experiments" / "single_hop.yaml"), "--periods", "0.01,fast", cwd=tmp_path)
    assert bad.returncode == 2 and "--periods '0.01,fast': expected comma-separated sampling times" in bad.stderr


def test_a_packet_whose_airtimes_end_at_an_instant_is_used_at_it():
    """One loop over one max-weight hop: each packet's delay is a whole number of slots (one
    data frame, 1.344 ms). At T = 2 slots the sensor sample arrives mid-period and the
    control, queued behind it, exactly at the next instant — the sum of float airtimes an ulp
    either side of it, counted at it: every sample is used at the first sampling instant at
    or after its arrival, in integer ns (in float seconds 362 of 399 controls were used a
    period late)."""
    from network.clock import to_ns
    from network.phy80211 import Timing

    from .test_loop import samples_used

    slot = to_ns(Timing(260).data)
    assert slot == 1_344_000
    T, n = 2 * slot, 400
    net = ("{kind: packet, mac: maxweight, capacity: 2.0e6, packet_size: 260, tx_range: 250, cs_range: 250, "
           "topology: {nodes: {n1: [0, 0], n2: [50, 0]}}}")
    ages, used, records = samples_used(net, T / 1e9, n, level="packets", nodes=(", node: n1", ", node: n2"))
    delivered = {(r["flow"], r["seq"]): to_ns(r["t"]) for topic, r in records
                 if topic == "/network/packets" and r["event"] == "deliver"}
    sent = {(r["flow"], r["seq"]): to_ns(r["t"]) for topic, r in records if topic == "/network/packets" and r["event"] == "enqueue"}
    assert {d - sent[key] for key, d in delivered.items() if key[0] == "joint/sensor"} == {slot}
    assert {d - sent[key] for key, d in delivered.items() if key[0] == "joint/control"} == {2 * slot}
    # the first instant at or after each arrival: the next one, for both
    first_use = {key: -(-d // T) * T for key, d in delivered.items()}
    assert all(first_use[key] == sent[key] + T for key in delivered)
    assert len(ages) == len(used) == n
    assert ages == [-1] + [T] * (n - 1)  # the plant: N of N controls one period old
    assert used == [-1] + list(range(n - 1))  # the controller: sample j at instant j + 1
