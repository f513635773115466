"""FMU faults during a run, injected by the project's LTI FMU (``fault_time``, ``fault_kind``):
each stops the run with a message naming the FMU, the time and the call; the trace is
closed and readable up to the fault, ``report.json`` says failed and why. ``isolate: true``
turns a crash of the FMU's process into the same kind of failed run."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from cosim.errors import ConfigError, SimulationError
from cosim.scenario.loading import parse_experiment
from cosim.fmu.isolated import IsolatedFMU
from cosim.run import run_experiment
from fmus import build_fmu, lti_start_values

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim.cli"]

EXPERIMENT = """
name: faults
duration: {duration}
seed: 3
reference: {{kind: sine, period: 1.0}}
network: {{kind: fixed, delay: 0.004, loss: 0.1}}
trace: {{level: {level}}}
loops:
  - name: loop1
    plant: {{fmu: robot_joint, fmi: {fmi}, isolate: {isolate}, disturbance: {{psd: 1.0}}, parameters: {plant}}}
    controller: {{fmu: pi_controller, isolate: {isolate}, parameters: {controller}}}
    sampling: {{policy: fixed, period: 0.01}}
"""
FAULT_TIME = 1.5


def experiment(kind=0, role="plant", fmi=2, isolate=False, duration=3, level="signals", fault_time=FAULT_TIME):
    fault = f"{{fault_time: {fault_time}, fault_kind: {kind}}}"
    text = EXPERIMENT.format(duration=duration, level=level, fmi=fmi, isolate=str(isolate).lower(),
                             plant=fault if role == "plant" else "{}", controller=fault if role == "controller" else "{}")
    return parse_experiment(text, "faults.yaml")[0], text


def trace_of(path: Path) -> dict:
    """The last log time per topic and the run status, through mcap's (summary) reader."""
    last, status = {}, None
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            last[channel.topic] = message.log_time / 1e9
            if channel.topic == "/run/status":
                status = json.loads(message.data)
    return {"last": last, "status": status}


def failed_run(tmp_path, exp, text, expected: str):
    out = tmp_path / "run"
    with pytest.raises(SimulationError) as info:
        run_experiment(exp, out, source_text=text, progress=False, plots=False)
    message = str(info.value)
    assert re.fullmatch(expected, message), message
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed" and report["error"] == message
    trace = trace_of(out / "trace.mcap")
    assert trace["status"]["status"] == "failed" and trace["status"]["error"] == message
    assert "/network/stats" in trace["last"]
    return message, report, trace


LOG = r" \(injected fault '{}' at t=1\.5 \(fault_time=1\.5\)\)"
CASES = {  # kind: the message, for FMI 2 (fmi3 in the names for FMI 3)
    1: r"loop1\.plant: fmi2DoStep at t=1\.5 s returned Error" + LOG.format("error"),
    2: r"loop1\.plant: fmi2DoStep at t=1\.5 s returned Discard" + LOG.format("discard"),
    3: r"loop1\.plant: output 'y\[1\]' is NaN after doStep at t=1\.5 s",
    5: r"loop1\.plant: fmi2GetReal\(y\[1\](, x\[1\])?\) at t=1\.51 s returned Error \(injected fault 'get_error': output value reference 720 not available\)",
}


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("kind", list(CASES))
def test_a_fault_fails_the_run_naming_fmu_time_and_call(tmp_path, temp_root, kind, fmi):
    exp, text = experiment(kind, fmi=fmi)
    expected = CASES[kind].replace("fmi2DoStep", f"fmi{fmi}DoStep").replace("fmi2GetReal", "fmi2GetReal" if fmi == 2 else "fmi3GetFloat64")
    _, report, trace = failed_run(tmp_path, exp, text, expected)
    # the trace holds the loop up to the sample before the failing step (written before it)
    assert trace["last"]["/loops/loop1"] == pytest.approx(FAULT_TIME, abs=1e-9)
    assert report["simulated"] == pytest.approx(FAULT_TIME, abs=0.011)
    assert list(temp_root.iterdir()) == []  # the FMUs' folders are gone


def test_a_controller_fault(tmp_path, temp_root):
    exp, text = experiment(1, role="controller")
    failed_run(tmp_path, exp, text, r"loop1\.controller: fmi2DoStep at t=1\.5 s returned Error" + LOG.format("error"))


def test_fault_parameters_are_checked_before_the_run(tmp_path):
    for plant, expected in (("{fault_kind: 9}", r"loops\.0\.plant\.parameters\.fault_kind: expected one of 0 none, 1 doStep"),
                            ("{fault_kind: 1.5}", r"fault_kind: expected one of"),
                            ("{fault_time: soon}", r"loops\.0\.plant\.parameters\.fault_time: expected a finite time")):
        text = EXPERIMENT.format(duration=1, level="off", fmi=2, isolate="false", plant=plant, controller="{}")
        with pytest.raises(ConfigError, match=expected):
            run_experiment(parse_experiment(text, "x.yaml")[0], tmp_path / "o", progress=False, plots=False)
        assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ isolate: true


