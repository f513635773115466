"""The ns-3 backend against the Python network, on the paper's single hop (six 260-byte
flows, 802.11b DCF at 2 Mbit/s): the network study (`cosim network --backend ns3`), the
loops over ns-3 in `cosim run` (fixed and adaptive sampling), and the glue's per-hop
counters and headers. Every ns-3 job runs in one child process (importing ns-3 takes
13–20 s; cppyy's interpreter stays out of the test process), one after the other: ns-3
keeps one simulator per process, destroyed between jobs."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import network.ns3
from network.phy80211 import CCA_TIME
from network.simulator import Network
from network.topology import Topology
from cosim.cli import main
from cosim.errors import ConfigError
from cosim.federates.rti import CausalityError
from cosim.federates.ns3_network import EXTRA, ns3_network_study
from cosim.scenario.loading import load_experiment

ROOT = Path(__file__).resolve().parents[2]
EXPERIMENT = ROOT / "experiments" / "single_hop.yaml"
PERIODS = [0.02, 0.015]  # below the knee (T ≈ 12.5 ms) on both
HAVE_NS3 = importlib.util.find_spec("ns") is not None and importlib.util.find_spec("cppyy") is not None
needs_ns3 = pytest.mark.skipif(not HAVE_NS3, reason="ns-3 is not installed (pip install -e '.[ns3]')")

# the Python DCF with ns-3's PHY: the clear-channel assessment time and preamble detection
PHY = ["network.dcf.cca_time=15e-6", "network.dcf.capture=true"]
# 10 s per period: every compared number as over 20 s (delays 4.4 / 5.1 % apart, airtime per
# packet 0.3 / 0.1 %, the CCA window's 5.0 / 5.8 % and without it 20.5 / 19.2 %)
STUDY_DURATION = 10.0
STUDY = ["network", str(EXPERIMENT), "--set", "network.mac=dcf", "--duration", str(STUDY_DURATION), "--json"] + [
    a for o in PHY for a in ("--set", o)]

FIXED = ["network.mac=dcf", "duration=8", "reference.period=2", "trace.level=packets"] + PHY + [
    f"loops.{i}.sampling.{k}={v}" for i in range(3) for k, v in (("policy", "fixed"), ("delay_requirement", 0.01))]
# adaptive from a start that does not hold the answer: T = 40 ms and cold prices; D fixed at
# 20 ms (feasible on both: Table I's D search is the 180 s run of docs/science/validation.md)
ADAPTIVE = ["network.mac=dcf", "duration=20", "adaptation.start=cold"] + PHY + [
    f"loops.{i}.sampling.{k}={v}" for i in range(3) for k, v in (("period", 0.04), ("delay_requirement", 0.02))]


GRID = ROOT / "experiments" / "paper" / "grid_optimal.yaml"
# the middle row's relay down and back, then moved out of range and back
EVENTS = ["duration=30", "network.events=[{at: 8, down: n6}, {at: 16, up: n6}, {at: 20, move: {n6: [200, -1000]}}, "
          "{at: 25, move: {n6: [200, -200]}}]"]


# the single hop at T = 20 ms through 90 % loss on every link, a rate step and a burst on one link
BURSTS = ["duration=20", "network.mac=dcf"] + PHY + [f"loops.{i}.sampling.{k}={v}" for i in range(3) for k, v in (
    ("policy", "fixed"), ("period", 0.02), ("delay_requirement", 0.02))] + [
    "network.events=[{at: 5, until: 10, loss: {model: bernoulli, p: 0.9}}, {at: 12, until: 15, capacity: 1e6}, "
    "{at: 16, until: 18, loss: {model: bernoulli, p: 0.9}, link: n1-n4}]"]


def cosim_run(out: Path, options: list[str]) -> list[str]:
    return ["run", str(EXPERIMENT), "-q", "--out", str(out)] + [a for o in options for a in ("--set", o)]


# the glue on a chain a—b—c (200 m apart, 250 m range: a reaches c through b) and a single
# hop flooded past its queue: per-hop counters and the header's prices, read in the child;
# the glue's times are integer ns
CHECKS = """
from network.ns3 import Ns3Network
S = 1_000_000_000
out = {}
net = Ns3Network({"a": (0, 0), "b": (200, 0), "c": (400, 0)}, 250, 2e6, 1e6, 50, 31, 1023, 7, 4, None, 1)
f = net.add_flow("f", ["a", "b", "c"])
ab, bc = f.route
ab.price, bc.price = 1.0, 2.0
for k in range(20):
    net.send_at(50_000_000 * k, f, k, 260, mu=0.5)
