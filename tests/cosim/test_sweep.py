"""`cosim sweep`: variants in parallel (local pool, Dask), resuming, failures, bad sweep files."""

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.errors import ConfigError
from cosim.scenario.loading import load_experiment
from cosim.run import run_experiment
from cosim.sweep import load_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim.cli"]
BASE = ROOT / "experiments" / "one_loop_ideal.yaml"
FIXED = ROOT / "experiments" / "single_hop_fixed.yaml"

# 2 periods x 2 seeds of a 3-loop experiment, plus fault injection as a variant dimension
SWEEP = f"""\
name: small
base: {FIXED}
set: {{duration: 2, trace.level: "off", reference.period: 0.5}}
grid: {{loops.*.sampling.period: [0.01, 0.02]}}
seeds: [1, 2]
plot: {{x: loops.*.sampling.period, y: tracking_error}}
"""


def write(tmp: Path, text: str, name: str = "sweep.yaml") -> Path:
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    result = run_sweep(write(tmp, SWEEP), out=tmp / "out", workers=2, progress=False)
    return result


def test_expansion_names_and_overrides(tmp_path):
    s = load_sweep(write(tmp_path, SWEEP))
    assert [v.name for v in s.variants] == [
        "v000-seed=1-loops.all.sampling.period=0.01", "v001-seed=2-loops.all.sampling.period=0.01",
        "v002-seed=1-loops.all.sampling.period=0.02", "v003-seed=2-loops.all.sampling.period=0.02"]
    v = s.variants[2]
    assert v.overrides[-4:] == ["loops.0.sampling.period=0.02", "loops.1.sampling.period=0.02",
                                "loops.2.sampling.period=0.02", "seed=1"]
    assert [lp["sampling"]["period"] for lp in v.experiment["loops"]] == [0.02] * 3
    assert v.experiment["duration"] == 2 and v.experiment["trace"]["level"] == "off"


def test_local_pool_reports_equal_direct_runs(local_sweep, tmp_path):
    assert local_sweep.count("completed") == 4 and not local_sweep.failed
    for v in local_sweep.sweep.variants:
        exp, _ = load_experiment(FIXED, v.overrides)  # independent: the plain single-run path
        direct = run_experiment(exp, tmp_path / v.name, progress=False, plots=False)
        got = local_sweep.out / v.name
        assert json.loads((got / "report.json").read_text()) == direct
        assert (got / "report.md").read_bytes() == (tmp_path / v.name / "report.md").read_bytes()
        assert json.loads((got / "variant.json").read_text())["overrides"] == v.overrides
    # the table holds the reports' numbers: one row per variant and loop
    rows = list(csv.DictReader((local_sweep.out / "sweep.csv").open()))
    assert len(rows) == 4 * 3
    first = json.loads((local_sweep.out / local_sweep.sweep.variants[0].name / "report.json").read_text())
    assert float(rows[0]["tracking_error"]) == first["loops"][0]["tracking_error"]
    assert float(rows[0]["utilization"]) == first["network"]["utilization"]
    assert rows[0]["loops.*.sampling.period"] == "0.01" and rows[0]["seed"] == "1" and rows[0]["status"] == "completed"
    assert (local_sweep.out / "sweep.png").stat().st_size > 1000
    assert "| v003-seed=2-loops.all.sampling.period=0.02 |" in (local_sweep.out / "sweep.md").read_text()


def test_resume_skips_done_and_reruns_deleted(local_sweep, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(local_sweep.out, out)
    path = local_sweep.sweep.path
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("v*/*.json")}
    again = run_sweep(path, out=out, workers=2, progress=False)
    assert all(r.get("skipped") for r in again.records)
    assert {p: p.stat().st_mtime_ns for p in out.glob("v*/*.json")} == stamps  # nothing was run

    gone = again.records[1]["name"]
    before = (out / gone / "report.json").read_bytes()
    shutil.rmtree(out / gone)
    third = run_sweep(path, out=out, workers=2, progress=False)
    assert [r["name"] for r in third.records if not r.get("skipped")] == [gone]
    assert (out / gone / "report.json").read_bytes() == before

    # a changed override is not "the same variant": it runs again
    changed = write(tmp_path, SWEEP.replace("duration: 2", "duration: 1"), "changed.yaml")
    fourth = run_sweep(changed, out=out, workers=2, progress=False)
    assert not any(r.get("skipped") for r in fourth.records)
    assert json.loads((out / gone / "report.json").read_text())["duration"] == 1


