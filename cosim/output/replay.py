"""``cosim replay TRACE.mcap``: the run's report recomputed from its trace alone.

The report is :func:`cosim.output.report.build_report` of the loops' samples and the network's
counters; a trace holds both — ``/loops/<loop>`` (t, r, y, T at every instant, floats
written with ``repr`` so they read back exactly) and, written when the run ended,
``/network/stats`` and ``/run/status`` — so the replay calls the same function on the same
numbers and gives a byte-identical ``report.json`` (and the same ``report.md`` and plots).
A failed or interrupted run's trace replays to its own failed or interrupted report.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError
from cosim.federates.loop import LoopRecord
from cosim.federates.monitor import WINDOWS_TOPIC, NetworkWindows
from cosim.federates.packet_network import event_instants
from cosim.federates.series import DecimatedSeries
from cosim.output.plots import PLOTS, Timelines, first_burst
from cosim.output.report import build_report, report_header, write_report
from cosim.output.trace import LOOP_TOPIC, STATS_TOPIC, STATUS_TOPIC
from cosim.output.trace_network import open_trace, recorded_experiment
from cosim.scenario.experiment import metrics_from

ADAPTATION_LOOPS_TOPIC = "/adaptation/loops"


def read_trace(path: str | Path) -> tuple[dict, list[LoopRecord], dict, dict, Timelines]:
    """(experiment as run, a JSON dict; loop records; /network/stats, /run/status; the
    figures' timelines) of a trace; ConfigError if it lacks any of the first four."""
    path = Path(path)
    f, reader = open_trace(path, "trace")
    with f:
        experiment = recorded_experiment(reader, path, "trace")
        network = experiment["network"]
        breaks = event_instants(network, experiment["duration"]) if network["kind"] in ("packet", "ns3") else []
        records = {LOOP_TOPIC.format(lp["name"]): LoopRecord(lp["name"], metrics_from=metrics_from(experiment),
                                                             breaks=breaks)
                   for lp in experiment["loops"]}
        timelines = Timelines()
        stats = status = None
        topics = [*records, STATS_TOPIC, STATUS_TOPIC, WINDOWS_TOPIC, ADAPTATION_LOOPS_TOPIC]
        try:  # every channel in write order, as the run added to its records
            for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
                topic = channel.topic
                d = json.loads(message.data)
                if topic == STATS_TOPIC:
                    stats = d
                elif topic == STATUS_TOPIC:
                    status = d
                elif topic == WINDOWS_TOPIC:
                    if timelines.network is None:
                        timelines.network = NetworkWindows([str(i) for i in range(len(d["sent"]))])
                    timelines.network.add(d)
                elif topic == ADAPTATION_LOOPS_TOPIC:
                    h = timelines.adaptation.get(d["loop"])
                    if h is None:
                        h = timelines.adaptation[d["loop"]] = DecimatedSeries(("t", "T", "D"))
                    h.add(d["t"], *(math.nan if d[k] is None else d[k] for k in ("T", "D")))
                else:
                    records[topic].add(d["t"], d["r"], d["y"], d["T"])
        except Exception as e:  # a truncated or corrupt file
            raise ConfigError(f"trace {path}: unreadable ({type(e).__name__}: {e})") from None
    if stats is None or status is None:
        missing = STATS_TOPIC if stats is None else STATUS_TOPIC
        raise ConfigError(f"trace {path}: no {missing} message, written when a run ends; the run was killed "
                          "or the trace predates cosim replay, so its report cannot be recomputed")
    if timelines.network is not None:
        timelines.network.flows = [fl["name"] for fl in stats["flows"]]
    return experiment, list(records.values()), stats, status, timelines


def replay(path: str | Path, out: str | Path | None = None, plots: bool = True) -> dict[str, Any]:
    """Recompute ``report.json``, ``report.md`` and the plots of a trace into ``out``
    (default: ``<run dir>-replay`` beside the trace's directory); return the report."""
    path = Path(path)
    experiment, records, stats, status, timelines = read_trace(path)
    report = build_report(report_header(experiment), records, stats, status["simulated"], status["status"], status["error"],
                          status["adaptation"], status.get("models"))
    out = Path(out) if out is not None else default_out(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    # written aside (beside `out`: nothing foreign left in a run directory), then each file
    # moved into place: no half-written report, the trace untouched
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.replay-", dir=out.parent))
    try:
        write_report(report, records, work, plots=plots and status["status"] != "interrupted", burst=first_burst(experiment),
                     timelines=timelines)
        for name in PLOTS:
            if not (work / name).exists() and (out / name).exists():
                (out / name).unlink()  # an earlier replay's plot would not match this report
        for p in sorted(work.iterdir()):
            os.replace(p, out / p.name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return report


def default_out(trace: Path) -> Path:
    run_dir = trace.resolve().parent
    return run_dir.with_name(run_dir.name + "-replay")
