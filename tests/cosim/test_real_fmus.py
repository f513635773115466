"""Plants exported by real modelling tools — OpenModelica 1.24.2, Dymola 2022x/2023x (FMI 2
and 3), the Modelica Reference FMUs — from ``../shared/fmus`` (skipped where it is absent,
as in a user's clone).

Independent truth: the models' equations written out here (A, B, C, D and the operating
point), the continuous closed loop of the linear model with its PI controller from
python-control (the tracking bound), closed forms for the margins and for the continuous
loop's steady sinusoidal error.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.analysis.closed_loop import margins, tracking_error
from cosim.scenario.loading import load_experiment
from cosim.fmu.linearize import linearize, max_relative_error
from cosim.run import run_experiment

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT / ".." / "shared" / "fmus"
pytestmark = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/fmus is not here (a user's clone)")

STABLE_STATE_SPACE = {"A": [[-1, 0, 0], [0, -2, 0], [0, 0, -3]], "D": [[0, 0, 0], [0, 0, 0], [0, 0, 0]]}
# name: (file, input, output, parameters, (A, B, C, D) from the model's equations)
PLANTS = {
    # mass m1 = 1 on a spring-damper (k1 = 10, c1 = 0.2) to the ground, force F, speed v1
    "OpenModelica DualMassOscillator.System1": (
        "OpenModelica/1.24.2/2.0/DualMassOscillator.System1/DualMassOscillator.System1.fmu", "F", "v1", {},
        ([[0, 1], [-10, -0.2]], [[0], [1]], [[0, 1]], [[0]])),
    # y = k ∫u, k = 1
    "OpenModelica Integrator": (
        "OpenModelica/1.24.2/2.0/Modelica.Blocks.Continuous.Integrator/Modelica.Blocks.Continuous.Integrator.fmu", "u", "y", {},
        ([[0]], [[1]], [[1]], [[0]])),
    # mass m = 1 on an undamped spring c = 10 (rest length 1, fixed end at 0.1), force extForce, speed v
    "Dymola 2022x FMI 2 SpringPendulumExtForce1D": (
        "Dymola/2022x/2.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu", "extForce", "v", {},
        ([[0, 1], [-10, 0]], [[0], [1]], [[0, 1]], [[0]])),
    "Dymola 2023x FMI 3 SpringPendulumExtForce1D": (
        "Dymola/2023x/3.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu", "extForce", "v", {},
        ([[0, 1], [-10, 0]], [[0], [1]], [[0, 1]], [[0]])),
    # x' = A x + B u, y = C x + D u with the matrices set here (B = C = I: element 1 of each array)
    "Reference FMUs 3.0 StateSpace": (
        "reference/3.0/StateSpace.fmu", "u[1]", "y[1]", STABLE_STATE_SPACE,
        ([[-1, 0, 0], [0, -2, 0], [0, 0, -3]], [[1], [0], [0]], [[1, 0, 0]], [[0]])),
}


def overrides(name: str, duration: float) -> list[str]:
    path, u, y, params, _ = PLANTS[name]
    out = [f"loops.0.plant.fmu={SHARED / path}", f"loops.0.plant.input={u}", f"loops.0.plant.output={y}",
           f"duration={duration}", "trace.level=off"]
    return out + [f"loops.0.plant.parameters.{k}={json.dumps(v)}" for k, v in params.items()]


@pytest.mark.parametrize("name", PLANTS)
def test_linearization_is_the_models_equations(name):
    path, u, y, params, (A, B, C, D) = PLANTS[name]
    lin = linearize(SHARED / path, u, y, start_values=params)
    for got, want in ((lin.lti.A, A), (lin.lti.B, B), (lin.lti.C, C), (lin.lti.D, D)):
        assert np.shape(got) == np.shape(want)
        assert max_relative_error(got, want) < 1e-6, (name, got, want)
    if "Dymola" in name:  # it declares providesDirectionalDerivative: the exact Jacobian is used
        assert "directional" in lin.method


def test_the_operating_point_is_the_fmus_start_or_its_steady_state():
    """The pendulum starts at s = 0.5, away from its rest at s0 + L = 0.1 + 1: the spring
    pushes with c·(1.1 − 0.5) = 6 N on 1 kg."""
    path, u, y, _, _ = PLANTS["Dymola 2022x FMI 2 SpringPendulumExtForce1D"]
    start = linearize(SHARED / path, u, y, about="start").operating_point
    assert start["x"] == pytest.approx([0.5, 0.0]) and start["dx"] == pytest.approx([0.0, 6.0], abs=1e-9)
    steady = linearize(SHARED / path, u, y, about="steady").operating_point
    assert steady["x"] == pytest.approx([1.1, 0.0], abs=1e-9) and steady["dx"] == pytest.approx([0, 0], abs=1e-9)
    assert steady["x_start"] == pytest.approx([0.5, 0.0])


@pytest.mark.parametrize("experiment", ["single_hop.yaml", "single_hop_fixed.yaml"])
@pytest.mark.parametrize("name", PLANTS)
def test_the_plant_drops_in_and_tracks_near_the_continuous_loop(tmp_path, name, experiment):
    """Loop 1's plant replaced, wave variables on (single_hop: adaptive sampling over the
    packet network; single_hop_fixed: fixed T over a constant delay): the run completes and
    its tracking error lies within 1.5× of the continuous closed loop's (python-control)."""
    # at 1 Hz: the bundled 20 s reference leaves no period to measure
    # in 8 s (benchmarks/bench_third_party.py runs it for 180 s: docs/science/validation.md)
    exp, _ = load_experiment(ROOT / "experiments" / experiment, overrides(name, 8.0) + ["reference.period=1"])
    bound = tracking_error(exp, 0)
    report = run_experiment(exp, tmp_path / "r", progress=False, plots=False)
    assert report["status"] == "completed"
    error = report["loops"][0]["tracking_error"]
    print(f"{name} {experiment}: tracking error {error:.4f}, continuous loop {bound:.4f}, ratio {error / bound:.3f}")
    assert bound / 1.5 <= error <= 1.5 * bound


