"""Hybrid plants: the linear model from where the plant operates.

A clutch FMU exported here with pythonfmu3 (model exchange only) whose own schedule engages
the clutch at 0.1 s: at its start the Jacobian says the second inertia's speed does not
depend on the torque, though from 0.1 s on it does. ``method: auto`` identifies it along
its trajectory instead (one warning line, recorded in report.json); the independent truth is
the engaged plant's transfer function, written out. MapleSim's coupled clutches (an
engagement input that acts one way only) are refused in one line.
"""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import control as ct
import numpy as np
import pytest

from cosim.errors import FMUError
from cosim.fmu.linearize import linearize

pytest.importorskip("pythonfmu3")

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "fmus" / "more"

CLUTCH = '''
from pythonfmu3 import Fmi3SlaveBase, ModelExchange, Fmi3Causality, Fmi3Variability, Float64

class TpClutchMe(Fmi3SlaveBase, ModelExchange):
    description = "two inertias, a clutch its schedule engages at T; torque on the first, the second's speed out"
    def __init__(self, **kw):
        super().__init__(**kw)
        self.time = 0.0
        self.J1, self.J2, self.b1, self.b2, self.c, self.T = 1.0, 1.0, 0.5, 0.5, 20.0, 0.1
        self.w1, self.w2, self.der_w1, self.der_w2, self.tau = 0.0, 0.0, 0.0, 0.0, 0.0
        C = Fmi3Variability.continuous
        self.register_variable(Float64("time", causality=Fmi3Causality.independent, variability=C))
        for n in ("J1", "J2", "b1", "b2", "c", "T"):
            self.register_variable(Float64(n, causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed))
        self.register_variable(Float64("tau", causality=Fmi3Causality.input, description="torque on J1"))
        self.register_variable(Float64("w1", causality=Fmi3Causality.local, variability=C))
        self.register_variable(Float64("der_w1", causality=Fmi3Causality.local, variability=C, derivative=8))
        self.register_variable(Float64("w2", causality=Fmi3Causality.local, variability=C))
        self.register_variable(Float64("der_w2", causality=Fmi3Causality.local, variability=C, derivative=10))
        self.register_variable(Float64("speed", causality=Fmi3Causality.output, getter=lambda: self.w2))

    def get_continuous_state_derivatives(self):
        c = self.c if self.time >= self.T else 0.0  # the clutch: open, then engaged (viscous, stiff)
        torque = c * (self.w1 - self.w2)
        self.der_w1 = (self.tau - torque - self.b1 * self.w1) / self.J1
        self.der_w2 = (torque - self.b2 * self.w2) / self.J2
        return [self.der_w1, self.der_w2]
'''


def engaged(J1=1.0, J2=1.0, b1=0.5, b2=0.5, c=20.0):
    """The plant with its clutch engaged: torque to the second inertia's speed."""
    A = np.array([[-(b1 + c) / J1, c / J1], [c / J2, -(b2 + c) / J2]])
    return ct.ss(A, [[1 / J1], [0.0]], [[0.0, 1.0]], [[0.0]])


@pytest.fixture(scope="module")
def clutch(tmp_path_factory):
    from pythonfmu3 import FmuBuilder

    tmp = tmp_path_factory.mktemp("hybrid")
    script = tmp / "tp_clutch_me.py"
    script.write_text(textwrap.dedent(CLUTCH))
    return Path(FmuBuilder.build_FMU(script, dest=tmp))


def test_an_uninformative_jacobian_gives_way_to_identification_along_the_trajectory(clutch):
    lin = linearize(clutch, "tau", "speed", where="loops.0.plant")
    assert lin.about == "trajectory" and "does not depend on tau" in lin.note
    assert lin.method.startswith("identification (ARX") and lin.method.endswith("through model exchange")
    truth = engaged()
    model = ct.ss(lin.lti.A, lin.lti.B, lin.lti.C, lin.lti.D)
    assert ct.dcgain(model) == pytest.approx(ct.dcgain(truth), rel=1e-3)
    # the slow pole (the two inertias together) is the engaged plant's; the fast one (the
    # clutch's slip, −40.5) is there too unless the fit found it below the sampling's reach
    slow = min(np.abs(truth.poles()))
    assert min(np.abs(model.poles())) == pytest.approx(slow, rel=1e-3)
    # the Jacobian itself, asked for by name, is what the start says: no dependence
    jac = linearize(clutch, "tau", "speed", method="jacobian")
    assert jac.about == "start" and not jac.note
    assert np.allclose(jac.lti.C @ jac.lti.B, 0) and np.allclose(jac.lti.C @ jac.lti.A @ jac.lti.B, 0)


def test_the_hybrid_plant_tracks_with_designed_gains_and_the_report_says_how(clutch, tmp_path, capfd):
    from cosim.run import run_experiment
    from cosim.scenario.loading import load_experiment

    experiment, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", [
        f"loops.0.plant={{fmu: {clutch}, input: tau, output: speed, node: n1}}",
        "loops.0.controller={fmu: pi_controller, gains: auto, node: n4}", "duration=40"])
    report = run_experiment(experiment, tmp_path / "run", progress=False, plots=False)
    warnings = [line for line in capfd.readouterr().err.splitlines() if "linearization" in line]
    assert warnings == [f"cosim: warning: loops.0.plant.linearization: the Jacobian of {clutch.name} at its start says "
                        f"speed does not depend on tau (a hybrid plant in a mode that decouples them): identified "
                        f"along its trajectory instead"]
    saved = json.loads((tmp_path / "run" / "report.json").read_text())["models"]["loop1"]
    assert saved["plant"]["about"] == "trajectory" and saved["plant"]["note"] == warnings[0].split("linearization: ", 1)[1]
    design = saved["controller"]
    assert design["phase_margin_deg"] >= 59.5 and design["kp"] >= 0 and design["ki"] > 0
    # the bound: the continuous loop of the engaged plant with the designed PI, r a unit
    # sine of 20 s (time average of |r − y| in steady state = 2/π |S(jω)|)
    w = 2 * math.pi / 20
    L = (design["kp"] + design["ki"] / (1j * w)) * design["sign"] * engaged()(1j * w)
    bound = 2 / math.pi * abs(1 / (1 + L))
    error = report["loops"][0]["tracking_error"]
    print(f"clutch (hybrid, ME): tracking error {error:.4g}, continuous bound {bound:.4g}")
    assert error < max(1.5 * bound, 0.01) and error < 0.1


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_an_input_that_acts_one_way_is_refused_in_one_line(kind):
    """MapleSim's coupled clutches: ``inputs`` engages the last clutch (0 open, more pressure
    engages it): the responses to +a and −a do not mirror each other."""
    path = SHARED / f"MapleSim_2023_{kind}_CoupledClutches.fmu"
    if not path.exists():
        pytest.skip("../shared/fmus absent")
    with pytest.raises(FMUError) as e:
        linearize(path, "inputs", "outputs[4]", where="loops.0.plant")
    message = str(e.value)
    assert "\n" not in message
    assert message.startswith(f"loops.0.plant.linearization: outputs[4] of {path.name} does not answer inputs ±0.001 "
                              f"in proportion (the two responses sum to ")
