"""Metrics of a run and the files that show them: ``report.json``, ``report.md``, PNG plots.

Definitions (paper Sec. VI, paper/NOTES.md):

- *tracking error*: the time average of |r − y| after the first period of the reference,
  with y the plant output at the sampling instants held over each step (for a constant T
  this is the plain mean over samples, the paper's "average absolute difference");
- *sampling time*: the median of T_k over the second half of the run (the converged value);
- *delay*: mean end-to-end delay of the loop's delivered packets, both flows;
- *loss*: packets lost / packets sent, both flows;
- *utilization*: payload load over capacity, Σ_f 8·packet_size·(packets sent by f)/duration
  / capacity — exactly the paper's Table II figure (T = 0.0125 s, six flows: 49.9 %).

The report holds no wall-clock figure, so the same experiment and seed give an identical file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from cosim.federates.loop import LoopRecord
from cosim.output.plots import MANY_LOOPS, WORST_COLOURS, Timelines, worst_loops, write_plots
from cosim.scenario.experiment import metrics_from


def _num(x: float | None, digits: int = 10) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def flow_summary(f: dict) -> dict[str, Any]:
    """A flow of ``report.json`` from its ``/network/stats`` counters."""
    n = f["delivered"]
    return {
        "name": f["name"],
        "loop": f["loop"],
        "src": f["src"],
        "dst": f["dst"],
        "path": list(f["path"]),
        "sent": f["sent"],
        "delivered": n,
        "dropped": sum(f["dropped_by_reason"].values()),
        "dropped_by_reason": dict(sorted(f["dropped_by_reason"].items())),
        "delay_mean": _num(f["delay_sum"] / n) if n else None,
        "delay_p95": _num(f["delay_p95"]),
        "delay_max": _num(f["delay_max"]),
    }


def report_header(resolved: dict) -> dict[str, Any]:
    """What the report takes from the experiment, read from its JSON dump (``model_dump(mode="json")``,
    also the trace's metadata ``experiment.resolved``): the same dict in the run and the replay."""
    net = resolved["network"]
    return {"experiment": resolved["name"], "seed": resolved["seed"], "duration": resolved["duration"],
            "metrics_from": metrics_from(resolved), "capacity": net["capacity"], "packet_size": net["packet_size"]}


def build_report(header: dict, records: list[LoopRecord], stats: dict, simulated: float, status: str,
                 error: str | None, adaptation: dict | None = None, models: dict | None = None) -> dict[str, Any]:
    """The report, from :func:`report_header`, the loops' samples and the network's counters
    (``NetworkFederate.stats``).

    The one computation behind both ``cosim run`` and ``cosim replay``: the replay rebuilds
    the same inputs from the trace (floats round-trip exactly through JSON), so it gives a
    byte-identical ``report.json``.
    """
    flows = stats["flows"]
    loops = []
    for rec in records:
        mine = [f for f in flows if f["loop"] == rec.name]
        delivered = sum(f["delivered"] for f in mine)
        sent = sum(f["sent"] for f in mine)
        lost = sum(sum(f["dropped_by_reason"].values()) for f in mine)
        # the median over the second half, of the samples the record kept (all, or every stride-th)
        half = [T for t, T in zip(rec.t, rec.T) if t >= simulated / 2] or rec.T
        loop = {
            "name": rec.name,
            "tracking_error": _num(rec.tracking_error),
            "sampling_time": _num(float(np.median(half))) if half else None,
            "delay": _num(math.fsum(f["delay_sum"] for f in mine) / delivered) if delivered else None,
            "loss": _num(lost / sent) if sent else None,
            "samples": rec.samples,
        }
        why = _why_missing(loop, rec, header["metrics_from"], simulated, sent, delivered)
        if why:
            loop["missing"] = why
        loops.append(loop)
    capacity = header["capacity"]
    bits = 8 * header["packet_size"] * sum(f["sent"] for f in flows)
    extra = {k: v for k, v in stats.items() if k not in ("t", "kind", "flows", "events")}
    report = {
        "experiment": header["experiment"],
        "status": status,
        "error": error,
        "seed": header["seed"],
        "duration": header["duration"],
        "simulated": _num(simulated),
        "metrics_from": _num(header["metrics_from"]),
        "loops": loops,
        "network": {
            "kind": stats["kind"],
            "capacity": capacity,
            "packet_size": header["packet_size"],
            "utilization": _num(bits / simulated / capacity) if simulated > 0 else None,
            "flows": [flow_summary(f) for f in flows],
            **extra,
        },
    }
    if "events" in stats:
        report["events"] = event_summary(stats["events"], flows, records, simulated)
    if adaptation is not None:
        report["adaptation"] = adaptation
    if models:  # third-party plants: the operating point and the linear model they ran with
        report["models"] = models
    return report


METRIC_LABELS = {"tracking_error": "tracking error", "sampling_time": "sampling time", "delay": "delay", "loss": "loss"}


def _why_missing(loop: dict, rec: LoopRecord, start: float, simulated: float, sent: int, delivered: int) -> dict[str, str]:
    """Per metric the loop has no value for, why (the report's ``missing``)."""
    why = {}
    if loop["tracking_error"] is None:
        if simulated <= start:
            why["tracking_error"] = (f"run shorter than the metrics window: it starts at {start:g} s, the run ends at "
                                     f"{simulated:g} s (metrics.from sets the start)")
        elif rec.time > 0:
            why["tracking_error"] = "not finite: the loop diverged"
        else:
            why["tracking_error"] = f"no sampling instant after the metrics window's start ({start:g} s)"
    if loop["sampling_time"] is None:
        why["sampling_time"] = "no sampling instant was recorded"
    if loop["delay"] is None:
        why["delay"] = "no packets sent" if not sent else f"no packet delivered of {sent} sent"
    if loop["loss"] is None:
        why["loss"] = "no packets sent"
    return why


def missing_lines(report: dict[str, Any]) -> list[str]:
    """``metric: why`` for the metrics the report lacks, one line per reason (naming the
    loops unless it is every loop's)."""
    names = [lp["name"] for lp in report["loops"]]
    reasons: dict[tuple[str, str], list[str]] = {}
    for lp in report["loops"]:
        for metric, why in (lp.get("missing") or {}).items():
            reasons.setdefault((metric, why), []).append(lp["name"])
    return [f"{METRIC_LABELS.get(metric, metric)}" + ("" if who == names else f" ({', '.join(who)})") + f": {why}"
            for (metric, why), who in reasons.items()]


def event_summary(events: list[dict], flows: list[dict], records: list[LoopRecord], simulated: float) -> list[dict]:
    """Per network event (network.events, and where a loss burst or a rate change ends), over
    the interval to the next one: the reroutings in it, packets lost, and per loop the worst
    |r − y| and when its sampling time settled again (within ±5 % of where it ended up in the
    interval; s after the event; null: it had not), and its mean |r − y| over the interval."""
    from cosim.analysis.settling import settle_time

    totals = [sum(f["dropped_by_reason"].values()) for f in flows]
    changes = [e for e in events if e["kind"] != "reroute"]
    out = []
    for i, e in enumerate(changes):
        later = [x for x in changes[i + 1:] if x["t"] > e["t"]]
        end = later[0]["t"] if later else simulated
        lost_then = later[0]["lost"] if later else totals
        loops = {}
        for rec in records:
            worst = [w for b, w in zip(rec.breaks, rec.worst) if e["t"] <= b < end]
            acc = [a for b, a in zip(rec.breaks, rec.error_time) if e["t"] <= b < end]
            err, time = sum(a[0] for a in acc), sum(a[1] for a in acc)
            t = np.asarray(rec.t)
            inside = (t >= e["t"]) & (t < end)
            settled = settle_time(t[inside], np.asarray(rec.T)[inside]) if inside.any() else None
            loops[rec.name] = {"worst_error": _num(max(worst)) if worst else None,
                               "mean_error": _num(err / time) if time > 0 else None,
                               "settled_after": _num(settled - e["t"]) if settled is not None else None}
        reroutes = [{k: v for k, v in x.items() if k not in ("kind", "lost")} for x in events
                    if x["kind"] == "reroute" and e["t"] <= x["t"] < end]
        out.append({"t": e["t"], "kind": e["kind"], **{k: v for k, v in e.items() if k not in ("t", "kind", "lost")},
                    "to": _num(end), "reroutes": reroutes, "lost": int(sum(lost_then) - sum(e["lost"])), "loops": loops})
    return out


def mean_sampling_time(report: dict, loop: dict) -> float | None:
    """Simulated time per sample of the loop [s]."""
    return report["simulated"] / loop["samples"] if loop["samples"] and report["simulated"] else None


def _fmt(x: Any, spec: str = ".4g") -> str:
    return "–" if x is None else format(x, spec)


def report_markdown(report: dict[str, Any]) -> str:
    net = report["network"]
    lines = [
        f"# {report['experiment']}",
        "",
        f"Status: **{report['status']}**" + (f" — {report['error']}" if report["error"] else ""),
        f"Seed {report['seed']}, {report['simulated']:.6g} s of {report['duration']:.6g} s simulated, "
        f"network `{net['kind']}`, channel utilization {_fmt(net['utilization'], '.1%')}.",
        "",
    ]
    if len(report["loops"]) > MANY_LOOPS and all(lp["tracking_error"] is None for lp in report["loops"]):
        lines += ["No tracking error: the run ended before the metrics window (see Not measured below).", ""]
    elif len(report["loops"]) > MANY_LOOPS:  # the loops the figures draw out
        lines += [f"Worst {len(WORST_COLOURS)} of {len(report['loops'])} loops by tracking error:", "",
                  "| loop | tracking error | mean T [s] | sampling time [s] |", "|---|---:|---:|---:|"]
        for lp in worst_loops(report["loops"], len(WORST_COLOURS)):
            lines.append(f"| {lp['name']} | {_fmt(lp['tracking_error'])} | {_fmt(mean_sampling_time(report, lp))} | "
                         f"{_fmt(lp['sampling_time'])} |")
        lines += ["", "Mean T: simulated time per sample; sampling time: the median over the second half.", ""]
    lines += ["| loop | tracking error | sampling time [s] | delay [s] | loss | samples |",
              "|---|---:|---:|---:|---:|---:|"]
    for lp in report["loops"]:
        na = lambda x, spec=".4g": "n/a" if x is None else format(x, spec)  # why: below the table
        lines.append(f"| {lp['name']} | {na(lp['tracking_error'])} | {na(lp['sampling_time'])} | "
                     f"{na(lp['delay'])} | {na(lp['loss'], '.2%')} | {lp['samples']} |")
    gaps = missing_lines(report)
    if gaps:
        lines += ["", "Not measured:", ""] + [f"- {line}" for line in gaps]
    lines += ["", "| flow | src → dst | sent | delivered | dropped | delay mean [s] | p95 [s] | max [s] |",
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    for f in net["flows"]:
        lines.append(f"| {f['name']} | {f['src']} → {f['dst']} | {f['sent']} | {f['delivered']} | {f['dropped']} | "
                     f"{_fmt(f['delay_mean'])} | {_fmt(f['delay_p95'])} | {_fmt(f['delay_max'])} |")
    adaptation = report.get("adaptation")
    if adaptation:
        lines += ["", "Cross-layer algorithm (final state):", "",
                  "| loop | sampling time [s] | delay requirement [s] | rate [bit/s] | κ | settled at [s] |",
                  "|---|---:|---:|---:|---:|---:|"]
        for name, lp in adaptation["loops"].items():
            lines.append(f"| {name} | {_fmt(lp['sampling_time'])} | {_fmt(lp['delay_requirement'])} | {_fmt(lp['rate'], '.4g')} | "
                         f"{_fmt(lp['kappa'], '.3g')} | {_fmt(lp['settle_time'], '.1f')} |")
        model = adaptation.get("model")
        if model:  # which network the start values came from, and the optimum it gives
            caps = sorted(set(model["links"].values()))
            cap = f"{caps[0] / 1e6:.4g}" + (f"-{caps[-1] / 1e6:.4g}" if len(caps) > 1 else "")
            lines += ["", f"Started {adaptation.get('start', 'model')} (× {adaptation.get('start_scale', 1):g}) from the "
                      f"network model with {model['capacity']} capacities c_l = {cap} Mbit/s ({model['interference']} "
                      f"conflict graph, MAC {model['mac']}); its optimum: W^l T = "
                      + ", ".join(_fmt(x) for x in model["Wl"]["T"].values()) + " s; W T = "
                      + ", ".join(_fmt(x) for x in model["W"]["T"].values()) + " s."]
    if report.get("events"):
        names = [lp["name"] for lp in report["loops"]]
        lines += ["", "Network events (each to the next; worst |r − y| and when T settled again, s after the event):", "",
                  "| t [s] | event | to [s] | reroutes | lost | " + " | ".join(f"{n}: worst, settled" for n in names) + " |",
                  "|---:|---|---:|---:|---:|" + "---|" * len(names)]
        for e in report["events"]:
            what = e.get("node") or ("every link" if e["kind"].startswith("loss") and not e.get("links") else
                                     ", ".join(e.get("links") or []) or _fmt(e.get("rate")))
            cells = [f"{_fmt(v['worst_error'])}, {_fmt(v['settled_after'])}" for v in (e["loops"][n] for n in names)]
            lines.append(f"| {e['t']:g} | {e['kind']} {what} | {_fmt(e['to'])} | {len(e['reroutes'])} | {e['lost']} | "
                         + " | ".join(cells) + " |")
    lines += ["", "![outputs](outputs.png)", "", "![tracking error](tracking_error.png)", "", "![sampling time](sampling_time.png)", "",
              "![network](network.png)", ""]
    return "\n".join(lines)


def write_report(report: dict[str, Any], records: list[LoopRecord], out: Path, plots: bool = True,
                 burst: tuple[float, float] | None = None, timelines: Timelines | None = None) -> None:
    """report.json, report.md and (``plots``) the figures (:mod:`cosim.output.plots`);
    ``burst``: (start, duration) of the first disturbance burst, for outputs.png's windows;
    ``timelines``: the network's windows and the adaptation's D_h over time."""
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    (out / "report.md").write_text(report_markdown(report), encoding="utf-8")
    if plots and any(rec.t for rec in records):
        write_plots(records, out, report, burst=burst, timelines=timelines)
