"""``cosim sweep``: one experiment over a grid of overrides and seeds, each variant in its
own process, with one table and one plot of them all.

A sweep file names a ``base`` experiment and what to vary by the ``--set`` dotted paths:

```yaml
name: period_sweep                 # optional (default: the file's stem)
base: ../single_hop_fixed.yaml     # relative to this file
set: {duration: 30, trace.level: "off"}            # optional: applied to every variant
grid: {loops.0.sampling.period: [0.01, 0.02]}      # cartesian product ...
variants: [{network.delay: 0.0}, {network.delay: 0.01}]   # ... crossed with this list
seeds: [1, 2, 3]                   # optional: crossed with the rest
plot: {x: loops.0.sampling.period, y: tracking_error}
```

Every variant is validated by :func:`cosim.scenario.loading.load_experiment` before anything
runs. Each runs :func:`cosim.run.run_experiment` into ``OUT/vNNN-<overrides>/`` and leaves
``variant.json`` (its overrides, the resolved experiment, status, error, wall time) beside
the run's files; a variant whose directory holds a completed run of the same resolved
experiment is skipped, so an interrupted sweep resumes where it stopped. Variants run on a
local process pool or on a Dask ``distributed`` cluster (whose workers must see ``OUT`` at
the same path). At the end ``sweep.csv``, ``sweep.md`` (one row per variant and loop) and
``sweep.png`` are written, each replaced whole.

SIGINT (Ctrl-C) and SIGTERM alike cancel the variants not started, stop the running ones
between two grants (each directory a whole run saying ``interrupted``), await them and
write the table: :attr:`SweepResult.interrupted`, exit code 130 from ``cosim sweep``.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cosim.errors import ConfigError, CosimError
from cosim.scenario.locations import yaml_line

METRICS = ("tracking_error", "sampling_time", "delay", "loss", "utilization")
VARIANT_FILE = "variant.json"
TABLE_COLUMNS_HEAD = ["variant"]
TABLE_COLUMNS_TAIL = ["seed", "status", "error", "loop", *METRICS, "wall_time"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Plot(_Strict):
    x: str
    y: Literal[METRICS] = "tracking_error"


Overrides = dict[Annotated[str, Field(min_length=1)], Any]


class SweepFile(_Strict):
    base: str
    name: Annotated[str, Field(min_length=1)] | None = None
    set: Overrides = Field(default_factory=dict)
    grid: dict[Annotated[str, Field(min_length=1)], Annotated[list[Any], Field(min_length=1)]] | None = None
    variants: Annotated[list[Annotated[Overrides, Field(min_length=1)]], Field(min_length=1)] | None = None
    seeds: Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=1)] | None = None
    plot: Plot | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "SweepFile":
        if self.grid is None and self.variants is None and self.seeds is None:
            raise ValueError("nothing to sweep: give grid, variants and/or seeds")
        swept = self.swept_keys()
        if self.seeds is not None and ("seed" in (self.grid or {}) or any("seed" in v for v in self.variants or ())):
            raise ValueError("the seed is swept by seeds: and by grid/variants at once; keep one")
        if self.seeds is not None and len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: repeated seed in {self.seeds}")
        overlap = set(self.grid or ()) & {k for v in self.variants or () for k in v}
        if overlap:
            raise ValueError(f"{sorted(overlap)[0]!r} is swept by both grid and variants; keep one")
        fixed = set(self.set) & set(swept)
        if fixed:
            raise ValueError(f"set.{sorted(fixed)[0]} is also swept; remove it from set")
        if self.plot is not None and self.plot.x not in swept:
            raise ValueError(f"plot.x {self.plot.x!r} is not swept (expected one of: {', '.join(swept)})")
        return self

    def swept_keys(self) -> list[str]:
        """The varied paths, in file order: grid, then variants, then ``seed``."""
        keys = list(self.grid or ())
        for v in self.variants or ():
            keys += [k for k in v if k not in keys]
        if self.seeds is not None and "seed" not in keys:
            keys.append("seed")
        return keys


@dataclass
class Variant:
    index: int
    name: str  # its directory under OUT
    swept: dict[str, Any]  # the varied paths and their values
    overrides: list[str]  # PATH=VALUE, `set` then `swept`: what load_experiment applies
    experiment: dict[str, Any]  # the resolved experiment (model_dump(mode="json"))


@dataclass
class Sweep:
    path: Path
    name: str
    base: Path
    spec: SweepFile
    variants: list[Variant]
    plot_x: str | None
    plot_y: str


@dataclass
class SweepResult:
    out: Path
    sweep: Sweep
    records: list[dict[str, Any]]  # per variant: variant.json's content plus `skipped`
    files: list[Path] = field(default_factory=list)
    interrupted: bool = False

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.records)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] not in ("completed", "not run")]


# ---------------------------------------------------------------- the sweep file


def value_text(value: Any) -> str:
    """VALUE of a ``PATH=VALUE`` override that YAML reads back as ``value`` (one line)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip()
    return text.removesuffix("...").strip()  # a scalar's document end marker


