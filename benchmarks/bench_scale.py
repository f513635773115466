"""How the full co-simulation scales: the paper's single-hop run, loops, duration, memory.

(a) experiments/single_hop.yaml over DCF (adaptive sampling, 180 s): simulation wall time
    with tracing on and off (median of ``--runs``), the tracing overhead, the whole
    ``run_experiment`` without plots, and a cProfile breakdown by subsystem;
(b) wall time vs the number of loops (generated on a grid, fixed sampling) and vs the
    simulated time, with delivered packets, and the fitted exponent of wall ∝ packets^a;
(c) resident memory (VmRSS, VmHWM of a fresh subprocess) vs simulated duration, 60 s to 1 h.

    python benchmarks/bench_scale.py [--runs 3] [--quick]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.scenario.loading import load_experiment, parse_experiment  # noqa: E402
from cosim.run import build, load_models, run_experiment, simulate  # noqa: E402
from cosim.output.trace import TraceWriter  # noqa: E402

SINGLE_HOP = ROOT / "experiments" / "single_hop.yaml"

# n loops, plant and controller neighbours on a grid just large enough (200 m spacing, 4-neighbour)
GRID = """
name: scale_{n}
duration: {duration}
seed: 1
network:
  kind: packet
  mac: dcf
  topology: {{grid: {{rows: {rows}, cols: {cols}, spacing: 200}}}}
trace: {{level: signals}}
generate:
  count: {n}
  hops: 1
  seed: 1
  sampling: {{policy: fixed, period: 0.05}}
  disturbance: {{psd: 1.0, bursts: {{every: 15, duration: 1, start: 15}}}}
"""


def grid_experiment(n: int, duration: float):
    side = math.ceil(math.sqrt(2 * n))
    rows = math.ceil(2 * n / side)
    return parse_experiment(GRID.format(n=n, duration=duration, rows=rows, cols=side))[0]


def simulate_once(exp, profile: cProfile.Profile | None = None) -> tuple[float, int]:
    """Wall time of the simulation alone (models loaded, scenario built; no report) and the
    packets delivered end to end."""
    with ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        pairs = load_models(exp, stack)
        trace = None
        if exp.trace.level != "off":
            trace = stack.enter_context(TraceWriter(Path(tmp) / "trace.mcap", {"experiment": {"name": exp.name}}))
        scenario = build(exp, pairs, trace)
        start = time.perf_counter()
        if profile is not None:
            profile.enable()
        simulate(scenario, exp.duration, progress=False)
        if trace is not None:
            trace.close()
        if profile is not None:
            profile.disable()
        wall = time.perf_counter() - start
        return wall, sum(f.delivered for f in scenario.network.flows)


SUBSYSTEMS = [  # first match wins, on the profiled function's file
    ("FMU", ("cosim/fmu/instance.py", "cosim/control/ipesh.py", "scipy", "fmpy")),
    ("network/MAC", ("network/", "cosim/federates/network_federate.py")),
    ("RTI", ("cosim/federates/rti.py", "cosim/run.py")),
    ("cross-layer", ("cosim/adaptation/cross_layer.py", "cosim/adaptation/double_price.py", "cosim/adaptation/optimization.py", "cosim/control/utility.py", "cosim/control/sampled_loop.py")),
    ("trace", ("cosim/output/trace.py", "mcap", "zstandard")),
    ("loops (endpoints, wave, signals)", ("cosim/federates/loop.py", "cosim/control/wave.py", "cosim/federates/signals.py", "cosim/federates/sampling.py")),
]


def breakdown(profile: cProfile.Profile) -> dict[str, float]:
    """Own (tottime) profile time by subsystem, as fractions; built-ins go to their caller's file."""
    stats = pstats.Stats(profile).stats
    total, by = 0.0, {}
    for (file, _, name), (_, _, tottime, _, callers) in stats.items():
        if file == "~" and callers:  # a built-in (heapq, list.append): charge the caller with most time
            file = max(callers.items(), key=lambda kv: kv[1][2])[0][0]
        group = next((g for g, keys in SUBSYSTEMS if any(k in file for k in keys)), "other")
        by[group] = by.get(group, 0.0) + tottime
        total += tottime
    return {g: t / total for g, t in sorted(by.items(), key=lambda kv: -kv[1])}


def single_hop(runs: int, duration: float | None) -> dict:
    over = ["network.mac=dcf"] + ([f"duration={duration}"] if duration else [])
    exps = {level: load_experiment(SINGLE_HOP, over + [f"trace.level={level}"])[0] for level in ("signals", "off")}
    walls = {"signals": [], "off": [], "run_experiment": []}
    for _ in range(runs):  # interleaved: a slow spell of the machine hits all three alike
        for level, exp in exps.items():
            walls[level].append(simulate_once(exp)[0])
        with tempfile.TemporaryDirectory() as tmp:  # everything `cosim run` does but the plots
            start = time.perf_counter()
            run_experiment(exps["signals"], Path(tmp) / "run", progress=False, plots=False)
            walls["run_experiment"].append(time.perf_counter() - start)
    prof = cProfile.Profile()
    simulate_once(exps["signals"], prof)
    on, off = statistics.median(walls["signals"]), statistics.median(walls["off"])
    # the overhead as the median of each round's ratio: a slow spell of the shared machine
    # hits both runs of a round, not one level's median
    ratio = statistics.median(a / b for a, b in zip(walls["signals"], walls["off"]))
    return {"simulate_trace_on": on, "simulate_trace_off": off, "tracing_overhead": ratio - 1,
            "run_experiment_no_plots": statistics.median(walls["run_experiment"]), "runs": walls,
            "profile_share": breakdown(prof)}


