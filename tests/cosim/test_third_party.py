"""Third-party FMUs as plants: FMUs exported at test time by pythonfmu (FMI 2, co-simulation)
and pythonfmu3 (FMI 3, co-simulation and model exchange), never by this project's builder.

Independent truth: the analytic Jacobians of the three plants (pendulum, DC motor,
mass-spring-damper) for the linearization, and the continuous closed loop of the
linearized plant with its PI controller (scipy) for the tracking bounds.
"""

from __future__ import annotations

import math
import textwrap
import zipfile
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

pythonfmu = pytest.importorskip("pythonfmu")

from cosim.cli import main  # noqa: E402
from cosim.errors import ConfigError, CosimError  # noqa: E402
from cosim.scenario.loading import parse_experiment  # noqa: E402
from cosim.fmu.instance import FMUModel  # noqa: E402
from cosim.fmu.inspect_fmu import describe, format_text  # noqa: E402
from cosim.fmu.linearize import linearize, max_relative_error  # noqa: E402
from cosim.fmu.models import open_endpoint, resolve  # noqa: E402
from cosim.control.utility import TableUtility  # noqa: E402
from cosim.analysis.utilities import loop_utility

# Each FMU has its own module and class name: pythonfmu runs the first-loaded code of a name.
PENDULUM = '''
import math
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real

class TpPendulum(Fmi2Slave):
    description = "damped pendulum, torque input"
    def __init__(self, **kw):
        super().__init__(**kw)
        self.mass, self.length, self.gravity, self.damping = 1.0, 0.5, 9.81, 1.0
        self.theta, self.omega, self.tau, self.w = 0.0, 0.0, 0.0, 0.0
        for n, d in (("mass", "kg"), ("length", "m"), ("gravity", "m/s2"), ("damping", "N m s")):
            self.register_variable(Real(n, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable, description=d))
        self.register_variable(Real("tau", causality=Fmi2Causality.input, description="torque"))
        self.register_variable(Real("w", causality=Fmi2Causality.input, description="disturbance torque"))
        self.register_variable(Real("theta", causality=Fmi2Causality.output, description="angle"))
        self.register_variable(Real("omega", causality=Fmi2Causality.local, description="angular velocity"))

    def f(self, th, om):
        J = self.mass * self.length ** 2
        return om, (-self.gravity / self.length * math.sin(th) - self.damping * om / J + (self.tau + self.w) / J)

    def do_step(self, t, h):
        n = max(1, math.ceil(h / 1e-3 - 1e-9)); dt = h / n
        for _ in range(n):  # RK4
            a = self.f(self.theta, self.omega)
            b = self.f(self.theta + dt / 2 * a[0], self.omega + dt / 2 * a[1])
            c = self.f(self.theta + dt / 2 * b[0], self.omega + dt / 2 * b[1])
            d = self.f(self.theta + dt * c[0], self.omega + dt * c[1])
            self.theta += dt / 6 * (a[0] + 2 * b[0] + 2 * c[0] + d[0])
            self.omega += dt / 6 * (a[1] + 2 * b[1] + 2 * c[1] + d[1])
        return True
'''

