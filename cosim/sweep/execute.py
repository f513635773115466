"""Running a sweep's variants: each in its own process (a local pool, or a Dask cluster of
one-thread workers), resumed where a completed run of the same resolved experiment, ncs-cosim
version and FMU files exists, Ctrl-C and SIGTERM stopping them all between two grants."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError, CosimError
from cosim.sweep.outputs import _write_json, write_outputs
from cosim.sweep.spec import VARIANT_FILE, Sweep, SweepResult, Variant, load_sweep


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
    raises for a failed run: its status and one-line error are in the returned record. One
    at a time in a process, whatever threads call it (see :func:`_one_thread_per_process`).
    """
    with _one_variant:
        return _run_variant(task)


def _run_variant(task: dict[str, Any]) -> dict[str, Any]:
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
                                progress=False, plots=task.get("plots", True))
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


_running = 0  # variants running in this process (a pool worker's watch reads it)
_one_variant = threading.Lock()


def _worker_init(parent: int, stop) -> None:
    """A local pool worker: out of the terminal's reach, under its parent's orders.

    Its own process group: a terminal's Ctrl-C, or a SIGTERM to the sweep's group, reaches
    only the parent, which sets ``stop`` (a ``multiprocessing`` Event) and awaits the
    running variants (:func:`_run_local`). SIGINT is ignored but while ``cosim.run.simulate``
    runs (which installs its own handler: the simulation stops between two grants, the run
    is written whole); SIGTERM keeps its default, by which the pool ends a broken pool's
    workers. Once ``stop`` is set, or should the parent die without ending the pool
    (SIGKILL), the worker stops its variant by SIGINT to itself; an orphan then exits.
    """
    try:
        os.setpgid(0, 0)
    except OSError:
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch, args=(parent, stop), name="cosim-watch", daemon=True).start()


def _watch(parent: int, stop, every: float = 0.5) -> None:
    """Once the sweep stops or the parent is gone: SIGINT to this process while a variant
    runs, again until the simulation takes it; an orphan exits once idle."""
    while not stop.wait(every) and os.getppid() == parent:
        pass
    while True:
        orphan = os.getppid() != parent
        if not _running and orphan:
            os._exit(1)
        if _running:
            os.kill(os.getpid(), signal.SIGINT)  # taken once the simulation runs; until then, again
        time.sleep(every / 2)


# ---------------------------------------------------------------- the whole sweep


def project_version() -> str:
    """ncs-cosim's version, as ``report.json``'s ``versions`` give it."""
    from cosim.output import trace

    return trace.package_versions()["ncs-cosim"]


def _fmu_hashes(experiment: dict[str, Any], known: dict[str, str | None]) -> dict[str, str | None]:
    """The sha256 of every FMU file a variant loads, by what names it: a third-party FMU's
    path as the experiment gives it, ``built-in FMI N`` for the project's own (built from its
    sources as the run would: cached, so once). None where it cannot be read or built: the
    run then says why. ``known``: the digests of this sweep so far (variants share files)."""
    from cosim.fmu.models import BUILTIN_MODELS

    names = {}
    for loop in experiment["loops"]:
        for role in ("plant", "controller"):
            ep = loop[role]
            names[f"built-in FMI {ep['fmi']}" if ep["fmu"] in BUILTIN_MODELS else ep["fmu"]] = ep
    for name, ep in names.items():
        if name not in known:
            known[name] = _sha256(ep, ep["fmu"] in BUILTIN_MODELS)
    return {name: known[name] for name in sorted(names)}


def _sha256(endpoint: dict[str, Any], builtin: bool) -> str | None:
    import hashlib

    try:
        if builtin:
            from fmus import FMUBuildError, build_fmu

            try:
                path = build_fmu(endpoint["fmi"])
            except FMUBuildError:
                return None
        else:
            path = Path(endpoint["fmu"]).expanduser()
        h = hashlib.sha256()
        with open(path, "rb") as f:
            while chunk := f.read(1 << 20):
                h.update(chunk)
        return h.hexdigest()
    except OSError:
        return None


