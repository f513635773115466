"""Wave variables for a plant whose state is unknown and cannot be saved: a steady-state
Kalman filter on the identified model gives x̂(k), and the IPESH response C_d x̂(k).

Independent truth: the sampled plant from scipy's zero-order-hold discretization, and
python-control's ``dlqe`` for the gain; for the FMUs, the same plant run with its states
named (the known-state path).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from cosim.control.lti import LTI

# a damped oscillator with feedthrough, a disturbance and an operating point; the paper's joint
OSCILLATOR = dict(A=[[0.0, 1.0], [-4.0, -0.8]], B=[[0.0], [1.0]], C=[[1.0, 0.5]], D=[[0.2]], Bw=[[0.0], [0.5]],
                  x_op=[0.1, -0.2], u_op=0.3, w_op=0.05, y_op=0.4, f_op=[0.02, -0.1])
JOINT = dict(A=[[0.0]], B=[[1.0]], C=[[0.3413]], D=[[0.0]], Bw=[[1.0]], x_op=[0.0], u_op=0.0, w_op=0.0, y_op=0.0,
             f_op=[0.0])


def _lti(p):
    m = {k: np.array(v, float) for k, v in p.items() if k not in ("u_op", "w_op", "y_op")}
    return LTI(m["A"], m["B"], m["C"], m["D"], m["Bw"], np.zeros(len(m["A"])), x_op=m["x_op"], u_op=p["u_op"],
               w_op=p["w_op"], y_op=p["y_op"], f_op=m["f_op"])


def _true_run(p, T, steps, x0, seed=3):
    """x(k), y(k) (read at the end of step k−1, its input still applied), u, w of the plant
    x' = f_op + A (x − x_op) + B (u − u_op) + Bw (w − w_op), y = y_op + C (x − x_op) + D (u − u_op)."""
    A, B, C, D, Bw = (np.array(p[k], float) for k in ("A", "B", "C", "D", "Bw"))
    x_op, f_op = np.array(p["x_op"]), np.array(p["f_op"])
    n = len(A)
    g = f_op - A @ x_op - B[:, 0] * p["u_op"] - Bw[:, 0] * p["w_op"]
    # the affine term as a third input held at 1
    Phi, G, *_ = scipy.signal.cont2discrete((A, np.column_stack([B, Bw, g]), np.eye(n), np.zeros((n, 3))), T, "zoh")
    rng = np.random.default_rng(seed)
    u, w = rng.normal(size=steps), rng.normal(size=steps)
    xs, ys = [np.array(x0, float)], []
    h = p["y_op"] - C[0] @ x_op - D[0, 0] * p["u_op"]
    for k in range(steps):
        xs.append(Phi @ xs[-1] + G @ [u[k], w[k], 1.0])
        ys.append(C[0] @ xs[-1] + D[0, 0] * u[k] + h)
    return np.array(xs), np.array(ys), u, w


@pytest.mark.parametrize("plant", [OSCILLATOR, JOINT], ids=["oscillator", "joint"])
@pytest.mark.parametrize("T", [0.005, 0.02, 0.1, 0.4])
def test_the_estimate_converges_to_the_true_state_from_zero(plant, T):
    from cosim.control.observer import Observer

    x0 = [1.0, -0.5][: len(plant["A"])]
    xs, ys, u, w = _true_run(plant, T, 12, x0)
    obs = Observer(_lti(plant), x0=np.zeros(len(x0)))
    errors = []
    for k in range(12):
        xh = obs.update(ys[k], u[k], w[k], T)
        errors.append(np.max(np.abs(xh - xs[k + 1])))
    scale = np.max(np.abs(xs))
    assert errors[0] > 1e-3 * scale or len(x0) == 1  # it did start wrong
    assert max(errors[4:]) < 1e-5 * scale, errors


def test_the_gain_is_python_controls_kalman_filter():
    import control

    from cosim.control.observer import MEASUREMENT_NOISE, Observer, error_direction

    lti = _lti(OSCILLATOR)
    obs = Observer(lti)
    for T in (0.01, 0.3):
        Phi, _, _, _, L = obs.at(T)
        N = error_direction(Phi, lti.C)
        Lp, _, _ = control.dlqe(Phi, N.reshape(2, 1), lti.C, [[1.0]], [[MEASUREMENT_NOISE]])
        assert np.allclose(Phi @ L, np.ravel(Lp), rtol=1e-8, atol=1e-12)
    assert obs.at(0.01) is obs.at(0.01)  # cached per T


def test_adaptive_steps_keep_the_estimate_on_the_true_state():
    """T changes every step (adaptive sampling): the prediction uses the step just taken."""
    from cosim.control.observer import Observer

    rng = np.random.default_rng(7)
    Ts = rng.choice([0.01, 0.0125, 0.02, 0.05], size=30)
    lti = _lti(OSCILLATOR)
    obs = Observer(lti, x0=np.zeros(2))
    x = np.array([0.5, 0.5])
    err = []
    for k, T in enumerate(Ts):
        xs, ys, u, w = _true_run(OSCILLATOR, T, 1, x, seed=k)
        x = xs[1]
        err.append(np.max(np.abs(obs.update(ys[0], u[0], w[0], T) - x)))
    assert max(err[6:]) < 1e-6


# ---------------------------------------------------------------- a pythonfmu black box (no state saving)


@pytest.fixture(scope="module")
def boxes(tmp_path_factory):
    pytest.importorskip("pythonfmu")
    from tests.cosim import test_third_party as tp

    tmp = tmp_path_factory.mktemp("observer")
    # names of their own: pythonfmu runs the first-loaded code of a name
    return {"pendulum": tp._export(tmp, tp.PENDULUM.replace("TpPendulum", "ObsPendulum"), "obs_pendulum"),
            "motor": tp._export(tmp, tp.DC_MOTOR.replace("TpDcMotor", "ObsDcMotor"), "obs_dc_motor")}


