"""Interrupting the real CLI mid-run: SIGINT (a terminal's Ctrl-C, sent to the process group)
and SIGTERM (``kill``, a batch system, a container stop, sent to the process) both stop
``cosim run`` and ``cosim sweep`` cleanly with exit code 130: closed readable traces,
reports saying ``interrupted``, finished sweep variants untouched, nothing half-written,
no orphaned worker, and a rerun of the sweep resumes."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from mcap.reader import make_reader

from cosim.run import RUN_FILES
from cosim.sweep import VARIANT_FILE
from cosim.output.trace import JsonDecoderFactory

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim.cli"]
SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM}


def trace_messages(path: Path) -> list[tuple[str, int, dict]]:
    """Every message, decoded; fails unless the file is a closed MCAP (summary and footer)."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[JsonDecoderFactory()])
        assert reader.get_summary() is not None, f"{path}: no summary (not closed)"
        return [(ch.topic, m.log_time, data) for _, ch, m, data in reader.iter_decoded_messages(log_time_order=False)]


def check_trace(path: Path, status: str, report: dict) -> None:
    msgs = trace_messages(path)
    ends = [d for topic, _, d in msgs if topic == "/run/status"]
    assert len(ends) == 1 and ends[0]["status"] == status, ends
    assert ends[0]["simulated"] == pytest.approx(report["simulated"], abs=1e-8)
    assert len([1 for topic, _, _ in msgs if topic == "/network/stats"]) == 1
    assert max(t for _, t, _ in msgs) == int(ends[0]["simulated"] * 1e9)  # nothing after the end, which is last
    for lp in report["loops"]:  # every sample the report counts is in the trace
        assert sum(topic == f"/loops/{lp['name']}" for topic, _, _ in msgs) == lp["samples"]


