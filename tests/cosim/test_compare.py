"""`cosim report`: the tables against the runs' report.json, the figures, bad input."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cosim.output.compare import paper_report
from cosim.errors import CosimError
from cosim.scenario.loading import load_experiment
from cosim.run import run_experiment

from .test_run import cli

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    common = ["duration=6", "trace.level=signals", "reference.period=2"]
    for name, extra in (("adaptive", []), ("fixed", [f"loops.{i}.sampling.policy=fixed" for i in range(3)])):
        exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml", common + extra)
        run_experiment(exp, base / name, progress=False, plots=False)
    return base / "adaptive", base / "fixed"


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def value(cell):
    return None if cell == "" else float(cell)


def test_tables_hold_the_reports_numbers_and_the_means_over_loops(runs, tmp_path):
    out = tmp_path / "paper"
    result = paper_report(list(runs), out)
    reports = {d.name: json.loads((d / "report.json").read_text()) for d in runs}
    # both runs are "single_hop": told apart by directory name
    names = {d.name: f"single_hop ({d.name})" for d in runs}
    rows = read_csv(out / "runs.csv")
    assert len(rows) == sum(len(r["loops"]) for r in reports.values())
    for d, rep in reports.items():
        mine = {r["loop"]: r for r in rows if r["run"] == names[d]}
        adaptive = (rep.get("adaptation") or {}).get("loops", {})
        assert set(mine) == {lp["name"] for lp in rep["loops"]}
        for lp in rep["loops"]:
            row = mine[lp["name"]]
            assert row["status"] == rep["status"] == "completed"
            for key in ("tracking_error", "sampling_time", "delay", "loss"):
                assert value(row[key]) == lp[key], (d, key)
            assert value(row["utilization"]) == rep["network"]["utilization"]
            a = adaptive.get(lp["name"], {})
            assert value(row["delay_requirement"]) == a.get("delay_requirement")
            assert value(row["settle_time"]) == a.get("settle_time")
    assert all(r["delay_requirement"] == "" for r in rows if r["run"] == names["fixed"])
    assert all(r["delay_requirement"] != "" for r in rows if r["run"] == names["adaptive"])

    summary = {r["run"]: r for r in read_csv(out / "summary.csv")}
    for d, rep in reports.items():
        row = summary[names[d]]
        assert int(row["loops"]) == 3
        for key in ("tracking_error", "sampling_time", "delay"):
            assert value(row[key]) == pytest.approx(np.mean([lp[key] for lp in rep["loops"]]), rel=1e-12)
        assert value(row["utilization"]) == rep["network"]["utilization"]
    # the markdown rounds the same numbers to 4 significant digits
    md = (out / "tables.md").read_text()
    assert md == result.markdown
    assert format(reports["fixed"]["loops"][0]["tracking_error"], ".4g") in md
    assert f"| {names['adaptive']} | completed | 3 | {value(summary[names['adaptive']]['tracking_error']):.4g} |" in md


def test_figures_are_pngs_and_delays_only_for_the_adaptive_run(runs, tmp_path):
    out = tmp_path / "paper"
    result = paper_report(list(runs), out)
    expected = {"tables.md", "runs.csv", "summary.csv"}
    for d in ("adaptive", "fixed"):
        expected |= {f"single_hop_{d}_outputs.png", f"single_hop_{d}_sampling_time.png"}
    expected.add("single_hop_adaptive_delays.png")
    assert {p.name for p in out.iterdir()} == expected
    assert {p.name for p in result.files} == expected
    for p in out.glob("*.png"):
        data = p.read_bytes()
        assert data[:8] == PNG and len(data) > 1000, p


def test_a_status_other_than_completed_is_shown(runs, tmp_path):
    bad = tmp_path / "broken"
    bad.mkdir()
    rep = json.loads((runs[1] / "report.json").read_text())
    rep["status"] = "interrupted"
    (bad / "report.json").write_text(json.dumps(rep))  # no trace: rows but no figures
    result = paper_report([runs[0], bad], tmp_path / "paper")
    assert "| single_hop (broken) | interrupted | 3 |" in result.markdown
    assert not list((tmp_path / "paper").glob("single_hop_broken_*.png"))


def test_cli_bad_run_dir_is_one_line_exit_2_and_writes_nothing(runs, tmp_path):
    malformed = tmp_path / "malformed"
    malformed.mkdir()
    (malformed / "report.json").write_text('{"experiment": ')
    empty = tmp_path / "empty"
    empty.mkdir()
    for bad, expected in ((tmp_path / "missing", "missing: not found"),
                          (empty, "empty/report.json: not found (expected a run directory written by cosim run)"),
                          (malformed, "malformed/report.json: malformed JSON")):
        res = cli("report", str(runs[0]), str(bad), "--out", str(tmp_path / "out"), cwd=tmp_path)
        assert res.returncode == 2, res.stderr
        assert res.stderr.count("\n") == 1 and res.stderr.startswith("cosim: error: ") and expected in res.stderr
        assert "Traceback" not in res.stderr and res.stdout == ""
        assert not (tmp_path / "out").exists()
    assert not list(tmp_path.glob(".out*"))
    with pytest.raises(CosimError):
        paper_report([], tmp_path / "out")


def test_cli_prints_the_tables_and_the_files(runs, tmp_path, capsys, monkeypatch):
    from cosim.cli import main

    monkeypatch.chdir(tmp_path)  # in this process, where the subprocess ran: ./paper_report
    assert main(["report", *map(str, runs)]) == 0
    stdout = capsys.readouterr().out
    assert "| single_hop (fixed) | completed | 3 |" in stdout
    assert str(Path("paper_report") / "tables.md") in stdout
    assert (tmp_path / "paper_report" / "runs.csv").is_file()
