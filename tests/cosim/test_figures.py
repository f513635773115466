"""The run's figures (cosim.output.plots): a few loops drawn one by one, many as summaries
that keep their size, and report.md's worst loops."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

from cosim.federates.loop import LoopRecord
from cosim.federates.monitor import NetworkWindows
from cosim.output import plots
from cosim.output.plots import MANY_LOOPS, PLOTS, Timelines, write_plots
from cosim.output.report import report_markdown, worst_loops

from cosim.run import run_experiment
from cosim.scenario.loading import parse_experiment

# eight loops on a grid with a 1 s reference period: a tracking error from 1 s on
MANY = f"""
name: many
duration: 3
reference: {{kind: sine, period: 1.0, amplitude: 1.0}}
network:
  kind: packet
  topology: {{grid: {{rows: 4, cols: 4, spacing: 200}}}}
trace: {{level: off}}
generate:
  count: {MANY_LOOPS + 2}
  hops: 1
  seed: 0
  sampling: {{policy: fixed, period: 0.1}}
"""


def synthetic(n: int, end: float = 40.0, T: float = 0.1, P: float = 20.0):
    """n loops sampled every T s tracking a sine of period P, loop k's error growing with k
    (the last is the worst); the network's 1 s windows of their 2n flows; and the report."""
    records, flows = [], []
    for k in range(n):
        rng = np.random.default_rng(0)  # the same noise, scaled
        rec = LoopRecord(f"loop{k + 1}", metrics_from=P)
        for t in np.arange(0.0, end, T):
            r = math.sin(2 * math.pi * t / P)
            rec.add(float(t), r, r + (k + 1) * 0.01 * rng.standard_normal(), T)
        records.append(rec)
        flows += [f"loop{k + 1}/sensor", f"loop{k + 1}/control"]
    windows = NetworkWindows(flows)
    for w in range(int(end) + 1):
        f = len(flows)
        windows.add({"t": float(w), "airtime": 0.5 * w, "sent": [10 * w] * f, "delivered": [9 * w] * f,
                     "lost": [w] * f, "delay_sum": [0.02 * 9 * w * (1 + i / f) for i in range(f)]})
    report = {"experiment": "synthetic", "status": "completed", "error": None, "seed": 1, "duration": end,
              "simulated": end, "metrics_from": P,
              "loops": [{"name": rec.name, "tracking_error": rec.tracking_error, "sampling_time": T, "delay": 0.02,
                         "loss": 0.1, "samples": rec.samples} for rec in records],
              "network": {"kind": "packet", "capacity": 2e6, "packet_size": 260, "utilization": 0.5, "flows": []}}
    return records, report, Timelines(network=windows)


