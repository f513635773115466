"""The master keeps the co-simulation contract of FMI 2 and 3, checked on the project's LTI
FMU loaded as a third-party file (which refuses a restored state from before a doStep that
promised noSetFMUStatePriorToCurrentPoint, and injects faults on request), and isolation
holds in every phase that calls into an FMU.

Independent truth: the FMI standard's rules (what doStep's flags promise, what an FMU's
request to terminate means), the built-in loop for what a black-box plant must give, and
the exit code and report of the process that ran the experiment.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import zipfile
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import ConfigError, SimulationError
from cosim.fmu.models import open_endpoint
from cosim.run import build, load_models, run_experiment, simulate
from cosim.scenario.loading import parse_experiment
from fmus import build_fmu, lti_start_values

COSIM = [sys.executable, "-m", "cosim.cli"]
ROBOT = lti_start_values([[0.0]], [[1.0]], [[0.3413]])


def experiment_text(plant: str, wave: bool, duration: float = 1.0) -> str:
    return textwrap.dedent(f"""\
        name: contract
        duration: {duration}
        seed: 1
        reference: {{period: 20}}
        network: {{kind: ideal}}
        trace: {{level: signals}}
        loops:
          - name: loop1
            plant: {plant}
            controller: {{fmu: pi_controller}}
            sampling: {{policy: fixed, period: 0.01}}
            wave: {{enabled: {str(wave).lower()}}}
        """)


def third_party(path: Path, extra: str = "", **parameters) -> str:
    """The LTI FMU as a third-party file: the robot joint, identified as a black box."""
    params = ", ".join(f'"{k}": {v}' for k, v in {**ROBOT, **parameters}.items())
    return f'{{fmu: "{path}", input: "u[1]", output: "y[1]", parameters: {{{params}}}{extra}}}'


def loop_output(text: str) -> np.ndarray:
    exp, _ = parse_experiment(text)
    with ExitStack() as stack:
        scenario = build(exp, load_models(exp, stack), None)
        simulate(scenario, exp.duration, progress=False)
        return np.array(scenario.records[0].y)


@pytest.fixture(scope="module")
def lti_file() -> Path:
    return build_fmu(2)


def test_the_black_box_probe_does_not_promise_what_it_breaks(lti_file):
    """The probe restores the state saved at t_k after sub-steps: its doSteps must not say
    noSetFMUStatePriorToCurrentPoint (the LTI FMU refuses the restore if they do). The
    measured response of the integrator is exact (the trapezoid of a line), so the loop is
    the built-in one."""
    y = loop_output(experiment_text(third_party(lti_file), wave=True))
    y_builtin = loop_output(experiment_text("{fmu: robot_joint}", wave=True))
    np.testing.assert_allclose(y, y_builtin, rtol=0, atol=1e-9)


@pytest.mark.parametrize("fmi", [2, 3])
def test_an_fmu_asking_to_terminate_stops_the_run(tmp_path, fmi):
    """FMI 3's terminateSimulation (with an OK status) and FMI 2's Discard with fmi2Terminated:
    the run ends there as failed, saying the FMU asked for it."""
    text = experiment_text(f"{{fmu: robot_joint, fmi: {fmi}, parameters: {{fault_kind: 8, fault_time: 0.5}}}}", wave=False)
    exp, _ = parse_experiment(text)
    with pytest.raises(SimulationError, match=rf"loop1\.plant: the FMU asked to terminate the simulation at t=0\.5 s "
                                              rf"\(fmi{fmi}DoStep"):
        run_experiment(exp, tmp_path / "run", progress=False, plots=False)
    assert json.loads((tmp_path / "run" / "report.json").read_text())["status"] == "failed"


def test_a_fixed_step_black_box_is_not_probed_in_sub_steps(lti_file, tmp_path):
    """It cannot take the probe's sub-steps of T/8: an observer on its identified model
    estimates the state instead, and the exactly identified integrator gives the built-in loop."""
    fixed = tmp_path / "fixed_step.fmu"
    with zipfile.ZipFile(lti_file) as zin, zipfile.ZipFile(fixed, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'canHandleVariableCommunicationStepSize="true"',
                                    b'canHandleVariableCommunicationStepSize="false"')
            zout.writestr(item, data)
    loop = parse_experiment(experiment_text(third_party(fixed), wave=True))[0].loops[0]
    model, ep = open_endpoint(loop, "plant", "loops.0.plant")
    model.close()
    assert ep.response == "observer" and not model.rollback
    y = loop_output(experiment_text(third_party(fixed), wave=True))
    y_builtin = loop_output(experiment_text("{fmu: robot_joint}", wave=True))
    np.testing.assert_allclose(y, y_builtin, rtol=0, atol=1e-6)


@pytest.mark.parametrize("phase", ["instantiation", "linearization", "probe", "doStep"])
def test_an_isolated_crash_in_any_phase_is_a_failed_run(tmp_path, lti_file, phase):
    """A SIGSEGV injected while the FMU instantiates, while it is identified for its linear
    model, while the wave port probes its response, or in a step: the process that runs the
    experiment exits with 1 and one line naming the phase, ``report.json`` says failed."""
    isolate = ", isolate: true"
    plant, wave, expected = {
        "instantiation": ("{fmu: robot_joint, isolate: true, parameters: {fault_kind: 7}}", False,
                          "loop1.plant: the FMU process died (signal SIGSEGV) during instantiation"),
        "linearization": (third_party(lti_file, isolate + ", linearization: {method: identification}",
                                      fault_kind=6, fault_time=0.1), True,
                          "loops.0.plant: the FMU process died (signal SIGSEGV) during linearization"),
        "probe": (third_party(lti_file, isolate + ", linearization: {samples: 40}", fault_kind=6, fault_time=0.5), True,
                  "loop1.plant: the FMU process died (signal SIGSEGV) during the wave port's probe at t=0.5 s"),
        "doStep": (third_party(lti_file, isolate, fault_kind=6, fault_time=0.5), False,
                   "loop1.plant: the FMU process died (signal SIGSEGV) during doStep at t=0.5 s"),
    }[phase]
    path = tmp_path / "contract.yaml"
    path.write_text(experiment_text(plant, wave))
    out = tmp_path / "run"
    proc = subprocess.run(COSIM + ["run", str(path), "--out", str(out), "-q"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"cosim: error: {expected}"), proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed" and report["error"].startswith(expected)


def test_every_kind_of_endpoint_offers_the_endpoint_interface(lti_file):
    from cosim.fmu.endpoint import Endpoint
    from cosim.fmu.instance import FMUModel
    from cosim.fmu.isolated import IsolatedFMU

    start = {**ROBOT}
    for make in (lambda: FMUModel(lti_file, ["u[1]"], ["y[1]"], start),
                 lambda: IsolatedFMU(lti_file, ["u[1]"], ["y[1]"], start, rollback=True)):
        with make() as model:
            assert isinstance(model, Endpoint)
            model.u[0] = 1.0
            model.step(0.0, 0.5)
            assert model.y[0] == pytest.approx(0.3413 * 0.5, rel=1e-12)  # x' = u held: x = 0.5
