"""A third-party controller FMU in the loop: what it sends at t_k depends only on what it
received up to t_k.

Independent truth: the sampled recursions of the robot joint (A=0, B=1, C=Cp) with the
paper's PI (Cc/s + Dc) written out by hand — the causal zero-order-hold controller
u_k = Cc·x_c(k) + Dc·e_k, and the IPESH one u_k = Cc·x_c(k) + (Dc + Cc·T/2)·e_k — with
x(k+1) = x(k) + T·input for both integrators. Controllers: the built-in, the generic LTI
FMU loaded as a third-party file, and a PI exported by pythonfmu.
"""

from __future__ import annotations

import textwrap
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest

from cosim.scenario.loading import parse_experiment
from cosim.run import build, load_models, simulate

Cp, Cc, Dc, T = 0.3413, 32.1, 8.2, 0.01
DURATION = 2.0

PI_SOURCE = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real

class TpPiController(Fmi2Slave):
    description = "PI controller kp + ki/s; u is its output now, u_avg its average over the last step"
    def __init__(self, **kw):
        super().__init__(**kw)
        self.kp, self.ki, self.e, self.xi, self.u_avg = 8.2, 32.1, 0.0, 0.0, 0.0
        for n in ("kp", "ki"):
            self.register_variable(Real(n, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("e", causality=Fmi2Causality.input))
        self.register_variable(Real("u", causality=Fmi2Causality.output, getter=lambda: self.kp * self.e + self.ki * self.xi))
        self.register_variable(Real("u_avg", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        # e is held over the step: the integral is exact, the average of kp e + ki xi closed form
        self.u_avg = self.kp * self.e + self.ki * (self.xi + h * self.e / 2)
        self.xi += h * self.e
        return True
'''


def recursion(t: np.ndarray, ipesh: bool) -> np.ndarray:
    """y(t_k) of the loop over an ideal network: e_k = r(t_k) − y(t_k), u_k from x_c(k), e_k."""
    xp = xc = 0.0
    ys = []
    for tk in t:
        y = Cp * xp
        ys.append(y)
        e = np.sin(2 * np.pi * tk / 20.0) - y
        u = Cc * xc + (Dc + (Cc * T / 2 if ipesh else 0.0)) * e
        xc += T * e
        xp += T * u
    return np.array(ys)


def loop_output(controller: str) -> tuple[np.ndarray, np.ndarray]:
    text = textwrap.dedent(f"""\
        name: timing
        duration: {DURATION}
        network: {{kind: ideal}}
        trace: {{level: off}}
        reference: {{period: 20}}
        loops:
          - name: joint
            plant: {{fmu: robot_joint}}
            controller: {controller}
            sampling: {{policy: fixed, period: {T}}}
            wave: {{enabled: false}}
        """)
    exp, _ = parse_experiment(text)
    with ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        simulate(scenario, DURATION, progress=False)
        rec = scenario.records[0]
        return np.array(rec.t), np.array(rec.y)


@pytest.fixture(scope="module")
def lti_fmu() -> Path:
    from fmus import build_fmu

    return build_fmu(2)


def lti_pi(path: Path, output: str, timing: str = "") -> str:
    from fmus import lti_start_values

    start = lti_start_values([[0.0]], [[1.0]], [[Cc]], [[Dc]])
    params = ", ".join(f'"{k}": {v}' for k, v in start.items())
    extra = f", output_timing: {timing}" if timing else ""
    return f'{{fmu: "{path}", input: "u[1]", output: "{output}", parameters: {{{params}}}{extra}}}'


@pytest.fixture(scope="module")
def pythonfmu_pi(tmp_path_factory) -> Path:
    pytest.importorskip("pythonfmu")
    from pythonfmu import FmuBuilder

    tmp = tmp_path_factory.mktemp("pi")
    script = tmp / "tp_pi_controller.py"
    script.write_text(textwrap.dedent(PI_SOURCE))
    return Path(FmuBuilder.build_FMU(script, dest=tmp))


def test_the_builtin_controller_is_the_ipesh_recursion():
    t, y = loop_output("{fmu: pi_controller}")
    assert len(t) == round(DURATION / T)
    np.testing.assert_allclose(y, recursion(t, ipesh=True), rtol=0, atol=1e-9)


def test_a_third_party_lti_controller_is_the_causal_zoh_recursion(lti_fmu):
    """The generic LTI FMU as a file, output y (its value now): u_k = Cc x_c(k) + Dc e_k,
    not Cc x_c(k+1) + Dc e_k (the output read after the step: one step ahead)."""
    t, y = loop_output(lti_pi(lti_fmu, "y[1]"))
    zoh = recursion(t, ipesh=False)
    np.testing.assert_allclose(y, zoh, rtol=0, atol=1e-9)
    assert np.max(np.abs(y - recursion(t, ipesh=True))) > 1e-4  # the two rules differ visibly


def test_a_pythonfmu_controller_is_the_causal_zoh_recursion(pythonfmu_pi):
    t, y = loop_output(f'{{fmu: "{pythonfmu_pi}", input: e, output: u}}')
    np.testing.assert_allclose(y, recursion(t, ipesh=False), rtol=0, atol=1e-9)


@pytest.mark.parametrize("which", ["lti", "pythonfmu"])
def test_a_step_average_controller_gives_the_builtin_loop(which, lti_fmu, pythonfmu_pi):
    """Declared ``output_timing: step_average``, a third-party controller whose output is its
    step average is the IPESH controller: the built-in's loop to 1e-9."""
    spec = (lti_pi(lti_fmu, "y_avg[1]", "step_average") if which == "lti"
            else f'{{fmu: "{pythonfmu_pi}", input: e, output: u_avg, output_timing: step_average}}')
    t, y = loop_output(spec)
    _, y_builtin = loop_output("{fmu: pi_controller}")
    np.testing.assert_allclose(y, y_builtin, rtol=0, atol=1e-9)


def test_a_plant_cannot_declare_a_step_average(lti_fmu):
    from cosim.errors import ConfigError

    text = textwrap.dedent(f"""\
        name: timing
        duration: 1
        network: {{kind: ideal}}
        loops:
          - name: joint
            plant: {{fmu: robot_joint, output_timing: step_average}}
            controller: {{fmu: pi_controller}}
            sampling: {{policy: fixed, period: {T}}}
        """)
    exp, _ = parse_experiment(text)
    with ExitStack() as stack, pytest.raises(ConfigError, match=r"loops\.0\.plant\.output_timing: a plant"):
        load_models(exp, stack)
