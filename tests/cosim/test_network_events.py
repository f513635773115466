"""network.events in cosim run: the paper's grid with the middle row's relay n6 down and
back, a loss burst, the report's per-event record, replay and determinism."""

import json
from pathlib import Path

import pytest
import yaml

from cosim.cli import main
from cosim.errors import ConfigError
from cosim.scenario.loading import load_experiment

ROOT = Path(__file__).resolve().parents[2]
GRID = ROOT / "experiments" / "paper" / "grid_optimal.yaml"


def grid_with_events(tmp_path: Path, events: list[dict], duration: float = 30.0) -> Path:
    d = yaml.safe_load(GRID.read_text())
    d["duration"] = duration
    d["network"]["events"] = events
    path = tmp_path / "grid_events.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def run(path: Path, out: Path) -> dict:
    assert main(["run", str(path), "-q", "--out", str(out)]) == 0
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def n6_down(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("events")
    path = grid_with_events(tmp, [{"at": 8, "down": "n6"}, {"at": 16, "up": "n6"},
                                  {"at": 22, "until": 25, "loss": {"model": "bernoulli", "p": 0.9}, "link": "n1-n2"}])
    return tmp, path, run(path, tmp / "a")


def test_the_middle_row_reroutes_around_its_dead_relay_and_back(n6_down):
    """n6 (on loop 2's row: n5 → n6 → n7 → n8) goes down at 8 s: a second later routing
    sends loop 2 around it, the other loops keep their rows; n6 is back at 16 s and so is
    the route at 17 s. Every loop's output stays bounded; every packet is accounted for."""
    _, _, report = n6_down
    assert report["status"] == "completed"
    down, up, burst, end = report["events"]
    assert (down["kind"], down["node"], down["t"], down["to"]) == ("down", "n6", 8.0, 16.0)
    (reroute,) = down["reroutes"]
    assert reroute["t"] == 9.0 and set(reroute["flows"]) == {"loop2/sensor", "loop2/control"}
    assert all("n6" not in path for path in reroute["flows"].values()) and not reroute["unreachable"]
    assert up["reroutes"][0]["flows"] == {"loop2/sensor": ["n5", "n6", "n7", "n8"], "loop2/control": ["n8", "n7", "n6", "n5"]}
    assert (burst["kind"], burst["until"], burst["to"], end["kind"]) == ("loss", 25.0, 25.0, "loss end")
    assert down["lost"] > 0 and burst["lost"] > 0
    for e in report["events"]:
        assert set(e["loops"]) == {"loop1", "loop2", "loop3"}
        assert all(v["worst_error"] is not None and v["worst_error"] < 2.0 for v in e["loops"].values())
    flows = report["network"]["flows"]
    assert sum(f["sent"] for f in flows) == sum(f["delivered"] + f["dropped"] for f in flows) + report["network"]["in_network"]
    # ... and per hop: the links' own counters (a hop counts a packet offered, delivered to
    # the next node, dropped there with a reason, or still on it at the end)
    links = report["network"]["links"]
    assert links and all(l["sent"] == l["delivered"] + l["dropped"] + l["queued"] for l in links)
    assert sum(l["queued"] for l in links) == report["network"]["in_network"]
    # (whether n6 or a hop into it had a packet queued when it died depends on the rates the
    # algorithm found: tests/network/test_faults.py drops a queue as link down deterministically)


def test_the_events_replay_and_repeat(n6_down, tmp_path):
    tmp, path, report = n6_down
    assert main(["replay", str(tmp / "a" / "trace.mcap"), "--out", str(tmp_path / "replay")]) == 0
    assert (tmp_path / "replay" / "report.json").read_bytes() == (tmp / "a" / "report.json").read_bytes()
    assert run(path, tmp_path / "again") == report


def test_events_are_checked_against_the_experiment():
    with pytest.raises(ConfigError, match=r"network.events.0.down: 'n13' is not a node"):
        load_experiment(GRID, ["network.events=[{at: 5, down: n13}]"])
    with pytest.raises(ConfigError, match=r"network.events.0.at: 500 s is not within the run"):
        load_experiment(GRID, ["network.events=[{at: 500, down: n6}]"])
    with pytest.raises(ConfigError, match="ns-3's 802.11b rates are 1e6, 2e6, 5.5e6 and 11e6"):
        load_experiment(GRID, ["network.kind=ns3", "network.events=[{at: 5, capacity: 3e6}]"])


def test_the_prices_conflict_neighbourhoods_follow_the_network():
    """After n6 goes down (and routing follows), every link's price neighbourhood is its
    conflict neighbourhood among the links that are up — none touching n6 — under the
    model's interference model; the links of the new route are priced too."""
    import contextlib

    from network.conflict import conflict_graph

    from cosim.run import build, load_models, simulate

    exp, _ = load_experiment(GRID, ["duration=4", "trace.level=off", "network.events=[{at: 1, down: n6}]",
                                    "network.route_detection=0.5"])
    with contextlib.ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        simulate(scenario, 4.0, False)
    cl = scenario.cross_layer
    net = scenario.network.network
    route = [l for f in net.flows if f.name.startswith("loop2/") for l in f.route]
    assert route and all(l in cl._by_link for l in route) and all("n6" not in (l.src, l.dst) for l in route)
    up = [i for i, s in enumerate(cl.links) if s.link.up]
    keys = [(cl.links[i].link.src, cl.links[i].link.dst) for i in up]
    g = conflict_graph(keys, net.topology.positions, net.topology.cs_range, model=cl.model.interference)
    for i, key in zip(up, keys):
        assert {keys[up.index(j)] for j in cl._neighbours[i]} == set(g.neighbors(key))
    for i, s in enumerate(cl.links):
        if "n6" in (s.link.src, s.link.dst):
            assert not s.link.up and cl._neighbours[i] == [] and i not in {j for nb in cl._neighbours for j in nb}


def test_scheduled_on_the_prices_the_grid_settles_again_within_30_s_after_each_event(tmp_path):
    """The paper grid (n6 down at 60 s, up at 120 s, 180 s) with the MAC scheduling on the
    prices (max-weight, eq. 31): after each event every loop's T_h settles again within 30 s
    (measured 16.0 / 15.4 / 23.0 s after the down, 13.4 / 17.4 / 14.0 after the up) on a new
    answer — loop 1 sharing its row with loop 2's detour slows (13.8 → 17.5 ms), loop 3 alone
    on the bottom row speeds up (13.8 → 8.4 ms) — and the network as before gives the answer
    as before (within 2 %). Outputs bounded, every packet accounted for. On DCF (the YAML's
    MAC) the grid does not settle within 30 s (docs/science/findings.md, "Network events")."""
    import numpy as np

    from cosim.output.compare import load_run, read_trace

    path = grid_with_events(tmp_path, [{"at": 60, "down": "n6"}, {"at": 120, "up": "n6"}], duration=180.0)
    out = tmp_path / "run"
    assert main(["run", str(path), "-q", "--out", str(out), "--set", "network.mac=maxweight"]) == 0
    report = json.loads((out / "report.json").read_text())
    down, up = report["events"]
    assert (down["kind"], up["kind"]) == ("down", "up") and down["reroutes"] and up["reroutes"]
    for e in (down, up):
        assert all(v["settled_after"] is not None and v["settled_after"] <= 30 for v in e["loops"].values()), e
        assert all(v["worst_error"] < 1.0 for v in e["loops"].values()), e
    flows, links = report["network"]["flows"], report["network"]["links"]
    assert sum(f["sent"] for f in flows) == sum(f["delivered"] + f["dropped"] for f in flows) + report["network"]["in_network"]
    assert all(l["sent"] == l["delivered"] + l["dropped"] + l["queued"] for l in links)
    assert sum(l["queued"] for l in links) == report["network"]["in_network"]
    traced = load_run(out)
    read_trace(traced)  # /adaptation/loops: T_h at every update
    at = {k: [float(np.median(v["T"][(v["t"] >= a - 10) & (v["t"] < a)])) for a in (60, 120, 180)]
          for k, v in traced.adaptation.items()}
    print({k: [round(1e3 * x, 2) for x in v] for k, v in at.items()})
    assert at["loop1"][1] > 1.15 * at["loop1"][0] and at["loop3"][1] < 0.8 * at["loop3"][0]
    assert all(abs(v[2] / v[0] - 1) < 0.02 for v in at.values()), at


@pytest.mark.parametrize("seed", [2, 5])
def test_a_rerouted_flows_delay_price_stays_on_its_scale(tmp_path, seed):
    """After n6 goes down loop 2's flows start on links that had carried nothing (n5 → n1,
    n8 → n4): their delay profile keeps the queue model until its margins spread, so the
    delay price's cap (eq. 33) stays finite and μ_f stays below what the start transient
    reached (before the fix, seeds 2 and 5: μ_f = 9e12 and 4e13 for an update)."""
    import numpy as np

    from cosim.output.compare import load_run, read_trace

    path = grid_with_events(tmp_path, [{"at": 60, "down": "n6"}], duration=70.0)
    out = tmp_path / "run"
    assert main(["run", str(path), "-q", "--out", str(out), "--set", f"seed={seed}"]) == 0
    run = load_run(out)
    read_trace(run)
    mu = {k: (v["t"], np.fmax(np.nan_to_num(v["mu_sensor"]), np.nan_to_num(v["mu_control"]))) for k, v in run.adaptation.items()}
    before = max(m[t < 60].max() for t, m in mu.values())
    t, m = mu["loop2"]
    assert 0 < m[t >= 60].max() <= before, (m[t >= 60].max(), before)


def test_the_single_hop_rides_out_a_loss_burst_and_returns():
    """50 % loss on every link for 20 s (max-weight, adaptive): T_h lengthens during
    the burst — each extra attempt is airtime the channel took, so each link counts less
    capacity (c_l · 1/attempts) — and is back within ±5 % of its value before, and staying,
    within 30 s after it (measured over 180 s: 8.21 → 38.9 ms mean, back 10.0 s after)."""
    import contextlib

    import numpy as np

    from cosim.run import build, load_models, simulate

    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                             ["duration=90", "trace.level=off",
                              "network.events=[{at: 30, until: 50, loss: {model: bernoulli, p: 0.5}}]"])
    with contextlib.ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        simulate(scenario, 90.0, False)
    for lp in scenario.cross_layer.loops:
        t, T = np.array(lp.history.column("t")), np.array(lp.history.column("T"))
        before, during = T[(t >= 20) & (t < 30)].mean(), T[(t >= 30) & (t < 50)].mean()
        after = T[t >= 50]
        outside = np.nonzero(np.abs(after / before - 1) > 0.05)[0]
        back = t[t >= 50][outside[-1] + 1] - 50 if len(outside) else 0.0
        print(f"{lp.name}: T {1e3 * before:.2f} ms before, {1e3 * during:.1f} during, back {back:.1f} s after")
        # each packet takes two attempts on average, so the channel carries half: T_h at least doubles
        assert during > 2.0 * before and back <= 30, (lp.name, before, during, back)


