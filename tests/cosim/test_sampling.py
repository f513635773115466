"""Sampling clocks and loop phases: the instants every loop samples at."""

from pathlib import Path

import pytest

from cosim.scenario.loading import parse_experiment
from cosim.federates.packet_network import network_study
from cosim.federates.sampling import FixedSampling, SamplingClock, loop_phase

ROOT = Path(__file__).resolve().parents[2]
SINGLE_HOP = (ROOT / "experiments" / "single_hop.yaml").read_text()


def instants(clock: SamplingClock, n: int) -> list[float]:
    out, t = [], 0.0
    for _ in range(n):
        clock.instant(t)
        out.append(t)
        t = clock.next_t
    return out


def test_a_phase_offsets_every_instant_after_the_first_and_does_not_drift():
    T, phi = 0.0125, 0.0031
    ts = instants(SamplingClock(FixedSampling(T), phi), 1601)
    assert ts[0] == 0.0 and ts[1] == pytest.approx(T + phi, abs=1e-12)
    assert ts[1600] == round((1600 * T + phi) * 1e9) / 1e9  # integer nanoseconds: exact after 20 s
    assert instants(SamplingClock(FixedSampling(T)), 3) == [0.0, T, 2 * T]  # aligned: t = k·T


def test_random_phases_are_per_loop_and_fixed_by_the_seed():
    phases = [loop_phase("random", 0.02, seed=1, index=i) for i in range(3)]
    assert all(0 <= p < 0.02 for p in phases) and len(set(phases)) == 3
    assert phases == [loop_phase("random", 0.02, seed=1, index=i) for i in range(3)]
    assert phases != [loop_phase("random", 0.02, seed=2, index=i) for i in range(3)]
    # the same uniform draw scales with T, so a network study at another T keeps the fractions
    assert loop_phase("random", 0.01, 1, 0) == pytest.approx(phases[0] / 2)
    assert loop_phase("aligned", 0.02, 1, 0) == 0.0 and loop_phase(0.004, 0.02, 1, 0) == 0.004


def test_staggered_loops_see_the_network_of_one_loop_alone():
    """Three loops whose instants never overlap each get the delay of a loop that has the
    channel to itself (superposition); aligned, six packets contend and wait for each other."""
    T = 0.02
    dcf = ["network.mac=dcf", "trace.level=off"]
    alone, _ = parse_experiment(SINGLE_HOP, "single_hop.yaml", dcf + ["loops=[{name: a, plant: {fmu: robot_joint, node: n1}, "
                                                                     "controller: {fmu: pi_controller, node: n4}, sampling: {period: 0.02}}]"])
    one = network_study(alone, [T], duration=10)[0]
    staggered, _ = parse_experiment(SINGLE_HOP, "single_hop.yaml", dcf + [f"loops.{i}.sampling.phase={p}" for i, p in enumerate((0.001, 0.0075, 0.012))])
    three = network_study(staggered, [T], duration=10)[0]
    aligned, _ = parse_experiment(SINGLE_HOP, "single_hop.yaml", dcf)
    burst = network_study(aligned, [T], duration=10)[0]
    assert three["loss"] == one["loss"] == 0
    assert three["delay_mean"] == pytest.approx(one["delay_mean"], rel=0.03)
    assert burst["delay_mean"] > 1.8 * three["delay_mean"]
