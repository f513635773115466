"""The online cross-layer algorithm from different starts: where it settles, how fast, what it loses.

The figures of docs/science/findings.md, full length (the tests run the same on shortened runs): the single hop
(``experiments/single_hop.yaml``) over DCF and max-weight from five starts — the model's
prices, cold from T0 = 50 ms and from T0 = 5 ms, the model's prices × 0.25 and × 4 — and the
grid (``experiments/paper/grid_optimal.yaml``, DCF) cold from T0 = 50 ms. Per loop: the final
T (median over the last 20 % of the run), the settle time (within ±5 % of it and staying,
:func:`cosim.adaptation.cross_layer.settle_time`), the largest deviation from it after 30 s, the loss
over the whole run and over its last third, the mean delay and the final D. Beside them the
saturation knees the network itself gives (six packets per T through one channel: DCF
Bianchi's S(6), max-weight six slots) and the model's optima for both capacity choices.

    python benchmarks/bench_cross_layer.py [--duration 180] [--workers 2] [--only single_hop|grid]
        [--phase aligned|random|SECONDS] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import contextlib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SINGLE = ROOT / "experiments" / "single_hop.yaml"
GRID = ROOT / "experiments" / "paper" / "grid_optimal.yaml"


def starts(n_loops: int) -> dict[str, list[str]]:
    periods = lambda T: [f"loops.{i}.sampling.period={T}" for i in range(n_loops)]
    return {"model": ["adaptation.start=model"], "cold 50 ms": ["adaptation.start=cold"] + periods(0.05),
            "cold 5 ms": ["adaptation.start=cold"] + periods(0.005),
            "model x 0.25": ["adaptation.start=model", "adaptation.start_scale=0.25"],
            "model x 4": ["adaptation.start=model", "adaptation.start_scale=4"]}


def run(path: Path, overrides: list[str], duration: float) -> list[dict]:
    """One run without writing anything: per loop what the module docstring lists."""
    from cosim.adaptation import cross_layer
    from cosim.scenario.loading import load_experiment
    from cosim.run import build, load_models, simulate

    exp, _ = load_experiment(path, overrides + [f"duration={duration}", "trace.level=off"])
    snapshot: dict[str, tuple[int, int]] = {}
    with contextlib.ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        simulate(scenario, 2 * duration / 3, False)
        for lp in scenario.cross_layer.loops:
            snapshot[lp.name] = (lp.sensor.lost + lp.control.lost, lp.sensor.sent + lp.control.sent)
        simulate(scenario, duration, False)
    rows = []
    for lp in scenario.cross_layer.loops:
        t, T = np.array(lp.history.column("t")), np.array(lp.history.column("T"))
        final = float(np.median(T[t >= t[0] + 0.8 * (t[-1] - t[0])]))
        flows = (lp.sensor, lp.control)
        lost, sent = sum(f.lost for f in flows), sum(f.sent for f in flows)
        l0, s0 = snapshot[lp.name]
        rows.append({"loop": lp.name, "T": final, "settle": cross_layer.settle_time(t, T),
                     "deviation": float(np.max(np.abs(T[t >= 30] / final - 1))) if t[-1] > 30 else None,
                     "loss": lost / sent, "loss_tail": (lost - l0) / max(1, sent - s0),
                     "delay": sum(f.delays.sum for f in flows) / max(1, sum(f.delivered for f in flows)), "D": lp.D})
    return rows


def knees() -> dict[str, float]:
    """T at which six packets per T fill one channel: DCF (Bianchi, six stations) and max-weight."""
    from network.analysis import bianchi
    from network.phy80211 import Timing

    bits = 8 * 260
    return {"dcf": 6 * bits / bianchi(6, 260, retry_limit=7)["throughput_bps"], "maxweight": 6 * Timing(260, 2e6).data}


def model_optima() -> list[str]:
    from cosim.adaptation.delay_tuning import model_summary
    from cosim.scenario.loading import load_experiment
    from cosim.adaptation.optimization import network_model
    from cosim.analysis.utilities import utilities

    lines = []
    for mac in ("dcf", "maxweight"):
        for capacity in ("nominal", "calibrated"):
            exp, _ = load_experiment(SINGLE, [f"network.mac={mac}", f"adaptation.capacity={capacity}"])
            s = model_summary(network_model(exp), utilities(exp), table_one=False)
            lines.append(f"  single hop {mac:9s} {capacity:10s} c_l = {min(s['links'].values()) / 1e6:.4f} Mbit/s: "
                         f"W^l T = {1e3 * s['Wl']['T']['loop1']:.2f} ms, W T = {1e3 * s['W']['T']['loop1']:.2f} ms")
    return lines


def _job(args):
    name, path, overrides, duration = args
    return name, run(path, overrides, duration)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=180.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=("single_hop", "grid"))
    ap.add_argument("--phase", default="aligned", help="every loop's sampling.phase: aligned | random | seconds")
    ap.add_argument("--set", action="append", default=[], help="more overrides, as cosim run --set")
    args = ap.parse_args()
    extra = [f"loops.{i}.sampling.phase={args.phase}" for i in range(3)] + args.set
    jobs = []
    if args.only != "grid":
        for mac in ("dcf", "maxweight"):
            for start, ov in starts(3).items():
                jobs.append((f"single hop {mac} {start}", SINGLE, [f"network.mac={mac}"] + ov + extra, args.duration))
    if args.only != "single_hop":
        jobs.append(("grid dcf cold 50 ms", GRID, starts(3)["cold 50 ms"] + extra, args.duration))
    print(f"{args.duration:g} s runs; saturation knees: " + ", ".join(f"{k} {1e3 * v:.2f} ms" for k, v in knees().items()))
    print("\n".join(model_optima()))
    print(f"{'run':34s} {'loop':6s} {'T [ms]':>7s} {'settle [s]':>10s} {'dev>30s':>8s} {'loss':>7s} {'last 1/3':>8s} "
          f"{'delay [ms]':>10s} {'D [ms]':>7s}")
    with ProcessPoolExecutor(args.workers) as pool:
        for name, rows in pool.map(_job, jobs):
            for r in rows:
                settle = "never" if r["settle"] is None else f"{r['settle']:.1f}"
                dev = "-" if r["deviation"] is None else f"{r['deviation']:.0%}"
                print(f"{name:34s} {r['loop']:6s} {1e3 * r['T']:7.2f} {settle:>10s} {dev:>8s} {r['loss']:7.2%} "
                      f"{r['loss_tail']:8.2%} {1e3 * r['delay']:10.1f} {1e3 * r['D']:7.2f}", flush=True)


if __name__ == "__main__":
    main()