def _done(out: Path, variant: Variant, key: dict[str, Any]) -> tuple[dict[str, Any] | None, str | None]:
    """(the record of a completed earlier run of exactly this variant, None), else (None,
    why a completed run does not count: what changed since it ran; None if there is none).

    Exactly: the same resolved experiment, ncs-cosim version and FMU files (by content)."""
    try:
        record = json.loads((out / VARIANT_FILE).read_text(encoding="utf-8"))
        report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None, None
    if record.get("status") != "completed" or report.get("status") != "completed":
        return None, None
    if record.get("overrides") != variant.overrides or record.get("experiment") != variant.experiment:
        return None, "the experiment changed"
    if record.get("version") != key["version"]:
        return None, f"ncs-cosim {record.get('version') or '(version not recorded)'} -> {key['version']}"
    before = record.get("fmus") or {}
    for name, digest in key["fmus"].items():
        if digest is None:
            return None, f"FMU {name} cannot be read"
        if before.get(name) != digest:
            return None, f"FMU {name} {'changed' if name in before else 'not recorded'}"
    return record, None


def run_sweep(path: str | Path, out: str | Path | None = None, workers: int | None = None, scheduler: str | None = None,
              progress: bool = True, force: bool = False, plots: bool = True) -> SweepResult:
    """Run every variant not already done, then write the table and the plot (``plots``:
    each variant's figures too).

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
        return _sweep(sweep, out, workers, client, progress, force, plots)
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
        client = Client(address, timeout="5s")
    except Exception as e:
        raise CosimError(f"--scheduler {address}: cannot connect ({type(e).__name__}: {e})".splitlines()[0]) from None
    try:
        _one_thread_per_process(client, address)
    except BaseException:
        client.close()
        raise
    return client


def _one_thread_per_process(client, address: str) -> None:
    """Refuse a cluster that would run two variants at once in one process.

    Loading an FMU changes its process's working directory (fmpy) and locale (some
    exporters' setlocale), and ns-3 has one simulator per process: variants are processes,
    never threads. Refusing, with the fix, beats running the variants one at a time behind
    a lock on a worker whose other threads then idle while the rest of the cluster waits
    (a worker that joins later is still held to one variant at a time: :func:`run_variant`).
    """
    try:
        where = client.run(_process)  # {worker: (host, pid)}: workers of one process share it
        threads = client.nthreads()
    except Exception as e:
        raise CosimError(f"--scheduler {address}: cannot query its workers ({type(e).__name__}: {e})".splitlines()[0]) from None
    processes: dict[tuple, list[str]] = {}
    for worker, proc in sorted(where.items()):
        processes.setdefault(tuple(proc), []).append(worker)
    for workers in processes.values():
        n = sum(threads.get(w, 1) for w in workers)
        if n > 1:
            raise ConfigError(f"--scheduler {address}: worker{'s' if len(workers) > 1 else ''} {', '.join(workers)} "
                              f"run{'' if len(workers) > 1 else 's'} {n} threads in one process, where variants must run "
                              f"one at a time; start the workers with one thread each: dask worker {address} --nthreads 1")


def _process() -> tuple[str, int]:
    import socket

    return socket.gethostname(), os.getpid()


def _sweep(sweep: Sweep, out: Path, workers: int | None, client, progress: bool, force: bool = False,
           plots: bool = True) -> SweepResult:
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()

    records: dict[int, dict[str, Any]] = {}
    tasks = []
    again: dict[int, str] = {}  # variants whose completed run no longer counts: what changed
    version, digests = project_version(), {}
    for v in sweep.variants:
        key = {"version": version, "fmus": _fmu_hashes(v.experiment, digests)}
        earlier, changed = _done(out / v.name, v, key)
        if earlier is not None:
            records[v.index] = {**earlier, "skipped": True}
            continue
        if changed is not None:
            again[v.index] = changed
        record = {"index": v.index, "name": v.name, "swept": v.swept, "overrides": v.overrides, "experiment": v.experiment,
                  **key}
        tasks.append({"base": str(sweep.base), "overrides": v.overrides, "dir": str(out / v.name), "record": record,
                      "force": force, "plots": plots})

    log = _Progress(len(sweep.variants), len(records), progress)
    for why in dict.fromkeys(again.values()):
        n = sum(w == why for w in again.values())
        log.write(f"cosim: {n} completed variant{'s' if n > 1 else ''} run again: {why}")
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
    for index, why in again.items():
        records[index]["again"] = why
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
    context = multiprocessing.get_context("spawn")
    halt = context.Event()  # the workers stop their variants themselves: no need to know their pids
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_init,
                               initargs=(os.getpid(), halt))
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
        halt.set()  # each worker interrupts its own variant (_watch)
        patient = True
        try:
            while running:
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