def test_an_fmu_that_breaks_the_schema_but_loads_gets_one_warning_line(tmp_path, capsys):
    args = ["run", str(ROOT / "experiments" / "single_hop_fixed.yaml"), "--out", str(tmp_path / "r"), "-q"]
    ov = overrides("Dymola 2023x FMI 3 SpringPendulumExtForce1D", 1.0)
    ov[0] = ov[0].replace("2023x/3.0/SpringPendulumExtForce1D", "2023x/3.0/SpringFrictionPendulumExtForce1D").replace(
        "SpringPendulumExtForce1D.fmu", "SpringFrictionPendulumExtForce1D.fmu")  # a file no other test loaded first
    assert main(args + sum((["--set", o] for o in ov), [])) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: warning: loops.0.plant.fmu: SpringFrictionPendulumExtForce1D.fmu")
    assert "FMI 3.0 schema" in lines[0] and "loaded without validation" in lines[0]


# The rest of the corpus: no inputs, no dynamics between input and output, non-Real types.
OTHERS = [
    ("reference/2.0/BouncingBall.fmu", "u", "h", "has no Real input variable (it has no inputs at all)"),
    ("reference/3.0/VanDerPol.fmu", "u", "x0", "has no Real input variable (it has no inputs at all)"),
    ("reference/2.0/Feedthrough.fmu", "Float64_continuous_input", "Float64_continuous_output", "has no continuous states"),
    ("reference/3.0/Feedthrough.fmu", "Float32_continuous_input", "Float32_continuous_output", "is Float32, expected a Real"),
    ("reference/3.0/Feedthrough.fmu", "Boolean_input", "Float64_continuous_output", "is Boolean, expected a Real"),
    ("reference/3.0/Feedthrough.fmu", "String_input", "Float64_continuous_output", "is String, expected a Real"),
    ("reference/3.0/Feedthrough.fmu", "Binary_input", "Float64_continuous_output", "is Binary, expected a Real"),
    ("Dymola/2022x/2.0/IO/IO.fmu", "u_integer", "y_real", "is Integer, expected a Real"),
    ("Dymola/2023x/3.0/IO/IO.fmu", "u_real", "y_real", "has no continuous states"),
    ("OpenModelica/1.24.2/2.0/Modelica.Blocks.Math.Gain/Modelica.Blocks.Math.Gain.fmu", "u", "y", "has no continuous states"),
    ("OpenModelica/1.24.2/2.0/DualMassOscillator.System1/DualMassOscillator.System1.fmu", "F", "a1",
     "its output follows its input directly (D_p = 1)"),
    ("OpenModelica/1.24.2/2.0/DualMassOscillator.System2/DualMassOscillator.System2.fmu", "a1", "F",
     "the plant's output does not depend on its input"),
    ("reference/3.0/StateSpace.fmu", "u", "y[1]", "'u' is an array; a loop signal is one element of it, e.g. 'u[1]'"),
    ("reference/3.0/StateSpace.fmu", "u[4]", "y[1]", "'u[4]': index 4 outside 1..3"),
]


