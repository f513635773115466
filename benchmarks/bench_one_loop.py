"""One loop for 180 s at T = 0.0125 s over the ideal network, tracing on.

Reports the median wall time of the simulation (all federates, RTI and trace writing;
FMU loading and the report excluded) over several runs, and µs per loop sampling instant.
Goal: ≤ 30 µs per sampling instant on the project's 2-core machine.

    python benchmarks/bench_one_loop.py [--runs 5] [--wave both|on|off] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

from cosim.scenario.loading import parse_experiment
from cosim.run import build, load_models, simulate
from cosim.output.trace import LOOP_FORMAT, LOOP_SCHEMA, TraceWriter

EXPERIMENT = """
name: bench_one_loop
duration: 180
reference: {{kind: sine, period: 1.0}}
network: {{kind: ideal}}
trace: {{level: {level}}}
loops:
  - name: joint
    plant: {{fmu: robot_joint, disturbance: {{psd: 1.0, bursts: {{every: 15, duration: 1, start: 15}}}}}}
    controller: {{fmu: pi_controller}}
    sampling: {{policy: fixed, period: 0.0125}}
    wave: {{enabled: {wave}}}
"""


def once(wave: bool, level: str, profile: bool = False) -> tuple[float, int]:
    exp, _ = parse_experiment(EXPERIMENT.format(wave=str(wave).lower(), level=level))
    with ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        pairs = load_models(exp, stack)
        trace = stack.enter_context(TraceWriter(Path(tmp) / "trace.mcap", {"experiment": {"name": exp.name}})) if level != "off" else None
        scenario = build(exp, pairs, trace)
        prof = cProfile.Profile() if profile else None
        start = time.perf_counter()
        if prof:
            prof.enable()
        simulate(scenario, exp.duration, progress=False)
        if trace is not None:
            trace.close()
        wall = time.perf_counter() - start
        if prof:
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(14)
        return wall, scenario.records[0].samples


def breakdown(n: int = 14401) -> dict[str, float]:
    """µs per instant of the parts, each timed alone: the two FMU steps, one trace message."""
    exp, _ = parse_experiment(EXPERIMENT.format(wave="true", level="signals"))
    with ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        (plant, _), (controller, _) = load_models(exp, stack)[0]
        start = time.perf_counter()
        t = 0.0
        for k in range(n):
            plant.step(t, 0.0125)
            controller.step(t, 0.0125)
            t = (k + 1) * 0.0125
        fmu = (time.perf_counter() - start) / n * 1e6
        trace = TraceWriter(Path(tmp) / "t.mcap", {})
        channel = trace.channel("/loops/joint", LOOP_SCHEMA)
        start = time.perf_counter()
        for k in range(n):
            t = k * 0.0125
            trace.write(channel, t, LOOP_FORMAT % (t, k, 0.8414709848078965, 0.7986355100472928, 0.04283547476060371,
                                                   -1.2345678901234567, 0.0, 0.0125, 0.0))
        trace.close()
        return {"fmu steps": fmu, "trace message": (time.perf_counter() - start) / n * 1e6}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--wave", choices=("both", "on", "off"), default="both")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    waves = {"both": (True, False), "on": (True,), "off": (False,)}[args.wave]
    if args.profile:
        once(waves[0], "signals", profile=True)
        return
    parts = [breakdown() for _ in range(args.runs)]
    for key in parts[0]:
        print(f"{key:>14}: {statistics.median(p[key] for p in parts):5.1f} µs per instant (alone)")
    print(f"{'wave':>5} {'trace':>8} {'median wall [s]':>16} {'instants':>9} {'µs/instant':>11}")
    for wave in waves:
        for level in ("signals", "off"):
            walls, n = [], 0
            for _ in range(args.runs):
                w, n = once(wave, level)
                walls.append(w)
            med = statistics.median(walls)
            print(f"{str(wave):>5} {level:>8} {med:16.3f} {n:9d} {med / n * 1e6:11.1f}")


if __name__ == "__main__":
    main()
