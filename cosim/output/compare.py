"""``cosim report``: several finished runs side by side, as the paper's tables and figures.

From each run directory (written by ``cosim run``) it reads ``report.json`` for the numbers
and ``trace.mcap`` for the time series, and writes into one directory:

- ``tables.md``, ``runs.csv`` (one row per run and loop: Tables III–IV's columns) and
  ``summary.csv`` (one row per run, means over its loops: the shape of Table II);
- per run ``<name>_outputs.png`` (y and r of each loop, Figs. 7a, 8, 9),
  ``<name>_sampling_time.png`` (T_h, and D_h dashed for adaptive loops, Fig. 7b) and, when
  the trace holds the cross-layer state, ``<name>_delays.png`` (end-to-end delay of each
  loop's sensor and control flows against D_h).

Every input is read and every file built in a scratch directory before any file of ``out``
is replaced, so bad input or a failed plot leaves ``out`` as it was. The CSVs hold the
report's numbers unrounded; ``tables.md`` rounds them to 4 significant digits.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import CosimError
from cosim.output.plots import mark_events
from cosim.output.trace import LOOP_TOPIC

ADAPTATION_TOPIC = "/adaptation/loops"
MAX_POINTS = 5000  # per line: keeps a 180 s run's figures under a second each

RUNS_COLUMNS = ["run", "status", "loop", "tracking_error", "sampling_time", "delay_requirement", "delay", "loss",
                "utilization", "settle_time"]
SUMMARY_COLUMNS = ["run", "status", "loops", "tracking_error", "sampling_time", "delay", "utilization"]
HEADINGS = {
    "run": "run", "status": "status", "loop": "loop", "loops": "loops",
    "tracking_error": "tracking error", "sampling_time": "T [s]", "delay_requirement": "D [s]",
    "delay": "delay [s]", "loss": "loss", "utilization": "utilization", "settle_time": "settled at [s]",
}


@dataclass
class Run:
    """One run directory: its report and, once read, its trace."""

    path: Path
    report: dict[str, Any]
    name: str = ""
    loops: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # /loops/<loop>
    adaptation: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # /adaptation/loops by loop
    trace_note: str | None = None  # why there are no figures

    @property
    def adaptive(self) -> dict[str, dict[str, Any]]:
        return (self.report.get("adaptation") or {}).get("loops") or {}


def load_run(path: str | Path) -> Run:
    """Read ``report.json`` of a run directory; raises CosimError naming the file if it can't."""
    path = Path(path)
    where = path / "report.json"
    hint = "expected a run directory written by cosim run"
    if not path.is_dir():
        raise CosimError(f"{path}: not found or not a directory ({hint})")
    try:
        report = json.loads(where.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CosimError(f"{where}: not found ({hint})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CosimError(f"{where}: unreadable ({e})") from None
    except json.JSONDecodeError as e:
        raise CosimError(f"{where}: malformed JSON at line {e.lineno} column {e.colno} ({e.msg})") from None
    if not isinstance(report, dict) or not isinstance(report.get("loops"), list) or "experiment" not in report:
        raise CosimError(f"{where}: not a cosim run report (no 'experiment' and 'loops'; {hint})")
    return Run(path, report)


def _decode(data: bytes) -> dict[str, Any]:
    try:
        return json.loads(data)
    except json.JSONDecodeError:  # a non-finite float formatted with %r ('nan', 'inf')
        text = re.sub(rb"(?<![A-Za-z])(-?)inf\b", rb"\1Infinity", data.replace(b"nan", b"NaN"))
        return json.loads(text)


def read_trace(run: Run) -> None:
    """Fill ``run.loops`` and ``run.adaptation`` from ``trace.mcap`` (numeric fields only).

    A missing or unreadable trace is not an error: the run still has its table rows, and
    ``run.trace_note`` says why it has no figures.
    """
    from mcap.reader import make_reader

    path = run.path / "trace.mcap"
    if not path.is_file():
        run.trace_note = "no trace.mcap (trace.level: off?)"
        return
    names = [lp["name"] for lp in run.report["loops"]]
    topics = {LOOP_TOPIC.format(n): n for n in names}
    loops: dict[str, list[dict]] = {n: [] for n in names}
    adaptation: dict[str, list[dict]] = {}
    try:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=[*topics, ADAPTATION_TOPIC]):
                data = _decode(message.data)
                if channel.topic == ADAPTATION_TOPIC:
                    adaptation.setdefault(data.pop("loop"), []).append(data)
                else:
                    loops[topics[channel.topic]].append(data)
    except Exception as e:  # a truncated file from a killed run: figures are a bonus, the tables still stand
        run.trace_note = f"trace.mcap unreadable ({type(e).__name__}: {e})"
        return

    def columns(rows: list[dict]) -> dict[str, np.ndarray]:
        keys = [k for k, v in rows[0].items() if isinstance(v, (int, float))] if rows else []
        return {k: np.array([r[k] for r in rows], dtype=float) for k in keys}

    run.loops = {n: columns(rows) for n, rows in loops.items() if rows}
    run.adaptation = {n: columns(rows) for n, rows in adaptation.items() if rows}
    if not run.loops:
        run.trace_note = "trace.mcap holds no loop samples"


def name_runs(runs: list[Run]) -> None:
    """Name each run by its experiment; runs sharing one are told apart by directory name."""
    counts: dict[str, int] = {}
    for run in runs:
        counts[run.report["experiment"]] = counts.get(run.report["experiment"], 0) + 1
    taken: set[str] = set()
    for run in runs:
        name = str(run.report["experiment"])
        if counts[name] > 1:
            name = f"{name} ({run.path.resolve().name})"
        base, i = name, 2
        while name in taken:  # same experiment and same directory name under different parents
            name, i = f"{base} #{i}", i + 1
        taken.add(name)
        run.name = name


def file_stem(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "run"


def _mean(values: list[float | None]) -> float | None:
    xs = [x for x in values if x is not None]
    return float(np.mean(xs)) if xs else None


def tables(runs: list[Run]) -> dict[str, list[dict[str, Any]]]:
    """The rows of the ``runs`` and ``summary`` tables, with the reports' numbers as they are."""
    rows, summary = [], []
    for run in runs:
        rep = run.report
        utilization = (rep.get("network") or {}).get("utilization")
        adaptive = run.adaptive
        for lp in rep["loops"]:
            a = adaptive.get(lp["name"], {})
            rows.append({
                "run": run.name, "status": rep.get("status"), "loop": lp["name"],
                "tracking_error": lp.get("tracking_error"), "sampling_time": lp.get("sampling_time"),
                "delay_requirement": a.get("delay_requirement"), "delay": lp.get("delay"), "loss": lp.get("loss"),
                "utilization": utilization, "settle_time": a.get("settle_time"),
            })
        summary.append({
            "run": run.name, "status": rep.get("status"), "loops": len(rep["loops"]),
            **{k: _mean([lp.get(k) for lp in rep["loops"]]) for k in ("tracking_error", "sampling_time", "delay")},
            "utilization": utilization,
        })
    return {"summary": summary, "runs": rows}


def _cell(key: str, x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if key in ("loss", "utilization"):
        return format(x, ".2%" if key == "loss" else ".1%")
    if key == "settle_time":
        return format(x, ".1f")
    return format(x, ".4g") if isinstance(x, float) else str(x)


def markdown(rows: list[dict[str, Any]], columns: list[str]) -> str:
    text = [key in ("run", "status", "loop") for key in columns]
    lines = ["| " + " | ".join(HEADINGS[k] for k in columns) + " |",
             "|" + "|".join("---" if t else "---:" for t in text) + "|"]
    lines += ["| " + " | ".join(_cell(k, r[k]) for k in columns) + " |" for r in rows]
    return "\n".join(lines)


def tables_markdown(runs: list[Run], rows: dict[str, list[dict[str, Any]]]) -> str:
    lines = ["# Runs compared", "",
             "Means over each run's loops (the paper's Table II):", "", markdown(rows["summary"], SUMMARY_COLUMNS), "",
             "Per loop (Tables III–IV); D and the settle time for loops with adaptive sampling:", "",
             markdown(rows["runs"], RUNS_COLUMNS), "", "Run directories:", ""]
    lines += [f"- {run.name}: `{run.path}`" + (f" — no figures: {run.trace_note}" if run.trace_note else "") for run in runs]
    return "\n".join(lines) + "\n"


def _csv(rows: list[dict[str, Any]], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow(["" if r[k] is None else (repr(r[k]) if isinstance(r[k], float) else r[k]) for k in columns])
    return buf.getvalue()


def _thin(*arrays: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, ...]:
    step = max(1, math.ceil(len(arrays[0]) / max_points))
    return tuple(a[::step] for a in arrays)


def write_figures(run: Run, out: Path) -> list[Path]:
    """The run's figures into ``out``; returns the files written (none without a trace)."""
    if not run.loops:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stem = file_stem(run.name)
    names = [n for n in (lp["name"] for lp in run.report["loops"]) if n in run.loops]
    colors = {n: f"C{i % 10}" for i, n in enumerate(names)}
    events = run.report.get("events") or []  # the network's (network.events)
    written = []

    def save(fig, suffix: str) -> None:
        path = out / f"{stem}_{suffix}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    n = len(names)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.2 * n + 0.6), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], names):
        s = run.loops[name]
        t, r, y = _thin(s["t"], s["r"], s["y"])
        ax.plot(t, r, "k--", lw=0.8, label="reference r")
        ax.plot(t, y, lw=0.9, color=colors[name], label=f"{name} output y")
        ax.set_ylabel("y")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    mark_events(axes[:, 0], events)
    fig.suptitle(f"{run.name}: plant outputs and reference")
    save(fig, "outputs")

    fig, ax = plt.subplots(figsize=(9, 3.4))
    for name in names:
        t, T = _thin(run.loops[name]["t"], run.loops[name]["T"])
        ax.plot(t, T, lw=0.9, color=colors[name], drawstyle="steps-post", label=f"{name} T")
        a = run.adaptation.get(name)
        if a is not None and "D" in a:
            ta, D = _thin(a["t"], a["D"])
            ax.plot(ta, D, "--", lw=0.9, color=colors[name], drawstyle="steps-post", label=f"{name} D")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[s]")
    ax.set_title(f"{run.name}: sampling time" + (" T_h and delay requirement D_h" if run.adaptation else " T_h"))
    ax.legend(fontsize=8, ncol=2)
    mark_events([ax], events)
    save(fig, "sampling_time")

    delayed = [nm for nm in names if nm in run.adaptation and "delay_sensor" in run.adaptation[nm]]
    if delayed:
        m = len(delayed)
        fig, axes = plt.subplots(m, 1, figsize=(9, 2.2 * m + 0.6), sharex=True, squeeze=False)
        for ax, name in zip(axes[:, 0], delayed):
            a = run.adaptation[name]
            t, ds, dc, D = _thin(a["t"], a["delay_sensor"], a["delay_control"], a["D"])
            ax.plot(t, ds, lw=0.9, color=colors[name], label=f"{name} sensor flow")
            ax.plot(t, dc, ":", lw=1.1, color=colors[name], label=f"{name} control flow")
            ax.plot(t, D, "k--", lw=0.8, drawstyle="steps-post", label="D_h")
            ax.set_ylabel("delay [s]")
            ax.legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("time [s]")
        mark_events(axes[:, 0], events)
        fig.suptitle(f"{run.name}: end-to-end delay of each loop's flows")
        save(fig, "delays")
    return written


@dataclass
class PaperReport:
    markdown: str
    files: list[Path]
    runs: list[Run]


def paper_report(run_dirs: list[str | Path], out: str | Path = "paper_report") -> PaperReport:
    """Tables and figures of ``run_dirs`` into ``out``. Bad input raises CosimError before
    ``out`` is touched; files of ``out`` other than the ones written here stay as they are."""
    if not run_dirs:
        raise CosimError("no run directory given")
    runs = [load_run(p) for p in run_dirs]  # every report first: one bad directory, nothing written
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CosimError(f"--out {out}: exists and is not a directory")
    name_runs(runs)
    for run in runs:
        read_trace(run)
    rows = tables(runs)
    text = tables_markdown(runs, rows)
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        (work / "tables.md").write_text(text, encoding="utf-8")
        (work / "summary.csv").write_text(_csv(rows["summary"], SUMMARY_COLUMNS), encoding="utf-8")
        (work / "runs.csv").write_text(_csv(rows["runs"], RUNS_COLUMNS), encoding="utf-8")
        for run in runs:
            write_figures(run, work)
        made = sorted(p.name for p in work.iterdir())
        out.mkdir(exist_ok=True)
        for name in made:  # each file replaced whole, and only once all of them exist
            os.replace(work / name, out / name)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return PaperReport(text, [out / name for name in made], runs)
