"""The run's figures, drawn the same from a run and from its replay.

- ``outputs.png``: r and y in windows of a few reference periods — the start, around the
  first disturbance burst, the end (where the adaptation has settled) — over |r − y|
  averaged per reference period (a shorter interval in runs of fewer than 20 periods) over
  the whole run, so that any duration reads;
- ``tracking_error.png``: |r − y| at every sampling instant;
- ``sampling_time.png``: T_h, and for adaptive loops the delay requirement D_h as the paper's
  Table I (its delay-requirement adjustment) moved it and T_h at the model's optimum of the
  paper's problem W (eqs. 19–22);
- ``network.png``: per flow, the mean delay and the loss of each window of
  :mod:`cosim.federates.monitor`, and the channel's load (payload bits over capacity, and
  the fraction of time a frame was on the air).

Past :data:`MANY_LOOPS` loops a line or a panel per loop would not read: outputs.png draws
|r − y| of every loop as a heat map (loops × time) above r and y of the loops with the
largest tracking error; tracking_error.png, sampling_time.png and network.png draw the
spread over the loops (flows) as 5–95 % and 25–75 % bands and the median, with those loops'
own lines."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.federates.loop import LoopRecord
from cosim.federates.monitor import NetworkWindows
from cosim.federates.series import DecimatedSeries

PLOTS = ("outputs.png", "tracking_error.png", "sampling_time.png", "network.png")


def worst_loops(loops: list[dict], k: int) -> list[dict]:
    """The k loops of ``report["loops"]`` with the largest tracking error (none known: last)."""
    known = [lp for lp in loops if lp["tracking_error"] is not None]
    return (sorted(known, key=lambda lp: -lp["tracking_error"]) + [lp for lp in loops if lp["tracking_error"] is None])[:k]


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


# more loops than this: summaries over the loops and the worst few drawn out, not one line or
# panel per loop (the figures keep their size, and their legends stay readable)
MANY_LOOPS = 6
WORST_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:green")
BAND = "tab:blue"
DPI = 110

D_LABEL = "D_h: delay requirement, moved by\nthe paper's Table I (its delay-\nrequirement adjustment)"
W_LABEL = ("T_h at the model's optimum of W\n(the paper's problem, eqs. 19–22:\nmax Σ utility U_h s.t. link capacity\n"
           "and flow delay ≤ T_h)")


def _nice(x: float) -> float:
    """The smallest 1, 2 or 5 × 10^k not below x."""
    k = 10.0 ** np.floor(np.log10(x))
    return next(m * k for m in (1, 2, 5, 10) if m * k >= x * (1 - 1e-9))


def error_bin(end: float, P: float) -> float:
    """The averaging interval of outputs.png's error panel: the reference period, unless the run
    holds fewer than 20 of them (then a round interval giving some 60 points)."""
    return P if end >= 20 * P else float(_nice(end / 60))


def _binned(t: np.ndarray, v: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of v over the samples in each bin of ``edges``; in a bin without samples, the last
    sample's value, held (as the tracking error holds y over each step; NaN: none yet)."""
    n = len(edges) - 1
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n - 1)
    sums, counts = np.bincount(idx, v, n), np.bincount(idx, None, n)
    last = np.searchsorted(t, edges[:-1], side="right") - 1
    held = np.where(last >= 0, np.asarray(v)[np.maximum(last, 0)] if len(v) else np.nan, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, held)


def summary_edges(end: float, series) -> np.ndarray:
    """Time bins of the many-loop summaries: a round width, at most some 300 bins, each wide
    enough for two samples of the slowest loop."""
    steps = [float(np.median(np.diff(t))) for t, *_ in series if len(t) > 1]
    width = float(_nice(max(end / 300, 2 * max(steps, default=0.0))))
    return width * np.arange(max(1, int(np.ceil(end / width - 1e-9))) + 1)


