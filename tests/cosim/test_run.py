"""End to end: `cosim run` on small experiments, against closed forms and independent solvers."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from mcap.reader import make_reader

from cosim.scenario.loading import parse_experiment
from cosim.run import run_experiment

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim.cli"]

ONE_LOOP = """
name: one
duration: {duration}
seed: {seed}
reference: {{kind: sine, period: 1.0}}
network: {network}
trace: {{level: {level}}}
loops:
  - name: joint
    plant: {{fmu: robot_joint{plant_extra}}}
    controller: {{fmu: pi_controller}}
    sampling: {{policy: fixed, period: {period}}}
    wave: {{enabled: {wave}}}
"""


def experiment(duration=10, seed=0, network="{kind: ideal}", level="signals", period=0.0125, wave="true", plant_extra=""):
    text = ONE_LOOP.format(duration=duration, seed=seed, network=network, level=level, period=period, wave=wave, plant_extra=plant_extra)
    return parse_experiment(text, "one.yaml")[0], text


def continuous_tracking_error(duration, period_r=1.0):
    """The continuous-time loop (joint + PI, no network) with scipy.signal.lsim."""
    Cp, Cc, Dc = 0.3413, 32.1, 8.2
    A = np.array([[-Dc * Cp, Cc], [-Cp, 0.0]])  # x = [x_plant, x_controller]
    B = np.array([[Dc], [1.0]])
    C = np.array([[Cp, 0.0]])
    t = np.linspace(0, duration, int(duration * 20000) + 1)
    r = np.sin(2 * np.pi * t / period_r)
    _, y, _ = scipy.signal.lsim((A, B, C, 0), r, t)
    m = t >= period_r
    return np.trapezoid(np.abs(r - y)[m], t[m]) / (duration - period_r)


@pytest.mark.parametrize("wave", ["true", "false"])
def test_ideal_network_approaches_the_continuous_loop_as_T_shrinks(tmp_path, wave):
    truth = continuous_tracking_error(10)
    gaps = []
    for T in (0.05, 0.0125, 0.002):
        exp, _ = experiment(period=T, wave=wave, level="off")
        report = run_experiment(exp, tmp_path / f"T{T}", progress=False, plots=False)
        gaps.append(abs(report["loops"][0]["tracking_error"] - truth))
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] < 0.01 * truth  # within 1 % at T = 2 ms (the gap is O(T))


def messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=True)]


def test_same_experiment_and_seed_give_identical_report_and_trace(tmp_path):
    net = "{kind: fixed, delay: 0.004, loss: 0.1}"
    extra = ", disturbance: {psd: 1.0, bursts: {every: 3, duration: 1}}"
    runs = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        exp, text = experiment(duration=6, seed=seed, network=net, level="packets", plant_extra=extra)
        run_experiment(exp, tmp_path / name, source_text=text, progress=False, plots=False)
        runs.append(((tmp_path / name / "report.json").read_text(), messages(tmp_path / name / "trace.mcap")))
    assert runs[0] == runs[1]
    assert runs[0][1] != runs[2][1]  # another seed: other noise and losses
    assert json.loads(runs[0][0])["seed"] == 5


def test_trace_is_readable_json_with_schema_and_metadata(tmp_path):
    exp, text = experiment(duration=2, level="packets", network="{kind: fixed, delay: 0.003, loss: 0.2}")
    report = run_experiment(exp, tmp_path / "r", source_text=text, progress=False, plots=False)
    with open(tmp_path / "r" / "trace.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
        assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
        assert all(c.message_encoding == "json" for c in summary.channels.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["experiment"]["yaml"] == text and meta["experiment"]["seed"] == "0"
        assert "fmpy" in meta["versions"]
        samples, events = [], []
        for _, channel, message in reader.iter_messages():
            data = json.loads(message.data)
            if channel.topic in ("/loops/joint", "/network/packets"):  # not the end-of-run /network/stats, /run/status
                (samples if channel.topic == "/loops/joint" else events).append(data)
            assert message.log_time == round(data["t"] * 1e9)  # to the nearest ns, as the run's clock
    required = schemas["cosim.LoopSample"]["required"]
    assert all(set(required) <= set(s) for s in samples)
    assert len(samples) == report["loops"][0]["samples"]
    flows = {f["name"]: f for f in report["network"]["flows"]}
    for name, f in flows.items():
        mine = [e for e in events if e["flow"] == name]
        assert sum(e["event"] == "drop" for e in mine) == f["dropped"]
        assert sum(e["event"] == "deliver" for e in mine) == f["delivered"]
        assert sum(e["event"] in ("send", "drop") for e in mine) == f["sent"]


def test_fixed_network_delay_loss_and_utilization_match_their_definitions(tmp_path):
    T, delay, loss, duration = 0.01, 0.0042, 0.1, 20
    exp, _ = experiment(duration=duration, period=T, network=f"{{kind: fixed, delay: {delay}, loss: {loss}}}", level="off")
    report = run_experiment(exp, tmp_path / "r", progress=False, plots=False)
    for f in report["network"]["flows"]:
        assert f["sent"] == f["delivered"] + f["dropped"]  # conservation (nothing left in flight)
        assert f["delay_mean"] == pytest.approx(delay) and f["delay_max"] == pytest.approx(delay)
        n = f["sent"]
        assert abs(f["dropped"] / n - loss) < 4 * np.sqrt(loss * (1 - loss) / n)  # binomial, 4 sigma
    # paper's utilisation: two flows of 260-byte packets every T over 2 Mbit/s
    assert report["network"]["utilization"] == pytest.approx(2 * 260 * 8 / T / 2e6, rel=1e-3)


def cli(*args, cwd):
    return subprocess.run(COSIM + list(args), cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("edit,expected", [
    (("period: 0.0125", "perod: 0.0125"), "unknown key 'perod' (did you mean 'period'?)"),
    (("fmu: robot_joint", "fmu: missing/plant.fmu"), "loops.0.plant.fmu: FMU file 'missing/plant.fmu' not found"),
    (("fmu: robot_joint", "fmu: robot_jiont"), "neither a built-in model"),
    (("duration: 10", "duration: 0"), "duration: expected a time in seconds > 0"),
])
def test_cli_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, edit, expected):
    _, text = experiment()
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(*edit))
    res = cli("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert res.returncode == 2
    assert expected in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists() and list(tmp_path.iterdir()) == [path]


def test_cli_names_the_real_variables_of_an_fmu(tmp_path):
    res = cli("fmu", "build", "--out", str(tmp_path / "fmus"), "--fmi", "3", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    fmu = res.stdout.strip()
    _, text = experiment(wave="false")
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace("fmu: robot_joint", f"fmu: '{fmu}', input: 'u[1]', output: 'yy[1]'"))
    res = cli("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "has no output variable 'yy[1]' (did you mean 'y[1]'" in res.stderr
    assert not (tmp_path / "out").exists()


def test_ctrl_c_leaves_a_closed_readable_trace_and_a_report(tmp_path):
    _, text = experiment(duration=100000)
    path = tmp_path / "long.yaml"
    path.write_text(text)
    proc = subprocess.Popen(COSIM + ["run", str(path), "--out", str(tmp_path / "out"), "-q"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "interrupted" and 0 < report["simulated"] < 100000
    msgs = messages(tmp_path / "out" / "trace.mcap")  # has a summary: closed properly
    assert len([m for m in msgs if m[0] == "/loops/joint"]) == report["loops"][0]["samples"]


def test_an_fmu_fault_mid_run_fails_the_run_with_a_readable_trace_and_report(tmp_path):
    _, text = experiment(duration=10, plant_extra=", parameters: {fault_time: 2.0, fault_kind: 2}")
    path = tmp_path / "fault.yaml"
    path.write_text(text)
    res = cli("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert "joint.plant: fmi2DoStep at t=2 s returned Discard" in res.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "failed" and "fmi2DoStep" in report["error"]
    assert report["simulated"] == pytest.approx(2.0)
    msgs = messages(tmp_path / "out" / "trace.mcap")
    assert msgs and max(t for _, t, _ in msgs) <= 2e9
