"""Ours, whole process, against ns-3 simulating the same network traffic alone (goal: ns-3 ≥ 4× slower).

For each experiment (the paper's single hop over DCF, and its grid): ``cosim run`` as a user
runs it — three FMU loops, adaptive sampling, the MCAP trace, the plots — timed as a whole
process; then ns-3 3.44 simulating only the network: the same nodes, routes and 802.11b DCF
(``network.kind: ns3``'s glue), every flow sending as many 260-byte packets as it sent in our
run, evenly over the same duration, aligned as the loops' instants are. ns-3's time is that
of ``Simulator::Run`` alone (its import and the glue's compilation, 13–20 s, and building the
network are not counted), and its whole process apart. Rounds interleave the runs so that
both see the same machine; medians and the ratios of medians are printed. Where the network
kernel is compiled (setup.py), each round also runs ours on its pure-Python sources
(``NCS_COSIM_PURE_PYTHON=1``; the same report, checked) and prints compiled / Python.

    .venv/bin/python benchmarks/bench_vs_ns3.py [--rounds 3] [--only single_hop|grid] [--duration 180]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import network

ROOT = Path(__file__).resolve().parents[1]
COSIM = [sys.executable, "-m", "cosim.cli"]
EXPERIMENTS = {
    "single_hop": (ROOT / "experiments" / "single_hop.yaml", ["network.mac=dcf"]),
    "grid": (ROOT / "experiments" / "paper" / "grid_optimal.yaml", []),
}

# the ns-3 side, in a child process: the experiment's network, each flow at the period that
# gives it the packets it sent in our run; prints the seconds of Simulator::Run and what it delivered
NS3 = r"""
import json, sys, time
from cosim.scenario.loading import load_experiment
from cosim.federates.ns3_network import ns3_network
from network.clock import to_ns
path, overrides, flows, duration = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3]), float(sys.argv[4])
exp, _ = load_experiment(path, overrides)
net = ns3_network(exp, exp.seed)
for f in flows:
    flow = net.add_flow(f["name"], f["path"])
    net.send_periodic(flow, 0, to_ns(duration / f["sent"]), to_ns(duration), exp.network.packet_size)
start = time.perf_counter()
net.run(to_ns(duration))
run = time.perf_counter() - start
delivered = sum(1 for x in net.fates() if x[4] is None)
net.close()
print(json.dumps({"run": run, "delivered": delivered}))
"""


def ours(path: Path, overrides: list[str], duration: float, out: Path, pure: bool = False) -> tuple[float, dict]:
    cmd = COSIM + ["run", str(path), "-q", "--out", str(out), "--set", f"duration={duration}"]
    cmd += [a for o in overrides for a in ("--set", o)]
    env = {**os.environ, "NCS_COSIM_PURE_PYTHON": "1"} if pure else {k: v for k, v in os.environ.items()
                                                                       if k != "NCS_COSIM_PURE_PYTHON"}
    start = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - start, json.loads((out / "report.json").read_text())


def ns3(path: Path, overrides: list[str], report: dict, duration: float) -> tuple[float, float, int]:
    flows = [{"name": f["name"], "path": f["path"], "sent": f["sent"]} for f in report["network"]["flows"]]
    start = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", NS3, str(path), json.dumps(overrides + ["network.kind=ns3"]),
                          json.dumps(flows), str(duration)], check=True, cwd=ROOT, capture_output=True, text=True)
    whole = time.perf_counter() - start
    got = json.loads(res.stdout.strip().splitlines()[-1])
    return got["run"], whole, got["delivered"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", choices=sorted(EXPERIMENTS))
    ap.add_argument("--duration", type=float, default=180.0)
    args = ap.parse_args()
    names = [args.only] if args.only else list(EXPERIMENTS)
    compiled = bool(network.COMPILED)
    times = {n: {"ours": [], "ns3": [], "ns3_process": [], "pure": []} for n in names}
    facts = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for n in names:
                path, overrides = EXPERIMENTS[n]
                wall, report = ours(path, overrides, args.duration, Path(tmp) / f"{n}{r}")
                if compiled:
                    pure, same = ours(path, overrides, args.duration, Path(tmp) / f"{n}{r}p", pure=True)
                    if same != report:
                        raise SystemExit(f"{n}: the pure-Python kernel gave another report")
                    times[n]["pure"].append(pure)
                run, whole, delivered = ns3(path, overrides, report, args.duration)
                times[n]["ours"].append(wall)
                times[n]["ns3"].append(run)
                times[n]["ns3_process"].append(whole)
                ours_delivered = sum(f["delivered"] for f in report["network"]["flows"])
                instants = sum(f["sent"] for f in report["network"]["flows"]) / 2
                facts[n] = (ours_delivered, delivered, instants)
                print(f"round {r + 1} {n}: ours {wall:.2f} s, ns-3 Simulator::Run {run:.2f} s "
                      f"(whole process {whole:.2f} s)", flush=True)
    print(f"\n{args.duration:g} s simulated, medians of {args.rounds} interleaved rounds:")
    for n in names:
        m = {k: statistics.median(v) for k, v in times[n].items() if v}
        ours_delivered, ns3_delivered, instants = facts[n]
        print(f"{n}: ours {m['ours']:.2f} s whole process ({1e6 * m['ours'] / ours_delivered:.1f} µs per delivered "
              f"packet, {1e6 * m['ours'] / instants:.1f} µs per loop instant); ns-3 {m['ns3']:.2f} s simulating the "
              f"network alone ({1e6 * m['ns3'] / ns3_delivered:.1f} µs per delivered packet), {m['ns3_process']:.2f} s "
              f"as a process; ns-3 / ours = {m['ns3'] / m['ours']:.2f} (goal ≥ 4), whole processes "
              f"{m['ns3_process'] / m['ours']:.2f}")
        if "pure" in m:
            print(f"  compiled kernel / pure Python: {m['ours']:.2f} / {m['pure']:.2f} s = {m['ours'] / m['pure']:.3f} per "
                  f"delivered packet and per loop instant (the same packets and instants)")
        # each round's runs are neighbours in time: their ratio shares the machine's mood of the moment
        t = times[n]
        paired = [f"ns-3 / ours {statistics.median(a / b for a, b in zip(t['ns3'], t['ours'])):.2f}"]
        if t["pure"]:
            paired.append(f"compiled / Python {statistics.median(a / b for a, b in zip(t['ours'], t['pure'])):.3f}")
        print("  medians of the rounds' own ratios: " + ", ".join(paired))


if __name__ == "__main__":
    main()
