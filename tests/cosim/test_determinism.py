"""Determinism: the same experiment and seed give the same trace messages — every (topic,
log time, data), in order — and the same report.json bytes, whatever the network, the
sampling policy, the size of the scenario, the sweep executor (local pool of 1 or 2
processes, a Dask cluster) and the process's environment (hash seed, time zone, locale,
working directory); another seed gives other noise and other losses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cosim.scenario.loading import load_experiment, parse_experiment
from cosim.run import run_experiment
from cosim.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim.cli"]

# two loops on four nodes in range of each other, continuous noise on both plants
TWO_LOOPS = """\
name: det
duration: {duration}
seed: 3
reference: {{kind: sine, period: 0.5}}
network:
  kind: packet
  mac: dcf
  topology: {{nodes: {{n1: [0, 0], n2: [50, 0], n3: [0, 50], n4: [50, 50]}}}}
trace: {{level: packets}}
loops:
  - name: a
    plant: {{fmu: robot_joint, node: n1, disturbance: {{psd: 1.0}}}}
    controller: {{fmu: pi_controller, node: n2}}
    sampling: {{policy: fixed, period: 0.004}}
  - name: b
    plant: {{fmu: robot_joint, node: n3, disturbance: {{psd: 0.5}}}}
    controller: {{fmu: pi_controller, node: n4}}
    sampling: {{policy: fixed, period: 0.005}}
"""
BERNOULLI = ["network.loss.model=bernoulli", "network.loss.p=0.1"]
GILBERT = ["network.loss.model=gilbert_elliott", "network.loss.p_gb=0.05", "network.loss.p_bg=0.3",
           "network.loss.loss_bad=0.8"]
SCENARIOS = {
    "ideal": (None, ["network={kind: ideal}", "trace.level=signals"]),
    "maxweight": (None, ["network.mac=maxweight"]),
    "dcf": (None, []),
    "dcf_bernoulli": (None, BERNOULLI),
    "maxweight_gilbert_elliott": (None, ["network.mac=maxweight", *GILBERT]),
    # the cross-layer algorithm: prices, rates and D_h online, over max-weight on the prices
    "adaptive": (ROOT / "experiments" / "single_hop.yaml", ["duration=3", "loops.1.plant.disturbance.bursts=null"]),
    # 50 generated loops on a 10 x 10 grid over DCF, multi-hop
    "large": (ROOT / "experiments" / "large" / "grid_50_loops.yaml", ["duration=0.6", "loops.0.plant.disturbance={psd: 1.0}"]),
}


def experiment(name: str, extra: list[str] = (), duration: float = 2):
    path, overrides = SCENARIOS[name]
    overrides = [*overrides, *extra]
    if path is None:
        text = TWO_LOOPS.format(duration=duration)
        return parse_experiment(text, "det.yaml", overrides)[0], text
    return load_experiment(path, overrides)[0], path.read_text()


def messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def run(tmp: Path, name: str, extra: list[str] = (), tag: str = "") -> tuple[bytes, list]:
    exp, text = experiment(name, extra)
    out = tmp / f"{name}{tag}"
    run_experiment(exp, out, source_text=text, progress=False, plots=False)
    return (out / "report.json").read_bytes(), messages(out / "trace.mcap")


@pytest.mark.parametrize("name", SCENARIOS)
def test_same_seed_same_trace_and_report(tmp_path, name):
    first, second = run(tmp_path, name, tag="-1"), run(tmp_path, name, tag="-2")
    assert first[0] == second[0]
    assert len(first[1]) == len(second[1]) > 100
    assert first[1] == second[1]
    report = json.loads(first[0])
    assert report["status"] == "completed"
    if name in ("dcf_bernoulli", "maxweight_gilbert_elliott"):
        assert sum(f["dropped"] for f in report["network"]["flows"]) > 0  # the loss realisation is exercised


def packet_events(msgs):
    return [json.loads(d) for topic, _, d in msgs if topic == "/network/packets"]


def test_another_seed_gives_other_noise_other_losses_other_reports(tmp_path):
    a_report, a = run(tmp_path, "dcf_bernoulli", ["seed=3"], "-s3")
    b_report, b = run(tmp_path, "dcf_bernoulli", ["seed=4"], "-s4")
    for loop in ("a", "b"):
        wa = [json.loads(d)["w"] for topic, _, d in a if topic == f"/loops/{loop}"]
        wb = [json.loads(d)["w"] for topic, _, d in b if topic == f"/loops/{loop}"]
        assert len(wa) == len(wb) > 100  # the same sampling instants ...
        assert sum(x != 0 for x in wa) > 0.9 * len(wa)
        assert sum(x == y for x, y in zip(wa, wb)) < 0.01 * len(wa)  # ... other noise at nearly all of them
    # the network: another set of lost transmissions, another set of packets dropped
    lost = lambda msgs: {(e["flow"], e["seq"]) for e in packet_events(msgs) if e["event"] == "drop"}
    assert lost(a) and lost(b) and lost(a) != lost(b)
    assert a_report != b_report
    ra, rb = json.loads(a_report), json.loads(b_report)
    assert ra["seed"] == 3 and rb["seed"] == 4
    assert [lp["tracking_error"] for lp in ra["loops"]] != [lp["tracking_error"] for lp in rb["loops"]]
    # the seed is the only random input: a's realisation again under seed 3 (loss model unchanged)
    assert run(tmp_path, "dcf_bernoulli", ["seed=3"], "-s3-again") == (a_report, a)


def test_no_dependence_on_hash_seed_time_zone_locale_or_directory(tmp_path):
    """The CLI in a fresh interpreter with another PYTHONHASHSEED (set and dict order of
    strings), TZ and locale, from another working directory, gives the in-process run's bytes."""
    exp, text = experiment("maxweight_gilbert_elliott")
    (tmp_path / "det.yaml").write_text(text)
    here_report, here = run(tmp_path, "maxweight_gilbert_elliott")
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    _, overrides = SCENARIOS["maxweight_gilbert_elliott"]
    args = [a for o in overrides for a in ("--set", o)]
    procs = []
    for hash_seed, tz in (("1", "Asia/Kathmandu"), ("4242", "America/St_Johns")):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed, "TZ": tz, "LC_ALL": "C.UTF-8", "LANG": "C.UTF-8"}
        out = tmp_path / f"cli-{hash_seed}"
        procs.append((out, subprocess.Popen(COSIM + ["run", str(tmp_path / "det.yaml"), "--duration", "2", "--out", str(out),
                                                     "-q", *args], cwd=cwd, env=env, text=True,
                                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE)))
    for out, p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert (out / "report.json").read_bytes() == here_report
        assert messages(out / "trace.mcap") == here


