"""Which FMU interface runs an endpoint (``interface: cs | me | auto``).

A co-simulation FMU that cannot vary its communication step runs through its model
exchange under adaptive sampling; without model exchange it steps at its own fixed step,
the loop's period rounded to a multiple of it; what cannot hold is refused in one line.
"""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

import pytest

from cosim.errors import ConfigError
from cosim.fmu.inspect_fmu import describe, format_text
from cosim.fmu.models import open_endpoint, resolve_loop
from cosim.run import run_experiment
from cosim.scenario.loading import load_experiment, parse_experiment

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(__file__).resolve().parents[3] / "shared" / "fmus"
PENDULUM = SHARED / "Dymola/2022x/2.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu"  # CS and ME
need_shared = pytest.mark.skipif(not PENDULUM.is_file(), reason=f"{PENDULUM} is not here (a user's clone)")


def patched(src: Path, dst: Path, step: str | None = None) -> Path:
    """A copy of ``src`` declaring canHandleVariableCommunicationStepSize="false" (and
    DefaultExperiment stepSize ``step``)."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zo:
        for info in zi.infolist():
            data = zi.read(info)
            if info.filename == "modelDescription.xml":
                text = re.sub(r'canHandleVariableCommunicationStepSize="[^"]*"',
                              'canHandleVariableCommunicationStepSize="false"', data.decode())
                if step is not None:
                    text = re.sub(r'stepSize="[^"]*"', f'stepSize="{step}"', text)
                data = text.encode()
            zo.writestr(info, data)
    return dst


def pendulum_overrides(path: Path, *extra: str) -> list[str]:
    return [f"loops.0.plant.fmu={path}", "loops.0.plant.input=extForce", "loops.0.plant.output=v",
            "duration=2", "trace.level=off", *extra]


@pytest.fixture(scope="module")
def lti_fixed(tmp_path_factory) -> tuple[Path, dict]:
    """The project's LTI FMU (co-simulation only) declaring a fixed step of 4 ms, as the robot joint."""
    from fmus import build_fmu, lti_start_values

    path = patched(build_fmu(2), tmp_path_factory.mktemp("iface") / "lti_fixed.fmu", step="0.004")
    return path, lti_start_values([[0.0]], [[1.0]], [[0.3413]], [[0.0]])


def single_hop_with(path: Path, params: dict, *overrides: str):
    """The bundled single hop (adaptive) with the fixed-step LTI FMU as loop 1's plant."""
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                             [f"loops.0.plant.fmu={path}", "loops.0.plant.input=u[1]", "loops.0.plant.output=y[1]",
                              *overrides] + [f"loops.0.plant.parameters.{k}={v}" for k, v in params.items()])
    return exp


def lti_experiment(path: Path, params: dict, sampling: str, interface: str = "auto"):
    text = f"""
name: lti_fixed
duration: 2
seed: 0
reference: {{kind: sine, period: 20.0, amplitude: 1.0}}
network: {{kind: ideal}}
trace: {{level: off}}
loops:
  - name: joint
    plant: {{fmu: {path}, input: "u[1]", output: "y[1]", states: ["x[1]"], interface: {interface},
             parameters: {json.dumps(params)}}}
    controller: {{fmu: pi_controller}}
    sampling: {sampling}
"""
    return parse_experiment(text)[0]


def one_line_error(call) -> str:
    with pytest.raises(ConfigError) as e:
        call()
    msg = str(e.value)
    assert "\n" not in msg
    return msg


@need_shared
def test_adaptive_sampling_runs_a_fixed_step_cs_fmu_through_model_exchange(tmp_path, capsys):
    fixed = patched(PENDULUM, tmp_path / "pendulum_fixed.fmu")
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", pendulum_overrides(fixed))
    assert exp.loops[0].sampling.policy == "adaptive"
    report = run_experiment(exp, tmp_path / "auto", progress=False, plots=False)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "model exchange" in line]
    assert len(lines) == 1 and "canHandleVariableCommunicationStepSize=false" in lines[0] and "adaptive" in lines[0]
    entry = report["models"]["loop1"]
    assert entry["plant"]["interface"] == "ME" and entry["notes"] == [lines[0].removeprefix("cosim: warning: ")]

    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                             pendulum_overrides(PENDULUM, "loops.0.plant.interface=me"))
    me = run_experiment(exp, tmp_path / "me", progress=False, plots=False)
    assert me["models"]["loop1"]["plant"]["interface"] == "ME" and "notes" not in me["models"]["loop1"]
    assert report["loops"] == me["loops"] and report["status"] == me["status"] == "completed"
    assert report["loops"][0]["samples"] > 100


