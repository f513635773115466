"""Can the paper's grid hold its sampling times still at all? The settling floor of the DCF grid.

"Settles again within 30 s" (report.json ``events[].loops[].settled_after``) asks every
loop's T_h to stay within ±5 % of where it ends up for the rest of the interval. This runs
``experiments/paper/grid_optimal.yaml`` with no event at all and counts, over 90–180 s, the
30-s windows (one starting every second) in which all three loops' T_h stay within ±5 % of the
window's median over its last 40 %: the share of windows that would count as settled if an
event had ended just before them. A network whose share is ~0 cannot settle within 30 s of an
event, whatever the event.

    .venv/bin/python benchmarks/settle_floor.py [--seeds 1,2] [--backends dcf,ns3,maxweight]

``dcf``: the YAML as committed (the Python network's 802.11 DCF); ``ns3``: the same on ns-3
(skipped without it); ``maxweight``: the MAC scheduling on the prices (eq. 31).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GRID = ROOT / "experiments" / "paper" / "grid_optimal.yaml"
OVERRIDES = {"dcf": [], "ns3": ["network.kind=ns3"], "maxweight": ["network.mac=maxweight"]}


def quiet_windows(t: np.ndarray, T: dict[str, np.ndarray], lo: float = 90.0, hi: float = 180.0,
                  length: float = 30.0, band: float = 0.05) -> tuple[float, float]:
    """(share of windows where every loop stays within ±band, median over windows of the worst loop's deviation)."""
    quiet, worst = [], []
    for t0 in np.arange(lo, hi - length + 1e-9, 1.0):
        inside = (t >= t0) & (t < t0 + length)
        dev = 0.0
        for x in T.values():
            s = x[inside]
            ref = np.median(s[-max(1, int(0.4 * len(s))):])
            dev = max(dev, float(np.max(np.abs(s / ref - 1))))
        worst.append(dev)
        quiet.append(dev <= band)
    return float(np.mean(quiet)), float(np.median(worst))


def main() -> int:
    from cosim.output.compare import load_run, read_trace

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1,2")
    p.add_argument("--backends", default="dcf,ns3,maxweight")
    args = p.parse_args()
    for backend in args.backends.split(","):
        if backend == "ns3" and importlib.util.find_spec("ns") is None:  # (the PyPI ns3 package)
            print("ns3: not installed, skipped")
            continue
        for seed in args.seeds.split(","):
            with tempfile.TemporaryDirectory() as tmp:
                sets = OVERRIDES[backend] + [f"seed={seed}"]
                cmd = [sys.executable, "-m", "cosim.cli", "run", str(GRID), "-q", "--out", tmp]
                subprocess.run(cmd + [a for s in sets for a in ("--set", s)], check=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
                run = load_run(tmp)
                read_trace(run)
                loops = run.adaptation  # T_h at every update
                t = next(iter(loops.values()))["t"]
                share, worst = quiet_windows(t, {k: v["T"] for k, v in loops.items()})
            print(f"{backend:9s} seed {seed}: {100 * share:5.1f} % of 30-s windows within ±5 %, "
                  f"median worst deviation {100 * worst:5.1f} %", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