def test_failing_variant_is_recorded_and_the_rest_complete(tmp_path):
    sweep = write(tmp_path, f"""\
base: {BASE}
set: {{duration: 2, trace.level: "off"}}
variants:
  - {{loops.0.plant.parameters: {{fault_time: 0.5, fault_kind: 2}}}}
  - {{loops.0.sampling.period: 0.01}}
  - {{loops.0.sampling.period: 0.02}}
""")
    result = run_sweep(sweep, out=tmp_path / "out", workers=2, progress=False)
    statuses = [r["status"] for r in result.records]
    assert statuses == ["failed", "completed", "completed"]
    assert "fault" in result.records[0]["error"]
    rows = list(csv.DictReader((tmp_path / "out" / "sweep.csv").open()))
    assert [r["status"] for r in rows] == statuses and "fault" in rows[0]["error"]
    report = json.loads((tmp_path / "out" / result.records[0]["name"] / "report.json").read_text())
    assert report["status"] == "failed" and report["simulated"] < 2
    # the next run retries the failed variant, skips the completed ones, and exits 1
    stamps = [(tmp_path / "out" / r["name"] / "variant.json").stat().st_mtime_ns for r in result.records]
    res = subprocess.run(COSIM + ["sweep", str(sweep), "--out", str(tmp_path / "out"), "--workers", "1"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1, res.stderr
    assert "1 run" not in res.stdout and "2 skipped, 1 failed" in res.stdout, res.stdout
    again = [(tmp_path / "out" / r["name"] / "variant.json").stat().st_mtime_ns for r in result.records]
    assert [a == b for a, b in zip(stamps, again)] == [False, True, True]


def test_dask_cluster_gives_the_local_pool_reports(local_sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        result = run_sweep(local_sweep.sweep.path, out=tmp_path / "out", scheduler=cluster.scheduler_address, progress=False)
    assert result.count("completed") == 4
    for v in local_sweep.sweep.variants:
        for f in ("report.json", "report.md"):
            assert (tmp_path / "out" / v.name / f).read_bytes() == (local_sweep.out / v.name / f).read_bytes()



def test_dask_workers_of_more_than_one_thread_are_refused(tmp_path):
    """Variants never share a process: a worker of two threads, or two workers in one
    process, is a one-line error naming the fix, before anything is written."""
    distributed = pytest.importorskip("distributed")
    sweep = write(tmp_path, f"base: {BASE}\nset: {{duration: 1, trace.level: 'off'}}\nseeds: [1, 2]\n")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        res = subprocess.run(COSIM + ["sweep", str(sweep), "--out", "out", "--scheduler", address], cwd=tmp_path,
                             capture_output=True, text=True, timeout=120)
        info = distributed.Client(address).scheduler_info()["workers"]
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith(f"cosim: error: --scheduler {address}: worker tcp://127.0.0.1:")
    assert "runs 2 threads in one process" in res.stderr and f"dask worker {address} --nthreads 1" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert [w["nthreads"] for w in info.values()] == [2]
    assert not (tmp_path / "out").exists()
    # one thread per worker, but both workers in this process
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with pytest.raises(ConfigError, match=r"workers tcp://\S+, tcp://\S+ run 2 threads in one process"):
            run_sweep(sweep, out=tmp_path / "out", scheduler=cluster.scheduler_address, progress=False)
    assert not (tmp_path / "out").exists()


BAD = [
    ("unknown_key", "base: {base}\ngird: {{seed: [1]}}\n", "sweep.yaml:2: (top level): unknown key 'gird'"),
    ("no_base", "grid: {{seed: [1, 2]}}\n", "sweep.yaml:1: base: missing required field"),
    ("base_missing", "base: nowhere.yaml\nseeds: [1]\n", "sweep.yaml:1: base: experiment file"),
    ("nothing", "base: {base}\n", "nothing to sweep"),
    ("bad_value", "base: {base}\ngrid: {{loops.0.sampling.period: [0.01, -1]}}\n",
     "variant v001-loops.0.sampling.period=-1: loops.0.sampling.period=-1: loops.0.sampling.period: expected a time in seconds > 0"),
    ("bad_path", "base: {base}\nvariants: [{{loops.3.sampling.period: 0.01}}]\n", "variant v000-loops.3.sampling.period=0.01"),
    ("plot_x", "base: {base}\nseeds: [1, 2]\nplot: {{x: network.delay}}\n", "plot.x 'network.delay' is not swept"),
    ("plot_y", "base: {base}\nseeds: [1, 2]\nplot: {{x: seed, y: speed}}\n", "sweep.yaml:3: plot.y: expected one of"),
    ("seeds_type", "base: {base}\nseeds: [1, a]\n", "sweep.yaml:2: seeds.1:"),
    ("yaml", "base: {base}\ngrid: {{seed: [1, 2]\n", "invalid YAML"),
]


def test_bad_sweep_files_are_one_line_errors(tmp_path):
    procs = []
    for name, text, expected in BAD:
        d = tmp_path / name
        d.mkdir()
        write(d, text.format(base=BASE))
        procs.append((name, expected, d, subprocess.Popen(COSIM + ["sweep", "sweep.yaml", "--out", "out"], cwd=d, text=True,
                                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE)))
    for name, expected, d, p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 2, (name, err)
        assert err.startswith("cosim: error: ") and expected in err, (name, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (name, err)
        assert not (d / "out").exists(), name  # nothing written


def test_ctrl_c_keeps_what_finished_and_starts_no_more(tmp_path):
    import glob
    import os
    import signal
    import time

    sweep = write(tmp_path, f"base: {BASE}\nset: {{duration: 20, trace.level: 'off'}}\nseeds: [1, 2, 3, 4]\n")
    p = subprocess.Popen(COSIM + ["sweep", str(sweep), "--workers", "1", "--out", "out"], cwd=tmp_path, text=True,
                         start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while not glob.glob(str(tmp_path / "out" / "v*" / "variant.json")) and time.time() < deadline:
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C sends: the whole process group
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    rows = list(csv.DictReader((tmp_path / "out" / "sweep.csv").open()))
    status = [r["status"] for r in rows]
    assert status[0] == "completed" and status[-1] == "not run", status
    assert json.loads((tmp_path / "out" / rows[0]["variant"] / "report.json").read_text())["status"] == "completed"
    assert not list((tmp_path / "out").glob(".*"))  # no half-written directory or file left


class PublicPool:
    """A ProcessPoolExecutor reached through its public methods only."""

    def __init__(self, *args, **kwargs):
        from concurrent.futures.process import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(*args, **kwargs)

    def submit(self, *args, **kwargs):
        return self.pool.submit(*args, **kwargs)

    def shutdown(self, *args, **kwargs):
        return self.pool.shutdown(*args, **kwargs)


def test_interrupt_stops_the_pool_through_its_public_interface(tmp_path, monkeypatch):
    """Ctrl-C stops the running variants (each a whole run saying interrupted) and no worker
    outlives the sweep, with nothing known of the pool but its public methods."""
    import concurrent.futures
    import os
    import signal
    import threading
    import time

    import psutil

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", PublicPool)
    sweep = write(tmp_path, f"base: {BASE}\nset: {{duration: 300, trace.level: signals}}\nseeds: [1, 2]\n")
    out = tmp_path / "out"
    workers: list[int] = []
    sent: list[float] = []

    def interrupt() -> None:
        deadline = time.monotonic() + 60
        while len(list(out.glob(".v*.partial-*/trace.mcap"))) < 2:
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
        time.sleep(0.5)  # both simulating
        workers.extend(c.pid for c in psutil.Process().children() if "spawn_main" in " ".join(c.cmdline()))
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)  # the sweep's handler, in this (the main) thread, takes it

    thread = threading.Thread(target=interrupt, daemon=True)
    thread.start()
    result = run_sweep(sweep, out=out, workers=2, progress=False)
    stopped = time.monotonic()
    thread.join()
    assert sent and len(workers) == 2
    assert result.interrupted and [r["status"] for r in result.records] == ["interrupted"] * 2
    assert stopped - sent[0] < 10
    for r in result.records:
        report = json.loads((out / r["name"] / "report.json").read_text())
        assert report["status"] == "interrupted" and report["simulated"] < 300
    assert not list(out.glob(".*"))  # nothing half-written
    assert not [p for p in workers if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