@pytest.fixture
def figures(monkeypatch):
    """{file name: the matplotlib figure} of every figure saved."""
    from matplotlib.figure import Figure

    saved, save = {}, Figure.savefig

    def keep(fig, path, *args, **kwargs):
        saved[path.name] = fig
        save(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved


def legend_labels(ax) -> list[str]:
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend else []


def assert_beside_the_data(fig) -> None:
    """No legend overlaps its axes (a figure's legend: any), and the suptitle is inside the figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    r = FigureCanvasAgg(fig).get_renderer()  # (the figure was closed)
    fig.draw(r)
    box = fig.bbox
    for ax in fig.axes:
        legend = ax.get_legend()
        if legend is not None:
            assert not legend.get_window_extent(r).overlaps(ax.get_window_extent(r)), legend_labels(ax)
        for legend in fig.legends:
            assert not legend.get_window_extent(r).overlaps(ax.get_window_extent(r))
    if fig._suptitle is not None:
        title = fig._suptitle.get_window_extent(r)
        assert box.x0 <= title.x0 and title.x1 <= box.x1 and title.y1 <= box.y1


def test_many_loops_are_drawn_as_summaries_of_bounded_size(tmp_path, figures):
    records, report, timelines = synthetic(40)
    write_plots(records, tmp_path, report, timelines=timelines)
    for png in PLOTS:
        w, h = Image.open(tmp_path / png).size
        assert w <= 1400 and h <= 2000, (png, w, h)
    worst = ["loop40", "loop39", "loop38", "loop37"]  # the error grows with the loop's number

    out = figures["outputs.png"]
    heat = [ax for ax in out.axes if ax.images]
    assert len(heat) == 1 and heat[0].images[0].get_array().shape[0] == 40  # a row per loop
    assert any("|r − y|" in ax.get_ylabel() for ax in out.axes if ax not in heat)  # the colour bar, with its unit
    names = [ax.get_ylabel().split("\n")[0] for ax in out.axes if "tracking error" in ax.get_ylabel()]
    assert names == worst  # one window here: a panel per worst loop, worst first
    assert_beside_the_data(out)

    for png, what in (("tracking_error.png", "40 loops"), ("sampling_time.png", "40 loops' T_h")):
        ax, = figures[png].axes
        labels = legend_labels(ax)
        assert labels[:3] == [f"5–95 % of the {what}", "25–75 %", "median"]
        assert [lb.split()[0] for lb in labels[3:]] == worst
        assert len(ax.collections) == 2 and len(ax.lines) == 5  # two bands, the median, the worst loops
        assert_beside_the_data(figures[png])
    delay, loss, _ = figures["network.png"].axes
    assert legend_labels(delay)[0] == "5–95 % of the 80 flows" and len(delay.lines) == 1 + len(worst)
    assert "all flows together" in legend_labels(loss)
    assert_beside_the_data(figures["network.png"])


def test_few_loops_keep_a_line_and_a_panel_per_loop(tmp_path, figures):
    records, report, timelines = synthetic(3)
    write_plots(records, tmp_path, report, timelines=timelines)
    out = figures["outputs.png"]
    assert not any(ax.images for ax in out.axes)
    assert [ax.get_ylabel() for ax in out.axes[:3]] == ["loop1", "loop2", "loop3"]  # 40 s: one window
    assert len(out.axes) == 3 + 1
    te, = figures["tracking_error.png"].axes
    assert legend_labels(te) == ["loop1", "loop2", "loop3"] and not te.collections
    st, = figures["sampling_time.png"].axes
    assert legend_labels(st) == ["loop1 T_h", "loop2 T_h", "loop3 T_h"]
    delay = figures["network.png"].axes[0]
    assert legend_labels(delay) == [f"loop{k}/{f}" for k in (1, 2, 3) for f in ("sensor", "control")]
    assert "Worst" not in report_markdown(report)


def test_a_short_run_shades_only_before_the_tracking_error_and_the_legends_say_what_w_and_table_i_are(
        tmp_path, figures):
    records, report, timelines = synthetic(3, end=40.0, P=20.0)
    report["adaptation"] = {"loops": {rec.name: {"delay_requirement": 0.08} for rec in records},
                            "model": {"W": {"T": {rec.name: 0.09 for rec in records}}}}
    write_plots(records, tmp_path, report, timelines=timelines)
    error = figures["outputs.png"].axes[-1]
    spans = [p.get_path().get_extents(p.get_transform() - error.transData) for p in error.patches]
    assert len(spans) == 1 and spans[0].x0 == 0.0 and spans[0].x1 == pytest.approx(20.0)
    assert sum(len(line.get_xdata()) for line in error.lines) >= 3 * 30  # not two 20 s means a loop
    for png in PLOTS:
        assert_beside_the_data(figures[png])
    labels = legend_labels(figures["sampling_time.png"].axes[0])
    assert labels[:3] == ["loop1 T_h", "loop2 T_h", "loop3 T_h"]
    assert "the paper's Table I (its delay-\nrequirement adjustment)" in labels[3]
    assert "problem, eqs. 19–22" in labels[4] and "link capacity" in labels[4]


def test_report_md_lists_the_worst_loops_of_a_many_loop_run(tmp_path):
    exp = parse_experiment(MANY, "many.yaml", [])[0]
    run_experiment(exp, tmp_path, progress=False)
    report = json.loads((tmp_path / "report.json").read_text())
    expected = sorted(report["loops"], key=lambda lp: -lp["tracking_error"])[:len(plots.WORST_COLOURS)]
    assert worst_loops(report["loops"], len(plots.WORST_COLOURS)) == expected
    md = (tmp_path / "report.md").read_text()
    table = md[md.index("Worst"):].split("\n\n")[1].splitlines()[2:]
    assert [row.split(" | ")[0].strip("| ") for row in table] == [lp["name"] for lp in expected]
    assert all(f"| {report['simulated'] / lp['samples']:.4g} |" in row for row, lp in zip(table, expected))
    for png in PLOTS:
        assert Image.open(tmp_path / png).size[1] <= 2000


def test_summary_bins_are_round_and_hold_a_slow_loops_last_sample():
    fast, slow = np.arange(0.0, 10.0, 0.1), np.arange(0.0, 10.0, 0.5)
    edges = plots.summary_edges(10.0, [(fast,), (slow,)])
    assert edges[1] == 1.0 and edges[-1] >= 10.0  # two samples of the slower loop: 1 s
    edges = np.arange(0.0, 10.01, 0.2)
    means = plots._binned(slow, slow * 2, edges)
    assert not np.isnan(means).any()
    assert means[1] == 0.0 and means[3] == 1.0  # 0.2–0.4 s and 0.6–0.8 s: no sample, the last one held