DC_MOTOR = '''
import math
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real

class TpDcMotor(Fmi2Slave):
    description = "DC motor, voltage in, speed out"
    def __init__(self, **kw):
        super().__init__(**kw)
        self.J, self.b, self.K, self.R, self.L = 0.01, 0.1, 0.01, 1.0, 0.5
        self.speed, self.current, self.V, self.load = 0.0, 0.0, 0.0, 0.0
        for n in ("J", "b", "K", "R", "L"):
            self.register_variable(Real(n, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        self.register_variable(Real("V", causality=Fmi2Causality.input, description="armature voltage"))
        self.register_variable(Real("load", causality=Fmi2Causality.input, description="load torque"))
        self.register_variable(Real("speed", causality=Fmi2Causality.output, description="shaft speed"))
        self.register_variable(Real("current", causality=Fmi2Causality.local))

    def f(self, w, i):
        return (self.K * i - self.b * w - self.load) / self.J, (self.V - self.R * i - self.K * w) / self.L

    def do_step(self, t, h):
        n = max(1, math.ceil(h / 1e-3 - 1e-9)); dt = h / n
        for _ in range(n):
            a = self.f(self.speed, self.current)
            b = self.f(self.speed + dt / 2 * a[0], self.current + dt / 2 * a[1])
            c = self.f(self.speed + dt / 2 * b[0], self.current + dt / 2 * b[1])
            d = self.f(self.speed + dt * c[0], self.current + dt * c[1])
            self.speed += dt / 6 * (a[0] + 2 * b[0] + 2 * c[0] + d[0])
            self.current += dt / 6 * (a[1] + 2 * b[1] + 2 * c[1] + d[1])
        return True
'''

MSD_ME = '''
from pythonfmu3 import Fmi3SlaveBase, ModelExchange, Fmi3Causality, Fmi3Variability, Float64

class TpMsdMe(Fmi3SlaveBase, ModelExchange):
    description = "mass-spring-damper, model exchange only"
    def __init__(self, **kw):
        super().__init__(**kw)
        self.time = 0.0
        self.m, self.k, self.c = 1.0, 4.0, 2.0
        self.x, self.v, self.der_x, self.der_v, self.F, self.w = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        C = Fmi3Variability.continuous
        self.register_variable(Float64("time", causality=Fmi3Causality.independent, variability=C))
        for n in ("m", "k", "c"):
            self.register_variable(Float64(n, causality=Fmi3Causality.parameter, variability=Fmi3Variability.fixed))
        self.register_variable(Float64("F", causality=Fmi3Causality.input, description="force"))
        self.register_variable(Float64("w", causality=Fmi3Causality.input, description="disturbance force"))
        self.register_variable(Float64("x", causality=Fmi3Causality.local, variability=C))
        self.register_variable(Float64("der_x", causality=Fmi3Causality.local, variability=C, derivative=6))
        self.register_variable(Float64("v", causality=Fmi3Causality.local, variability=C))
        self.register_variable(Float64("der_v", causality=Fmi3Causality.local, variability=C, derivative=8))
        self.register_variable(Float64("position", causality=Fmi3Causality.output, getter=lambda: self.x))

    def get_continuous_state_derivatives(self):
        self.der_x = self.v
        self.der_v = (self.F + self.w - self.k * self.x - self.c * self.v) / self.m
        return [self.der_x, self.der_v]
'''

PENDULUM3 = '''
import math
from pythonfmu3 import Fmi3Slave, Fmi3Causality, Fmi3Variability, Float64

class TpPendulum3(Fmi3Slave):
    description = "damped pendulum, FMI 3 co-simulation"
    def __init__(self, **kw):
        super().__init__(**kw)
        self.time = 0.0
        self.mass, self.length, self.gravity, self.damping = 1.0, 0.5, 9.81, 1.0
        self.theta, self.omega, self.tau = 0.0, 0.0, 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous))
        for n in ("mass", "length", "gravity", "damping"):
            self.register_variable(Float64(n, causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable))
        self.register_variable(Float64("tau", causality=Fmi3Causality.input))
        self.register_variable(Float64("theta", causality=Fmi3Causality.output))
        self.register_variable(Float64("omega", causality=Fmi3Causality.local))

    def do_step(self, t, h):
        n = max(1, math.ceil(h / 1e-3 - 1e-9)); dt = h / n
        J = self.mass * self.length ** 2
        for _ in range(n):  # semi-implicit Euler is enough here: the test checks tracking
            self.omega += dt * (-self.gravity / self.length * math.sin(self.theta) - self.damping * self.omega / J + self.tau / J)
            self.theta += dt * self.omega
        return True
'''