def percentiles(rows: np.ndarray) -> np.ndarray:
    """5, 25, 50, 75, 95th percentiles over the rows, per column, NaNs left out."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column stays NaN
        return np.nanpercentile(rows, [5, 25, 50, 75, 95], axis=0)


def _bands(ax, x, rows, what: str, scale: float = 1.0) -> None:
    p = percentiles(rows) * scale
    ax.fill_between(x, p[0], p[4], color=BAND, alpha=0.18, lw=0, label=f"5–95 % of the {what}")
    ax.fill_between(x, p[1], p[3], color=BAND, alpha=0.4, lw=0, label="25–75 %")
    ax.plot(x, p[2], color=BAND, lw=1.2, label="median")


def _legend_right(ax, last: tuple[str, ...] = (), **kw) -> None:
    """The legend beside the axes, never over the data; the labels in ``last`` at its end."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i] in last)
    ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="upper left", bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0, fontsize=7, **kw)


def worst_records(records: list[LoopRecord], report: dict) -> list[tuple[LoopRecord, str, str]]:
    """(record, colour, what its error is) of the loops with the largest tracking error in the
    report; in a run that ended before the tracking error starts, with the largest mean |r − y|."""

    k = len(WORST_COLOURS)
    by_name = {rec.name: rec for rec in records}
    if any(lp["tracking_error"] is not None for lp in report["loops"]):
        worst = [(by_name[lp["name"]], f"tracking error {lp['tracking_error']:.3g}" if lp["tracking_error"] is not None
                  else "no tracking error") for lp in worst_loops(report["loops"], k) if lp["name"] in by_name]
    else:
        mean = {rec.name: float(np.mean(np.abs(np.asarray(rec.r) - np.asarray(rec.y)))) for rec in records if rec.t}
        worst = [(by_name[name], f"mean |r − y| {mean[name]:.3g}") for name in sorted(mean, key=lambda m: -mean[m])[:k]]
    return [(rec, colour, what) for (rec, what), colour in zip(worst, WORST_COLOURS)]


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
    P = report.get("metrics_from") or end / 10
    events = report.get("events") or []
    adaptation, history = report.get("adaptation"), timelines.adaptation
    if len(records) > MANY_LOOPS:
        worst = worst_records(records, report)
        edges = summary_edges(end, series)
        _outputs_many(plt, records, series, out, end, P, burst, worst, edges, events)
        _tracking_error_many(plt, series, out, worst, edges, events)
        _sampling_time_many(plt, series, out, adaptation, history, worst, edges, events)
    else:
        worst = None
        _outputs(plt, records, series, out, end, P, burst)
        _tracking_error(plt, records, series, out, events)
        _sampling_time(plt, records, series, out, adaptation, history, events)
    if timelines.network is not None and len(timelines.network.series) >= 2:
        _network(plt, timelines.network, out, report["network"], events, worst)


def mark_events(axes, events: list[dict]) -> None:
    """The network's events (report.json ``events``) as dotted verticals, named on the first axes."""
    for i, ax in enumerate(axes):
        for e in events:
            ax.axvline(e["t"], color="0.4", ls=":", lw=0.8)
            if i == 0:
                what = e.get("node") or ("every link" if e["kind"] in ("loss", "loss end") and not e.get("links") else "")
                ax.annotate(f"{e['kind']} {what}".strip(), (e["t"], 1.0), xycoords=("data", "axes fraction"),
                            fontsize=7, rotation=90, va="top", ha="right", color="0.3")


def _window_panels(fig, grid, rows, windows, top: int = 0) -> list:
    """r and y of each (record, series, colour, label) over outputs.png's windows, one row each."""
    axes = []
    for i, (rec, (t, r, y, _), colour, label) in enumerate(rows):
        for j, (name, lo, hi) in enumerate(windows):
            ax = fig.add_subplot(grid[top + i, j])
            keep = (t >= lo) & (t <= hi)
            ax.plot(t[keep], r[keep], "k--", lw=0.8)
            ax.plot(t[keep], y[keep], lw=0.9, color=colour)
            ax.set_xlim(lo, hi)
            if i == 0:
                ax.set_title(f"{name}: {lo:g}–{hi:g} s", fontsize=9)
            if j == 0:
                ax.set_ylabel(label, fontsize=8, color=colour if colour != "C0" else "black")
            axes.append(ax)
    return axes