PLANTS = {  # (input, output, states, gains, amplitude)
    "pendulum": ("tau", "theta", "[theta, omega]", dict(kp=5.0, ki=20.0), 0.3),
    "motor": ("V", "speed", "[speed, current]", dict(kp=100.0, ki=200.0), 1.0),
}


def _run(boxes, name, states: bool, policy="fixed", T=0.01, mac="dcf"):
    from tests.cosim.test_third_party import experiment_yaml, run_loop

    inp, out, names, gains, amplitude = PLANTS[name]
    plant = f"fmu: {boxes[name]}, input: {inp}, output: {out}" + (f", states: {names}" if states else "")
    rec, _ = run_loop(experiment_yaml(plant, **gains, period_ref=10, amplitude=amplitude, mac=mac, policy=policy,
                                      T=T, wave=True, duration=20))
    return rec


def test_a_black_box_without_state_saving_gets_wave_variables_through_the_observer(boxes):
    from cosim.fmu.models import open_endpoint
    from cosim.scenario.loading import parse_experiment
    from tests.cosim.test_third_party import experiment_yaml

    inp, out, _, gains, amplitude = PLANTS["pendulum"]
    text = experiment_yaml(f"fmu: {boxes['pendulum']}, input: {inp}, output: {out}", **gains, period_ref=10,
                           amplitude=amplitude, wave=True)
    model, ep = open_endpoint(parse_experiment(text)[0].loops[0], "plant", "loops.0.plant")
    model.close()
    assert ep.response == "observer" and ep.states == () and not model.rollback


@pytest.mark.parametrize("name", ["pendulum", "motor"])
def test_the_observer_tracks_as_well_as_the_known_state(boxes, name):
    box, known = _run(boxes, name, states=False), _run(boxes, name, states=True)
    print(f"{name} wave dcf fixed: observer {box.tracking_error:.5g}, known state {known.tracking_error:.5g}")
    assert np.isfinite(box.tracking_error)
    assert box.tracking_error == pytest.approx(known.tracking_error, rel=0.10)


def test_the_observer_tracks_as_well_as_the_known_state_under_adaptive_sampling(boxes):
    box = _run(boxes, "pendulum", states=False, policy="adaptive", T=0.02, mac="maxweight")
    known = _run(boxes, "pendulum", states=True, policy="adaptive", T=0.02, mac="maxweight")
    print(f"pendulum wave maxweight adaptive: observer {box.tracking_error:.5g}, known state {known.tracking_error:.5g}, "
          f"T {min(box.T):.4g}..{max(box.T):.4g}")
    assert len(set(box.T)) > 1  # T did move: the gain was taken at several T
    assert box.tracking_error == pytest.approx(known.tracking_error, rel=0.10)


# ---------------------------------------------------------------- a 20-sim black box

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "fmus"
BODY = SHARED / "more" / "20sim_unknown_cs_Body_Block.fmu"


@pytest.mark.skipif(not BODY.is_file(), reason="../shared/fmus/more/20sim_unknown_cs_Body_Block.fmu is not here")
def test_a_20sim_black_box_runs_with_wave_variables():
    """The 20-sim line follower (states not declared, no state saving): its wheel angle
    runs in the wave loop through the observer; its encoder, a count of whole steps, does
    not move at the default amplitude and is refused in one line naming the field."""
    from cosim.fmu.models import open_endpoint
    from cosim.scenario.loading import parse_experiment
    from tests.cosim.test_third_party import experiment_yaml, run_loop

    def text(output, wave=True):  # the FMU stops at 5 s
        return experiment_yaml(f"fmu: {BODY}, input: servo_left_input, output: {output}", kp=5, ki=2, period_ref=4,
                               amplitude=1.0, wave=wave, duration=4.5)

    model, ep = open_endpoint(parse_experiment(text("wheel_left_rotation"))[0].loops[0], "plant", "loops.0.plant")
    model.close()
    assert ep.response == "observer"
    rec, _ = run_loop(text("wheel_left_rotation"))
    plain, _ = run_loop(text("wheel_left_rotation", wave=False))
    print(f"20-sim wheel angle: wave (observer) {rec.tracking_error:.4g}, no wave {plain.tracking_error:.4g}")
    assert rec.tracking_error < 0.2  # without control: 2/π ≈ 0.64
    from cosim.errors import ConfigError

    with pytest.raises(ConfigError) as e:
        open_endpoint(parse_experiment(text("encoder_left_output"))[0].loops[0], "plant", "loops.0.plant")
    message = str(e.value)
    assert "\n" not in message and "linearization.amplitude" in message and "did not move" in message


def test_report_json_says_which_response_the_wave_port_used(boxes, tmp_path):
    import json

    from cosim.run import run_experiment
    from cosim.scenario.loading import parse_experiment
    from tests.cosim.test_third_party import experiment_yaml

    inp, out, names, gains, amplitude = PLANTS["pendulum"]
    seen = {}
    for states in ("", f", states: {names}"):
        text = experiment_yaml(f"fmu: {boxes['pendulum']}, input: {inp}, output: {out}{states}", **gains, period_ref=10,
                               amplitude=amplitude, wave=True, duration=1)
        run_experiment(parse_experiment(text)[0], tmp_path / str(len(seen)), progress=False, plots=False)
        report = json.loads((tmp_path / str(len(seen)) / "report.json").read_text())
        seen[bool(states)] = report["models"]["loop1"]["plant"]["response"]
    assert seen == {False: "observer", True: "state"}