def send(proc: subprocess.Popen, sig: signal.Signals) -> None:
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # a terminal's Ctrl-C: the whole foreground process group
    else:
        proc.send_signal(sig)  # kill PID, docker stop, a batch system: the process


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    # own process group (setsid), so that a group signal reaches the CLI and its children only; SIGINT at its
    # default (a background job of a non-interactive shell would inherit it ignored)
    return subprocess.Popen(COSIM + args, cwd=cwd, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def wait_for(condition, proc: subprocess.Popen, timeout: float = 60.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"ended before {what}: rc={proc.returncode}\n{proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def no_orphans(pids: list[int], timeout: float = 10.0) -> list[int]:
    """The processes of ``pids`` still alive (zombies count as gone) after ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        alive = []
        for pid in pids:
            try:
                if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                    alive.append(pid)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.1)


@pytest.mark.parametrize("name", SIGNALS)
def test_run_interrupted_leaves_a_closed_trace_and_an_interrupted_report(tmp_path, name):
    duration = 300
    proc = start(["run", str(ROOT / "experiments" / "single_hop.yaml"), "--duration", str(duration), "--out", "out", "-q"],
                 tmp_path)

    def simulating() -> bool:  # the partial run directory's trace has its first chunk (~2.5 s simulated)
        return any(p.stat().st_size > 30_000 for p in tmp_path.glob(".out.partial-*/trace.mcap"))

    wait_for(simulating, proc, what="the simulation to run")
    time.sleep(0.3)
    send(proc, SIGNALS[name])
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted; partial trace and report in out/" in err, err

    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # the work directory was moved into place
    out = tmp_path / "out"
    files = {p.name for p in out.iterdir()}
    assert {"trace.mcap", "report.json", "report.md"} <= files <= RUN_FILES, files
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "interrupted" and report["error"] == "interrupted by the user"
    assert 2.5 <= report["simulated"] < duration
    check_trace(out / "trace.mcap", "interrupted", report)


SWEEP = f"""\
name: stop
base: {ROOT / "experiments" / "single_hop_fixed.yaml"}
set: {{duration: 5, trace.level: signals, network.loss: 0.05, reference.period: 0.5}}
seeds: [1, 2, 3, 4, 5, 6]
"""


def snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def check_variant_dirs(out: Path) -> dict[str, str]:
    """Every variant directory is one whole run whose files agree on how it ended; returns
    the status by variant, from ``sweep.csv``, which agrees too."""
    assert not [p.name for p in out.rglob(".*")], "a half-written file or directory is left"
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    table = {r["variant"]: r["status"] for r in rows}
    assert len(table) == 6
    for name, status in table.items():
        d = out / name
        if status == "not run":  # cancelled before it started: nothing of it on disk
            assert not d.exists(), name
            continue
        record = json.loads((d / VARIANT_FILE).read_text())
        assert record["status"] == status in ("completed", "interrupted"), (name, record, status)
        assert {p.name for p in d.iterdir()} <= RUN_FILES | {VARIANT_FILE}
        if (d / "report.json").exists() or status == "completed":
            report = json.loads((d / "report.json").read_text())
            assert report["status"] == status, name
            check_trace(d / "trace.mcap", status, report)
        else:  # interrupted while loading its models, before the run directory was begun
            assert [p.name for p in d.iterdir()] == [VARIANT_FILE], name
    return table


@pytest.mark.parametrize("name", SIGNALS)
def test_sweep_interrupted_keeps_what_finished_and_resumes(tmp_path, name, capsys):
    """And a rerun resumes (tried after SIGTERM: after SIGINT, the table and directories are
    the same, and so is resuming from them)."""
    (tmp_path / "sweep.yaml").write_text(SWEEP)
    out = tmp_path / "out"
    proc = start(["sweep", "sweep.yaml", "--workers", "2", "--out", "out"], tmp_path)
    wait_for(lambda: any(out.glob(f"v*/{VARIANT_FILE}")), proc, what="a first variant to finish")
    children = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
    assert len(children) >= 2  # the two workers (and multiprocessing's resource tracker)
    finished = {d.name: snapshot(d) for d in sorted(out.glob("v*")) if (d / VARIANT_FILE).exists()}
    send(proc, SIGNALS[name])
    stdout, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted; finished variants stay in" in err, err
    assert no_orphans(children) == []  # the workers were awaited, not left running

    for d, files in finished.items():  # what had finished is untouched
        assert snapshot(out / d) == files, d
    table = check_variant_dirs(out)
    assert all(table[d] == "completed" for d in finished)
    assert list(table.values()).count("completed") < 6  # it did stop

    if name != "SIGTERM":
        return
    # a rerun skips what completed and runs the rest
    done = {d: snapshot(out / d) for d, s in table.items() if s == "completed"}
    from cosim.cli import main  # the rerun is not interrupted: in this process

    capsys.readouterr()
    assert main(["sweep", str(tmp_path / "sweep.yaml"), "--workers", "2", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert f"{6 - len(done)} run, {len(done)} skipped, 0 failed" in stdout, stdout
    for d, files in done.items():
        assert snapshot(out / d) == files, d
    assert set(check_variant_dirs(out).values()) == {"completed"}
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(rows) == 6 * 3 and all(r["tracking_error"] for r in rows)


def test_sweep_workers_do_not_outlive_a_killed_parent(tmp_path):
    """SIGKILL cannot be handled: the workers notice their parent is gone, stop their running
    variant cleanly (a whole run directory saying interrupted) and exit."""
    (tmp_path / "sweep.yaml").write_text(SWEEP.replace("duration: 5", "duration: 600").replace(", 3, 4, 5, 6]", "]"))
    out = tmp_path / "out"
    proc = start(["sweep", "sweep.yaml", "--workers", "2", "--out", "out"], tmp_path)
    wait_for(lambda: sum(p.stat().st_size > 30_000 for p in out.glob(".v*.partial-*/trace.mcap")) == 2, proc,
             what="both variants to simulate")
    workers = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
    proc.kill()
    proc.communicate(timeout=30)
    assert no_orphans(workers) == []
    assert not list(out.glob(".*")), "a worker left its partial run directory"
    assert len(list(out.glob("v*"))) == 2
    for d in out.glob("v*"):
        record = json.loads((d / VARIANT_FILE).read_text())
        report = json.loads((d / "report.json").read_text())
        assert record["status"] == report["status"] == "interrupted"
        assert 0 < report["simulated"] < 600
        check_trace(d / "trace.mcap", "interrupted", report)
    assert not (out / "sweep.csv").exists()  # the parent never got to write it
