"""The cross-layer algorithm online, inside the co-simulation, on the single-hop network."""

from pathlib import Path

import pytest

from cosim.cross_layer import settle_time
from cosim.experiment import load_experiment
from cosim.run import run_experiment

ROOT = Path(__file__).resolve().parents[2]


def test_settle_time_is_the_start_of_the_last_stay_in_the_band():
    t, T = [0, 1, 2, 3, 4, 5], [1.0, 2.0, 1.02, 0.9, 1.01, 1.0]
    assert settle_time(t, T) == 4
    assert settle_time([0], [1.0]) == 0 and settle_time([], []) is None


@pytest.mark.parametrize("mac,delay_model", [("maxweight", "analytic"), ("dcf", "analytic"), ("maxweight", "profiled")])
def test_adaptive_sampling_settles_without_loss_on_the_single_hop(tmp_path, mac, delay_model):
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                             [f"network.mac={mac}", "duration=50", "trace.level=off", f"adaptation.delay_model={delay_model}"]
                             + [f"loops.{i}.wave.enabled=false" for i in range(3)])
    report = run_experiment(exp, tmp_path / mac, progress=False, plots=False)
    loops = report["adaptation"]["loops"]
    for name, lp in loops.items():
        assert lp["settle_time"] is not None and lp["settle_time"] < 45, (name, lp)
    periods = [lp["sampling_time"] for lp in loops.values()]
    # the loops are alike (Q only scales U): they settle to about the same T ...
    assert max(periods) / min(periods) < 1.15
    # ... at the MAC's capacity: max-weight's 6 slots of 1.344 ms, or DCF's knee near 12 ms
    low, high = (0.0075, 0.0110) if mac == "maxweight" else (0.0105, 0.0150)
    assert all(low < T < high for T in periods), periods
    flows = report["network"]["flows"]
    assert sum(f["dropped"] for f in flows) <= 0.01 * sum(f["sent"] for f in flows)


def test_adaptive_sampling_settles_on_the_grid_and_the_middle_loop_samples_slowest(tmp_path):
    exp, _ = load_experiment(ROOT / "experiments" / "multi_hop_grid.yaml",
                             ["duration=80", "trace.level=off"] + [f"loops.{i}.wave.enabled=false" for i in range(3)])
    report = run_experiment(exp, tmp_path / "grid", progress=False, plots=False)
    loops = report["adaptation"]["loops"]
    for name, lp in loops.items():  # 180 s runs settle after 48-51 s
        assert lp["settle_time"] is not None and lp["settle_time"] < 65, (name, lp)
    T = {name: lp["sampling_time"] for name, lp in loops.items()}
    # from 50 ms down to near max-weight's capacity: three 3-hop loops share 4 schedule sets
    assert all(0.006 < t < 0.010 for t in T.values()), T
    # loop2's flows cross the middle row, whose links conflict with both other loops'
    assert T["loop2"] > max(T["loop1"], T["loop3"])
    for lp in loops.values():  # Table I ends with 0 <= T - D <= ε (give one step of slack)
        assert -0.001 < lp["sampling_time"] - lp["delay_requirement"] < 0.0015
    flows = report["network"]["flows"]
    assert sum(f["dropped"] for f in flows) == 0