@pytest.mark.parametrize("kind, sig", [(4, "SIGABRT"), (6, "SIGSEGV")])
def test_an_isolated_crash_is_a_failed_run(tmp_path, temp_root, kind, sig):
    exp, text = experiment(kind, isolate=True)
    name = "abort" if kind == 4 else "segv"
    message, report, trace = failed_run(
        tmp_path, exp, text, rf"loop1\.plant: the FMU process died \(signal {sig}\) during doStep at t=1\.5 s"
                             rf" \(ncs_lti: injected fault '{name}' at t=1\.5 \(fault_time=1\.5\)\)")
    assert trace["last"]["/loops/loop1"] == pytest.approx(FAULT_TIME, abs=1e-9)
    assert list(temp_root.iterdir()) == []  # the dead child's extraction folder too


def test_isolated_faults_read_as_in_process_ones(tmp_path, temp_root):
    exp, text = experiment(1, isolate=True)
    failed_run(tmp_path, exp, text, CASES[1])


def test_isolated_results_equal_in_process_results(tmp_path, temp_root):
    reports = []
    for isolate in (False, True):
        exp, text = experiment(0, isolate=isolate, duration=4, level="packets", fault_time=-1)
        report = run_experiment(exp, tmp_path / str(isolate), source_text=text, progress=False, plots=False)
        assert report["status"] == "completed"
        reports.append({k: v for k, v in report.items() if k != "experiment"})
    assert json.dumps(reports[0]) == json.dumps(reports[1])  # bit for bit
    assert list(temp_root.iterdir()) == []


def test_isolated_model_matches_the_in_process_model_and_dies_with_its_parent(tmp_path, temp_root):
    from cosim.fmu.instance import FMUModel

    start = lti_start_values([[-0.5, 1.0], [-1.0, -0.2]], [[0.0], [1.0]], [[1.0, 0.5]], [[0.1]])
    models = [cls(build_fmu(3), ["u[1]"], ["y[1]", "y_avg[1]", "x[1]"], start, label="p") for cls in (FMUModel, IsolatedFMU)]
    t = 0.0
    for k in range(200):
        h = (0.001, 0.0125, 0.05)[k % 3]
        for m in models:
            m.u[0] = (k % 7) - 3.0
            m.step(t, h)
        assert list(models[0].y) == list(models[1].y)
        t += h
    for m in models:
        m.u[0] = 2.5
        m.set_inputs(t)
    assert list(models[0].y) == list(models[1].y)
    child = models[1]._proc
    for m in models:
        m.close()
    assert child.poll() is not None and list(temp_root.iterdir()) == []
    # a parent killed outright takes its FMU processes along (no orphans)
    script = ("import sys, time; from cosim.fmu.isolated import IsolatedFMU; from fmus import build_fmu, lti_start_values\n"
              "m = IsolatedFMU(build_fmu(2), ['u[1]'], ['y[1]'], lti_start_values([[0.0]], [[1.0]], [[1.0]]))\n"
              "print(m._proc.pid, flush=True); time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    pid = int(parent.stdout.readline())
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 5
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(pid)


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def test_ctrl_c_with_isolated_fmus_stops_cleanly(tmp_path):
    exp = (ROOT / "experiments" / "single_hop_fixed.yaml").read_text().replace("duration: 180", "duration: 100000")
    path = tmp_path / "long.yaml"
    path.write_text(exp)
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen(COSIM + ["run", str(path), "--out", str(tmp_path / "run"), "-q",
                                     "--set", "loops.0.plant.isolate=true", "--set", "loops.0.controller.isolate=true"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 60  # until the simulation runs (its trace has a first chunk), not a fixed time
    while not any(p.stat().st_size > 30_000 for p in tmp_path.glob(".run.partial-*/trace.mcap")):
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.poll() is not None else "timeout"
        time.sleep(0.05)
    time.sleep(0.3)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to the whole process group, children too
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["status"] == "interrupted" and report["simulated"] > 0
    assert trace_of(tmp_path / "run" / "trace.mcap")["status"]["status"] == "interrupted"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("cosim-fmu-")]


# ------------------------------------------------------------------ a crash without isolate


def test_an_unisolated_crash_kills_the_process_and_leaves_the_trace_up_to_its_last_chunk(tmp_path):
    _, text = experiment(4, duration=4, level="packets", fault_time=3.0)
    (tmp_path / "crash.yaml").write_text(text.replace("period: 0.01", "period: 0.002"))
    env = dict(os.environ, TMPDIR=str(tmp_path))
    res = subprocess.run(COSIM + ["run", "crash.yaml", "--out", "run", "-q"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == -signal.SIGABRT, (res.returncode, res.stderr)
    assert "injected fault 'abort' at t=3" in res.stderr
    assert not (tmp_path / "run").exists()  # no report: the run never got to write one
    partial = [p for p in tmp_path.iterdir() if p.name.startswith(".run.partial-")]
    assert len(partial) == 1 and not (partial[0] / "report.json").exists()
    # mcap's summary reader needs the footer; the stream reader reads the complete chunks
    channels, last, n, stopped = {}, {}, 0, None
    with open(partial[0] / "trace.mcap", "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    n += 1
                    last[channels[record.channel_id]] = record.log_time / 1e9
        except Exception as e:  # the truncated end
            stopped = type(e).__name__
    assert stopped == "EndOfFile" and n > 1000
    assert 2.0 < last["/loops/loop1"] < 3.0 and "/run/status" not in last
