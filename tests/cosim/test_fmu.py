"""The FMU federate's lean hot path against fmpy's own high-level API, FMI 2 and 3."""


import numpy as np
import pytest
import shutil

from fmpy import extract, instantiate_fmu, read_model_description

from cosim.errors import FMUError, SimulationError
from cosim.fmu.instance import FMUModel
from cosim.run import run_experiment
from fmus import build_fmu, lti_start_values

from .test_run import experiment

A = np.array([[-0.5, 1.0], [-1.0, -0.2]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.5]])
D = np.array([[0.1]])


@pytest.mark.parametrize("fmi", [2, 3])
def test_hot_path_equals_fmpy_high_level_api_with_a_changing_step(fmi):
    path = build_fmu(fmi)
    start = lti_start_values(A, B, C, D)
    model = FMUModel(path, ["u[1]"], ["y[1]", "y_avg[1]", "x[1]", "x[2]"], start)
    md = read_model_description(str(path))
    unzipped = extract(str(path))
    ref = instantiate_fmu(unzipped, md, fmi_type="CoSimulation")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    set_real = ref.setReal if fmi == 2 else ref.setFloat64
    set_int = ref.setInteger if fmi == 2 else ref.setInt32
    get_real = ref.getReal if fmi == 2 else ref.getFloat64
    if fmi == 2:
        ref.setupExperiment(startTime=0)
    ref.enterInitializationMode()
    for name, value in start.items():
        (set_int if isinstance(value, int) else set_real)([vr[name]], [value])
    ref.exitInitializationMode()
    rng = np.random.default_rng(4)
    t = 0.0
    for _ in range(300):
        h, u = float(rng.choice([0.001, 0.0125, 0.05, 0.2])), float(rng.normal())
        model.u[0] = u
        model.step(t, h)
        set_real([vr["u[1]"]], [u])
        ref.doStep(t, h)
        expected = get_real([vr[n] for n in ("y[1]", "y_avg[1]", "x[1]", "x[2]")])
        assert list(model.y) == expected  # bit-identical: same C core, same calls
        t += h
    ref.terminate()
    ref.freeInstance()
    shutil.rmtree(unzipped, ignore_errors=True)
    model.close()


def test_fmi2_and_fmi3_builtins_give_the_same_loop(tmp_path):
    reports = []
    for fmi in (2, 3):
        exp, _ = experiment(duration=5, level="off", plant_extra=f", fmi: {fmi}")
        reports.append(run_experiment(exp, tmp_path / str(fmi), progress=False, plots=False))
    assert reports[0]["loops"][0]["tracking_error"] == pytest.approx(reports[1]["loops"][0]["tracking_error"], abs=1e-12)


def test_unknown_variable_names_the_real_ones():
    with pytest.raises(FMUError, match=r"has no input variable 'v\[1\]' \(did you mean 'w\[1\]' or 'u\[1\]'"):
        FMUModel(build_fmu(2), ["v[1]"], ["y[1]"], lti_start_values(A, B, C, D))


def test_a_failing_fmu_call_names_the_fmu_time_and_call():
    start = lti_start_values(A, B, C, D) | {"fault_time": 0.5, "fault_kind": 1}
    model = FMUModel(build_fmu(2), ["u[1]"], ["y[1]"], start, label="loop1.plant")
    with pytest.raises(SimulationError, match=r"loop1\.plant: fmi2DoStep at t=0\.5 s returned Error"):
        t = 0.0
        for _ in range(20):
            model.step(t, 0.1)
            t = round(t + 0.1, 12)
    model.close()


def test_a_nan_output_stops_the_step():
    start = lti_start_values(A, B, C, D) | {"fault_time": 0.0, "fault_kind": 3}
    model = FMUModel(build_fmu(3), ["u[1]"], ["y[1]"], start, label="p")
    with pytest.raises(SimulationError, match=r"^p: output 'y\[1\]' is NaN after doStep at t=0 s$"):
        model.step(0.0, 0.1)
    model.close()
