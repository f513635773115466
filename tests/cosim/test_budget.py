"""The resource budget (cosim/scenario/budget.py): absurd experiments are refused up front with an
estimate, ``--force`` lets them through, the bundled experiments pass, and the estimate is
near the measured wall time."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from cosim.scenario import budget
from cosim.cli import main
from cosim.errors import ConfigError
from cosim.scenario.loading import load_experiment, parse_experiment

ROOT = Path(__file__).resolve().parents[2]
IDEAL = (ROOT / "experiments" / "one_loop_ideal.yaml").read_text()
SINGLE_HOP = ROOT / "experiments" / "single_hop.yaml"

MICROSECOND = re.sub(r"(?m)^duration: .*$", "duration: 3600", IDEAL).replace("period: 0.0125}", "period: 1.0e-6}")
MILLION_NODES = (SINGLE_HOP.read_text().replace("mac: maxweight", "mac: dcf").split("  topology:")[0] + "  topology: {random: {n: 1000000, area: 100000}}\n"
                 + "loops:\n  - {name: a, plant: {fmu: robot_joint, node: n1}, controller: {fmu: pi_controller, node: n2},"
                   " sampling: {policy: fixed, period: 0.0125}}\n")


def refusal(text, overrides=()):
    with pytest.raises(ConfigError) as info:
        parse_experiment(text, "exp.yaml", list(overrides))
    message = str(info.value)
    assert "\n" not in message and message.endswith("pass --force to run anyway"), message
    return message


def test_microsecond_sampling_for_an_hour_is_refused_with_the_estimate():
    message = refusal(MICROSECOND)
    assert message.startswith("exp.yaml:6: duration: needs ≈ 3.6e+09 sampling instants: ≈ 28 h wall, "
                              "mostly ≈ 28 µs per instant (limit 24 h)"), message


def test_a_million_nodes_are_refused_for_their_memory():
    message = refusal(MILLION_NODES)
    assert "network.topology: needs ≈ 32 TB of memory, mostly the distance matrix of 1e+06 nodes" in message
    assert "(limit 16 GB)" in message


def test_a_generator_topology_is_refused_before_it_is_built():
    text = (ROOT / "experiments" / "large" / "grid_50_loops.yaml").read_text()
    start = time.perf_counter()
    message = refusal(text, ["network.topology.grid.rows=2000", "network.topology.grid.cols=2000"])
    assert time.perf_counter() - start < 1.0  # no 4e6-node topology was built
    assert message.startswith("--set network.topology.grid.rows=2000: network.topology: needs ≈ 5.1e+02 TB of memory")


def test_millions_of_loops_are_refused():
    e, _ = parse_experiment(IDEAL, "exp.yaml")
    many = e.model_copy(update={"loops": [e.loops[0]] * 2_000_000})
    problem = budget.problem(budget.estimate(many))
    assert problem is not None
    field, message = problem
    assert field == ("loops",) and "needs ≈ 2 TB of memory, mostly ≈ 1 MB for each of 2000000 loops" in message, message
    fewer = e.model_copy(update={"loops": [e.loops[0]] * 5000})  # ≈ 5 GB, ≈ 15 min: allowed
    assert budget.problem(budget.estimate(fewer)) is None


def test_a_packet_trace_beyond_the_disk_limit_is_refused():
    text = SINGLE_HOP.read_text()
    message = refusal(text, ["duration=1.5e6", "trace.level=packets"])  # ≈ 15 h: within the time limit
    assert message.startswith("--set trace.level=packets: trace.level: needs ≈ 3.6e+08 sampling instants") and \
        "a trace of ≈ 1.1e+02 GB (limit 1e+02 GB); set trace.level lower or pass --force" in message, message
    parse_experiment(text, "exp.yaml", ["duration=1.5e6", "trace.level=signals"])  # ≈ 27 GB of trace: allowed


def test_force_lets_the_check_pass():
    e, _ = parse_experiment(MICROSECOND, "exp.yaml", force=True)
    assert e.loops[0].sampling.period == 1e-6
    e, _ = parse_experiment(MILLION_NODES, "exp.yaml", force=True)  # names checked without building the topology
    assert e.network.topology.random.n == 10**6
    with pytest.raises(ConfigError, match="pass --force"):
        budget.check(e, "exp.yaml")


def test_cli_force_reaches_the_run(tmp_path, monkeypatch, capsys):
    path = tmp_path / "slow.yaml"
    path.write_text(MICROSECOND)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cosim: error: {path}:6: duration: needs ≈ 3.6e+09 sampling instants") and err.count("\n") == 1
    calls = []

    def fake_run(experiment, out, **kw):  # not the hours-long run itself: that the check let it through
        calls.append(experiment.loops[0].sampling.period)
        return {"loops": [], "network": {"utilization": None}}

    monkeypatch.setattr("cosim.run.run_experiment", fake_run)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "-q", "--force"]) == 0
    assert calls == [1e-6]


@pytest.mark.parametrize("path", sorted(str(p.relative_to(ROOT)) for d in ("", "paper", "large")
                                        for p in (ROOT / "experiments" / d).glob("*.yaml")))
def test_bundled_experiments_pass_the_check(path):
    e, _ = load_experiment(ROOT / path)
    est = budget.check(e, path)
    assert est.wall_time < 60 and est.peak_memory < 1e9  # minutes at most, far below the limits


def test_adaptive_loops_count_at_their_initial_period():
    e, _ = load_experiment(SINGLE_HOP)
    est = budget.estimate(e)
    assert est.instants == pytest.approx(3 * 180 / 0.0125)
    assert est.packet_hops == pytest.approx(2 * est.instants)  # one hop each way, all nodes in range
    assert est.nodes == 6 and est.links == 30


def test_the_estimate_is_within_a_factor_3_of_the_measured_wall_time(tmp_path):
    from cosim.run import run_experiment

    overrides = ["duration=10", "trace.level=off"]
    start = time.perf_counter()
    e, _ = load_experiment(SINGLE_HOP, overrides)
    run_experiment(e, tmp_path / "run", progress=False, plots=False)
    measured = time.perf_counter() - start
    estimated = budget.estimate(e).wall_time
    print(f"\nsingle_hop.yaml, 10 s: estimated {estimated:.2f} s, measured {measured:.2f} s wall")
    assert measured / 3 < estimated < 3 * measured
