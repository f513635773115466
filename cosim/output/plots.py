"""The run's figures, drawn the same from a run and from its replay.

- ``outputs.png``: r and y in windows of a few reference periods — the start, around the
  first disturbance burst, the end (where the adaptation has settled) — over |r − y|
  averaged per reference period over the whole run, so that any duration reads;
- ``tracking_error.png``: |r − y| at every sampling instant;
- ``sampling_time.png``: T_h, and for adaptive loops the delay requirement D_h as Table I
  moved it and the model's optimum of W;
- ``network.png``: per flow, the mean delay and the loss of each window of
  :mod:`cosim.federates.monitor`, and the channel's load (payload bits over capacity, and
  the fraction of time a frame was on the air).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.federates.loop import LoopRecord
from cosim.federates.monitor import NetworkWindows
from cosim.federates.series import DecimatedSeries

PLOTS = ("outputs.png", "tracking_error.png", "sampling_time.png", "network.png")


@dataclass
class Timelines:
    """What the figures draw beyond the loops' samples, kept as the run went (or read back
    from its trace): the network's windows, and each adaptive loop's (t, T, D) at every update."""

    network: NetworkWindows | None = None
    adaptation: dict[str, DecimatedSeries] = field(default_factory=dict)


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


def first_burst(resolved: dict) -> tuple[float, float] | None:
    """(start, duration) of the earliest disturbance burst of any loop (None: none), from the
    experiment's JSON dump (the run's and the trace's ``experiment.resolved``)."""
    bursts = [(lp["plant"].get("disturbance") or {}).get("bursts") for lp in resolved["loops"]]
    bursts = [b for b in bursts if b]
    if not bursts:
        return None
    b = min(bursts, key=lambda b: b["start"])
    return (b["start"], b["duration"])


# points per line at most: a figure 990 px wide shows no more, and its memory (matplotlib
# copies each line's vertices several times) then does not grow with the run's length
MAX_POINTS = 4096


