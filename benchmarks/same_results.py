"""Do two versions of the code give the same results? Run experiments on a git revision and on
the working tree, and compare report.json byte for byte and every trace message (channel,
log time, payload) of trace.mcap. For speed work: a step is kept only if nothing
of the results changed.

    .venv/bin/python benchmarks/same_results.py [--rev HEAD] [--duration 60] [EXPERIMENT[:OVERRIDE,...] ...]

Default experiments: the single hop (max-weight, and DCF), the paper's grid (DCF) and the
max-weight grid, each for ``--duration`` simulated seconds.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ["experiments/single_hop.yaml", "experiments/single_hop.yaml:network.mac=dcf",
           "experiments/paper/grid_optimal.yaml", "experiments/multi_hop_grid.yaml"]


def run(code: Path, spec: str, duration: float, out: Path) -> None:
    path, _, overrides = spec.partition(":")
    sets = [f"duration={duration}"] + [o for o in overrides.split(",") if o]
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(ROOT / path), "-q", "--out", str(out)]
    subprocess.run(cmd + [a for o in sets for a in ("--set", o)], check=True, cwd=code, stdout=subprocess.DEVNULL,
                   env=dict(os.environ, PYTHONPATH=str(code)))


def messages(trace: Path) -> list[tuple[str, int, bytes]]:
    with trace.open("rb") as f:
        return [(channel.topic, message.log_time, message.data)
                for _, channel, message in make_reader(f).iter_messages(log_time_order=False)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="HEAD")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("experiments", nargs="*", default=DEFAULT)
    args = ap.parse_args()
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(old), args.rev], check=True, cwd=ROOT)
        try:
            for k, spec in enumerate(args.experiments):
                a, b = Path(tmp) / f"a{k}", Path(tmp) / f"b{k}"
                run(old, spec, args.duration, a)
                run(ROOT, spec, args.duration, b)
                report = (a / "report.json").read_bytes() == (b / "report.json").read_bytes()
                ma, mb = messages(a / "trace.mcap"), messages(b / "trace.mcap")
                print(f"{spec}: report.json {'identical' if report else 'DIFFERS'}, "
                      f"{len(mb)} trace messages {'identical' if ma == mb else 'DIFFER'}")
                same &= report and ma == mb
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT)
    print("same results" if same else "results changed")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