def _export(tmp: Path, source: str, module: str, fmi3: bool = False, **options) -> Path:
    script = tmp / f"{module}.py"
    script.write_text(textwrap.dedent(source))
    if fmi3:
        from pythonfmu3 import FmuBuilder as Builder
    else:
        from pythonfmu import FmuBuilder as Builder
    return Path(Builder.build_FMU(script, dest=tmp, **options))


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("third_party")
    out = {
        "pendulum": _export(tmp, PENDULUM, "tp_pendulum"),
        "motor": _export(tmp, DC_MOTOR, "tp_dc_motor"),
    }
    fixed = tmp / "fixed"
    fixed.mkdir()
    # same code, only the capability flag differs: it is never run, only checked
    out["fixed_step"] = _export(fixed, PENDULUM, "tp_pendulum", canHandleVariableCommunicationStepSize=False)
    try:
        import pythonfmu3  # noqa: F401

        out["msd_me"] = _export(tmp, MSD_ME, "tp_msd_me", fmi3=True)
        out["pendulum3"] = _export(tmp, PENDULUM3, "tp_pendulum3", fmi3=True)
    except ImportError:
        pass
    return out


def _need(fmus, name):
    if name not in fmus:
        pytest.skip("pythonfmu3 not installed: no FMI 3 exporter")
    return fmus[name]


# ---------------------------------------------------------------- analytic models

def pendulum_lti(mass=1.0, length=0.5, gravity=9.81, damping=1.0):
    J = mass * length**2
    A = np.array([[0.0, 1.0], [-gravity / length, -damping / J]])
    B = np.array([[0.0], [1 / J]])
    return A, B, np.array([[1.0, 0.0]]), B.copy()


def motor_lti(J=0.01, b=0.1, K=0.01, R=1.0, L=0.5):
    A = np.array([[-b / J, K / J], [-K / L, -R / L]])
    return A, np.array([[0.0], [1 / L]]), np.array([[1.0, 0.0]]), np.array([[-1 / J], [0.0]])


def msd_lti(m=1.0, k=4.0, c=2.0):
    A = np.array([[0.0, 1.0], [-k / m, -c / m]])
    B = np.array([[0.0], [1 / m]])
    return A, B, np.array([[1.0, 0.0]]), B.copy()


def mean_abs_sine_error(A, B, C, kp, ki, period, amplitude):
    """Time average of |r − y| in the continuous loop with PI kp + ki/s, r a sine (steady state)."""
    num_p, den_p = scipy.signal.ss2tf(A, B, C, np.zeros((1, 1)))
    L_num = np.polymul(num_p[0], [kp, ki])
    L_den = np.polymul(den_p, [1.0, 0.0])
    w = 2 * np.pi / period
    S = np.polyval(L_den, 1j * w) / (np.polyval(L_den, 1j * w) + np.polyval(L_num, 1j * w))
    return 2 / np.pi * abs(S) * amplitude


# ---------------------------------------------------------------- experiments

def experiment_yaml(plant: str, *, kp: float, ki: float, period_ref: float, amplitude: float, mac: str = "dcf",
                    T: float = 0.01, policy: str = "fixed", duration: float = 20, wave: bool = False,
                    extra: str = "") -> str:
    return textwrap.dedent(f"""\
        name: third_party
        duration: {duration}
        seed: 1
        reference: {{kind: sine, period: {period_ref}, amplitude: {amplitude}}}
        network:
          kind: packet
          mac: {mac}
          topology: {{nodes: {{n1: [0, 0], n2: [50, 0]}}}}
        trace: {{level: off}}
        loops:
          - name: loop1
            plant: {{node: n1, {plant}}}
            controller: {{fmu: lti, node: n2, parameters: {{A: 0, B: 1, C: {ki}, D: {kp}}}}}
            sampling: {{policy: {policy}, period: {T}}}
            wave: {{enabled: {str(wave).lower()}}}
        """) + extra