def scaling(runs: int, loops: list[int], loop_duration: float, durations: list[float]) -> dict:
    rows = []
    for n in loops:
        exp = grid_experiment(n, loop_duration)
        walls, delivered = zip(*[simulate_once(exp) for _ in range(runs)])
        rows.append({"axis": "loops", "loops": n, "duration": loop_duration, "wall": statistics.median(walls),
                     "delivered": delivered[0]})
    for d in durations:
        exp, _ = load_experiment(SINGLE_HOP, ["network.mac=dcf", f"duration={d}"])
        walls, delivered = zip(*[simulate_once(exp) for _ in range(runs)])
        rows.append({"axis": "duration", "loops": 3, "duration": d, "wall": statistics.median(walls),
                     "delivered": delivered[0]})
    x = np.log([r["delivered"] for r in rows])
    y = np.log([r["wall"] for r in rows])
    exponent = float(np.polyfit(x, y, 1)[0])
    return {"rows": rows, "exponent": exponent}


def _status_mb(key: str) -> float:
    """VmRSS (resident now) or VmHWM (peak) of this process; ru_maxrss would carry the
    parent's peak over fork and exec."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(key)) / 1024


def _child(duration: float) -> None:
    """One traced run in a fresh process: resident memory before the simulation, at its end
    (scenario alive: every per-packet and per-sample list still held) and the peak."""
    exp, _ = load_experiment(SINGLE_HOP, ["network.mac=dcf", f"duration={duration}"])
    with ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        pairs = load_models(exp, stack)
        trace = stack.enter_context(TraceWriter(Path(tmp) / "trace.mcap", {"experiment": {"name": exp.name}}))
        scenario = build(exp, pairs, trace)
        before = _status_mb("VmRSS")
        simulate(scenario, exp.duration, progress=False)
        trace.close()
        end = _status_mb("VmRSS")
        size = (Path(tmp) / "trace.mcap").stat().st_size / 2**20
    peak = _status_mb("VmHWM")
    print(json.dumps({"rss_start_mb": before, "rss_end_mb": end, "maxrss_mb": peak, "trace_mb": size}))


def memory(durations: list[float]) -> list[dict]:
    rows = []
    for d in durations:
        out = subprocess.run([sys.executable, __file__, "--child", str(d)], capture_output=True, text=True, check=True)
        rows.append({"duration": d, **json.loads(out.stdout.splitlines()[-1])})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="shorter runs: a smoke test of the script")
    ap.add_argument("--child", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--json", help="also write the results to this file")
    args = ap.parse_args()
    if args.child is not None:
        _child(args.child)
        return
    quick = args.quick
    result = {
        "single_hop": single_hop(args.runs, 20 if quick else None),
        "scaling": scaling(args.runs, [3, 10] if quick else [3, 10, 30, 100], 5 if quick else 20,
                           [10, 20] if quick else [60, 180, 600]),
        "memory": memory([10, 20] if quick else [60, 180, 600, 1800, 3600]),
    }
    s = result["single_hop"]
    print(f"(a) single hop, DCF, adaptive, medians of {args.runs}: simulate {s['simulate_trace_on']:.2f} s traced, "
          f"{s['simulate_trace_off']:.2f} s untraced (tracing +{100 * s['tracing_overhead']:.0f} %); "
          f"run_experiment without plots {s['run_experiment_no_plots']:.2f} s")
    print("    profile share: " + ", ".join(f"{g} {100 * f:.0f} %" for g, f in s["profile_share"].items()))
    print("(b) axis      loops  sim [s]   delivered   wall [s]   µs/packet")
    for r in result["scaling"]["rows"]:
        print(f"    {r['axis']:<9} {r['loops']:>5} {r['duration']:>8g} {r['delivered']:>11,} {r['wall']:>10.2f} "
              f"{1e6 * r['wall'] / r['delivered']:>11.1f}")
    print(f"    wall ∝ delivered^{result['scaling']['exponent']:.2f}")
    print("(c) sim [s]   RSS before [MB]   RSS at end [MB]   peak [MB]   trace.mcap [MB]")
    for r in result["memory"]:
        print(f"    {r['duration']:>7g} {r['rss_start_mb']:>17.1f} {r['rss_end_mb']:>17.1f} {r['maxrss_mb']:>11.1f} "
              f"{r['trace_mb']:>17.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
