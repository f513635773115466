"""Resuming a sweep counts a completed run only if nothing it ran has changed since: the
resolved experiment, the content of every FMU file it loaded, the ncs-cosim version."""

import hashlib
import importlib.metadata
import json
import shutil
import subprocess
import zipfile
from pathlib import Path

import cosim.sweep.execute
from cosim.sweep import run_sweep
from fmus import build_fmu

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "experiments" / "one_loop_ideal.yaml"

# a third-party plant (the project's LTI FMU, copied) as the variants' swept dimension
EXPERIMENT = """\
name: third_party
duration: 0.5
reference: {kind: sine, period: 1.0}
network: {kind: ideal}
trace: {level: "off"}
loops:
  - name: loop1
    plant: {fmu: plant.fmu, input: 'u[1]', output: 'y[1]'}
    controller: {fmu: pi_controller}
    sampling: {policy: fixed, period: 0.01}
    wave: {enabled: false}
"""


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def sweep(cwd: Path, capfd, monkeypatch) -> subprocess.CompletedProcess:
    """``cosim sweep sweep.yaml --out out --workers 2`` in ``cwd``, through ``cosim.cli.main``
    in this process (what is asserted is what it prints and writes, not the process)."""
    from cosim.cli import main

    monkeypatch.chdir(cwd)
    capfd.readouterr()
    code = main(["sweep", "sweep.yaml", "--out", "out", "--workers", "2"])
    out, err = capfd.readouterr()
    assert code == 0, err
    return subprocess.CompletedProcess(["cosim", "sweep"], code, out, err)


def test_a_replaced_fmu_file_reruns_its_variant_and_the_same_content_does_not(tmp_path, capfd, monkeypatch):
    for name in ("plant.fmu", "other.fmu"):
        shutil.copyfile(build_fmu(2), tmp_path / name)
    (tmp_path / "experiment.yaml").write_text(EXPERIMENT)
    (tmp_path / "sweep.yaml").write_text("base: experiment.yaml\nvariants: [{loops.0.plant.fmu: plant.fmu}, "
                                         "{loops.0.plant.fmu: other.fmu}]\n")
    first = sweep(tmp_path, capfd, monkeypatch)
    assert "2 run, 0 skipped, 0 failed in" in first.stdout, first.stdout
    v0, v1 = sorted(d.name for d in (tmp_path / "out").glob("v*"))
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "out").glob("v*/*.json")}

    shutil.copyfile(tmp_path / "other.fmu", tmp_path / "plant.fmu")  # a new file, the same bytes
    same = sweep(tmp_path, capfd, monkeypatch)
    assert "0 run, 2 skipped, 0 failed in" in same.stdout and "again" not in same.stdout + same.stderr, same.stdout
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps

    with zipfile.ZipFile(tmp_path / "plant.fmu", "a") as z:  # another build of it: other bytes
        z.writestr("documentation/build.txt", "rebuilt")
    changed = sweep(tmp_path, capfd, monkeypatch)
    assert "1 run, 1 skipped, 0 failed, 1 run again as changed since completed in" in changed.stdout, changed.stdout
    assert f"  {v0}: run again: FMU plant.fmu changed" in changed.stdout, changed.stdout
    assert "cosim: 1 completed variant run again: FMU plant.fmu changed" in changed.stderr, changed.stderr
    assert {p: p.stat().st_mtime_ns for p in stamps if p.parent.name == v1} == {
        p: t for p, t in stamps.items() if p.parent.name == v1}  # the other variant was not run
    records = [json.loads((tmp_path / "out" / v / "variant.json").read_text()) for v in (v0, v1)]
    assert [r["status"] for r in records] == ["completed"] * 2
    assert [r["fmus"] for r in records] == [
        {"built-in FMI 2": sha256(build_fmu(2)), name: sha256(tmp_path / name)} for name in ("plant.fmu", "other.fmu")]


def test_another_ncs_cosim_version_reruns_every_variant(tmp_path, monkeypatch):
    path = tmp_path / "sweep.yaml"
    path.write_text(f"base: {BASE}\nset: {{duration: 0.5, trace.level: 'off'}}\nseeds: [1, 2]\n")
    first = run_sweep(path, out=tmp_path / "out", workers=1, progress=False)
    assert first.count("completed") == 2
    recorded = json.loads((tmp_path / "out" / first.records[0]["name"] / "variant.json").read_text()).get("version")

    monkeypatch.setattr(cosim.sweep.execute, "project_version", lambda: "99.0.0", raising=False)
    again = run_sweep(path, out=tmp_path / "out", workers=1, progress=False)
    assert [(r["status"], bool(r.get("skipped"))) for r in again.records] == [("completed", False)] * 2
    assert all(r["again"].endswith("-> 99.0.0") and r["again"].startswith("ncs-cosim ") for r in again.records)
    for r in again.records:
        assert json.loads((tmp_path / "out" / r["name"] / "variant.json").read_text())["version"] == "99.0.0"
    third = run_sweep(path, out=tmp_path / "out", workers=1, progress=False)  # the same version: nothing runs
    assert all(r.get("skipped") and not r.get("again") for r in third.records)
    assert recorded == importlib.metadata.version("ncs-cosim")  # what report.json's versions say