def run_loop(text: str):
    """Build and run through cosim.run, the endpoints loaded by models.open_endpoint
    (what run.load_models does per endpoint, plus wave variables and scales)."""
    from cosim.run import build, simulate

    experiment, _ = parse_experiment(text)
    with ExitStack() as stack:
        pairs = []
        for i, loop in enumerate(experiment.loops):
            ends = []
            for role in ("plant", "controller"):
                model, ep = open_endpoint(loop, role, f"loops.{i}.{role}")
                stack.callback(model.close)
                ends.append((model, ep))
            pairs.append(tuple(ends))
        scenario = build(experiment, pairs, None)
        simulate(scenario, experiment.duration, progress=False)
        rec = scenario.records[0]
        T = scenario.cross_layer.summary() if scenario.cross_layer is not None else None
        return rec, T


# ---------------------------------------------------------------- cosim inspect

def test_inspect_lists_what_the_yaml_needs(fmus, capsys):
    info = describe(fmus["pendulum"])
    assert info["fmiVersion"] == "2.0"
    assert info["interfaces"]["co-simulation"]["canHandleVariableCommunicationStepSize"] is True
    by_name = {v["name"]: v for v in info["variables"]}
    assert by_name["tau"]["causality"] == "input" and by_name["theta"]["causality"] == "output"
    assert by_name["length"]["start"] in ("0.5", 0.5) and by_name["mass"]["description"] == "kg"
    assert main(["inspect", str(fmus["pendulum"])]) == 0
    text = capsys.readouterr().out
    for word in ("FMI 2.0", "co-simulation", "canHandleVariableCommunicationStepSize=True", "tau", "theta", "gravity",
                 "YAML endpoint:", "input: tau", "output: theta"):
        assert word in text
    # the snippet pastes into an experiment as it is
    snippet = text.split("YAML endpoint:\n")[1]
    import yaml

    loop = yaml.safe_load(textwrap.dedent(snippet))
    spec = loop["plant"]
    assert spec["input"] == "tau" and spec["parameters"]["gravity"] == 9.81
    assert loop["controller"] == {"fmu": "pi_controller", "gains": "auto"}


def test_inspect_model_exchange_and_fixed_step(fmus, capsys):
    text = format_text(describe(_need(fmus, "msd_me")))
    assert "FMI 3.0" in text and "model exchange only" in text and "states: x, v" in text
    text = format_text(describe(fmus["fixed_step"]))
    assert "canHandleVariableCommunicationStepSize=False" in text and "sampling.policy: fixed" in text
    assert main(["inspect", "no/such.fmu"]) == 2
    assert "no/such.fmu" in capsys.readouterr().err


# ---------------------------------------------------------------- pre-run checks

def _endpoint(plant: str):
    experiment, _ = parse_experiment(experiment_yaml(plant, kp=1, ki=1, period_ref=10, amplitude=1))
    return experiment.loops[0]


def _error(fmus, plant: str, exc=CosimError) -> str:
    loop = _endpoint(plant.format(**{k: str(v) for k, v in fmus.items()}))
    with pytest.raises(exc) as e:
        resolve(loop.plant, "loops.0.plant", "plant")
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_names_are_checked_with_the_closest_suggested(fmus):
    msg = _error(fmus, "fmu: {pendulum}, input: torque, output: theta")
    assert "loops.0.plant.input" in msg and "'torque'" in msg and "did you mean 'tau'" in msg
    msg = _error(fmus, "fmu: {pendulum}, input: tau, output: omega_")
    assert "loops.0.plant.output" in msg and "did you mean 'omega'" in msg
    msg = _error(fmus, "fmu: {pendulum}, input: theta, output: theta")
    assert "has no input variable 'theta' (it is an output)" in msg
    msg = _error(fmus, "fmu: {pendulum}, input: tau, output: theta, parameters: {{lenght: 1}}")
    assert "loops.0.plant.parameters" in msg and "did you mean 'length'" in msg
    msg = _error(fmus, "fmu: {pendulum}, input: tau, output: theta, parameters: {{theta: 1}}")
    assert "loops.0.plant.parameters.theta" in msg and "output the FMU calculates" in msg
    msg = _error(fmus, "fmu: {pendulum}, input: tau, output: theta, parameters: {{mass: heavy}}")
    assert "loops.0.plant.parameters.mass" in msg and "expected a finite number" in msg
    msg = _error(fmus, "fmu: {pendulum}, input: tau, output: theta, disturbance: {{psd: 1, input: ww}}")
    assert "loops.0.plant.disturbance.input" in msg and "did you mean 'w'" in msg
    msg = _error(fmus, "fmu: {pendulum}, output: theta", ConfigError)
    assert "loops.0.plant.input: required for a third-party FMU (see `cosim inspect" in msg


