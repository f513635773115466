"""The cross-layer algorithm online, inside the co-simulation: it finds the rates by itself.

Shortened runs of the committed experiments from starts that do not hold the answer; the
independent truth is the network's own saturation knee (six packets per T through one
channel: Bianchi's DCF throughput of six stations, or six max-weight slots) and, for the
grid, which loop crosses the most interfered region. The full 180 s figures are printed by
``benchmarks/bench_cross_layer.py``.
"""

import contextlib
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from cosim.adaptation.price_steps import RelativeStep
from cosim.analysis.settling import settle_time
from cosim.scenario.loading import load_experiment
from cosim.run import build, load_models, simulate
from network.analysis import bianchi
from network.phy80211 import Timing

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "experiments" / "single_hop.yaml"
GRID = ROOT / "experiments" / "paper" / "grid_optimal.yaml"
NO_WAVES = [f"loops.{i}.wave.enabled=false" for i in range(3)]  # the prices do not depend on them; faster
STARTS = {
    "model": ["adaptation.start=model"],
    "cold from 50 ms": ["adaptation.start=cold"] + [f"loops.{i}.sampling.period=0.05" for i in range(3)],
    "cold from 5 ms": ["adaptation.start=cold"] + [f"loops.{i}.sampling.period=0.005" for i in range(3)],
    "model x 0.25": ["adaptation.start=model", "adaptation.start_scale=0.25"],
    "model x 4": ["adaptation.start=model", "adaptation.start_scale=4"],
}
# saturation: six packets per T through one channel (Bianchi's six stations; six slots)
SATURATION = {"dcf": 6 * 2080 / bianchi(6, 260, retry_limit=7)["throughput_bps"],  # 11.97 ms
              "maxweight": 6 * Timing(260, 2e6).data}                               # 8.06 ms


@lru_cache(maxsize=None)
def knee(mac: str) -> float:
    """The network's own knee, what `cosim network` shows: the smallest sampling time T (in
    0.25 ms steps above saturation) at which the network alone — every loop two periodic
    flows — keeps the 95th percentile of the delay below T (the paper's "delay should not
    exceed one sampling time"; its optimum is the knee of its ns-2 network, delay ≈ T)."""
    from cosim.federates.packet_network import network_study

    exp, _ = load_experiment(SINGLE, [f"network.mac={mac}"])
    periods = [SATURATION[mac] + 0.00025 * k for k in range(1, 13)]
    rows = network_study(exp, periods, 20.0)
    return next(r["period"] for r in rows if r["delay_p95"] <= r["period"] and r["loss"] == 0)


@lru_cache(maxsize=None)
def run(path: Path, overrides: tuple[str, ...], duration: float):
    exp, _ = load_experiment(path, list(overrides) + [f"duration={duration}", "trace.level=off"])
    with contextlib.ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        simulate(scenario, duration, False)
    return scenario.cross_layer


def final(lp) -> float:
    t, T = np.array(lp.history.column("t")), np.array(lp.history.column("T"))
    return float(np.median(T[t >= 0.8 * t[-1]]))


def loss(lp) -> float:
    flows = (lp.sensor, lp.control)
    return sum(f.lost for f in flows) / sum(f.sent for f in flows)


def test_settle_time_is_the_start_of_the_last_stay_in_the_band():
    t, T = [0, 1, 2, 3, 4, 5], [1.0, 2.0, 1.02, 0.9, 1.01, 1.0]
    assert settle_time(t, T) == 4
    assert settle_time([0], [1.0]) == 0 and settle_time([], []) is None


def test_a_relative_step_reaches_any_scale_in_log_time_and_holds_at_the_answer():
    """p ← p·r^g: a price 1000× off is corrected in tens of updates, not thousands."""
    for start in (1e-3, 1e3):
        step, p = RelativeStep(0.3), start
        for k in range(200):
            p = step(p, 1.0 / p, 1.0)  # demand/supply ratio 1/p: the answer is p = 1
            if abs(math.log(p)) < 0.01:
                break
        assert k < 60, (start, k, p)
    step = RelativeStep(0.3)
    assert step(2.0, 1.0, 1.0) == 2.0               # at the answer: no move
    assert step(0.0, 0.5, 1.0) == 0.0               # a price at 0 with slack stays at 0 ...
    assert step(0.0, 2.0, 1.0) > 0.0                # ... and rises again once violated
    assert step(1.0, 1e9, 1.0) <= math.exp(0.3)     # one measurement moves it by at most e^±g