SWEEP = f"""\
name: det
base: {ROOT / "experiments" / "one_loop_ideal.yaml"}
set: {{duration: 2, trace.level: packets, reference.period: 0.5,
       network: {{kind: fixed, delay: 0.003, loss: 0.2}}, loops.0.plant.disturbance: {{psd: 1.0}}}}
seeds: [7, 8]
"""


def variant_bytes(out: Path, names: list[str]) -> dict[str, tuple[bytes, list]]:
    return {n: ((out / n / "report.json").read_bytes(), messages(out / n / "trace.mcap")) for n in names}


def test_sweep_executors_give_the_same_bytes(tmp_path):
    distributed = pytest.importorskip("distributed")
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP)
    results = {}
    for label, kw in (("workers1", {"workers": 1}), ("workers2", {"workers": 2})):
        r = run_sweep(path, out=tmp_path / label, progress=False, **kw)
        assert r.count("completed") == 2
        results[label] = variant_bytes(r.out, [v["name"] for v in r.records])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        r = run_sweep(path, out=tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert r.count("completed") == 2
    results["dask"] = variant_bytes(r.out, [v["name"] for v in r.records])
    assert results["workers1"] == results["workers2"] == results["dask"]
    # and the seeds differ: per variant another realisation
    names = sorted(results["dask"])
    assert len({results["dask"][n][0] for n in names}) == 2


def test_a_multi_hop_max_weight_trace_does_not_depend_on_the_hash_seed(tmp_path):
    """Max-weight on the grid picks sets of several links at once; they start in the links'
    order, not the set's (whose iteration order follows PYTHONHASHSEED for name pairs)."""
    procs = []
    for hash_seed in ("1", "4242"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        out = tmp_path / f"grid-{hash_seed}"
        procs.append((out, subprocess.Popen(COSIM + ["run", str(ROOT / "experiments" / "multi_hop_grid.yaml"), "--duration", "2",
                                                     "--out", str(out), "-q", "--set", "trace.level=packets"],
                                                    cwd=tmp_path, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)))
    for _, p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    (a, pa), (b, pb) = procs
    same_instant = [m for m in messages(a / "trace.mcap") if m[0] == "/network/packets"]
    assert len(same_instant) > 1000
    assert messages(a / "trace.mcap") == messages(b / "trace.mcap")
    assert (a / "report.json").read_bytes() == (b / "report.json").read_bytes()
