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
    lines += ["", "![outputs](outputs.png)", "", "![tracking error](tracking_error.png)", "", "![sampling time](sampling_time.png)", ""]
    return "\n".join(lines)


def write_report(report: dict[str, Any], records: list[LoopRecord], out: Path, plots: bool = True,
                 burst: tuple[float, float] | None = None) -> None:
    """report.json, report.md and (``plots``) the figures; ``burst``: (start, duration) of
    the first disturbance burst, for outputs.png's windows."""
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    (out / "report.md").write_text(report_markdown(report), encoding="utf-8")
    if plots and any(rec.t for rec in records):
        write_plots(records, out, period=report.get("metrics_from"), burst=burst, end=report.get("simulated"),
                    adaptation=report.get("adaptation"))


def plot_windows(end: float, period: float, burst: tuple[float, float] | None) -> list[tuple[str, float, float]]:
    """(label, from, to) of outputs.png's windows: three reference periods at the start,
    around the first disturbance burst inside the run (if any), at the end."""
    width = min(3 * period, end)
    windows = [("start", 0.0, width)]
    if burst is not None and burst[0] < end:
        lo, hi = max(0.0, burst[0] - period), min(end, burst[0] + burst[1] + period)
        if lo >= width:
            windows.append(("disturbance burst", lo, hi))
    if end - width > windows[-1][2]:
        windows.append(("end", end - width, end))
    return windows


def write_plots(records: list[LoopRecord], out: Path, max_points: int = 20000, period: float | None = None,
                burst: tuple[float, float] | None = None, end: float | None = None, adaptation: dict | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def thin(rec: LoopRecord):
        step = max(1, len(rec.t) // max_points)
        t = np.asarray(rec.t[::step])
        return t, np.asarray(rec.r[::step]), np.asarray(rec.y[::step]), np.asarray(rec.T[::step])

    n = len(records)
    series = [thin(rec) for rec in records]
    # outputs.png: r and y in windows of a few reference periods — the start, around the
    # first disturbance burst, the end (where the adaptation has settled) — over a panel of
    # |r − y| over the whole run, averaged per reference period, so that any duration reads
    end = end or max(float(rec.t[-1]) for rec in records if rec.t)
    P = period or end / 10
    windows = plot_windows(end, P, burst)
    fig = plt.figure(figsize=(4.2 * len(windows) + 1.0, 2.0 * n + 2.6))
    grid = fig.add_gridspec(n + 1, len(windows), height_ratios=[1.0] * n + [1.1])
    for i, (rec, (t, r, y, _)) in enumerate(zip(records, series)):
        for j, (label, lo, hi) in enumerate(windows):
            ax = fig.add_subplot(grid[i, j])
            keep = (t >= lo) & (t <= hi)
            ax.plot(t[keep], r[keep], "k--", lw=0.8, label="reference r")
            ax.plot(t[keep], y[keep], lw=0.9, label=f"{rec.name} output y")
            ax.set_xlim(lo, hi)
            if i == 0:
                ax.set_title(f"{label}: {lo:g}–{hi:g} s", fontsize=9)
            if j == 0:
                ax.set_ylabel(rec.name)
            if i == 0 and j == len(windows) - 1:
                ax.legend(loc="upper right", fontsize=7)
    ax = fig.add_subplot(grid[n, :])
    for rec, (t, r, y, _) in zip(records, series):
        edges = np.arange(0.0, end + P, P)
        idx = np.digitize(t, edges) - 1
        e = np.abs(r - y)
        sums, counts = np.bincount(idx, e, len(edges)), np.bincount(idx, None, len(edges))
        ok = counts > 0
        ax.plot(edges[ok] + P / 2, sums[ok] / counts[ok], lw=0.9, label=rec.name)
    for label, lo, hi in windows:
        ax.axvspan(lo, hi, color="0.9", zorder=0)
    ax.set_xlim(0, end)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"mean |r − y| per {P:g} s")
    ax.legend(fontsize=7, ncol=min(n, 6))
    fig.suptitle("Plant outputs and reference (windows shaded below), tracking error over the whole run")
    fig.tight_layout()
    fig.savefig(out / "outputs.png", dpi=110)
    plt.close(fig)

    for fname, title, ylabel, pick in (
        ("tracking_error.png", "Tracking error |r − y|", "|r − y|", lambda s: np.abs(s[1] - s[2])),
        ("sampling_time.png", "Sampling time", "T [s]", lambda s: s[3]),
    ):
        fig, ax = plt.subplots(figsize=(9, 3.2))
        for k, (rec, s) in enumerate(zip(records, series)):
            line, = ax.plot(s[0], pick(s), lw=0.8, label=rec.name, drawstyle="steps-post" if fname.startswith("sampling") else "default")
            lp = (adaptation or {}).get("loops", {}).get(rec.name)
            if fname.startswith("sampling") and lp is not None:  # where the adaptation aims: D_h, and the model's optimum
                if lp.get("delay_requirement") is not None:
                    ax.axhline(lp["delay_requirement"], color=line.get_color(), ls="--", lw=0.7,
                               label="final delay requirement D_h" if k == 0 else None)
                optimum = (((adaptation.get("model") or {}).get("W") or {}).get("T") or {}).get(rec.name)
                if optimum is not None:
                    ax.axhline(optimum, color=line.get_color(), ls=":", lw=0.9, label="model's optimum of W" if k == 0 else None)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)


def first_burst(resolved: dict) -> tuple[float, float] | None:
    """(start, duration) of the earliest disturbance burst of any loop (None: none), from the
    experiment's JSON dump (the run's and the trace's ``experiment.resolved``)."""
    bursts = [(lp["plant"].get("disturbance") or {}).get("bursts") for lp in resolved["loops"]]
    bursts = [b for b in bursts if b]
    if not bursts:
        return None
    b = min(bursts, key=lambda b: b["start"])
    return (b["start"], b["duration"])
