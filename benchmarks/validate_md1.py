"""M/D/1 check of the network at loads 0.3, 0.6, 0.9, with long runs.

One link, max-weight MAC (an idle network starts a slot at the first arrival, so the link
is a work-conserving deterministic server), Poisson arrivals, 260-byte packets. The mean
wait in queue is compared with Pollaczek–Khinchine, W = ρS / (2(1 − ρ)). The CI test runs
ρ = 0.3 and 0.6 only; ρ = 0.9 needs millions of packets for a tight estimate.

    python benchmarks/validate_md1.py [--seconds 1500] [--seeds 8] [--workers 2]
"""

from __future__ import annotations

import argparse
import statistics
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from network.phy80211 import Timing
from network.simulator import Network
from network.topology import Topology
from network.traffic import poisson

S = Timing(260).data


def mean_wait(args: tuple[float, int, float]) -> tuple[float, int]:
    rho, seed, seconds = args
    net = Network(Topology({"a": (0, 0), "b": (100, 0)}, 250, 250), mac="maxweight", queue_limit=10**7)
    f = net.add_flow("f", "a", "b")
    poisson(net, f, rho / S, 260, np.random.default_rng(seed), until=seconds)
    net.run(seconds * 2)
    return f.stats.delays.mean - S, f.stats.delivered


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=1500)
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    print(f"{'rho':>5} {'P-K wait [ms]':>14} {'simulated [ms]':>15} {'error':>8} {'± 2 s.e.':>9} {'packets':>10}")
    with ProcessPoolExecutor(args.workers) as pool:
        for rho in (0.3, 0.6, 0.9):
            results = list(pool.map(mean_wait, [(rho, seed, args.seconds) for seed in range(args.seeds)]))
            waits = [w for w, _ in results]
            pk = rho * S / (2 * (1 - rho))
            m = statistics.mean(waits)
            se = statistics.stdev(waits) / len(waits) ** 0.5
            print(f"{rho:5.1f} {pk * 1e3:14.4f} {m * 1e3:15.4f} {m / pk - 1:+8.2%} {2 * se / pk:9.2%} {sum(n for _, n in results):10d}")


if __name__ == "__main__":
    main()