net.run(S // 2)
ab.price = 4.0  # from t = 0.5 s on, the first hop stamps 4
net.run(2 * S)
out["chain"] = {"fates": net.fates(), "links": [[l.name, vars(l.stats), l.service_time, l.mu_seen] for l in f.route]}
net.close()
net = Ns3Network({"a": (0, 0), "b": (100, 0)}, 250, 2e6, 1e6, 5, 31, 1023, 7, 4, None, 1)
g = net.add_flow("g", ["a", "b"])
for k in range(60):
    net.send_at(0, g, k, 260)
net.run(50_000_000)
out["flood"] = {"fates": net.fates(), "link": vars(g.route[0].stats), "in_network": net.in_network}
net.close()
for kind, v in (("bernoulli", {"p": 0.3}), ("gilbert_elliott", {"p_gb": 0.05, "p_bg": 0.2, "loss_good": 0.0, "loss_bad": 0.9})):
    net = Ns3Network({"a": (0, 0), "b": (100, 0)}, 250, 2e6, 1e6, 50, 31, 1023, 7, 4, None, 1, loss=(kind, v))
    g = net.add_flow("g", ["a", "b"])
    net.send_periodic(g, 0, 5_000_000, 40 * S, 260)
    net.run(41 * S)
    out[kind] = {"fates": [f[4] for f in net.fates()], "link": vars(g.route[0].stats), "in_network": net.in_network}
    net.close()
for cs in (250, 450):  # a and c hidden from each other, or within carrier sense
    net = Ns3Network({"a": (0, 0), "b": (200, 0), "c": (400, 0)}, 250, 2e6, 1e6, 50, 31, 1023, 7, 4, None, 1, cs_range=cs)
    fa, fc = net.add_flow("fa", ["a", "b"]), net.add_flow("fc", ["c", "b"])
    for f in (fa, fc):
        net.send_periodic(f, 0, 10_000_000, 10 * S, 260)
    net.run(11 * S)
    out[f"pair{cs}"] = {"delivered": sum(1 for f in net.fates() if f[4] is None),
                        "attempts": sum(l.stats.attempts for l in net.link_list)}
    net.close()
# one packet a → b delivered at A ns: run ahead to A − 1 inclusive, to A exclusive, to A
# inclusive; then a send before ns-3's clock, and one at the limit of a run ahead
def hop():
    net = Ns3Network({"a": (0, 0), "b": (100, 0)}, 250, 2e6, 1e6, 50, 31, 1023, 7, 4, None, 1)
    return net, net.add_flow("h", ["a", "b"])
net, h = hop()
net.send_at(1_000_000, h, 0, 260)
net.run(S)
A = net.fates()[0][3]
net.close()
net, h = hop()
net.send_at(1_000_000, h, 0, 260)
steps = [[net.run_ahead(limit, inclusive), net.now, len(net.fates())] for limit, inclusive in ((A - 1, True), (A, False), (A, True))]
try:
    net.send_at(A - 1, h, 1, 260)
    refused = None
except Exception as e:
    refused = [type(e).__module__ + "." + type(e).__name__, str(e)]
net.close()
net, h = hop()
net.send_at(1_000_000, h, 0, 260)
net.run_ahead(A - 1, True)
net.send_at(A - 1, h, 1, 260)  # the RTI's next grant is at the limit or later
net.run(S)
out["exact"] = {"A": A, "steps": steps, "refused": refused, "at_limit": [[seq, sent] for _, seq, sent, *_ in net.fates()]}
net.close()
"""

# one child process: each job's stdout to <name>.out, exit codes to codes.json
RUNNER = """
import contextlib, json, sys
from cosim.cli import main
jobs, out = json.load(open(sys.argv[1])), sys.argv[2]
codes = {}
for name, job in jobs.items():
    with open(f"{out}/{name}.out", "w") as f, contextlib.redirect_stdout(f):
        if name == "checks":
            scope = {}
            exec(job, scope)
            print(json.dumps(scope["out"]))
            codes[name] = 0
        else:
            codes[name] = main(job)
json.dump(codes, open(f"{out}/codes.json", "w"))
"""


@pytest.fixture(scope="module")
def ns3_jobs(tmp_path_factory):
    """Every ns-3 job of this module, run once in one child process: name → its stdout
    (the study's JSON; the runs write their report.json under ``dir``)."""
    if not HAVE_NS3:
        pytest.skip("ns-3 is not installed (pip install -e '.[ns3]')")
    tmp = tmp_path_factory.mktemp("ns3")
    jobs = {
        "study": STUDY + ["--periods", ",".join(map(str, PERIODS)), "--backend", "both"],
        "study_again": STUDY + ["--periods", str(PERIODS[0]), "--backend", "ns3"],
        "fixed": cosim_run(tmp / "fixed", FIXED + ["network.kind=ns3"]),
        "fixed_again": cosim_run(tmp / "fixed_again", FIXED + ["network.kind=ns3"]),
        "adaptive": cosim_run(tmp / "adaptive", ADAPTIVE + ["network.kind=ns3"]),
        "events": ["run", str(GRID), "-q", "--out", str(tmp / "events")] + [a for o in EVENTS + ["network.kind=ns3"]
                                                                             for a in ("--set", o)],
        "bursts": cosim_run(tmp / "bursts", BURSTS + ["network.kind=ns3"]),
        "checks": CHECKS,
    }
    (tmp / "jobs.json").write_text(json.dumps(jobs))
    res = subprocess.run([sys.executable, "-c", RUNNER, str(tmp / "jobs.json"), str(tmp)], capture_output=True, text=True,
                         timeout=900, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    codes = json.loads((tmp / "codes.json").read_text())
    assert all(c == 0 for c in codes.values()), (codes, res.stderr[-2000:])
    out = {name: (tmp / f"{name}.out").read_text() for name in jobs}
    out["dir"] = tmp
    return out


@pytest.fixture(scope="module")
def rows(ns3_jobs):
    both = json.loads(ns3_jobs["study"])
    return both["packet"], both["ns3"]


def report(ns3_jobs, name: str) -> dict:
    return json.loads((ns3_jobs["dir"] / name / "report.json").read_text())


@needs_ns3
def test_below_the_knee_both_deliver_everything_with_delays_within_a_quarter(rows):
    """Below the knee, the Python DCF with ns-3's PHY options and ns-3 itself deliver every
    packet; mean delays within 25 % (60 s runs: within 9 %, docs/science/validation.md)."""
    python, ns3 = rows
    for a, b in zip(python, ns3):
        assert a["loss"] == b["loss"] == 0.0
        assert a["in_network"] <= 6 and b["in_network"] <= 6  # at most the packets of the last instant
        assert b["delivered"] + b["in_network"] == a["delivered"] + a["in_network"] == a["sent"]
        assert b["delay_mean"] == pytest.approx(a["delay_mean"], rel=0.25), (a["period"], a["delay_mean"], b["delay_mean"])


@needs_ns3
def test_the_frames_are_the_same_size_on_both(rows):
    """Airtime per delivered packet: DATA (PLCP 192 µs + 288 bytes at 2 Mbit/s) + ACK (304 µs
    at the 1 Mbit/s basic rate) = 1.648 ms and the collisions' share. The datagram is 36 bytes
    short of the payload (LLC, IP, UDP headers), so the frames match; with all six packets of
    an instant arriving together about half the attempts collide on both, and the two agree
    within 2 %."""
    python, ns3 = rows
    for a, b in zip(python, ns3):
        per_packet = [r["airtime"] * STUDY_DURATION / r["delivered"] for r in (a, b)]
        assert 1.10 * 1.648e-3 <= per_packet[0] <= 1.25 * 1.648e-3
        assert per_packet[1] == pytest.approx(per_packet[0], rel=0.02), per_packet


@needs_ns3
def test_the_same_seed_gives_the_same_ns3_rows(rows, ns3_jobs):
    _, ns3 = rows
    assert json.loads(ns3_jobs["study_again"]) == ns3[:1]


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


def python_run(tmp_path, name: str, options: list[str], experiment: Path = EXPERIMENT) -> dict:
    assert main(["run", str(experiment), "-q", "--out", str(tmp_path / name)] + [a for o in options for a in ("--set", o)]) == 0
    return json.loads((tmp_path / name / "report.json").read_text())


@needs_ns3
def test_the_loops_run_over_ns3_as_over_the_python_network_and_replay(tmp_path, ns3_jobs):
    """network.kind: ns3 in cosim run: three loops at T = 12.5 ms (below the knee) deliver
    every packet on both networks, their delays within a quarter and their tracking errors
    within 10 % of each other; the same seed gives the same report; the trace replays to it."""
    ns3, python = report(ns3_jobs, "fixed"), python_run(tmp_path, "packet", FIXED)
    assert ns3["status"] == "completed" and ns3["network"]["kind"] == "ns3"
    for a, b in zip(python["loops"], ns3["loops"]):
        assert a["loss"] == b["loss"] == 0.0
        assert b["delay"] == pytest.approx(a["delay"], rel=0.25), (a, b)
        assert b["tracking_error"] == pytest.approx(a["tracking_error"], rel=0.10), (a, b)
    assert sum(f["delivered"] for f in ns3["network"]["flows"]) + ns3["network"]["in_network"] == \
        sum(f["sent"] for f in ns3["network"]["flows"])
    assert report(ns3_jobs, "fixed_again") == ns3
    assert main(["replay", str(ns3_jobs["dir"] / "fixed" / "trace.mcap"), "--out", str(tmp_path / "replay")]) == 0
    assert (tmp_path / "replay" / "report.json").read_bytes() == (ns3_jobs["dir"] / "fixed" / "report.json").read_bytes()


@needs_ns3
def test_adaptive_sampling_over_ns3_finds_the_python_networks_sampling_time(tmp_path, ns3_jobs):
    """The cross-layer algorithm over ns-3, from T = 40 ms and cold prices: the link prices
    from ns-3's per-hop counters and the delay prices from its deliveries bring every loop
    to the sampling time the Python network's give (its mean over the second half of the run,
    within 5 %: T_h still wanders by ±4 % there, so the last update alone is no measure), far
    from where it started, with no packet lost."""
    from cosim.output.compare import load_run, read_trace

    ns3, python = report(ns3_jobs, "adaptive"), python_run(tmp_path, "adaptive", ADAPTIVE)
    assert ns3["status"] == "completed"
    runs = [load_run(path) for path in (tmp_path / "adaptive", ns3_jobs["dir"] / "adaptive")]
    for run in runs:
        read_trace(run)
    settled = [{name: float(np.mean(h["T"][h["t"] >= 10.0])) for name, h in run.adaptation.items()} for run in runs]
    for name in python["adaptation"]["loops"]:
        assert ns3["adaptation"]["loops"][name]["sampling_time"] < 0.6 * 0.04
        assert settled[1][name] == pytest.approx(settled[0][name], rel=0.05), (name, settled)
    assert all(l["loss"] == 0.0 for l in ns3["loops"])
    links = {l["name"]: l for l in ns3["network"]["links"]}
    assert len(links) == 6 and all(l["price"] > 0 for l in links.values())


@needs_ns3
def test_ns3_hops_count_and_stamp_as_the_python_links_do(ns3_jobs):
    """On a—b—c every hop counts each packet offered and delivered, reads μ_f in its header
    and adds its price as the frame goes through: 1 + 2 before the first hop's price turns
    4 at t = 0.5 s, 4 + 2 after; its MAC service time is at least the frames' air (DATA +
    ACK 1.648 ms each) and at most the hop delays and an ACK each. Flooded with 60 packets at once, a
    5-packet queue refuses what does not fit, counted `queue full` on the link and the
    packet alike: sent = delivered + dropped + still queued."""
    checks = json.loads(ns3_jobs["checks"])
    fates = checks["chain"]["fates"]
    assert len(fates) == 20 and all(reason is None for _, _, _, _, reason, _, _ in fates)
    for _, seq, sent, at, _, price, first in fates:
        assert (first, price) == ((1.0, 3.0) if at < 500_000_000 else (4.0, 6.0)), (seq, sent, at, price, first)
    assert any(f[3] < 500_000_000 for f in fates) and any(f[3] > 500_000_000 for f in fates)
    for name, stats, service, mu in checks["chain"]["links"]:
        assert stats["sent"] == stats["delivered"] == 20 and not stats["dropped"], name
        # the next node has the frame at the DATA's end; its sender's service ends at the ACK
        assert 20 * 1.648e-3 <= service <= stats["delay_sum"] + 20 * (10e-6 + 304e-6 + 2e-6), name  # (+ 2δ)
        assert mu == {"0": 0.5}, name
    flood = checks["flood"]
    link, lost = flood["link"], [f for f in flood["fates"] if f[4] is not None]
    assert lost and all(f[4] == "queue full" for f in lost)
    assert link["sent"] == 60 and link["dropped"] == {"queue full": len(lost)}
    assert link["delivered"] + len(lost) + flood["in_network"] == 60
    assert link["delivered"] == sum(1 for f in flood["fates"] if f[4] is None)


@needs_ns3
def test_ns3_runs_ahead_exactly_to_its_limit_and_refuses_a_send_in_its_past(ns3_jobs):
    """Times are integer ns on both sides: a run ahead to the instant A of a delivery runs it
    only when inclusive, and ns-3's clock never passes the limit (no ±1 ns stop), so a send
    at the limit — where the RTI grants next — is in ns-3's present; one before ns-3's clock
    is a CausalityError naming the flow and both times, not moved to now."""
    exact = json.loads(ns3_jobs["checks"])["exact"]
    A = exact["A"]
    assert A > 1_000_000
    (before, now0, n0), (exclusive, now1, n1), (inclusive, now2, n2) = exact["steps"]
    assert (before, n0) == (False, 0) and now0 <= A - 1
    assert (exclusive, n1) == (False, 0) and now1 <= A - 1
    assert (inclusive, n2) == (True, 1) and now2 == A
    kind, message = exact["refused"]
    assert kind == "network.clock.CausalityError" and CausalityError.__module__ == "network.clock"
    assert "'h'" in message and f"{A - 1} ns" in message and f"now {A} ns" in message
    assert exact["at_limit"] == [[0, 1_000_000], [1, A - 1]]  # sent when stamped


@needs_ns3
def test_ns3_loses_frames_as_the_experiments_loss_model_says(ns3_jobs):
    """One link, a packet every 5 ms for 40 s. Bernoulli p = 0.3 per DATA attempt: the
    attempts per packet are (1 − p⁷)/(1 − p) = 1.428 (the retry limit truncates the geometric
    series) and what the retry limit drops is `channel loss`; Gilbert–Elliott (p_gb 0.05,
    p_bg 0.2, loss 0.9 in Bad): the chain's stationary loss π_B·0.9 = 0.18 of the attempts."""
    checks = json.loads(ns3_jobs["checks"])
    for kind in ("bernoulli", "gilbert_elliott"):
        c = checks[kind]
        link, sent = c["link"], len(c["fates"]) + c["in_network"]
        assert sent == link["sent"] == 8000 and link["delivered"] == c["fates"].count(None)
        assert set(link["dropped"]) <= {"channel loss"} and set(c["fates"]) <= {None, "channel loss"}
        lost = (link["attempts"] - link["delivered"]) / link["attempts"]  # one link: every failure is the channel's
        if kind == "bernoulli":
            assert link["attempts"] / sent == pytest.approx((1 - 0.3 ** 7) / (1 - 0.3), rel=0.03)
            assert lost == pytest.approx(0.3, abs=0.015)
        else:
            assert lost == pytest.approx(0.2 * 0.9, abs=0.035)  # bursts of mean 5: ~360 independent draws


@needs_ns3
def test_a_carrier_sense_range_beyond_the_transmission_range_ends_the_hidden_terminals(ns3_jobs):
    """a → b ← c, 200 m apart, a packet each every 10 ms for 10 s at the same instants. With a
    and c hidden from each other (cs_range 250 m) most attempts collide at b; within carrier
    sense (450 m) they collide once per instant (both start at once) and then defer: 2
    attempts per packet on ns-3 as on the Python DCF with the CCA window — and, hidden, the
    Python DCF with preamble capture comes within 5 % of ns-3's attempts and deliveries."""
    checks = json.loads(ns3_jobs["checks"])
    hidden, sensed = checks["pair250"], checks["pair450"]
    assert sensed["delivered"] == 2000 and sensed["attempts"] / 2000 == pytest.approx(2.0, rel=0.02)
    assert hidden["attempts"] / hidden["delivered"] > 1.2 * sensed["attempts"] / 2000
    for cs, ns3 in ((250, hidden), (450, sensed)):
        topo = Topology({"a": (0.0, 0.0), "b": (200.0, 0.0), "c": (400.0, 0.0)}, 250, cs)
        net = Network(topo, mac_options={"cca_time": CCA_TIME, "capture": True}, rng=np.random.default_rng(1))
        flows = [net.add_flow("fa", "a", "b"), net.add_flow("fc", "c", "b")]
        for k in range(1000):
            for f in flows:
                net.sim.schedule(k * 0.01, net.send, f, 260)
        net.run(11.0)
        delivered = sum(f.stats.delivered for f in flows)
        assert delivered == pytest.approx(ns3["delivered"], rel=0.05)
        assert net.mac.attempts / delivered == pytest.approx(ns3["attempts"] / ns3["delivered"], rel=0.05), cs


@needs_ns3
def test_network_events_on_ns3_reroute_as_on_the_python_network(tmp_path, ns3_jobs):
    """The grid with n6 down at 8 s, up at 16 s, moved out of range at 20 s and back at 25 s:
    on ns-3 (the node placed out of every range, static routes rewritten a second later) loop
    2 takes the same detours at the same times as on the Python network, both lose its packets
    only while n6 is gone, and every packet is accounted for."""
    ns3, python = report(ns3_jobs, "events"), python_run(tmp_path, "events", EVENTS, GRID)
    assert ns3["status"] == python["status"] == "completed"
    assert [(e["t"], e["kind"], e["reroutes"]) for e in ns3["events"]] == \
        [(e["t"], e["kind"], e["reroutes"]) for e in python["events"]]
    assert [e["t"] for e in ns3["events"]] == [8.0, 16.0, 20.0, 25.0]
    for r in (ns3, python):
        flows = r["network"]["flows"]
        assert sum(f["sent"] for f in flows) == sum(f["delivered"] + f["dropped"] for f in flows) + r["network"]["in_network"]
        # the events cut only loop 2's path (the others may lose a packet to the grid's
        # hidden terminals, retry limit, as without events)
        assert all(not set(f["dropped_by_reason"]) - {"retry limit"} for f in flows if f["loop"] != "loop2")
        # n6 gone: loop 2's packets in flight are lost; back: at most a hidden-terminal
        # collision's (measured 20 then 1 on ns-3)
        assert r["events"][0]["lost"] > 0 and r["events"][1]["lost"] <= r["events"][0]["lost"] / 5
    assert any(f["dropped_by_reason"].get("link down") for f in ns3["network"]["flows"])


@needs_ns3
def test_loss_bursts_and_a_rate_step_on_ns3_as_on_the_python_network(tmp_path, ns3_jobs):
    """90 % loss on every link for 5 s loses about as many packets on both backends (the
    retry limit gives up on 0.9⁷ = 48 % of the packets, the queues overflow behind them), a
    burst on n1—n4 only loses loop 1's; at 1 Mbit/s the single hop still carries all."""
    ns3, python = report(ns3_jobs, "bursts"), python_run(tmp_path, "bursts", BURSTS)
    kinds = [(e["t"], e["kind"], e.get("links"), e.get("rate")) for e in python["events"]]
    assert [(e["t"], e["kind"], e.get("links"), e.get("rate")) for e in ns3["events"]] == kinds
    assert [k[1] for k in kinds] == ["loss", "loss end", "rate", "rate", "loss", "loss end"]
    for a, b in zip(python["events"], ns3["events"]):
        assert b["lost"] == pytest.approx(a["lost"], rel=0.4, abs=20), (a["t"], a["lost"], b["lost"])
    assert ns3["events"][0]["lost"] > 800 and ns3["events"][2]["lost"] == ns3["events"][3]["lost"] == 0
    lost = {f["name"]: f["dropped_by_reason"] for f in ns3["network"]["flows"]}
    assert all("channel loss" in v for v in lost.values())


def test_an_ns3_experiment_is_checked_like_a_packet_one():
    with pytest.raises(ConfigError, match="expected mac: dcf"):
        load_experiment(EXPERIMENT, ["network.kind=ns3"])  # single_hop schedules by max-weight


@needs_ns3
def test_the_cca_window_brings_the_aligned_delays_to_ns3s(rows):
    """Every loop samples at the same instants: without the CCA window our stations sense
    each other's frame the instant it starts and queue behind it (delays ~20 % below
    ns-3's); with the DSSS aCCATime those deciding together collide, as on ns-3."""
    from cosim.federates.packet_network import network_study

    _, ns3 = rows
    python = network_study(load_experiment(EXPERIMENT, ["network.mac=dcf"])[0], PERIODS, STUDY_DURATION)
    exp, _ = load_experiment(EXPERIMENT, ["network.mac=dcf", "network.dcf.cca_time=15e-6"])
    with_cca = network_study(exp, PERIODS, STUDY_DURATION)
    for a, c, b in zip(python, with_cca, ns3):
        assert abs(a["delay_mean"] / b["delay_mean"] - 1) > 0.15, (a["delay_mean"], b["delay_mean"])
        assert c["delay_mean"] == pytest.approx(b["delay_mean"], rel=0.10), (c["delay_mean"], b["delay_mean"])
        assert c["loss"] == 0.0
