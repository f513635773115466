"""What the README's first command shows: loops that track, and figures drawn from numbers
that agree with the trace's packet events."""

import json
import math
import re
from collections import defaultdict
from pathlib import Path

import pytest
from mcap.reader import make_reader

import cosim.run
from cosim.federates.monitor import WINDOWS_TOPIC
from cosim.output.trace import PACKET_TOPIC
from cosim.run import run_experiment
from cosim.scenario.loading import load_experiment

ROOT = Path(__file__).resolve().parents[2]


def messages(trace: Path, topic: str) -> list[dict]:
    with open(trace, "rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic], log_time_order=False)]


def test_the_readme_first_command_tracks_on_every_loop(tmp_path):
    # the experiment the README's first command runs, for its whole duration
    first = re.search(r"```sh\n(.*?)\n```", (ROOT / "README.md").read_text()).group(1)
    path = re.search(r"cosim run (\S+\.yaml)", first).group(1)
    exp, _ = load_experiment(ROOT / path, ["trace.level=off"])
    assert exp.duration >= 180 and exp.reference.period == 20.0
    report = run_experiment(exp, tmp_path / "run", progress=False, plots=False)
    errors = {lp["name"]: lp["tracking_error"] for lp in report["loops"]}
    assert all(e < 0.05 for e in errors.values()), errors
    # the 1 Hz reference stays available, and the Sec. VI gains cannot follow it (docs/results.md)
    exp, _ = load_experiment(ROOT / path, ["trace.level=off", "duration=8", "reference.period=1"])
    slow = run_experiment(exp, tmp_path / "1hz", progress=False, plots=False)
    assert all(lp["tracking_error"] > 0.5 for lp in slow["loops"])


def test_network_windows_count_what_the_packet_events_show(tmp_path):
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                             ["duration=4.5", "network.mac=dcf", "trace.level=packets", "reference.period=1"])
    report = run_experiment(exp, tmp_path / "run", progress=False, plots=True)
    trace = tmp_path / "run" / "trace.mcap"
    rows = messages(trace, WINDOWS_TOPIC)
    assert [r["t"] for r in rows] == [1.0, 2.0, 3.0, 4.0, 4.5]  # every second, and the run's end
    events = messages(trace, PACKET_TOPIC)
    names = [f["name"] for f in report["network"]["flows"]]
    for row in rows:
        delivered, delay, lost = defaultdict(int), defaultdict(float), defaultdict(int)
        for e in events:
            if e["t"] <= row["t"]:
                if e["event"] == "deliver":
                    delivered[e["flow"]] += 1
                    delay[e["flow"]] += e["delay"]
                elif e["event"] == "drop":
                    lost[e["flow"]] += 1
        assert row["delivered"] == [delivered[n] for n in names]
        assert row["lost"] == [lost[n] for n in names]
        assert row["delay_sum"] == pytest.approx([delay[n] for n in names], rel=1e-12)
        assert all(s >= d + l for s, d, l in zip(row["sent"], row["delivered"], row["lost"]))  # the rest in flight
    last = rows[-1]
    for i, f in enumerate(report["network"]["flows"]):
        assert (last["sent"][i], last["delivered"][i], last["lost"][i]) == (f["sent"], f["delivered"], f["dropped"])
    assert last["airtime"] / last["t"] == pytest.approx(report["network"]["airtime"], rel=1e-9)
    assert (tmp_path / "run" / "network.png").stat().st_size > 10000


def test_the_network_monitor_does_not_change_the_run(tmp_path, monkeypatch):
    # it only reads counters: waking it every 0.3 s or never gives the same report
    exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", ["duration=4", "network.mac=dcf", "reference.period=1"])
    reports = []
    for window in (0.3, math.inf):
        monkeypatch.setattr(cosim.run, "window_length", lambda duration, w=window: w)
        reports.append(run_experiment(exp, tmp_path / f"run{len(reports)}", progress=False, plots=False))
    assert reports[0] == reports[1]
    assert len(messages(tmp_path / "run0" / "trace.mcap", WINDOWS_TOPIC)) == 14
    assert len(messages(tmp_path / "run1" / "trace.mcap", WINDOWS_TOPIC)) == 1  # the end's row only