@pytest.mark.parametrize("path, u, y, expected", OTHERS, ids=[f"{Path(p).stem}:{u}" for p, u, _, _ in OTHERS])
def test_the_rest_of_the_corpus_is_refused_in_one_line(tmp_path, capsys, path, u, y, expected):
    args = ["run", str(ROOT / "experiments" / "single_hop.yaml"), "--out", str(tmp_path / "r"), "-q",
            "--set", f"loops.0.plant.fmu={SHARED / path}", "--set", f"loops.0.plant.input={u}",
            "--set", f"loops.0.plant.output={y}", "--set", "duration=1"]
    assert main(args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("cosim: warning:")]
    assert len(err) == 1 and err[0].startswith("cosim: error: loops.0.") and expected in err[0], err
    assert not (tmp_path / "r").exists()  # refused before anything is written


def test_structural_parameters_the_fmu_refuses_are_named(tmp_path, capsys):
    """The Reference StateSpace refuses fmi3SetUInt64 of its sizes even in configuration
    mode (it checks nValues against one more than it was given): one line says so."""
    args = ["run", str(ROOT / "experiments" / "single_hop.yaml"), "--out", str(tmp_path / "r"), "-q", "--set", "duration=1"]
    for o in overrides("Reference FMUs 3.0 StateSpace", 1.0)[:3] + ["loops.0.plant.parameters={n: 2}"]:
        args += ["--set", o]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "structural parameter(s) n: the FMU refused them in configuration mode" in err[0]


def test_inspect_prints_array_shapes_and_an_endpoint_that_is_valid_yaml(capsys):
    import yaml

    assert main(["inspect", str(SHARED / "reference/3.0/StateSpace.fmu")]) == 0
    out = capsys.readouterr().out
    assert "shape" in out and "3x3" in out
    endpoint = yaml.safe_load(out.split("YAML endpoint:\n", 1)[1])
    plant = endpoint["plant"]
    assert plant["input"] == "u[1]" and plant["output"] == "y[1]"
    assert plant["parameters"]["A"] == [[1, 0, 0], [0, 1, 0], [0, 0, 1]] and plant["parameters"]["x0"] == [0, 0, 0]


def test_margins_of_the_paper_loop_are_the_closed_form():
    """L(s) = 0.3413 (8.2 s + 32.1) / s²: |L(jω)| = 1 at ω⁴ = 0.3413² (8.2² ω² + 32.1²), phase
    margin atan(8.2 ω / 32.1); the phase never crosses −180°: infinite gain margin."""
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", [])
    m = margins(exp, 0)
    k = 0.3413
    w2 = max(np.roots([1, -(k * 8.2) ** 2, -(k * 32.1) ** 2]).real)
    w = math.sqrt(w2)
    assert m["gain_crossover"] == pytest.approx(w, rel=1e-6)
    assert m["phase_margin_deg"] == pytest.approx(math.degrees(math.atan(8.2 * w / 32.1)), rel=1e-6)
    assert math.isinf(m["gain_margin_db"])


def test_the_continuous_loop_tracks_the_sine_as_its_transfer_function_says():
    """E/R = s² / (s² + k D_c s + k C_c) for the robot joint (k = 0.3413) under the PI: the
    steady error is a sine of amplitude |E(jω)/R(jω)|, whose mean modulus is 2/π of it."""
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", ["duration=40", "reference.period=1"])
    k, w = 0.3413, 2 * math.pi
    s = 1j * w
    amplitude = abs(s * s / (s * s + k * 8.2 * s + k * 32.1))
    assert tracking_error(exp, 0) == pytest.approx(2 / math.pi * amplitude, rel=2e-3)


def test_an_fmu_that_sets_the_c_locale_does_not_change_pythons_file_encoding():
    """Dymola's FMUs call setlocale(LC_ALL, "C") when instantiated: the character type
    (Python's default encoding for every file it opens) is put back."""
    import locale

    from cosim.fmu.instance import FMUModel

    before = locale.getpreferredencoding(False)
    path, u, y, _, _ = PLANTS["Dymola 2022x FMI 2 SpringPendulumExtForce1D"]
    with FMUModel(SHARED / path, [u], [y]) as model:
        model.step(0.0, 0.01)
    assert locale.getpreferredencoding(False) == before


def test_the_report_records_the_operating_point_and_the_linear_model(tmp_path):
    from cosim.output.replay import replay

    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                             overrides("Dymola 2022x FMI 2 SpringPendulumExtForce1D", 2.0)[:-1] + ["trace.level=signals"])
    report = run_experiment(exp, tmp_path / "r", progress=False, plots=False)
    plant = report["models"]["loop1"]["plant"]
    assert plant["fmu"] == "SpringPendulumExtForce1D.fmu" and plant["states"] == ["mass.s", "mass.v"]
    assert plant["operating_point"]["about"] == "start" and plant["operating_point"]["x"] == pytest.approx([0.5, 0.0])
    assert max_relative_error(plant["A"], [[0, 1], [-10, 0]]) < 1e-6
    assert set(report["models"]) == {"loop1"}  # the built-in plants need no record
    replayed = replay(tmp_path / "r" / "trace.mcap", tmp_path / "again", plots=False)
    assert replayed == report