def test_through_a_loss_burst_every_adaptive_loop_tracks_better_than_at_a_fixed_rate(tmp_path):
    """The same burst (50 % on every link, 30-50 s), the loops adaptive and at the
    fixed T = 12.5 ms of the paper's optimum: every loop's mean |r − y| over the burst is
    lower adaptive (measured 0.071 / 0.107 / 0.109 against 0.081 / 0.172 / 0.309 over 180 s
    with the burst at 80-100 s; here over 60 s with the burst at 30-50 s)."""
    burst = ["duration=60", "trace.level=off", "network.events=[{at: 30, until: 50, loss: {model: bernoulli, p: 0.5}}]"]
    fixed = [f"loops.{i}.sampling.{k}={v}" for i in range(3)
             for k, v in (("policy", "fixed"), ("period", 0.0125), ("delay_requirement", 0.0125))]
    errors = {}
    for name, options in (("adaptive", burst), ("fixed", burst + fixed)):
        args = ["run", str(ROOT / "experiments" / "single_hop.yaml"), "-q", "--out", str(tmp_path / name)]
        assert main(args + [a for o in options for a in ("--set", o)]) == 0
        report = json.loads((tmp_path / name / "report.json").read_text())
        (event,) = [e for e in report["events"] if e["kind"] == "loss"]
        errors[name] = {k: v["mean_error"] for k, v in event["loops"].items()}
    print(errors)
    assert all(errors["adaptive"][k] < errors["fixed"][k] for k in errors["fixed"]), errors