def _outputs_legend(fig, colour: str = "C0") -> None:
    """r and y of the window panels, once, under the figure."""
    from matplotlib.lines import Line2D

    fig.legend(handles=[Line2D([], [], color="k", ls="--", lw=0.8, label="reference r"),
                        Line2D([], [], color=colour, lw=0.9, label="plant output y")],
               loc="outside lower center", ncol=2, fontsize=8, frameon=False)


def _outputs(plt, records, series, out: Path, end: float, P: float, burst) -> None:
    n = len(records)
    windows = plot_windows(end, P, burst)
    fig = plt.figure(figsize=(max(4.2 * len(windows) + 1.6, 7.0), 2.0 * n + 3.0), layout="constrained")
    grid = fig.add_gridspec(n + 1, len(windows), height_ratios=[1.0] * n + [1.2])
    _window_panels(fig, grid, [(rec, s, "C0", rec.name) for rec, s in zip(records, series)], windows)
    _outputs_legend(fig)
    ax = fig.add_subplot(grid[n, :])
    step = error_bin(end, P)
    edges = np.arange(0.0, end + step, step)
    for rec, (t, r, y, _) in zip(records, series):
        mean = _binned(t, np.abs(r - y), edges)
        ok = np.isfinite(mean)
        ax.plot(edges[:-1][ok] + step / 2, mean[ok], lw=0.9, marker="." if ok.sum() < 30 else None, label=rec.name)
    _metric_start(ax, P, end)
    ax.set_xlim(0, end)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"mean |r − y|\nper {step:g} s")
    _legend_right(ax)
    fig.suptitle("Plant outputs and reference in windows of the run; below, the tracking error over the whole run",
                 fontsize=10, wrap=True)
    fig.savefig(out / "outputs.png", dpi=DPI)
    plt.close(fig)


def _metric_start(ax, P: float, end: float) -> None:
    """Shade what the report's tracking error leaves out (its first reference period)."""
    if 0 < P < end:
        ax.axvspan(0, P, color="0.92", zorder=0, lw=0, label=f"before {P:g} s: not in\nthe report's tracking error")


