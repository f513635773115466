"""`cosim replay` (the report from the trace alone) and `cosim run --network-from` (a recorded network)."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from cosim.cli import main
from cosim.scenario.loading import load_experiment, parse_experiment
from cosim.output.plots import PLOTS
from cosim.output.replay import replay
from cosim.run import run_experiment
from cosim.output.trace import JsonDecoderFactory, TraceWriter

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim.cli"]
PAPER = sorted((ROOT / "experiments" / "paper").glob("*.yaml"))


def cli(*args, cwd):
    return subprocess.run(COSIM + [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=120)


def one_line_error(res, expected):
    assert res.returncode == 2, res.stderr
    assert expected in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


RUNS = [
    ("fixed", "single_hop_fixed.yaml", []),
    ("adaptive", "single_hop.yaml", []),
    ("dcf", "single_hop.yaml", ["network.mac=dcf"]),
    ("grid", "multi_hop_grid.yaml", []),
] + [(p.stem, f"paper/{p.name}", []) for p in PAPER]


@pytest.mark.parametrize("name,path,overrides", RUNS, ids=[r[0] for r in RUNS])
def test_replay_recomputes_the_report_byte_for_byte(tmp_path, name, path, overrides):
    # the paper runs' 20 s reference would leave no tracking error to compare in 8 s
    exp, _ = load_experiment(ROOT / "experiments" / path, overrides + ["duration=8", "reference.period=2"])
    plots = name in ("fixed", "adaptive")
    report = run_experiment(exp, tmp_path / "run", progress=False, plots=plots)
    again = replay(tmp_path / "run" / "trace.mcap", tmp_path / "replay", plots=plots)
    assert again == report == json.loads((tmp_path / "replay" / "report.json").read_text())
    for f in ("report.json", "report.md"):
        assert (tmp_path / "replay" / f).read_bytes() == (tmp_path / "run" / f).read_bytes()
    assert report["loops"][0]["tracking_error"] is not None and report["network"]["flows"][0]["delay_mean"] is not None
    adaptive = exp.loops[0].sampling.policy == "adaptive"
    assert ("adaptation" in report) == adaptive
    if exp.network.kind == "packet":
        assert report["network"]["links"] and report["network"]["mac"] == exp.network.mac
    if plots:  # drawn from the same numbers: D_h over time and the network's windows come back from the trace
        for png in PLOTS:
            assert (tmp_path / "replay" / png).stat().st_size > 1000
            assert (tmp_path / "replay" / png).read_bytes() == (tmp_path / "run" / png).read_bytes(), png


def test_cli_replay_of_a_failed_run_and_of_overrides(tmp_path):
    # --seed and --set are in the trace (metadata experiment.resolved), not only the YAML file
    res = cli("run", ROOT / "experiments" / "single_hop_fixed.yaml", "--duration", 3, "--seed", 7, "-q",
              "--set", "loops.0.plant.parameters={fault_time: 2.0, fault_kind: 2}", "--out", tmp_path / "run", cwd=tmp_path)
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert main(["replay", str(tmp_path / "run" / "trace.mcap")]) == 0  # in this process: its files are asserted
    out = tmp_path / "run-replay"  # the default: beside the run's directory
    assert (out / "report.json").read_bytes() == (tmp_path / "run" / "report.json").read_bytes()
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "failed" and report["seed"] == 7 and report["simulated"] == pytest.approx(2.0)
    assert (out / "outputs.png").exists()


def test_interrupted_run_trace_is_readable_and_replays_to_its_report(tmp_path):
    exp = (ROOT / "experiments" / "single_hop_fixed.yaml").read_text().replace("duration: 180", "duration: 100000")
    path = tmp_path / "long.yaml"
    path.write_text(exp)
    proc = subprocess.Popen(COSIM + ["run", str(path), "--out", str(tmp_path / "run"), "-q"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60  # until the simulation runs (its trace is being written), then 1 s more
    while not list(tmp_path.glob(".run.partial-*/trace.mcap")) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err
    run = json.loads((tmp_path / "run" / "report.json").read_text())
    assert run["status"] == "interrupted" and 0 < run["simulated"] < 100000
    n = decoded_messages(tmp_path / "run" / "trace.mcap")
    assert n["/loops/loop1"] == run["loops"][0]["samples"] > 0 and n["/run/status"] == n["/network/stats"] == 1
    assert main(["replay", str(tmp_path / "run" / "trace.mcap"), "--out", str(tmp_path / "replay")]) == 0  # in this process
    assert (tmp_path / "replay" / "report.json").read_bytes() == (tmp_path / "run" / "report.json").read_bytes()


def decoded_messages(path) -> dict[str, int]:
    """Every message through mcap's reader and a JSON decoder factory, checked against its channel's JSON Schema."""
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[JsonDecoderFactory()])
        summary = reader.get_summary()
        assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
        assert all(c.message_encoding == "json" for c in summary.channels.values())
        validators = {i: jsonschema.Draft202012Validator(json.loads(s.data)) for i, s in summary.schemas.items()}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            validators[schema.id].validate(decoded)
            assert message.log_time == round(decoded["t"] * 1e9)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_every_channel_decodes_and_matches_its_schema(tmp_path):
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", ["duration=3", "trace.level=packets"])
    report = run_experiment(exp, tmp_path / "run", progress=False, plots=False)
    counts = decoded_messages(tmp_path / "run" / "trace.mcap")
    assert {"/loops/loop1", "/loops/loop2", "/loops/loop3", "/network/packets", "/adaptation/links",
            "/adaptation/loops", "/network/stats", "/run/status", "/network/windows"} == set(counts)
    assert counts["/loops/loop2"] == report["loops"][1]["samples"]
    assert counts["/adaptation/loops"] == 3 * 14  # an update every 0.2 s, from 0.2 s to 2.8 s
    # the documented channels are the ones written
    readme = (ROOT / "README.md").read_text()
    for topic in ("/loops/<loop>", "/network/packets", "/adaptation/links", "/adaptation/loops", "/network/stats", "/run/status"):
        assert f"`{topic}`" in readme


# ---------------------------------------------------------------- --network-from

FIXED = [f"loops.{i}.sampling={{policy: fixed, period: 0.015}}" for i in range(3)]
DCF = ("paper/single_hop_loss10.yaml", ["duration=14", "reference.period=7"] + FIXED)
LOSSY = ("single_hop_fixed.yaml", ["duration=6", "reference.period=2", "network.loss=0.2", "network.delay=0.02"])


def loops(report):
    return [lp["tracking_error"] for lp in report["loops"]]


@pytest.mark.parametrize("path,overrides", [DCF, LOSSY], ids=["dcf", "fixed_lossy"])
def test_recorded_network_reproduces_the_run_and_tries_another_controller(tmp_path, path, overrides):
    src = ROOT / "experiments" / path
    exp, _ = load_experiment(src, overrides + ["trace.level=packets"])
    recorded = run_experiment(exp, tmp_path / "rec", progress=False, plots=False)
    trace = tmp_path / "rec" / "trace.mcap"
    same = run_experiment(exp, tmp_path / "same", progress=False, plots=False, network_from=trace)
    assert same["network"]["kind"] == "trace"
    for a, b in zip(loops(same), loops(recorded)):
        assert abs(a - b) <= 1e-9
    for a, b in zip(same["network"]["flows"], recorded["network"]["flows"]):
        assert (a["sent"], a["delivered"], a["dropped"], a["delay_mean"]) == (b["sent"], b["delivered"], b["dropped"], b["delay_mean"])
    assert sum(f["dropped"] for f in recorded["network"]["flows"]) > 0 or path.startswith("paper")
    # another controller gain on loop 1 against the same realisation
    other, _ = load_experiment(src, overrides + ["trace.level=packets", "loops.0.controller.parameters.C=20"])
    tried = run_experiment(other, tmp_path / "other", progress=False, plots=False, network_from=trace)
    assert abs(loops(tried)[0] - loops(recorded)[0]) > 1e-3
    assert loops(tried)[1:] == loops(recorded)[1:]
    if path.startswith("paper"):
        # still tracking (mean |r| of the sine is 2/π), and — fixed sampling, so the packet
        # network's delays do not depend on the values carried — exactly what the live network gives
        assert loops(tried)[0] < 0.2 and loops(recorded)[0] < 0.2
        live = run_experiment(other, tmp_path / "live", progress=False, plots=False)
        assert abs(loops(live)[0] - loops(tried)[0]) <= 1e-9
    # the trace-driven run's own packet events are the recorded deliveries
    def deliveries(p):
        with open(p, "rb") as f:
            return [(json.loads(m.data)["flow"], json.loads(m.data)["seq"], m.log_time)
                    for _, _, m in make_reader(f).iter_messages(topics=["/network/packets"], log_time_order=False)
                    if b'"deliver"' in m.data]
    assert deliveries(tmp_path / "other" / "trace.mcap") == deliveries(trace)


def test_network_from_errors_are_one_line_exit_2(tmp_path):
    yaml_path = ROOT / "experiments" / "single_hop_fixed.yaml"
    for out, level in (("sig", "signals"), ("pk", "packets")):
        exp, _ = load_experiment(yaml_path, ["duration=2", f"trace.level={level}"])
        run_experiment(exp, tmp_path / out, progress=False, plots=False)
    pk = tmp_path / "pk" / "trace.mcap"
    cases = [
        (["--network-from", tmp_path / "sig" / "trace.mcap"], "no packet events (/network/packets); record the run with trace.level=packets"),
        (["--network-from", tmp_path / "missing.mcap"], "missing.mcap: no such trace file"),
        (["--network-from", tmp_path / "pk" / "report.json"], "not an MCAP trace"),
        (["--network-from", pk, "--set", "loops.1.name=loopX"], "no recorded packets of flow 'loopX/sensor' (loops.1)"),
        (["--network-from", pk, "--set", "loops=[{name: loop1, plant: {fmu: robot_joint}, controller: {fmu: pi_controller}, sampling: {policy: fixed, period: 0.0125}}]"],
         "recorded flow 'loop2/control' has no loop in the experiment"),
        (["--network-from", pk, "--set", "loops.0.sampling.period=0.01"], "loops.0.sampling.period: 0.01 s differs from the recorded 0.0125 s"),
        (["--network-from", pk, "--duration", 3], "duration: 3 s is longer than the recorded network's 2 s"),
    ]
    for args, expected in cases:
        res = cli("run", yaml_path, "--duration", 2, "--out", tmp_path / "out", *args, cwd=tmp_path)
        one_line_error(res, expected)
        assert not (tmp_path / "out").exists()


def test_replay_errors_are_one_line_exit_2(tmp_path):
    one_line_error(cli("replay", tmp_path / "missing.mcap", cwd=tmp_path), "trace")
    (tmp_path / "x.mcap").write_text("not mcap")
    one_line_error(cli("replay", tmp_path / "x.mcap", cwd=tmp_path), "not an MCAP trace")
    # a trace of a run that never ended (killed): samples but no /run/status
    exp, text = parse_experiment((ROOT / "experiments" / "single_hop_fixed.yaml").read_text())
    with TraceWriter(tmp_path / "t.mcap", {"experiment": {"name": "x", "resolved": json.dumps(exp.model_dump(mode="json"))}}):
        pass
    one_line_error(cli("replay", tmp_path / "t.mcap", cwd=tmp_path), "no /network/stats message, written when a run ends")


def test_outputs_png_windows_are_the_start_the_first_burst_and_the_end():
    from cosim.output.plots import plot_windows

    assert plot_windows(180.0, 1.0, (15.0, 1.0)) == [("start", 0.0, 3.0), ("disturbance burst", 14.0, 17.0), ("end", 177.0, 180.0)]
    assert plot_windows(180.0, 20.0, None) == [("start", 0.0, 60.0), ("end", 120.0, 180.0)]
    assert plot_windows(2.0, 1.0, (15.0, 1.0)) == [("start", 0.0, 2.0)]  # a burst after the run's end is not shown
    # a burst inside the start window is seen there; the end window does not overlap the start
    assert plot_windows(5.0, 1.0, (1.0, 1.0)) == [("start", 0.0, 3.0)]