@need_shared
def test_isolate_keeps_the_interface_chosen(tmp_path):
    fixed = patched(PENDULUM, tmp_path / "pendulum_fixed.fmu")
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                             pendulum_overrides(fixed, "loops.0.plant.isolate=true", "loops.0.wave.enabled=false"))
    model, ep = open_endpoint(exp.loops[0], "plant", "loops.0.plant")
    try:
        assert ep.interface == "ME" and model.kind == "ME" and type(model).__name__ == "IsolatedFMU"
    finally:
        model.close()


@need_shared
def test_inspect_says_adaptive_sampling_takes_model_exchange(tmp_path):
    text = format_text(describe(patched(PENDULUM, tmp_path / "pendulum_fixed.fmu")))
    assert "co-simulation:" in text and "model exchange:" in text
    assert "interface: auto" in text and "use sampling.policy: fixed" not in text


def test_a_fixed_step_cs_only_fmu_gets_its_period_rounded(lti_fixed, tmp_path, capsys):
    path, params = lti_fixed
    report = run_experiment(lti_experiment(path, params, "{policy: fixed, period: 0.0125}"), tmp_path / "r",
                            progress=False, plots=False)
    lines = [line for line in capsys.readouterr().err.splitlines() if "lti_fixed.fmu" in line]
    assert len(lines) == 1 and "0.0125 s -> 0.012 s" in lines[0] and "fixed step 0.004 s" in lines[0]
    assert report["status"] == "completed" and report["loops"][0]["sampling_time"] == 0.012
    entry = report["models"]["joint"]
    assert entry["plant"]["interface"] == "CS" and entry["notes"] == [lines[0].removeprefix("cosim: warning: ")]

    exp = single_hop_with(path, params, 'loops.0.plant.states=["x[1]"]')
    msg = one_line_error(lambda: resolve_loop(exp.loops[0], "loops.0"))
    assert msg.startswith("loops.0.sampling.policy: lti_fixed.fmu declares canHandleVariableCommunicationStepSize=false")
    assert "use sampling.policy: fixed" in msg


def test_a_phase_on_a_fixed_step_fmu_splits_its_steps(lti_fixed, tmp_path):
    path, params = lti_fixed
    exp = lti_experiment(path, params, "{policy: fixed, period: 0.012, phase: 0.005}")
    report = run_experiment(exp, tmp_path / "r", progress=False, plots=False)
    assert report["status"] == "completed"
    assert report["models"]["joint"]["notes"] == ["loops.0.plant: lti_fixed.fmu steps at its own fixed step 0.004 s "
                                                  "(canHandleVariableCommunicationStepSize=false, no model exchange): "
                                                  "sampling.phase 0.005 s -> 0.004 s, a whole multiple of it"]
    from cosim.fmu.models import fit_sampling

    model, _ = open_endpoint(fit_sampling(exp)[0].loops[0], "plant", "loops.0.plant")
    try:  # steps T + φ and T: each made of doSteps of 4 ms, one step size as the FMU declares
        assert model.step_size == 0.004
    finally:
        model.close()


def test_the_interface_field_is_named_when_it_cannot_hold(lti_fixed):
    path, params = lti_fixed
    exp = lti_experiment(path, params, "{policy: fixed, period: 0.012}", interface="me")
    msg = one_line_error(lambda: resolve_loop(exp.loops[0], "loops.0"))
    assert msg.startswith("loops.0.plant.interface: lti_fixed.fmu has no model exchange interface")

    exp = single_hop_with(path, params, "loops.0.plant.interface=cs")
    msg = one_line_error(lambda: resolve_loop(exp.loops[0], "loops.0"))
    assert msg.startswith("loops.0.plant.interface: lti_fixed.fmu declares canHandleVariableCommunicationStepSize=false")
    assert "sampling.policy adaptive" in msg
