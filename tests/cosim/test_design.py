"""``gains: auto``: the passive PI designed from the plant's linear model.

Independent truth: python-control's own margins (``stability_margins`` of the loop's
frequency response with the delay e^{−jωτ}) and a closed loop with a high-order Padé delay
for the design; the paper's hand-set PI on the bundled experiment for what the run gives.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import control as ct
import numpy as np
import pytest

from cosim.control.design import DesignError, design_pi, plant_sign

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim.cli"]
PLANTS = {  # (A, B, C, D)
    "robot joint": ([[0.0]], [[1.0]], [[0.3413]], [[0.0]]),
    "first order, negative gain": ([[-1.0]], [[1.0]], [[-2.0]], [[0.0]]),
    "lightly damped": ([[0.0, 1.0], [-10.0, -0.5]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]]),
    "feedthrough": ([[-3.0]], [[1.0]], [[1.0]], [[0.5]]),
}


def control_margins(plant, d, period):
    """(phase margin °, gain margin dB, gain crossover) by python-control, with the delay."""
    A, B, C, D = (np.array(M, float) for M in plant)
    w = np.logspace(-4, math.log10(20 * math.pi / period), 4000)
    P = ct.ss(A, B, C, D)(1j * w)
    L = (d.kp + d.ki / (1j * w)) * d.sign * P * np.exp(-1j * w * 1.5 * period)
    gm, pm, _, _, wgc, _ = ct.stability_margins(ct.frd(L, w))
    return pm, 20 * math.log10(gm) if math.isfinite(gm) else math.inf, wgc


@pytest.mark.parametrize("name", list(PLANTS))
@pytest.mark.parametrize("period", [0.01, 0.05])
def test_the_design_meets_its_margins_and_has_no_gain_to_spare(name, period):
    plant = PLANTS[name]
    d = design_pi(*plant, period)
    assert d.kp >= 0 and d.ki >= 0  # passive
    pm, gm, wgc = control_margins(plant, d, period)
    assert pm >= 60 - 0.5 and gm >= 6 - 0.1
    assert wgc == pytest.approx(d.crossover, rel=0.02)
    # the closed loop with a 10th-order Padé delay is stable
    A, B, C, D = (np.array(M, float) for M in plant)
    delay = ct.ss(ct.tf(*ct.pade(1.5 * period, 10)))
    loop = ct.ss(ct.tf([d.kp, d.ki], [1, 0])) * ct.ss(A, d.sign * B, C, d.sign * D) * delay
    assert np.all(np.linalg.eigvals(np.asarray(ct.feedback(loop, 1).A)).real < 0)
    # the margins bind: 30 % more gain at the same corner breaks one
    pm_up, gm_up, _ = control_margins(plant, dataclasses.replace(d, kp=1.3 * d.kp, ki=1.3 * d.ki), period)
    assert pm_up < 60 or gm_up < 6


def test_the_plants_sign_goes_into_its_input():
    assert plant_sign(*PLANTS["robot joint"]) == 1.0
    assert plant_sign(*PLANTS["first order, negative gain"]) == -1.0
    assert design_pi(*PLANTS["first order, negative gain"], 0.01).sign == -1.0
    # a speed out of an undamped spring-mass, s/(s² + 10): P(jω) is imaginary, its slope at 0 is +
    speed = ([[0.0, 1.0], [-10.0, 0.0]], [[0.0], [1.0]], [[0.0, 1.0]], [[0.0]])
    assert plant_sign(*speed) == 1.0
    assert plant_sign(speed[0], speed[1], [[0.0, -1.0]], speed[3]) == -1.0


def test_a_plant_no_passive_pi_stabilizes_is_said_in_one_line():
    with pytest.raises(DesignError, match=r"^no passive PI stabilizes the loop with the network's delay of 150 ms"):
        design_pi([[10.0]], [[1.0]], [[1.0]], [[0.0]], 0.1)


def run(tmp_path, name, sets):
    """``cosim run`` in this process (what is asserted is the run's report, not the process)."""
    from cosim.cli import main

    out = tmp_path / name
    args = ["run", str(ROOT / "experiments" / "single_hop.yaml"), "-q", "--out", str(out), "--set", "duration=40"]
    assert main(args + [a for s in sets for a in ("--set", s)]) == 0
    return json.loads((out / "report.json").read_text())


def test_the_bundled_joints_track_with_designed_gains(tmp_path):
    """The single hop (adaptive, max-weight, waves on) with every controller designed: each
    loop tracks within 1.5× of the paper's hand-set PI (here: better), and report.json
    gives the design."""
    hand = run(tmp_path, "hand", [])
    auto = run(tmp_path, "auto", [f"loops.{i}.controller.gains=auto" for i in range(3)])
    for h, a in zip(hand["loops"], auto["loops"]):
        assert a["tracking_error"] <= 1.5 * h["tracking_error"], (a, h)
    design = auto["models"]["loop1"]["controller"]
    assert design["gains"] == "auto" and design["kp"] > 0 and design["ki"] > 0
    assert design["phase_margin_deg"] == pytest.approx(60, abs=0.5) and design["period"] == 0.0125


def test_gains_auto_is_refused_where_it_cannot_apply(tmp_path):
    for sets, expected in (
        (["loops.0.controller.fmu=lti", "loops.0.controller.parameters={A: 0, B: 1, C: 1}", "loops.0.controller.gains=auto"],
         "loops.0.controller.gains: auto designs the built-in pi_controller, not 'lti'"),
        (["loops.0.controller.parameters={C: 3.0}", "loops.0.controller.gains=auto"],
         "loops.0.controller.gains: auto designs the gains; drop loops.0.controller.parameters C"),
    ):
        cmd = COSIM + ["run", str(ROOT / "experiments" / "single_hop.yaml"), "-q", "--out", str(tmp_path / "x")]
        proc = subprocess.run(cmd + [a for s in sets for a in ("--set", s)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [f"cosim: error: {expected}"], proc.stderr
        assert not (tmp_path / "x").exists()