def _outputs_many(plt, records, series, out: Path, end: float, P: float, burst, worst, edges, events) -> None:
    """|r − y| of every loop as a heat map (loops × time), r and y of the worst loops in the windows."""
    import matplotlib.colors as mcolors

    n, k = len(records), len(worst)
    windows = plot_windows(end, P, burst)
    fig = plt.figure(figsize=(max(4.2 * len(windows) + 2.0, 9.0), 4.6 + 1.6 * k), layout="constrained")
    grid = fig.add_gridspec(k + 1, len(windows), height_ratios=[2.6] + [1.0] * k)
    ax = fig.add_subplot(grid[0, :])
    E = np.vstack([_binned(t, np.abs(r - y), edges) for t, r, y, _ in series])
    finite = E[np.isfinite(E)]
    top = float(np.percentile(finite, 99)) if finite.size else 1.0
    top = top if top > 0 else 1.0
    cmap = _cmap("viridis")
    im = ax.imshow(E, aspect="auto", interpolation="nearest", cmap=cmap, norm=mcolors.Normalize(0.0, top),
                   extent=(edges[0], edges[-1], n - 0.5, -0.5))
    stride = max(1, -(-n // 20))
    ticks = list(range(0, n, stride))
    ax.set_yticks(ticks, [records[i].name for i in ticks], fontsize=7)
    ax.set_xlim(0, end)
    ax.set_ylabel("loop")
    index = {rec.name: i for i, rec in enumerate(records)}
    _name_rows(ax, [(index[rec.name], rec.name, colour) for rec, colour, _ in worst], n)
    ax.set_title(f"|r − y| of each of the {n} loops, mean per {edges[1] - edges[0]:g} s (worst loops named "
                 "on the right)", fontsize=9)
    mark_events([ax], events)
    bar = fig.colorbar(im, ax=ax, extend="max" if finite.size and finite.max() > top else "neither", pad=0.01)
    bar.set_label("|r − y| [unit of y]", fontsize=8)
    rows = [(rec, series[index[rec.name]], colour, f"{rec.name}\n{what}") for rec, colour, what in worst]
    panels = _window_panels(fig, grid, rows, windows, top=1)
    for ax in panels[-len(windows):]:
        ax.set_xlabel("time [s]")
    _outputs_legend(fig, "0.3")
    fig.suptitle(f"Tracking error of all {n} loops; below, reference and output of the {k} with the largest "
                 "tracking error", fontsize=10)
    fig.savefig(out / "outputs.png", dpi=DPI)
    plt.close(fig)


def _name_rows(ax, rows: list[tuple[int, str, str]], n: int) -> None:
    """Name heat-map rows (index, name, colour) beside the map, spread apart where rows are adjacent."""
    gap = 0.07  # of the axes' height: one line of 7-point text
    rows = sorted(rows)
    at = [1.0 - (i + 0.5) / n for i, _, _ in rows]
    pos = list(at)
    for j in range(1, len(pos)):
        pos[j] = min(pos[j], pos[j - 1] - gap)
    shift = max(0.0, gap / 2 - pos[-1]) if pos else 0.0  # the lowest inside the axes
    for (i, name, colour), y, p in zip(rows, at, pos):
        ax.annotate(name, (1.0, y), xycoords="axes fraction", xytext=(1.015, p + shift), textcoords="axes fraction",
                    fontsize=7, color=colour, va="center", annotation_clip=False,
                    arrowprops=dict(arrowstyle="-", color=colour, lw=0.6, shrinkA=0, shrinkB=0))


def _cmap(name: str):
    import matplotlib

    return matplotlib.colormaps[name].with_extremes(bad="white")  # white: a bin without samples


def _tracking_error(plt, records, series, out: Path, events: list[dict] = ()) -> None:
    fig, ax = plt.subplots(figsize=(9, 3.2), layout="constrained")
    for rec, (t, r, y, _) in zip(records, series):
        ax.plot(t, np.abs(r - y), lw=0.8, label=rec.name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|r − y|")
    ax.set_title("Tracking error |r − y|")
    _legend_right(ax)
    mark_events([ax], events)
    fig.savefig(out / "tracking_error.png", dpi=DPI)
    plt.close(fig)


def _tracking_error_many(plt, series, out: Path, worst, edges, events) -> None:
    """|r − y| as percentile bands over the loops, and the worst loops' own."""
    fig, ax = plt.subplots(figsize=(9, 3.6), layout="constrained")
    mid = (edges[1:] + edges[:-1]) / 2
    _bands(ax, mid, np.vstack([_binned(t, np.abs(r - y), edges) for t, r, y, _ in series]), f"{len(series)} loops")
    for rec, colour, _ in worst:
        ax.plot(mid, _binned(np.asarray(rec.t), np.abs(np.asarray(rec.r) - np.asarray(rec.y)), edges), color=colour,
                lw=0.9, label=rec.name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"|r − y|, mean per {edges[1] - edges[0]:g} s")
    ax.set_title("Tracking error |r − y|: spread over the loops, and the worst loops")
    ax.set_ylim(bottom=0.0)
    _legend_right(ax)
    mark_events([ax], events)
    fig.savefig(out / "tracking_error.png", dpi=DPI)
    plt.close(fig)


def _adaptation_lines(ax, name: str, colour: str, adaptation: dict | None, history: dict[str, DecimatedSeries],
                      once) -> None:
    """D_h over time (or its final value) and W's optimum of one adaptive loop, in its colour."""
    lp = (adaptation or {}).get("loops", {}).get(name)
    if lp is None:
        return
    optimum = (((adaptation or {}).get("model") or {}).get("W") or {}).get("T") or {}
    h = history.get(name)
    if h is not None and len(h):
        rows = _rows(len(h), MAX_POINTS)
        ax.plot(np.asarray(h.column("t"))[rows], np.asarray(h.column("D"))[rows], color=colour, ls="--", lw=0.8,
                drawstyle="steps-post", label=once(D_LABEL))
    elif lp.get("delay_requirement") is not None:
        ax.axhline(lp["delay_requirement"], color=colour, ls="--", lw=0.7, label=once("final " + D_LABEL))
    if optimum.get(name) is not None:
        ax.axhline(optimum[name], color=colour, ls=":", lw=1.0, label=once(W_LABEL))


def _labeller():
    labelled: set[str] = set()

    def once(label: str) -> str | None:
        if label in labelled:
            return None
        labelled.add(label)
        return label

    return once


def _sampling_title(adaptation, many: bool = False) -> str:
    if many:
        return "Sampling time T_h: spread over the loops, and the worst loops" + (
            "\nwith their delay requirements D_h and T_h at the model's optimum of W" if adaptation else "")
    return "Sampling time T_h" + (", delay requirement D_h and T_h at the model's optimum of W" if adaptation else "")


def _sampling_time(plt, records, series, out: Path, adaptation: dict | None, history: dict[str, DecimatedSeries],
                   events: list[dict] = ()) -> None:
    """T_h per loop; for adaptive loops D_h over time (or its final value) and the model's optimum of W."""
    fig, ax = plt.subplots(figsize=(9, 3.6), layout="constrained")
    once = _labeller()
    for rec, (t, _, _, T) in zip(records, series):
        line, = ax.plot(t, T, lw=0.8, label=f"{rec.name} T_h", drawstyle="steps-post")
        _adaptation_lines(ax, rec.name, line.get_color(), adaptation, history, once)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[s]")
    ax.set_title(_sampling_title(adaptation))
    _legend_right(ax, last=(D_LABEL, "final " + D_LABEL, W_LABEL))
    mark_events([ax], events)
    fig.savefig(out / "sampling_time.png", dpi=DPI)
    plt.close(fig)


def _sampling_time_many(plt, series, out: Path, adaptation: dict | None, history: dict[str, DecimatedSeries],
                        worst, edges, events) -> None:
    """T_h as percentile bands over the loops; the worst loops' T_h (and D_h, W's optimum) drawn out."""
    fig, ax = plt.subplots(figsize=(9, 3.8), layout="constrained")
    mid = (edges[1:] + edges[:-1]) / 2
    _bands(ax, mid, np.vstack([_binned(t, T, edges) for t, _, _, T in series]), f"{len(series)} loops' T_h")
    once = _labeller()
    for rec, colour, _ in worst:
        rows = _rows(len(rec.t), MAX_POINTS)
        ax.plot(np.asarray(rec.t)[rows], np.asarray(rec.T)[rows], color=colour, lw=0.9, drawstyle="steps-post",
                label=f"{rec.name} T_h")
        _adaptation_lines(ax, rec.name, colour, adaptation, history, once)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[s]")
    ax.set_title(_sampling_title(adaptation, many=True), fontsize=10)
    _legend_right(ax, last=(D_LABEL, "final " + D_LABEL, W_LABEL))
    mark_events([ax], events)
    fig.savefig(out / "sampling_time.png", dpi=DPI)
    plt.close(fig)


def _network(plt, windows: NetworkWindows, out: Path, network: dict, events: list[dict] = (), worst=None) -> None:
    """Per-flow delay and loss per window (with ``worst``, of many loops: their spread over the
    flows and the worst loops' own), and the channel's load, over the run."""
    rows = _rows(len(windows.series), MAX_POINTS // 2)  # (counters since t = 0: coarser windows, still exact)
    t = np.asarray(windows.column("t"))[rows]
    mid, width = (t[1:] + t[:-1]) / 2, np.diff(t)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True, layout="constrained")
    many = worst is not None or len(windows.flows) > 12
    colours: dict[str, str] = {}
    sent_total = np.zeros(len(mid))
    delays, losses, per_loop = [], [], {}
    for i, name in enumerate(windows.flows):
        d = {k: np.diff(np.asarray(windows.column(k, i))[rows]) for k in ("sent", "delivered", "lost", "delay_sum")}
        sent_total += d["sent"]
        loop = name.rsplit("/", 1)[0]
        with np.errstate(invalid="ignore", divide="ignore"):
            delay = np.where(d["delivered"] > 0, d["delay_sum"] / d["delivered"], np.nan)
            fates = d["delivered"] + d["lost"]
            loss = np.where(fates > 0, d["lost"] / fates, np.nan)
        if many:
            delays.append(delay)
            losses.append(loss)
            acc = per_loop.setdefault(loop, {k: np.zeros(len(mid)) for k in d})
            for k in d:
                acc[k] += d[k]
            continue
        style = dict(lw=0.9, ls="--" if name.endswith("/control") else "-", label=name)
        if loop in colours:
            style["color"] = colours[loop]
        line, = axes[0].plot(mid, delay * 1e3, **style)
        colours.setdefault(loop, line.get_color())
        style["color"] = colours[loop]
        axes[1].plot(mid, loss * 100, **style)
    if many:
        _bands(axes[0], mid, np.vstack(delays), f"{len(delays)} flows", scale=1e3)
        _bands(axes[1], mid, np.vstack(losses), f"{len(losses)} flows", scale=100)
        lost = sum(acc["lost"] for acc in per_loop.values())
        fates = lost + sum(acc["delivered"] for acc in per_loop.values())
        with np.errstate(invalid="ignore", divide="ignore"):  # a flow's few packets per window: coarse percentiles
            axes[1].plot(mid, np.where(fates > 0, lost / fates, np.nan) * 100, color="k", lw=0.9, label="all flows together")
        for rec, colour, _ in worst or ():
            acc = per_loop.get(rec.name)
            if acc is None:
                continue
            with np.errstate(invalid="ignore", divide="ignore"):
                axes[0].plot(mid, np.where(acc["delivered"] > 0, acc["delay_sum"] / acc["delivered"], np.nan) * 1e3,
                             color=colour, lw=0.9, label=f"{rec.name} (both flows)")
                fates = acc["delivered"] + acc["lost"]
                axes[1].plot(mid, np.where(fates > 0, acc["lost"] / fates, np.nan) * 100, color=colour, lw=0.9,
                             label=f"{rec.name} (both flows)")
        axes[0].set_title("Spread over the flows" + (", and the loops with the largest tracking error" if worst else ""),
                          fontsize=9)
    axes[0].set_ylabel("mean delay [ms]")
    if any(np.nanmax(np.asarray(line.get_ydata(), float), initial=0.0) > 0 for line in axes[0].get_lines()):
        axes[0].set_yscale("log")  # not for an ideal network's zero delays
    axes[1].set_ylabel("loss [%]")
    axes[1].set_ylim(bottom=0.0, top=max(1.0, axes[1].get_ylim()[1]))
    _legend_right(axes[0])
    if many:
        _legend_right(axes[1])
    if network.get("capacity"):
        axes[2].plot(mid, sent_total * 8 * network["packet_size"] / width / network["capacity"] * 100, lw=0.9,
                     label="payload load\n(Σ bits sent / capacity)")
    airtime = np.asarray(windows.column("airtime"))[rows]
    if np.isfinite(airtime).all():
        axes[2].plot(mid, np.diff(airtime) / width * 100, lw=0.9, label="airtime\n(a frame on the air)")
    axes[2].set_ylabel("channel [%]")
    axes[2].set_xlabel("time [s]")
    _legend_right(axes[2])
    fig.suptitle(f"Network per {np.median(width):g} s window: delay and loss " + ("over the flows" if many else "of each flow")
                 + ", channel load")
    mark_events(axes, events)
    fig.savefig(out / "network.png", dpi=DPI)
    plt.close(fig)