def test_version_kind_and_binary_are_checked(fmus, tmp_path):
    src = fmus["pendulum"]
    old = tmp_path / "fmi1.fmu"
    no_bin = tmp_path / "nobin.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(old, "w") as z1, zipfile.ZipFile(no_bin, "w") as z2:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                z1.writestr(item.filename, data.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"'))
            else:
                z1.writestr(item.filename, data)
            if not item.filename.startswith("binaries/linux64"):
                z2.writestr(item.filename, data)
    fmus = dict(fmus, old=old, nobin=no_bin)
    msg = _error(fmus, "fmu: {old}, input: tau, output: theta")
    assert "FMI 1.0" in msg and "supported are FMI 2.0 and 3.0" in msg
    msg = _error(fmus, "fmu: {nobin}, input: tau, output: theta")
    assert "no binary for this platform" in msg and "binaries/linux64/TpPendulum.so" in msg and "win64" in msg
    msg = _error(fmus, "fmu: " + str(tmp_path / "absent.fmu") + ", input: tau, output: theta")
    assert "not found" in msg


def test_fixed_step_fmu_refuses_adaptive_sampling(fmus):
    text = experiment_yaml(f"fmu: {fmus['fixed_step']}, input: tau, output: theta", kp=5, ki=10, period_ref=10,
                           amplitude=0.2, policy="adaptive", T=0.02)
    experiment, _ = parse_experiment(text)
    loop = experiment.loops[0]
    for call in (lambda: open_endpoint(loop, "plant", "loops.0.plant"), lambda: loop_utility(experiment, 0)):
        with pytest.raises(ConfigError, match=r"loops\.0\.sampling\.policy: .*canHandleVariableCommunicationStepSize=false.*"
                                              r"use sampling.policy: fixed"):
            call()


def test_wave_variables_say_why_they_cannot_be_used(fmus):
    from cosim.fmu.models import with_linear_model

    # a black box (co-simulation, states not named, no state saving): an observer estimates its state
    text = experiment_yaml(f"fmu: {fmus['pendulum']}, input: tau, output: theta", kp=5, ki=10, period_ref=10,
                           amplitude=0.2, wave=True)
    loop = parse_experiment(text)[0].loops[0]
    model, ep = open_endpoint(loop, "plant", "loops.0.plant")
    model.close()
    assert ep.response == "observer"
    # a third-party controller: read at its step's end, not the step average IPESH needs
    ep = resolve(loop.plant, "loops.0.controller", "controller")
    with pytest.raises(ConfigError, match=r"loops\.0\.controller\.fmu: wave variables need .* third-party controller "
                                          r"FMU gives its output at the step's end.*wave\.enabled: false"):
        with_linear_model(ep, "wave variables")


# ---------------------------------------------------------------- linearization

def test_linearize_model_exchange_matches_the_analytic_jacobian(fmus):
    path = _need(fmus, "msd_me")
    lin = linearize(path, "F", "position", "w", {"k": 9.0})
    A, B, C, Bw = msd_lti(k=9.0)
    assert lin.method == "model_exchange" and lin.states == ("x", "v")
    for M, ref in ((lin.lti.A, A), (lin.lti.B, B), (lin.lti.C, C), (lin.lti.Bw, Bw)):
        assert max_relative_error(M, ref) < 1e-8
    assert np.all(lin.lti.D == 0)


