"""Wall time of the centralized solvers (W^l, W1, W, Table I) and of one double-price iteration.

Scenarios: the experiments' single hop and 3×4 grid (3 loops), and two synthetic 30-loop
networks built with :func:`cosim.adaptation.optimization.build_model`: ``grid30`` (a 6×10 grid, 200 m,
each loop between two horizontal neighbours, 60 links) and ``random30`` (70 nodes uniform
in 1500 m × 1000 m, seed 3, loops between nodes 2 hops apart where possible: ~100 links, a
dense conflict graph, too many independent sets to list, so the solvers generate them and
the max-weight schedule of eq. 31 is greedy on components of more than 60 links).
Utilities: the project's U (eq. 13) of the single-hop experiment's loop, for every loop.

    python benchmarks/bench_optimization.py [--scenarios single_hop,grid,grid30,random30] [--no-W] [--steps 200]

Table I is skipped on random30 unless ``--table-one-random30``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import networkx as nx
import numpy as np

from cosim.adaptation.delay_tuning import adjust_delay_requirements
from cosim.adaptation.double_price import DoublePrice, iterate
from cosim.scenario.loading import load_experiment
from cosim.adaptation.optimization import build_model, network_model, solve_W, solve_W1, solve_Wl
from network.topology import Topology, grid, random_positions

ROOT = Path(__file__).resolve().parents[1]


def utility():
    from cosim.analysis.utilities import utilities
    return utilities(load_experiment(ROOT / "experiments" / "single_hop.yaml")[0])[0]


def grid30():
    topo = Topology(grid(6, 10, 200.0), 250.0, 250.0)
    loops = [(f"loop{5 * r + k + 1}", f"n{10 * r + 2 * k + 1}", f"n{10 * r + 2 * k + 2}") for r in range(6) for k in range(5)]
    return build_model(topo, loops, 2e6, 2080)


def random30(seed: int = 3):
    topo = Topology(random_positions(70, (1500.0, 1000.0), seed), 250.0, 250.0)
    g = topo.graph.to_undirected()
    rng = np.random.default_rng(seed)
    used, loops = set(), []
    for a in rng.permutation(topo.nodes):
        if a in used:
            continue
        d = nx.single_source_shortest_path_length(g, a, cutoff=2)
        cand = [b for b, k in d.items() if k == 2 and b not in used] or [b for b, k in d.items() if k == 1 and b not in used]
        if cand:
            b = sorted(cand)[0]
            used |= {a, b}
            loops.append((f"loop{len(loops) + 1}", a, b))
        if len(loops) == 30:
            break
    return build_model(topo, loops, 2e6, 2080)


SCENARIOS = {
    "single_hop": lambda: network_model(load_experiment(ROOT / "experiments" / "single_hop.yaml")),
    "grid": lambda: network_model(load_experiment(ROOT / "experiments" / "multi_hop_grid.yaml")),
    "grid30": grid30,
    "random30": random30,
}


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", default="single_hop,grid,grid30,random30")
    ap.add_argument("--no-W", action="store_true", help="skip W and Table I")
    ap.add_argument("--table-one-random30", action="store_true",
                    help="also run Table I on random30 (tens of W1 solves of ~10 s each)")
    ap.add_argument("--steps", type=int, default=200, help="double-price steps timed")
    ap.add_argument("--D", type=float, default=0.05, help="W1's delay requirement [s]")
    args = ap.parse_args()
    u = utility()
    print(f"{'scenario':<11} {'loops':>5} {'links':>5} {'sets':>6} {'W^l [s]':>8} {'W1 [s]':>8} {'W [s]':>8} "
          f"{'Table I [s]':>11} {'step [ms]':>9} {'iter [ms]':>9}")
    for name in args.scenarios.split(","):
        model = SCENARIOS[name]()
        us = [u] * len(model.loops)
        sets = "gen" if model.vertices is None else str(len(model.vertices))
        t_l, _ = timed(lambda: solve_Wl(model, us))
        t_1, _ = timed(lambda: solve_W1(model, us, args.D))
        t_w = t_t = float("nan")
        if not args.no_W:
            t_w, _ = timed(lambda: solve_W(model, us))
            if name != "random30" or args.table_one_random30:
                t_t, _ = timed(lambda: adjust_delay_requirements(model, us))
        dp = DoublePrice(model, us, args.D)
        for _ in range(20):
            dp.step()
        steps = []
        for _ in range(args.steps):
            t, _ = timed(dp.step)
            steps.append(t)
        # iterate() also records and evaluates the history (utilities, violations, averages)
        t_it, _ = timed(lambda: iterate(model, us, args.D, iterations=args.steps, state=dp))
        print(f"{name:<11} {len(model.loops):5d} {len(model.links):5d} {sets:>6} {t_l:8.3f} {t_1:8.3f} {t_w:8.3f} "
              f"{t_t:11.3f} {1e3 * statistics.median(steps):9.3f} {1e3 * t_it / args.steps:9.3f}")


if __name__ == "__main__":
    main()