def _describe(error: ValidationError, filename: str, root: yaml.Node | None) -> str:
    err = sorted(error.errors(), key=lambda e: e["type"] != "extra_forbidden")[0]
    loc = tuple(p for p in err["loc"] if p != "[key]")
    field = ".".join(str(p) for p in loc) or "(top level)"
    kind = err["type"]
    if kind == "extra_forbidden":
        field = ".".join(str(p) for p in loc[:-1]) or "(top level)"
        text = f"unknown key {str(loc[-1])!r} (expected one of: {', '.join(SweepFile.model_fields)})"
    elif kind == "missing":
        text = "missing required field"
    elif kind == "too_short":
        text = "expected a non-empty list or mapping"
    elif kind == "literal_error":
        text = f"expected one of {', '.join(METRICS)}, got {err.get('input')!r}"
    elif kind == "value_error":
        text = err["msg"].removeprefix("Value error, ")
    else:
        text = f"{err['msg'][0].lower()}{err['msg'][1:]}, got {str(err.get('input'))[:60]!r}"
    line = yaml_line(root, loc)
    return f"{filename}{f':{line}' if line else ''}: {field}: {text}"


def load_sweep(path: str | Path, force: bool = False) -> Sweep:
    """Read and check a sweep file and every variant's experiment; raises ConfigError.
    ``force``: skip the resource budget (:mod:`cosim.scenario.budget`), as ``cosim run --force``."""
    from cosim.scenario.loading import load_experiment

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        raw = yaml.safe_load(text)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read: {e}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{where}: invalid YAML: {getattr(e, 'problem', None) or str(e).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping with base, grid/variants/seeds at the top level")
    try:
        spec = SweepFile.model_validate(raw)
    except ValidationError as e:
        raise ConfigError(_describe(e, str(path), root)) from None
    base = (path.parent / spec.base).resolve()
    if not base.is_file():
        raise ConfigError(f"{path}:{yaml_line(root, ('base',))}: base: experiment file {str(base)!r} not found "
                          f"(expected a path relative to the sweep file)")

    points = [dict(zip(spec.grid, combo)) for combo in itertools.product(*spec.grid.values())] if spec.grid else [{}]
    combos = [g | v for g in points for v in (spec.variants or [{}])]
    if spec.seeds is not None:
        combos = [c | {"seed": s} for c in combos for s in spec.seeds]
    width = max(3, len(str(len(combos) - 1)))
    try:
        base_raw = yaml.safe_load(base.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        base_raw = None  # load_experiment below names the problem

    def items(pairs: dict[str, Any]) -> list[str]:
        return [f"{p}={value_text(v)}" for k, v in pairs.items() for p in _expand(base_raw, k, path)]

    fixed = items(spec.set)
    variants: list[Variant] = []
    seen: dict[str, str] = {}
    for i, swept in enumerate(combos):
        ordered = dict(sorted(swept.items(), key=lambda kv: kv[0] != "seed"))  # seed first in the name
        pairs = [f"{k}={value_text(v)}" for k, v in ordered.items()]
        name = _dir_name(i, width, pairs)
        overrides = fixed + items(swept)
        try:
            experiment, _ = load_experiment(base, overrides, force=force)
        except ConfigError as e:
            msg = str(e).removeprefix("--set ")
            # the sweep file's line of the swept value the message is about
            j = i // len(spec.seeds or [0]) % len(spec.variants or [{}])
            locs = [("variants", j, k) if k in (spec.variants or [{}])[j] else ("grid", k) for k in swept if k != "seed"]
            hit = [loc for loc in locs if any(msg.startswith(p) for p in _expand(base_raw, loc[-1], path))]
            line = yaml_line(root, hit[0]) if hit else None
            raise ConfigError(f"{path}{f':{line}' if line else ''}: variant {name}: {msg}") from None
        resolved = experiment.model_dump(mode="json")
        key = json.dumps(resolved, sort_keys=True)
        if key in seen:
            raise ConfigError(f"{path}: variant {name} runs the same experiment as {seen[key]} (expected distinct variants)")
        seen[key] = name
        variants.append(Variant(i, name, swept, overrides, resolved))

    keys = spec.swept_keys()
    plot_x = spec.plot.x if spec.plot is not None else next((k for k in keys if k != "seed"), keys[0])
    plot_y = spec.plot.y if spec.plot is not None else "tracking_error"
    return Sweep(path, spec.name or path.stem, base, spec, variants, plot_x, plot_y)


def _expand(raw: Any, key: str, sweep_path: Path) -> list[str]:
    """``loops.*.sampling.period`` -> one path per loop of the base experiment."""
    if "*" not in key.split("."):
        return [key]
    paths = [[]]
    for part in key.split("."):
        if part != "*":
            paths = [p + [part] for p in paths]
            continue
        grown = []
        for p in paths:
            node = raw
            for k in p:
                node = node[int(k)] if isinstance(node, list) and k.isdigit() and int(k) < len(node) else (
                    node.get(k) if isinstance(node, dict) else None)
            if not isinstance(node, (list, dict)) or not node:
                raise ConfigError(f"{sweep_path}: {key}: '*' expects a list or mapping at {'.'.join(p) or '(top level)'} "
                                  f"of the base experiment")
            grown += [p + [str(i)] for i in (range(len(node)) if isinstance(node, list) else node)]
        paths = grown
    return [".".join(p) for p in paths]


def _dir_name(index: int, width: int, pairs: list[str], limit: int = 100) -> str:
    """``v003-seed=2-loops.0.sampling.period=0.01``: the index keeps names unique once cut."""
    tail = re.sub(r"[^A-Za-z0-9._=+-]+", "_", "-".join(pairs).replace("*", "all")).strip("_")
    name = f"v{index:0{width}d}" + (f"-{tail}" if tail else "")
    return name[:limit].rstrip("-_.")


# ---------------------------------------------------------------- one variant (in a worker)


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


def _clear_variant_dir(out: Path) -> None:
    """Remove an earlier (stale or failed) run of this variant, and nothing else."""
    from cosim.run import RUN_FILES

    if not out.exists():
        return
    foreign = [p.name for p in out.iterdir() if p.name not in RUN_FILES | {VARIANT_FILE}]
    if foreign:
        raise CosimError(f"{out}: holds files that are not a sweep variant's (e.g. {foreign[0]!r}); move them away")
    shutil.rmtree(out)


def run_variant(task: dict[str, Any]) -> dict[str, Any]:
    """Run one variant into ``task["dir"]``; return what ``variant.json`` says of it.

    Top level and on plain dicts so that a process pool and Dask can pickle it. Never
    raises for a failed run: its status and one-line error are in the returned record.
    """
    from cosim.scenario.loading import load_experiment
    from cosim.run import run_experiment

    global _running
    out = Path(task["dir"])
    start = time.perf_counter()
    status, error = "failed", None
    _running += 1
    try:
        _clear_variant_dir(out)
        experiment, _ = load_experiment(task["base"], task["overrides"], force=task.get("force", False))
        report = run_experiment(experiment, out, source_text=Path(task["base"]).read_text(encoding="utf-8"),
                                progress=False)
        status, error = report["status"], report["error"]
    except KeyboardInterrupt:
        status, error = "interrupted", "interrupted by the user"
    except CosimError as e:
        error = str(e)
    except Exception as e:  # an FMU or library bug: recorded, the sweep goes on
        error = f"{type(e).__name__}: {e}".splitlines()[0]
    finally:
        _running -= 1
    record = {**task["record"], "status": status, "error": error, "wall_time": round(time.perf_counter() - start, 3)}
    out.mkdir(parents=True, exist_ok=True)
    _write_json(out / VARIANT_FILE, record)
    return record


_running = 0  # variants running in this process (the orphan watch of a pool worker reads it)


def _worker_init(parent: int) -> None:
    """A local pool worker: out of the terminal's reach, under its parent's orders.

    Its own process group: a terminal's Ctrl-C, or a SIGTERM to the sweep's group, reaches
    only the parent, which stops the running variants by SIGINT and awaits them
    (:func:`_run_local`). SIGINT is ignored but while ``cosim.run.simulate`` runs (which
    installs its own handler: the simulation stops between two grants, the run is written
    whole); SIGTERM keeps its default, by which the pool ends a broken pool's workers.
    Should the parent die without ending the pool (SIGKILL), the worker stops its variant
    the same way and exits: no orphans.
    """
    import threading

    try:
        os.setpgid(0, 0)
    except OSError:
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), name="cosim-watch-parent", daemon=True).start()