@pytest.mark.parametrize("name, states, analytic, inputs", [
    ("pendulum", ["theta", "omega"], pendulum_lti, ("tau", "theta", "w")),
    ("motor", ["speed", "current"], motor_lti, ("V", "speed", "load")),
])
def test_identification_through_co_simulation_matches_the_analytic_jacobian(fmus, name, states, analytic, inputs):
    A, B, C, Bw = analytic()
    lin = linearize(fmus[name], *inputs, states=states)
    assert lin.method == "identification" and lin.residual < 1e-8
    for M, ref in ((lin.lti.A, A), (lin.lti.B, B), (lin.lti.C, C), (lin.lti.Bw, Bw)):
        assert max_relative_error(M, ref) < 1e-7, (M, ref)
    # black box (no state names): an ARX model; the same poles and DC gain
    box = linearize(fmus[name], *inputs)
    assert box.method.startswith("identification (ARX, order 2")
    assert np.allclose(np.sort_complex(np.linalg.eigvals(box.lti.A)), np.sort_complex(np.linalg.eigvals(A)), rtol=1e-5)
    dc = lambda lti_A, lti_B, lti_C: (-lti_C @ np.linalg.solve(lti_A, lti_B)).item()
    assert dc(box.lti.A, box.lti.B, box.lti.C) == pytest.approx(dc(A, B, C), rel=1e-5)
    assert dc(box.lti.A, box.lti.Bw, box.lti.C) == pytest.approx(dc(A, Bw, C), rel=1e-5)


def test_scales_enter_the_linear_model_and_the_signals(fmus):
    A, B, C, _ = motor_lti()
    lin = linearize(fmus["motor"], "V", "speed", states=["speed", "current"], input_scale=12.0, output_scale=60 / (2 * math.pi))
    assert max_relative_error(lin.lti.B, 12 * B) < 1e-5 and max_relative_error(lin.lti.C, 60 / (2 * math.pi) * C) < 1e-5
    with FMUModel(fmus["motor"], ["V"], ["speed"]) as plain, \
            FMUModel(fmus["motor"], ["V"], ["speed"], input_scale=12.0, output_scale=3.0) as scaled:
        plain.u[0], scaled.u[0] = 12.0, 1.0
        for k in range(10):
            plain.step(0.01 * k, 0.01)
            scaled.step(0.01 * k, 0.01)
        assert scaled.y[0] == pytest.approx(3.0 * plain.y[0], rel=1e-12) and plain.y[0] > 0


def test_utility_of_a_third_party_plant_is_that_of_its_analytic_model(fmus):
    from cosim.control.utility import LoopUtility

    text = experiment_yaml(f"fmu: {fmus['motor']}, input: V, output: speed, states: [speed, current]", kp=100, ki=200,
                           period_ref=10, amplitude=1, policy="adaptive", T=0.01)
    experiment, _ = parse_experiment(text)
    u = loop_utility(experiment, 0)
    A, B, C, _ = motor_lti()
    ref = LoopUtility((A, B, C, np.zeros((1, 1))), (np.zeros((1, 1)), [[1.0]], [[200.0]], [[100.0]]))
    for T in (0.002, 0.01, 0.02):
        assert u.U(u.rate(T)) == pytest.approx(ref.U(ref.rate(T)), rel=1e-4)


def test_utility_table_fits_a_concave_increasing_utility():
    T = np.array([0.005, 0.01, 0.02, 0.05])
    U = 1 - 0.8 * T**0.7
    tab = TableUtility(T, U, packet_bits=2080)
    assert tab.c == pytest.approx(0.8) and tab.p == pytest.approx(0.7) and tab.fit_error < 1e-12
    z = tab.rate(0.01)
    assert tab.dU(z) > 0 and tab.d2U(z) < 0
    assert tab.dU_inv(float(tab.dU(z))) == pytest.approx(z)
    with pytest.raises(ConfigError, match=r"loops\.0\.utility: periods \(3\) and values \(2\) must have the same length"):
        parse_experiment(experiment_yaml("fmu: robot_joint", kp=1, ki=1, period_ref=1, amplitude=1)
                         .replace("    wave:", "    utility: {periods: [0.01, 0.02, 0.04], values: [0.9, 0.8]}\n    wave:"))


