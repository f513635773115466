"""The paper's qualitative results (Sec. VI) on shortened runs of experiments/paper/*.yaml.

The full runs and their numbers beside the paper's are in docs/results.md; these assert
the orderings the paper reports, each from the committed experiment file with only the
duration shortened (and the trace off).
"""

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from cosim.scenario.loading import load_experiment
from cosim.run import run_experiment

PAPER = Path(__file__).resolve().parents[2] / "experiments" / "paper"


@lru_cache(maxsize=None)
def run(name: str, duration: float) -> dict:
    import tempfile

    exp, _ = load_experiment(PAPER / f"{name}.yaml", [f"duration={duration}", "trace.level=off"])
    with tempfile.TemporaryDirectory() as tmp:
        return run_experiment(exp, Path(tmp) / name, progress=False, plots=False)


def metric(report: dict, key: str) -> np.ndarray:
    return np.array([lp[key] for lp in report["loops"]])


def final_T(report: dict) -> np.ndarray:
    """The adaptive sampling times at the end of the run (the paper's "converged T_h")."""
    return np.array([report["adaptation"]["loops"][lp["name"]]["sampling_time"] for lp in report["loops"]])


SINGLE = 70  # s: three disturbance bursts (15, 30, 45 s), metrics after the first 20 s period


def test_a_delay_requirement_of_005_loads_the_channel_to_its_knee_and_tracks_worse():
    """The paper: with D = 0.05 s "the average end-to-end delay ... is more than 5 times of the
    sampling time" (its ns-2 queues at capacity). Here the congestion prices hold a collision
    domain at what DCF carries (the neighbourhood's time share against Bianchi's capacity),
    so a loose requirement cannot queue it up: it samples at the knee — the shortest T and the
    highest load of the three — with longer delays than the optimal requirement, and tracks
    worse (measured over 70 s: delay 9.9-11.2 vs 5.0-7.7 ms, mean error 1.12x)."""
    loose, optimal, tight = (run(n, SINGLE) for n in ("single_hop_d050", "single_hop_optimal", "single_hop_d0085"))
    assert np.all(metric(loose, "sampling_time") < metric(optimal, "sampling_time"))
    assert np.all(metric(loose, "delay") > 1.3 * metric(optimal, "delay"))
    assert loose["network"]["utilization"] > max(optimal["network"]["utilization"], tight["network"]["utilization"])
    assert metric(loose, "tracking_error").mean() > metric(optimal, "tracking_error").mean()


def test_a_delay_requirement_of_00085_lowers_the_sampling_rate_and_noise_rejection_suffers():
    """The paper's mechanism: below what the network can give (here an aligned burst of six
    packets takes ~12 ms), the delay price pushes T far out, the load far down, and every
    loop tracks worse (paper: T = 0.2013 s, 3 % load, error 0.0428)."""
    optimal, tight = run("single_hop_optimal", SINGLE), run("single_hop_d0085", SINGLE)
    assert final_T(tight).mean() > 5 * final_T(optimal).mean()
    assert tight["network"]["utilization"] < 0.3 * optimal["network"]["utilization"]
    assert np.all(metric(tight, "tracking_error") > 1.5 * metric(optimal, "tracking_error"))


def test_with_ten_percent_loss_the_plants_still_track():
    lossy, clean = run("single_hop_loss10", SINGLE), run("single_hop_optimal", SINGLE)
    assert lossy["network"]["links"] and all(l["attempts"] > l["delivered"] for l in lossy["network"]["links"])
    # the retransmissions delay the packets: the prices back the rates off (T 16 vs 13 ms) ...
    assert final_T(lossy).mean() > 1.05 * final_T(clean).mean()
    # ... and the plants still track, within twice the clean run's error and 5 % of the unit reference
    assert metric(lossy, "tracking_error").mean() < 2 * metric(clean, "tracking_error").mean()
    assert np.all(metric(lossy, "tracking_error") < 0.05)


@pytest.mark.parametrize("duration", [90])
def test_in_the_grid_adaptation_beats_fixed_sampling_and_the_middle_loop_samples_slowest(duration):
    adaptive, fixed = run("grid_optimal", duration), run("grid_fixed", duration)
    assert np.all(metric(adaptive, "tracking_error") < metric(fixed, "tracking_error"))
    T = final_T(adaptive)
    assert T[1] > max(T[0], T[2])
    # fixed at Table IV's rates the grid is far past its knee: delays of seconds
    assert np.all(metric(fixed, "delay") > 10 * metric(fixed, "sampling_time"))