def _watch_parent(parent: int, every: float = 0.5) -> None:
    while True:
        time.sleep(every)
        if os.getppid() == parent:
            continue
        if not _running:
            os._exit(1)
        os.kill(os.getpid(), signal.SIGINT)  # taken once the simulation runs; until then, again


# ---------------------------------------------------------------- the whole sweep


def _done(out: Path, variant: Variant) -> dict[str, Any] | None:
    """The record of a completed earlier run of exactly this variant, else None."""
    try:
        record = json.loads((out / VARIANT_FILE).read_text(encoding="utf-8"))
        report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    same = record.get("overrides") == variant.overrides and record.get("experiment") == variant.experiment
    return record if same and record.get("status") == "completed" and report.get("status") == "completed" else None


def run_sweep(path: str | Path, out: str | Path | None = None, workers: int | None = None, scheduler: str | None = None,
              progress: bool = True, force: bool = False) -> SweepResult:
    """Run every variant not already done, then write the table and the plot.

    ``scheduler``: the address of a Dask ``distributed`` scheduler (e.g.
    ``tcp://127.0.0.1:8786``) instead of a local pool of ``workers`` processes.
    """
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers {workers}: expected a number of processes >= 1")
    if workers is not None and scheduler is not None:
        raise ConfigError("--workers and --scheduler: give one (the cluster has its own workers)")
    sweep = load_sweep(path, force)
    out = Path(out) if out is not None else Path("sweeps") / sweep.name
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: exists and is not a directory")
    client = _connect(scheduler) if scheduler is not None else None  # before anything is written
    try:
        # SIGTERM (kill, a batch system, a container's stop) is Ctrl-C: the same clean stop
        previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        return _sweep(sweep, out, workers, client, progress, force)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if client is not None:
            client.close()