def _rows(n: int, limit: int) -> np.ndarray:
    """Indices of at most ``limit`` (+1) of n rows, evenly strided, the last one included."""
    rows = np.arange(0, n, max(1, -(-n // limit)))
    return rows if not n or rows[-1] == n - 1 else np.append(rows, n - 1)


def write_plots(records: list[LoopRecord], out: Path, report: dict, burst: tuple[float, float] | None = None,
                timelines: Timelines | None = None, max_points: int = MAX_POINTS) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    timelines = timelines or Timelines()

    def thin(rec: LoopRecord):
        rows = _rows(len(rec.t), max_points)
        return (np.asarray(rec.t)[rows], np.asarray(rec.r)[rows], np.asarray(rec.y)[rows], np.asarray(rec.T)[rows])

    series = [thin(rec) for rec in records]
    end = report.get("simulated") or max(float(rec.t[-1]) for rec in records if rec.t)
    _outputs(plt, records, series, out, end, report.get("metrics_from") or end / 10, burst)
    events = report.get("events") or []
    _tracking_error(plt, records, series, out, events)
    _sampling_time(plt, records, series, out, report.get("adaptation"), timelines.adaptation, events)
    if timelines.network is not None and len(timelines.network.series) >= 2:
        _network(plt, timelines.network, out, report["network"], events)


def mark_events(axes, events: list[dict]) -> None:
    """The network's events (report.json ``events``) as dotted verticals, named on the first axes."""
    for i, ax in enumerate(axes):
        for e in events:
            ax.axvline(e["t"], color="0.4", ls=":", lw=0.8)
            if i == 0:
                what = e.get("node") or ("every link" if e["kind"] in ("loss", "loss end") and not e.get("links") else "")
                ax.annotate(f"{e['kind']} {what}".strip(), (e["t"], 1.0), xycoords=("data", "axes fraction"),
                            fontsize=7, rotation=90, va="top", ha="right", color="0.3")


def _outputs(plt, records, series, out: Path, end: float, P: float, burst) -> None:
    n = len(records)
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
    edges = np.arange(0.0, end + P, P)
    for rec, (t, r, y, _) in zip(records, series):
        idx = np.digitize(t, edges) - 1
        sums, counts = np.bincount(idx, np.abs(r - y), len(edges)), np.bincount(idx, None, len(edges))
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


def _tracking_error(plt, records, series, out: Path, events: list[dict] = ()) -> None:
    fig, ax = plt.subplots(figsize=(9, 3.2))
    for rec, (t, r, y, _) in zip(records, series):
        ax.plot(t, np.abs(r - y), lw=0.8, label=rec.name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|r − y|")
    ax.set_title("Tracking error |r − y|")
    ax.legend(fontsize=8)
    mark_events([ax], events)
    fig.tight_layout()
    fig.savefig(out / "tracking_error.png", dpi=110)
    plt.close(fig)


def _sampling_time(plt, records, series, out: Path, adaptation: dict | None, history: dict[str, DecimatedSeries],
                   events: list[dict] = ()) -> None:
    """T_h per loop; for adaptive loops D_h over time (or its final value) and the model's optimum of W."""
    fig, ax = plt.subplots(figsize=(9, 3.6))
    optimum = (((adaptation or {}).get("model") or {}).get("W") or {}).get("T") or {}
    labelled: set[str] = set()

    def once(label: str) -> str | None:
        if label in labelled:
            return None
        labelled.add(label)
        return label

    for rec, (t, _, _, T) in zip(records, series):
        line, = ax.plot(t, T, lw=0.8, label=f"{rec.name} T_h", drawstyle="steps-post")
        colour = line.get_color()
        lp = (adaptation or {}).get("loops", {}).get(rec.name)
        if lp is None:
            continue
        h = history.get(rec.name)
        if h is not None and len(h):
            rows = _rows(len(h), MAX_POINTS)
            ax.plot(np.asarray(h.column("t"))[rows], np.asarray(h.column("D"))[rows], color=colour, ls="--", lw=0.8,
                    drawstyle="steps-post", label=once("delay requirement D_h (Table I)"))
        elif lp.get("delay_requirement") is not None:
            ax.axhline(lp["delay_requirement"], color=colour, ls="--", lw=0.7, label=once("final delay requirement D_h"))
        if optimum.get(rec.name) is not None:
            ax.axhline(optimum[rec.name], color=colour, ls=":", lw=1.0, label=once("model's optimum of W"))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[s]")
    ax.set_title("Sampling time T_h" + (", delay requirement D_h and the model's optimum" if adaptation else ""))
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    mark_events([ax], events)
    fig.savefig(out / "sampling_time.png", dpi=110)
    plt.close(fig)


def _network(plt, windows: NetworkWindows, out: Path, network: dict, events: list[dict] = ()) -> None:
    """Per-flow delay and loss per window, and the channel's load, over the run."""
    rows = _rows(len(windows.series), MAX_POINTS // 2)  # (counters since t = 0: coarser windows, still exact)
    t = np.asarray(windows.column("t"))[rows]
    mid, width = (t[1:] + t[:-1]) / 2, np.diff(t)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    many = len(windows.flows) > 12
    colours: dict[str, str] = {}
    sent_total = np.zeros(len(mid))
    for i, name in enumerate(windows.flows):
        d = {k: np.diff(np.asarray(windows.column(k, i))[rows]) for k in ("sent", "delivered", "lost", "delay_sum")}
        sent_total += d["sent"]
        loop = name.rsplit("/", 1)[0]
        style = dict(lw=0.5 if many else 0.9, ls="--" if name.endswith("/control") else "-", label=None if many else name)
        if loop in colours:
            style["color"] = colours[loop]
        with np.errstate(invalid="ignore", divide="ignore"):
            delay = np.where(d["delivered"] > 0, d["delay_sum"] / d["delivered"], np.nan)
            fates = d["delivered"] + d["lost"]
            loss = np.where(fates > 0, d["lost"] / fates, np.nan)
        line, = axes[0].plot(mid, delay * 1e3, **style)
        colours.setdefault(loop, line.get_color())
        style["color"] = colours[loop]
        axes[1].plot(mid, loss * 100, **style)
    axes[0].set_ylabel("mean delay [ms]")
    axes[0].set_yscale("log")
    axes[1].set_ylabel("loss [%]")
    axes[1].set_ylim(bottom=0.0, top=max(1.0, axes[1].get_ylim()[1]))
    if not many:
        axes[0].legend(fontsize=7, ncol=3)
    else:
        axes[0].set_title(f"{len(windows.flows)} flows (sensor solid, control dashed)", fontsize=9)
    if network.get("capacity"):
        axes[2].plot(mid, sent_total * 8 * network["packet_size"] / width / network["capacity"] * 100, lw=0.9,
                     label="payload load (Σ bits sent / capacity)")
    airtime = np.asarray(windows.column("airtime"))[rows]
    if np.isfinite(airtime).all():
        axes[2].plot(mid, np.diff(airtime) / width * 100, lw=0.9, label="airtime (a frame on the air)")
    axes[2].set_ylabel("channel [%]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(fontsize=7)
    fig.suptitle(f"Network per {np.median(width):g} s window: delay and loss of each flow, channel load")
    fig.tight_layout()
    mark_events(axes, events)
    fig.savefig(out / "network.png", dpi=110)
    plt.close(fig)