@pytest.mark.parametrize("mac", ["dcf", "maxweight"])
def test_the_single_hop_finds_the_knee_from_any_start(mac):
    """Five starts, none holding the answer: the same final T, just above the saturation
    knee the MAC gives (the paper's optimum is the knee of its network, delay ≈ T), in
    seconds, without loss."""
    # DCF settles last (27 s of 30 at 120 s; over 80 s the end moves and it reads 45 s);
    # max-weight reads the same over 60 s as over 120 s (settled by 19.0 s, median from 10 s
    # within 0.1 % of the end, ±1.2 % of the knee, the starts within 0.04 %)
    duration = {"dcf": 120, "maxweight": 60}[mac]
    loops = {name: run(SINGLE, (f"network.mac={mac}", *NO_WAVES, *ov), duration).loops for name, ov in STARTS.items()}
    finals = {name: [final(lp) for lp in lps] for name, lps in loops.items()}
    everything = [T for Ts in finals.values() for T in Ts]
    assert max(everything) / min(everything) < 1.10, finals            # equal within ±5 % across starts
    # within ±10 % of the knee (measured: −4.5 … +2.5 %): DCF 13.2 ms, max-weight 8.31 ms
    assert all(abs(T / knee(mac) - 1) < 0.10 for T in everything), (knee(mac), finals)
    for name, lps in loops.items():
        for lp in lps:
            print(f"{mac} {name} {lp.name}: loss {loss(lp):.4f}")
            assert loss(lp) <= (0.02 if name == "cold from 5 ms" else 0.01), (name, lp.name, loss(lp))
            # found in seconds, from starts 2.5-10x away: settled (within ±5 % of where it
            # ends, and staying) by 30 s (seed 1: max-weight over 60 s 4.4-19.0 s, the
            # "model x 4" start last; DCF over 180 s 4.0-20.6 s; seeds 2 and 3 on DCF: 14 of
            # 15 runs, one at 90.8 s)
            t, T = np.array(lp.history.column("t")), np.array(lp.history.column("T"))
            late = T[t >= 10] / final(lp) - 1
            after = T[t >= 30] / final(lp) - 1
            print(f"{mac} {name} {lp.name}: settled at {settle_time(t, T)} s, from 30 s within "
                  f"{after.min():+.1%} … {after.max():+.1%}")
            assert abs(np.median(late)) < 0.05, (name, lp.name)
            assert (settle_time(t, T) or math.inf) <= 30, (name, lp.name, settle_time(t, T))


def test_the_grid_from_a_cold_start_gives_the_middle_loop_the_largest_delay_requirement_and_period():
    """Cold from T0 = 50 ms on the DCF grid: the middle loop crosses the region its
    neighbours jam (hidden terminals), pays for both, and ends with the largest D and T."""
    cl = run(GRID, tuple(STARTS["cold from 50 ms"]) + tuple(NO_WAVES), 180)  # Table I climbs from D^l = 17 ms
    T = [final(lp) for lp in cl.loops]
    D = [lp.D for lp in cl.loops]
    print(f"grid: T {T}, D {D}, loss {[loss(lp) for lp in cl.loops]}")
    assert T[1] > max(T[0], T[2]) and D[1] > max(D[0], D[2]), (T, D)
    for lp in cl.loops:
        flows = (lp.sensor, lp.control)
        mean_delay = sum(f.delays.sum for f in flows) / sum(f.delivered for f in flows)
        assert mean_delay < 2 * final(lp), (lp.name, mean_delay)
    # every loop loses at most 2 % over the run (measured here 0.46 / 1.92 / 0.34 %,
    # with the wave blocks on 0.31 / 1.46 / 0.33 %, seeds 2-3: middle loop 1.92 / 1.38 %) —
    # close to the floor: the network alone loses
    # 1.39 % of loop 2's packets at fixed T = 0.1 s and 1.67 % at 0.4 s (aligned instants,
    # hidden terminals on both sides of the middle row: docs/science/findings.md)
    assert all(loss(lp) <= 0.02 for lp in cl.loops), [loss(lp) for lp in cl.loops]


def test_the_summary_states_which_capacities_the_run_started_from_and_their_optimum():
    cl = run(SINGLE, ("network.mac=dcf", *NO_WAVES, *STARTS["model"]), 120)
    model = cl.summary()["model"]
    assert model["capacity"] == "calibrated" and model["interference"] == "bidirectional"
    c = bianchi(6, 260, retry_limit=7)["throughput_bps"]  # six stations in one collision domain
    assert all(math.isclose(x, c, rel_tol=1e-9) for x in model["links"].values())
    # W^l fills the channel; W (φ = L/σ) leaves half of it as margin
    assert math.isclose(model["Wl"]["T"]["loop1"], SATURATION["dcf"], rel_tol=1e-3)
    assert math.isclose(model["W"]["T"]["loop1"], 2 * SATURATION["dcf"], rel_tol=1e-3)