def _connect(address: str):
    try:
        from distributed import Client
    except ImportError:
        raise CosimError("--scheduler: needs Dask distributed (pip install 'ncs-cosim[dask]')") from None
    try:
        return Client(address, timeout="5s")
    except Exception as e:
        raise CosimError(f"--scheduler {address}: cannot connect ({type(e).__name__}: {e})".splitlines()[0]) from None


def _sweep(sweep: Sweep, out: Path, workers: int | None, client, progress: bool, force: bool = False) -> SweepResult:
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()

    records: dict[int, dict[str, Any]] = {}
    tasks = []
    for v in sweep.variants:
        earlier = _done(out / v.name, v)
        if earlier is not None:
            records[v.index] = {**earlier, "skipped": True}
        else:
            record = {"index": v.index, "name": v.name, "swept": v.swept, "overrides": v.overrides, "experiment": v.experiment}
            tasks.append({"base": str(sweep.base), "overrides": v.overrides, "dir": str(out / v.name), "record": record,
                          "force": force})

    log = _Progress(len(sweep.variants), len(records), progress)
    interrupted = False
    try:
        if tasks:
            if client is not None:
                interrupted = _run_dask(tasks, records, log, client)
            else:
                interrupted = _run_local(tasks, records, log, workers or os.cpu_count() or 1)
    finally:
        log.close()
    for v in sweep.variants:  # never started: cancelled by Ctrl-C
        records.setdefault(v.index, {"index": v.index, "name": v.name, "swept": v.swept, "overrides": v.overrides,
                                     "experiment": v.experiment, "status": "not run", "error": None, "wall_time": None})
    result = SweepResult(out, sweep, [records[v.index] for v in sweep.variants], interrupted=interrupted)
    result.files = write_outputs(result)
    return result


