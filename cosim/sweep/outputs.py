"""A sweep's files, each replaced whole: ``variant.json`` beside each run, and at the end
``sweep.csv``, ``sweep.md`` (one row per variant and loop) and ``sweep.png``."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from cosim.sweep.spec import METRICS, TABLE_COLUMNS_HEAD, TABLE_COLUMNS_TAIL, SweepResult


def _mkstemp(path: Path, suffix: str = "") -> tuple[int, str]:
    """A temporary file beside ``path`` to be renamed over it, with the permissions a plain
    ``open`` would give (mkstemp's are 0600: a shared sweep directory would hide its table)."""
    from cosim.run import umask

    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.fchmod(fd, 0o666 & ~umask())
    return fd, tmp


def _write_json(path: Path, data: Any) -> None:
    fd, tmp = _mkstemp(path)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def table_rows(result: SweepResult) -> tuple[list[str], list[dict[str, Any]]]:
    """One row per variant and loop (one row without a loop when there is no report)."""
    params = [k for k in result.sweep.spec.swept_keys() if k != "seed"]
    columns = TABLE_COLUMNS_HEAD + params + TABLE_COLUMNS_TAIL
    rows = []
    for record in result.records:
        head = {"variant": record["name"], **{k: record["swept"].get(k) for k in params},
                "seed": record["experiment"]["seed"], "status": record["status"], "error": record.get("error"),
                "wall_time": record.get("wall_time")}
        report = _report(result.out / record["name"]) if record["status"] != "not run" else None
        if not report or not report.get("loops"):
            rows.append({**head, "loop": None})
            continue
        for lp in report["loops"]:
            rows.append({**head, "loop": lp["name"], **{m: lp.get(m) for m in METRICS[:-1]},
                         "utilization": report["network"].get("utilization")})
    return columns, rows


def _report(run_dir: Path) -> dict[str, Any] | None:
    try:
        return json.loads((run_dir / "report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _cell(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return format(x, ".4g")
    text = x if isinstance(x, str) else json.dumps(x)
    return text.replace("|", "\\|").replace("\n", " ")


def _atomic_text(path: Path, text: str) -> None:
    fd, tmp = _mkstemp(path)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_outputs(result: SweepResult) -> list[Path]:
    columns, rows = table_rows(result)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if r.get(k) is None else (json.dumps(r[k]) if isinstance(r[k], (list, dict)) else r[k]))
                         for k in columns})
    files = [result.out / "sweep.csv", result.out / "sweep.md"]
    _atomic_text(files[0], buf.getvalue())
    s = result.sweep
    counts = ", ".join(f"{n} {st}" for st in ("completed", "failed", "interrupted", "not run") if (n := result.count(st)))
    md = [f"# Sweep {s.name}", "", f"Base `{s.base.name}`, {len(s.variants)} variants ({counts}).", "",
          "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    md += ["| " + " | ".join(_cell(r.get(k)) for k in columns) + " |" for r in rows]
    png = result.out / "sweep.png"
    if plot_sweep(result, png):
        files.append(png)
        result.no_plot = None
    else:
        png.unlink(missing_ok=True)  # a figure of an earlier sweep would mislead
        result.no_plot = why_no_plot(result)
        md += ["", f"No sweep.png: {result.no_plot}."]
    _atomic_text(files[1], "\n".join(md) + "\n")
    return files


def why_no_plot(result: SweepResult) -> str:
    """Why :func:`plot_sweep` had nothing to plot: no variant completed, or none has the
    metric (with the reason its reports give, e.g. runs shorter than the metrics window)."""
    y_key = result.sweep.plot_y
    done = [r for r in result.records if r["status"] == "completed"]
    if not done:
        return "no variant completed"
    reasons: dict[str, int] = {}
    for record in done:
        report = _report(result.out / record["name"]) or {}
        for lp in report.get("loops", []):
            why = (lp.get("missing") or {}).get(y_key)
            if why:
                reasons[why] = reasons.get(why, 0) + 1
    label = y_key.replace("_", " ")
    if not reasons:
        return f"no completed variant has a {label}"
    return f"no completed variant has a {label}: {max(reasons, key=reasons.get)}"


def _mean_metric(result: SweepResult, record: dict[str, Any], metric: str) -> float | None:
    report = _report(result.out / record["name"]) if record["status"] == "completed" else None
    if report is None:
        return None
    if metric == "utilization":
        return report["network"].get("utilization")
    values = [lp.get(metric) for lp in report["loops"] if lp.get(metric) is not None]
    return math.fsum(values) / len(values) if values else None


def plot_sweep(result: SweepResult, png: Path) -> bool:
    """The metric (mean over loops) against ``plot.x``: a line per combination of the other
    swept paths, the mean over seeds with a min–max band. False when there is nothing to plot."""
    s = result.sweep
    x_key, y_key = s.plot_x, s.plot_y
    others = [k for k in s.spec.swept_keys() if k not in (x_key, "seed")]
    groups: dict[str, dict[str, list[float]]] = {}
    xs: dict[str, Any] = {}
    for record in result.records:
        y = _mean_metric(result, record, y_key)
        if y is None:
            continue
        xv = record["experiment"]["seed"] if x_key == "seed" else record["swept"].get(x_key)
        label = ", ".join(f"{k}={_cell(record['swept'].get(k))}" for k in others)
        xk = json.dumps(xv, sort_keys=True)
        xs[xk] = xv
        groups.setdefault(label, {}).setdefault(xk, []).append(y)
    if not groups:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs.values())
    order = sorted(xs, key=lambda k: xs[k]) if numeric else list(xs)
    pos = {k: (xs[k] if numeric else i) for i, k in enumerate(order)}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    banded = False
    for label, by_x in groups.items():
        keys = [k for k in order if k in by_x]
        px = [pos[k] for k in keys]
        ax.plot(px, [math.fsum(by_x[k]) / len(by_x[k]) for k in keys], marker="o", label=label or None)
        if any(len(by_x[k]) > 1 for k in keys):
            banded = True
            ax.fill_between(px, [min(by_x[k]) for k in keys], [max(by_x[k]) for k in keys], alpha=0.2)
    if not numeric:
        ax.set_xticks(range(len(order)), [_cell(xs[k]) for k in order])
    ax.set_xlabel(x_key)
    ax.set_ylabel(f"{y_key} (mean over loops)" if y_key != "utilization" else y_key)
    seeds = len(s.spec.seeds or ())
    ax.set_title(f"{s.name}" + (f": mean over {seeds} seeds, band min–max" if banded and seeds > 1 else ""))
    if len(groups) > 1:
        ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fd, tmp = _mkstemp(png, suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=120)
        os.replace(tmp, png)
    finally:
        plt.close(fig)
        Path(tmp).unlink(missing_ok=True)
    return True
