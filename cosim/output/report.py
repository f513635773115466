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
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.federates.loop import LoopRecord

if TYPE_CHECKING:
    from cosim.output.plots import Timelines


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
            "metrics_from": resolved["reference"]["period"], "capacity": net["capacity"], "packet_size": net["packet_size"]}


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
        loops.append({
            "name": rec.name,
            "tracking_error": _num(rec.tracking_error),
            "sampling_time": _num(float(np.median(half))) if half else None,
            "delay": _num(math.fsum(f["delay_sum"] for f in mine) / delivered) if delivered else None,
            "loss": _num(lost / sent) if sent else None,
            "samples": rec.samples,
        })
    capacity = header["capacity"]
    bits = 8 * header["packet_size"] * sum(f["sent"] for f in flows)
    extra = {k: v for k, v in stats.items() if k not in ("t", "kind", "flows")}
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
    if adaptation is not None:
        report["adaptation"] = adaptation
    if models:  # third-party plants: the operating point and the linear model they ran with
        report["models"] = models
    return report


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
        "| loop | tracking error | sampling time [s] | delay [s] | loss | samples |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for lp in report["loops"]:
        lines.append(f"| {lp['name']} | {_fmt(lp['tracking_error'])} | {_fmt(lp['sampling_time'])} | "
                     f"{_fmt(lp['delay'])} | {_fmt(lp['loss'], '.2%')} | {lp['samples']} |")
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
    lines += ["", "![outputs](outputs.png)", "", "![tracking error](tracking_error.png)", "", "![sampling time](sampling_time.png)", "",
              "![network](network.png)", ""]
    return "\n".join(lines)


def write_report(report: dict[str, Any], records: list[LoopRecord], out: Path, plots: bool = True,
                 burst: tuple[float, float] | None = None, timelines: "Timelines | None" = None) -> None:
    """report.json, report.md and (``plots``) the figures (:mod:`cosim.output.plots`);
    ``burst``: (start, duration) of the first disturbance burst, for outputs.png's windows;
    ``timelines``: the network's windows and the adaptation's D_h over time."""
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    (out / "report.md").write_text(report_markdown(report), encoding="utf-8")
    if plots and any(rec.t for rec in records):
        from cosim.output.plots import write_plots

        write_plots(records, out, report, burst=burst, timelines=timelines)
