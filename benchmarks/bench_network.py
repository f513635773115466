"""Delivered packets per wall-clock second of the packet network alone (goal: 30,000 on the single hop).

Scenarios (the experiments' topologies, every loop as two flows): the single-hop network
saturated (each of the 6 flows offered twice what DCF can carry) and the 3×4 grid at a
load its middle row can just about carry. Medians over several runs; cProfile with --profile.

    python benchmarks/bench_network.py [--runs 5] [--mac dcf|maxweight] [--seconds 60] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time
from pathlib import Path

from cosim.scenario.loading import load_experiment
from cosim.federates.packet_network import build_network
from network.traffic import periodic

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"single_hop (saturated)": ("single_hop.yaml", 0.006), "multi_hop_grid": ("multi_hop_grid.yaml", 0.03)}


def once(name: str, mac: str, seconds: float) -> tuple[float, int]:
    path, period = SCENARIOS[name]
    exp, _ = load_experiment(ROOT / "experiments" / path, [f"network.mac={mac}"])
    net = build_network(exp, 0)
    for loop in exp.loops:
        for fname, a, b in ((f"{loop.name}/sensor", loop.plant.node, loop.controller.node),
                            (f"{loop.name}/control", loop.controller.node, loop.plant.node)):
            periodic(net, net.add_flow(fname, a, b), period, exp.network.packet_size, until=seconds)
    start = time.perf_counter()
    net.run(seconds)
    wall = time.perf_counter() - start
    return wall, sum(f.stats.delivered for f in net.flows), sum(l.attempts for l in net.link_list)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--mac", default="dcf", choices=("dcf", "maxweight"))
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--scenario", default="single_hop (saturated)", choices=list(SCENARIOS), help="what --profile runs")
    args = ap.parse_args()
    if args.profile:
        prof = cProfile.Profile()
        prof.runcall(once, args.scenario, args.mac, args.seconds)
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)
        return
    print(f"MAC {args.mac}, {args.seconds:g} s simulated, median of {args.runs}")
    print(f"{'scenario':<24} {'delivered':>10} {'wall [s]':>9} {'packets/s':>10} {'attempts/s':>12}")
    for name in SCENARIOS:
        results = [once(name, args.mac, args.seconds) for _ in range(args.runs)]
        wall = statistics.median(w for w, _, _ in results)
        _, delivered, attempts = results[0]
        print(f"{name:<24} {delivered:10d} {wall:9.3f} {delivered / wall:10.0f} {attempts / wall:12.0f}")


if __name__ == "__main__":
    main()
