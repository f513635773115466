"""`cosim sweep` wall time: 24 variants of the single-hop experiment (3 delay requirements x
8 seeds, 20 s simulated each) on 1 and 2 local workers and on a local Dask cluster of 2
workers, whose per-variant reports must equal the local pool's byte for byte.

    .venv/bin/python benchmarks/bench_sweep.py [--duration 20] [--repeat 1]

Each configuration sweeps into a fresh directory (nothing skipped); with --repeat > 1 the
median wall time is reported.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.sweep import run_sweep  # noqa: E402

SWEEP = """\
name: bench_sweep
base: {base}
set: {{duration: {duration}, trace.level: "off"}}
grid: {{loops.*.sampling.delay_requirement: [0.0085, 0.05, optimal]}}
seeds: [1, 2, 3, 4, 5, 6, 7, 8]
plot: {{x: loops.*.sampling.delay_requirement, y: tracking_error}}
"""


def timed(sweep: Path, out: Path, **kw) -> tuple[float, object]:
    start = time.perf_counter()
    result = run_sweep(sweep, out=out, progress=False, **kw)
    wall = time.perf_counter() - start
    assert result.count("completed") == len(result.records) == 24, [r["error"] for r in result.failed]
    return wall, result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweep = tmp / "sweep.yaml"
        sweep.write_text(SWEEP.format(base=ROOT / "experiments" / "single_hop.yaml", duration=args.duration))
        walls: dict[str, list[float]] = {"1 worker": [], "2 workers": [], "dask 2 workers": []}
        for rep in range(args.repeat):
            for workers in (1, 2):
                wall, result = timed(sweep, tmp / f"local{workers}-{rep}", workers=workers)
                walls[f"{workers} worker{'s' * (workers > 1)}"].append(wall)
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cl:
            for rep in range(args.repeat):
                wall, dask_result = timed(sweep, tmp / f"dask-{rep}", scheduler=cl.scheduler_address)
                walls["dask 2 workers"].append(wall)
        identical = all((tmp / "dask-0" / r["name"] / f).read_bytes() == (tmp / "local2-0" / r["name"] / f).read_bytes()
                        for r in dask_result.records for f in ("report.json", "report.md"))
        also = all((tmp / "local1-0" / r["name"] / "report.json").read_bytes() == (tmp / "local2-0" / r["name"] / "report.json").read_bytes()
                   for r in dask_result.records)
        med = {k: statistics.median(v) for k, v in walls.items()}
        print(f"24 variants x {args.duration:g} s of single_hop (3 delay requirements x 8 seeds), "
              f"{args.repeat} repetition(s), {os.cpu_count()} CPUs")
        for k, v in med.items():
            print(f"  {k:<15} {v:7.1f} s wall   ({', '.join(f'{x:.1f}' for x in walls[k])})")
        print(f"  speed-up 1 -> 2 local workers: {med['1 worker'] / med['2 workers']:.2f}x")
        print(f"  dask per-variant reports identical to the local pool's: {'yes' if identical else 'NO'}; "
              f"1- and 2-worker reports identical: {'yes' if also else 'NO'}")


if __name__ == "__main__":
    main()