# ---------------------------------------------------------------- closed loops

PENDULUM_GAINS = dict(kp=5.0, ki=20.0)
MOTOR_GAINS = dict(kp=100.0, ki=200.0)
MSD_GAINS = dict(kp=10.0, ki=10.0)


def _bound(lti, gains, period, amplitude, factor=1.5):
    A, B, C, _ = lti
    return factor * mean_abs_sine_error(A, B, C, gains["kp"], gains["ki"], period, amplitude)


@pytest.mark.parametrize("mac", ["dcf", "maxweight"])
def test_pendulum_tracks_over_the_packet_network(fmus, mac):
    plant = f"fmu: {fmus['pendulum']}, input: tau, output: theta, disturbance: {{psd: 0.0001, input: w}}"
    rec, _ = run_loop(experiment_yaml(plant, **PENDULUM_GAINS, period_ref=10, amplitude=0.3, mac=mac, duration=20))
    bound = _bound(pendulum_lti(), PENDULUM_GAINS, 10, 0.3)
    print(f"pendulum {mac}: tracking error {rec.tracking_error:.4g} (bound {bound:.4g})")
    assert rec.tracking_error < bound


@pytest.mark.parametrize("mac", ["dcf", "maxweight"])
def test_dc_motor_tracks_over_the_packet_network(fmus, mac):
    plant = f"fmu: {fmus['motor']}, input: V, output: speed, parameters: {{R: 1.0}}"
    rec, _ = run_loop(experiment_yaml(plant, **MOTOR_GAINS, period_ref=10, amplitude=1.0, mac=mac, duration=20))
    bound = _bound(motor_lti(), MOTOR_GAINS, 10, 1.0)
    print(f"dc motor {mac}: tracking error {rec.tracking_error:.4g} (bound {bound:.4g})")
    assert rec.tracking_error < bound


@pytest.mark.parametrize("mac", ["dcf", "maxweight"])
def test_model_exchange_plant_runs_under_cvode_and_tracks(fmus, mac):
    plant = f"fmu: {_need(fmus, 'msd_me')}, input: F, output: position"
    rec, _ = run_loop(experiment_yaml(plant, **MSD_GAINS, period_ref=10, amplitude=0.5, mac=mac, duration=20))
    bound = _bound(msd_lti(), MSD_GAINS, 10, 0.5)
    print(f"msd (FMI 3 ME) {mac}: tracking error {rec.tracking_error:.4g} (bound {bound:.4g})")
    assert rec.tracking_error < bound


def test_adaptive_policy_with_a_linearized_third_party_plant(fmus):
    plant = f"fmu: {fmus['pendulum']}, input: tau, output: theta"
    rec, summary = run_loop(experiment_yaml(plant, **PENDULUM_GAINS, period_ref=10, amplitude=0.3, mac="maxweight",
                                            policy="adaptive", T=0.02, duration=20))
    bound = _bound(pendulum_lti(), PENDULUM_GAINS, 10, 0.3)
    print(f"pendulum adaptive maxweight: tracking error {rec.tracking_error:.4g} (bound {bound:.4g}), "
          f"T {rec.T[0]:.4g} -> {rec.T[-1]:.4g}")
    assert rec.tracking_error < bound
    assert len(set(rec.T)) > 1  # the algorithm did move T