class _Progress:
    """A tqdm bar over the variants on a terminal; one line per variant in a log."""

    def __init__(self, total: int, skipped: int, enabled: bool):
        self.enabled = enabled
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=skipped, unit="variant", file=sys.stderr, leave=False)
        if enabled and skipped:
            self.write(f"cosim: {skipped} of {total} variants already done, skipped")

    def write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        elif self.enabled:
            print(text, file=sys.stderr, flush=True)

    def done(self, record: dict[str, Any]) -> None:
        if record["status"] != "completed" or self.bar is None:
            extra = f": {record['error']}" if record.get("error") else ""
            self.write(f"cosim: {record['name']}: {record['status']} in {record['wall_time'] or 0:.1f} s{extra}")
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _lost(task: dict[str, Any], e: BaseException) -> dict[str, Any]:
    """The record of a variant whose worker itself failed (died, or the cluster lost it)."""
    return {**task["record"], "status": "failed", "error": f"worker failed: {type(e).__name__}: {e}".splitlines()[0],
            "wall_time": None}


def _collect(task: dict[str, Any], fut, records: list, log) -> None:
    """A finished future's record into its place in the table (a lost worker as a failure)."""
    try:
        record = fut.result()
    except Exception as e:
        record = _lost(task, e)
    records[task["record"]["index"]] = record
    log.done(record)


def _run_local(tasks, records, log, workers: int) -> bool:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    workers = min(workers, len(tasks))
    # spawn: a fresh interpreter per worker, whatever threads the parent has (tqdm, FMUs)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    queue = list(reversed(tasks))
    running: dict[Any, dict[str, Any]] = {}

    def collect(fut) -> None:
        _collect(running.pop(fut), fut, records, log)

    # SIGINT and SIGTERM only note the stop, which the loop below acts on between two steps of
    # its bookkeeping: a KeyboardInterrupt raised anywhere could lose a variant submitted or
    # finished in that instant (it would run, or have run, while the table says "not run").
    # A second one raises: stop waiting for the running variants.
    stop: list[int] = []

    def on_signal(signum, frame) -> None:
        stop.append(signum)
        if len(stop) > 1:
            raise KeyboardInterrupt

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread: Ctrl-C stays a KeyboardInterrupt
            pass
    try:
        try:
            while (queue or running) and not stop:
                # no more in the pool than it runs: the executor would start whatever it holds
                while queue and len(running) < workers and not stop:
                    task = queue.pop()
                    running[pool.submit(run_variant, task)] = task
                done, _ = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    collect(fut)
        except KeyboardInterrupt:
            stop.append(signal.SIGINT)
        if not stop:
            pool.shutdown()
            return False
        log.write("cosim: interrupted; stopping the running variants, starting no more")
        patient = True
        try:
            while running:
                # again until they end: a worker still loading its FMUs ignores it (cosim.run.simulate takes
                # SIGINT only while it runs); the workers are in their own process groups (_worker_init)
                for proc in list(getattr(pool, "_processes", {}).values()):
                    try:
                        os.kill(proc.pid, signal.SIGINT)
                    except OSError:
                        pass
                done, _ = wait(running, timeout=0.5)
                for fut in done:
                    collect(fut)
        except KeyboardInterrupt:  # a second Ctrl-C: stop waiting; each run still writes its directory whole
            patient = False
        # the idle workers exit at once; without a second Ctrl-C no worker outlives the sweep
        pool.shutdown(wait=patient, cancel_futures=True)
        return True
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run_dask(tasks, records, log, client) -> bool:
    from distributed import as_completed

    futures = {}
    for t in tasks:
        fut = client.submit(run_variant, t, pure=False, key=f"cosim-sweep-{t['record']['name']}-{os.getpid()}-{time.time_ns()}")
        futures[fut.key] = (fut, t)
    try:
        for fut in as_completed([f for f, _ in futures.values()]):
            _collect(futures[fut.key][1], fut, records, log)
        return False
    except KeyboardInterrupt:
        log.write("cosim: interrupted; cancelling the variants not finished (a running one finishes on its worker)")
        client.cancel([f for f, _ in futures.values() if not f.done()])
        return True


# ---------------------------------------------------------------- table and plot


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
    _atomic_text(files[1], "\n".join(md) + "\n")
    png = result.out / "sweep.png"
    if plot_sweep(result, png):
        files.append(png)
    else:
        png.unlink(missing_ok=True)  # a figure of an earlier sweep would mislead
    return files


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
