"""The same experiment on the Python packet network and on ns-3, in one process.

The single hop with the three loops at fixed T (``--period``, default the paper's 12.5 ms)
over 802.11 DCF, ``--duration`` simulated seconds, trace off: ``cosim run``'s wall time per
backend (median of ``--repeat``), their ratio, and the network study (``cosim network``) of
the same experiment alone. ns-3's import (its libraries and the glue compiled by cppyy) is
timed once, apart.

    .venv/bin/python benchmarks/bench_backends.py [--duration 60] [--repeat 3] [--period 0.0125]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.federates.ns3_network import ns3_network_study  # noqa: E402
from cosim.federates.packet_network import network_study  # noqa: E402
from cosim.run import run_experiment  # noqa: E402
from cosim.scenario.loading import load_experiment  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--period", type=float, default=0.0125)
    args = ap.parse_args()
    start = time.perf_counter()
    from network.ns3 import load

    load()
    print(f"ns-3 import and glue: {time.perf_counter() - start:.1f} s (once per process)")
    fixed = ["network.mac=dcf", f"duration={args.duration}", "trace.level=off"] + [
        f"loops.{i}.sampling.{k}={v}" for i in range(3)
        for k, v in (("policy", "fixed"), ("period", args.period), ("delay_requirement", 0.01))]
    walls, reports = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("packet", "ns3"):
            exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", fixed + [f"network.kind={kind}"])
            times = []
            for r in range(args.repeat):
                t0 = time.perf_counter()
                reports[kind] = run_experiment(exp, Path(tmp) / f"{kind}{r}", progress=False, plots=False)
                times.append(time.perf_counter() - t0)
            walls[kind] = statistics.median(times)
        exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", ["network.mac=dcf"])
        study = {}
        for name, fn in (("packet", network_study), ("ns3", ns3_network_study)):
            t0 = time.perf_counter()
            fn(exp, [args.period], args.duration)
            study[name] = time.perf_counter() - t0
    print(f"single hop, 3 loops at T = {args.period:g} s, {args.duration:g} s simulated, median of {args.repeat}:")
    print("| backend | cosim run [s] | network study [s] | delay loop1/2/3 [ms] | tracking error loop1/2/3 |")
    print("|---|---:|---:|---|---|")
    for kind in ("packet", "ns3"):
        lp = reports[kind]["loops"]
        print(f"| {kind} | {walls[kind]:.2f} | {study[kind]:.2f} | " + " / ".join(f"{x['delay'] * 1e3:.2f}" for x in lp)
              + " | " + " / ".join(f"{x['tracking_error']:.4f}" for x in lp) + " |")
    print(f"ns-3 / packet: cosim run {walls['ns3'] / walls['packet']:.2f}x, network study {study['ns3'] / study['packet']:.2f}x")


if __name__ == "__main__":
    main()