def test_wave_variables_with_a_third_party_plant(fmus):
    plant = f"fmu: {fmus['pendulum']}, input: tau, output: theta, states: [theta, omega]"
    rec, _ = run_loop(experiment_yaml(plant, **PENDULUM_GAINS, period_ref=10, amplitude=0.3, mac="maxweight",
                                      wave=True, duration=20))
    bound = _bound(pendulum_lti(), PENDULUM_GAINS, 10, 0.3)
    print(f"pendulum wave maxweight: tracking error {rec.tracking_error:.4g} (bound {bound:.4g})")
    assert rec.tracking_error < bound


def test_fmi3_co_simulation_plant_through_cosim_run(fmus, tmp_path):
    from cosim.run import run_experiment

    plant = f"fmu: {_need(fmus, 'pendulum3')}, input: tau, output: theta, parameters: {{damping: 1.0}}"
    experiment, _ = parse_experiment(experiment_yaml(plant, **PENDULUM_GAINS, period_ref=10, amplitude=0.3, duration=20))
    report = run_experiment(experiment, tmp_path / "run", progress=False, plots=False)
    err = report["loops"][0]["tracking_error"]
    bound = _bound(pendulum_lti(), PENDULUM_GAINS, 10, 0.3)
    print(f"pendulum (FMI 3 CS) dcf via cosim run: tracking error {err:.4g} (bound {bound:.4g})")
    assert report["status"] == "completed" and err < bound


def test_fixed_step_fmu_refuses_a_phase(fmus):
    """One communication step size for an FMU that declares it cannot vary it: a phase makes
    the first step T + φ."""
    plant = f"fmu: {fmus['fixed_step']}, input: tau, output: theta"
    text = experiment_yaml(plant, kp=5, ki=10, period_ref=10, amplitude=0.2, T=0.02)
    loop = parse_experiment(text.replace("period: 0.02", "period: 0.02, phase: 0.005"))[0].loops[0]
    with pytest.raises(ConfigError, match=r"loops\.0\.sampling\.phase: .*canHandleVariableCommunicationStepSize=false.*"
                                          r"use sampling.phase: aligned"):
        open_endpoint(loop, "plant", "loops.0.plant")


@pytest.mark.parametrize("name, plant, lti, amplitude", [
    ("pendulum", "fmu: {pendulum}, input: tau, output: theta", pendulum_lti(), 0.3),
    ("motor", "fmu: {motor}, input: V, output: speed", motor_lti(), 1.0),
    ("msd_me", "fmu: {msd_me}, input: F, output: position", msd_lti(), 0.5),
])
def test_gains_auto_fits_each_plant_without_hand_tuning(fmus, tmp_path, name, plant, lti, amplitude):
    """The same experiment for a pendulum, a DC motor (whose hand-set PI needs gains 20× the
    pendulum's) and an FMI 3 ME mass-spring-damper: ``gains: auto`` designs each one's PI
    from its linear model, and each loop tracks within 1.5× of its continuous loop with those
    gains (python-control-free closed form of the analytic model: the independent truth)."""
    from cosim.run import run_experiment

    fmu = _need(fmus, name)
    text = experiment_yaml(plant.format(**{name: fmu}), kp=0, ki=0, period_ref=10, amplitude=amplitude, mac="maxweight",
                           policy="adaptive", T=0.02, duration=20)
    text = text.replace("controller: {fmu: lti, node: n2, parameters: {A: 0, B: 1, C: 0, D: 0}}",
                        "controller: {fmu: pi_controller, node: n2, gains: auto}")
    experiment, _ = parse_experiment(text)
    report = run_experiment(experiment, tmp_path / "run", progress=False, plots=False)
    d = report["models"]["loop1"]["controller"]
    A, B, C, _ = lti
    bound = _bound((A, d["sign"] * B, C, None), d, 10, amplitude)
    err = report["loops"][0]["tracking_error"]
    print(f"{name} gains: auto Kp {d['kp']:.4g} Ki {d['ki']:.4g}: tracking error {err:.4g} (bound {bound:.4g})")
    assert d["phase_margin_deg"] >= 59.5 and d["gain_margin_db"] >= 5.9
    assert err < bound