THREE_LAGS = {"A": [[-1, 0, 0], [1, -1, 0], [0, 1, -1]], "B": [[1, 0, 0], [0, 0, 0], [0, 0, 0]],
              "C": [[0, 0, 1], [0, 0, 0], [0, 0, 0]], "D": [[0, 0, 0], [0, 0, 0], [0, 0, 0]]}  # 1/(s+1)³ from u[1] to y[1]


def test_a_plant_the_default_pi_cannot_stabilise_is_refused_and_runs_with_its_own_gains(tmp_path, capsys):
    """1/(s+1)³ under the paper's PI 8.2 + 32.1/s: the closed loop has poles at
    0.897 ± 1.937j (the characteristic polynomial (s+1)³ s + 8.2 s + 32.1); with
    1 + 0.5/s it is stable and tracks within 1.5× of its continuous loop."""
    base = overrides("Reference FMUs 3.0 StateSpace", 8.0)[:3] + [f"loops.0.plant.parameters={json.dumps(THREE_LAGS)}"]
    args = ["run", str(ROOT / "experiments" / "single_hop_fixed.yaml"), "--out", str(tmp_path / "r"), "-q", "--set", "duration=8"]
    assert main(args + sum((["--set", o] for o in base), [])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    poles = np.roots(np.polymul([1, 3, 3, 1], [1, 0]) + np.array([0, 0, 0, 8.2, 32.1]))
    unstable = max(poles, key=lambda p: p.real)
    assert len(err) == 1 and err[0].startswith("cosim: error: loops.0.controller.parameters: the continuous closed loop")
    assert f"{unstable.real:.4g}" in err[0] and "phase margin" in err[0]
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop_fixed.yaml",
                             base + ["duration=8", "trace.level=off", "reference.period=1", "loops.0.controller.parameters={C: 0.5, D: 1.0}"])
    report = run_experiment(exp, tmp_path / "ok", progress=False, plots=False)
    bound = tracking_error(exp, 0)
    assert bound / 1.5 <= report["loops"][0]["tracking_error"] <= 1.5 * bound


@pytest.mark.parametrize("experiment", ["single_hop.yaml", "single_hop_fixed.yaml"])
def test_a_black_box_plant_gets_wave_variables_by_measuring_its_response(tmp_path, experiment):
    """Identified through co-simulation without its states (an ARX black box), the Dymola
    pendulum cannot give C_d x(k); the b block measures ȳ = a_p + d_p τ on the FMU from its
    saved state instead. The run tracks as the one whose model came from model exchange."""
    runs, exps = {}, {}
    for method in ("model_exchange", "identification"):
        exps[method], _ = load_experiment(ROOT / "experiments" / experiment, overrides("Dymola 2022x FMI 2 SpringPendulumExtForce1D", 8.0)
                                          + [f"loops.0.plant.linearization.method={method}", "reference.period=1"])
        runs[method] = run_experiment(exps[method], tmp_path / method, progress=False, plots=False)
    black_box = runs["identification"]
    assert black_box["models"]["loop1"]["plant"]["method"].startswith("identification (ARX")
    assert black_box["models"]["loop1"]["plant"]["states"] == []
    error, reference = black_box["loops"][0]["tracking_error"], runs["model_exchange"]["loops"][0]["tracking_error"]
    assert error == pytest.approx(reference, rel=0.01)
    bound = tracking_error(exps["model_exchange"], 0)  # the black box's initial state is unknown
    assert bound / 1.5 <= error <= 1.5 * bound


def test_identification_through_co_simulation_is_the_models_equations_too():
    """The pendulum from its start s = 0.5 (not at rest): the excited run minus the free run
    is the forced response, identified as s / (s² + 10) with the FMU's solver made tight."""
    import control as ct

    path, u, y, _, _ = PLANTS["Dymola 2022x FMI 2 SpringPendulumExtForce1D"]
    lin = linearize(SHARED / path, u, y, method="identification")
    num, den = ct.tfdata(ct.ss2tf(lin.lti.A, lin.lti.B, lin.lti.C, lin.lti.D))
    num, den = np.ravel(num[0][0]), np.ravel(den[0][0])
    assert den[-3:] == pytest.approx([1.0, 0.0, 10.0], abs=2e-3) and num[-2:] == pytest.approx([1.0, 0.0], abs=5e-3)
