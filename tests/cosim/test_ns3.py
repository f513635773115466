"""The ns-3 backend of the network study (`cosim network --backend ns3`) against the Python
network, on the paper's single hop (six 260-byte flows, 802.11b DCF at 2 Mbit/s). ns-3 runs
in a child process (the CLI): cppyy's interpreter stays out of the test process."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import network.ns3
from cosim.cli import main
from cosim.errors import ConfigError
from cosim.federates.ns3_network import EXTRA, ns3_network_study
from cosim.scenario.loading import load_experiment

ROOT = Path(__file__).resolve().parents[2]
EXPERIMENT = ROOT / "experiments" / "single_hop.yaml"
PERIODS = [0.02, 0.015]  # below the knee (T ≈ 12.5 ms) on both
HAVE_NS3 = importlib.util.find_spec("ns") is not None and importlib.util.find_spec("cppyy") is not None
needs_ns3 = pytest.mark.skipif(not HAVE_NS3, reason="ns-3 is not installed (pip install -e '.[ns3]')")


def study(backend: str, periods: list[float]) -> dict:
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "network", str(EXPERIMENT), "--set", "network.mac=dcf",
                          "--periods", ",".join(map(str, periods)), "--duration", "20", "--backend", backend, "--json"],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def rows():
    both = study("both", PERIODS)
    return both["packet"], both["ns3"]


@needs_ns3
def test_below_the_knee_both_deliver_everything_with_delays_within_a_quarter(rows):
    python, ns3 = rows
    for a, b in zip(python, ns3):
        assert a["loss"] == b["loss"] == 0.0
        assert a["in_network"] <= 6 and b["in_network"] <= 6  # at most the packets of the last instant
        assert b["delivered"] + b["in_network"] == a["delivered"] + a["in_network"] == a["sent"]
        assert b["delay_mean"] == pytest.approx(a["delay_mean"], rel=0.25), (a["period"], a["delay_mean"], b["delay_mean"])


@needs_ns3
def test_the_frames_are_the_same_size_on_both(rows):
    """Airtime per delivered packet: DATA (PLCP 192 µs + 288 bytes at 2 Mbit/s) + ACK (304 µs)
    = 1.648 ms and the collisions' share. The datagram is 36 bytes short of the payload (LLC,
    IP, UDP headers), so the frames match; ns-3's is 7–9 % higher here, from stations that
    start within one clear-channel assessment of each other and collide (issue 16, point 5)."""
    python, ns3 = rows
    for a, b in zip(python, ns3):
        per_packet = [r["airtime"] * 20.0 / r["delivered"] for r in (a, b)]
        assert 1.648e-3 <= per_packet[0] <= 1.05 * 1.648e-3
        assert 1.0 <= per_packet[1] / per_packet[0] <= 1.10, per_packet


@needs_ns3
def test_the_same_seed_gives_the_same_ns3_rows(rows):
    _, ns3 = rows
    assert study("ns3", PERIODS[:1]) == ns3[:1]


def test_without_ns3_one_line_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    def missing():
        raise ImportError("No module named 'cppyy'")

    monkeypatch.setattr(network.ns3, "load", missing)
    exp, _ = load_experiment(EXPERIMENT, ["network.mac=dcf"])
    with pytest.raises(ConfigError, match="pip install"):
        ns3_network_study(exp, [0.02], 1.0)
    assert main(["network", str(EXPERIMENT), "--set", "network.mac=dcf", "--backend", "ns3", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"cosim: error: {EXTRA}"


def test_what_ns3_does_not_model_is_refused_in_one_line():
    exp, _ = load_experiment(EXPERIMENT, [])  # max-weight: no ns-3 counterpart
    with pytest.raises(ConfigError, match="mac: dcf"):
        ns3_network_study(exp, [0.02], 1.0)
    exp, _ = load_experiment(EXPERIMENT, ["network.mac=dcf", "network.cs_range=400"])
    with pytest.raises(ConfigError, match="cs_range"):
        ns3_network_study(exp, [0.02], 1.0)


FIXED = ["network.mac=dcf", "duration=8", "reference.period=2", "trace.level=packets"] + [
    f"loops.{i}.sampling.{k}={v}" for i in range(3) for k, v in (("policy", "fixed"), ("delay_requirement", 0.01))]


def run(tmp_path, name: str, kind: str) -> dict:
    args = [sys.executable, "-m", "cosim.cli", "run", str(EXPERIMENT), "-q", "--out", str(tmp_path / name)]
    for o in FIXED + [f"network.kind={kind}"]:
        args += ["--set", o]
    res = subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    return json.loads((tmp_path / name / "report.json").read_text())


@needs_ns3
def test_the_loops_run_over_ns3_as_over_the_python_network_and_replay(tmp_path):
    """network.kind: ns3 in cosim run: three loops at T = 12.5 ms (below the knee) deliver
    every packet on both networks, their delays within a quarter and their tracking errors
    within 10 % of each other; the same seed gives the same report; the trace replays to it."""
    ns3, python = run(tmp_path, "ns3", "ns3"), run(tmp_path, "packet", "packet")
    assert ns3["status"] == "completed" and ns3["network"]["kind"] == "ns3"
    for a, b in zip(python["loops"], ns3["loops"]):
        assert a["loss"] == b["loss"] == 0.0
        assert b["delay"] == pytest.approx(a["delay"], rel=0.25), (a, b)
        assert b["tracking_error"] == pytest.approx(a["tracking_error"], rel=0.10), (a, b)
    assert sum(f["delivered"] for f in ns3["network"]["flows"]) + ns3["network"]["in_network"] == \
        sum(f["sent"] for f in ns3["network"]["flows"])
    assert run(tmp_path, "ns3_again", "ns3") == ns3
    res = subprocess.run([sys.executable, "-m", "cosim.cli", "replay", str(tmp_path / "ns3" / "trace.mcap"), "--out",
                          str(tmp_path / "replay")], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "replay" / "report.json").read_bytes() == (tmp_path / "ns3" / "report.json").read_bytes()


def test_an_ns3_experiment_is_checked_like_a_packet_one():
    with pytest.raises(ConfigError, match="expected mac: dcf"):
        load_experiment(EXPERIMENT, ["network.kind=ns3"])  # single_hop schedules by max-weight
    with pytest.raises(ConfigError, match="adaptive sampling needs"):
        load_experiment(EXPERIMENT, ["network.kind=ns3", "network.mac=dcf"])  # no prices over ns-3 yet


@needs_ns3
def test_the_cca_window_brings_the_aligned_delays_to_ns3s(rows):
    """Every loop samples at the same instants: without the CCA window our stations sense
    each other's frame the instant it starts and queue behind it (delays ~19 % below
    ns-3's); with the DSSS aCCATime those deciding together collide, as on ns-3."""
    from cosim.federates.packet_network import network_study

    python, ns3 = rows
    exp, _ = load_experiment(EXPERIMENT, ["network.mac=dcf", "network.dcf.cca_time=15e-6"])
    with_cca = network_study(exp, PERIODS, 20.0)
    for a, c, b in zip(python, with_cca, ns3):
        assert abs(a["delay_mean"] / b["delay_mean"] - 1) > 0.15, (a["delay_mean"], b["delay_mean"])
        assert c["delay_mean"] == pytest.approx(b["delay_mean"], rel=0.10), (c["delay_mean"], b["delay_mean"])
        assert c["loss"] == 0.0
