"""Bad FMU files are refused before anything is extracted or run, and extracted FMUs leave
no folder behind: each bad archive is the project's own FMU, rewritten with ``zipfile``."""

from __future__ import annotations

import json
import re
import stat
import uuid
import zipfile
from pathlib import Path

import pytest

import cosim.fmu.description
import cosim.run
from cosim.cli import main
from cosim.errors import FMUError
from cosim.scenario.loading import parse_experiment
from cosim.fmu.instance import FMUModel
from cosim.run import run_experiment
from fmus import build_fmu, lti_start_values

EXPERIMENT = """
name: bad
duration: 1
reference: {{kind: sine, period: 1.0}}
network: {{kind: ideal}}
trace: {{level: signals}}
loops:
  - name: loop1
    plant: {{fmu: '{fmu}', input: 'u[1]', output: 'y[1]', isolate: {isolate}}}
    controller: {{fmu: pi_controller}}
    sampling: {{policy: fixed, period: 0.01}}
    wave: {{enabled: false}}
"""


def leftovers(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if p.name.startswith("cosim-fmu-"))


def entries() -> dict[str, bytes]:
    with zipfile.ZipFile(build_fmu(2)) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def rewrite(path: Path, drop=(), add=(), rename=None) -> Path:
    """The project's FMU 2 with entries dropped, renamed or added (ZipInfo or (name, data))."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries().items():
            if name in drop:
                continue
            z.writestr((rename or {}).get(name, name), data)
        for item in add:
            info, data = item if isinstance(item, tuple) and isinstance(item[0], zipfile.ZipInfo) else (zipfile.ZipInfo(item[0]), item[1])
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
    return path


def run(tmp_path: Path, fmu: Path | str, isolate=False):
    exp, _ = parse_experiment(EXPERIMENT.format(fmu=fmu, isolate=str(isolate).lower()), "bad.yaml")
    out = tmp_path / "out"
    with pytest.raises(FMUError) as info:
        run_experiment(exp, out, progress=False, plots=False)
    assert not out.exists()  # nothing written, not even the run directory
    message = str(info.value)
    assert "\n" not in message and message.startswith("loops.0.plant")
    return message


def symlink(name: str, target: str):
    info = zipfile.ZipInfo(name)
    info.create_system = 3
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info, target.encode()


EVIL = f"/tmp/cosim-evil-{uuid.uuid4().hex}"

CASES = {
    "not_a_zip": (lambda p: (p.write_bytes(b"PK? no, plain text\n"), p)[1], r"bad\.fmu: not an FMU \(not a zip archive\)"),
    "no_model_description": (lambda p: rewrite(p, drop={"modelDescription.xml"}),
                             r"bad\.fmu: not an FMU \(the archive has no modelDescription\.xml\)"),
    "malformed_xml": (lambda p: rewrite(p, drop={"modelDescription.xml"}, add=[("modelDescription.xml", b"<fmiModelDescription fmiVersion='2.0'><oops></fmiModelDescription>")]),
                      r"bad\.fmu: modelDescription\.xml is not well-formed XML \(mismatched tag: line 1"),
    "windows_binary_only": (lambda p: rewrite(p, rename={"binaries/linux64/ncs_lti.so": "binaries/win64/ncs_lti.dll"}),
                            r"bad\.fmu has no binary for this platform \(binaries/linux64/ncs_lti\.so missing; it has win64\)"),
    "dot_dot": (lambda p: rewrite(p, add=[("../evil", b"x")]),
                r"refused, archive entry '\.\./evil' would be written outside the extraction folder"),
    "nested_dot_dot": (lambda p: rewrite(p, add=[("resources/../../../evil", b"x")]), r"entry 'resources/\.\./\.\./\.\./evil' would be written outside"),
    "absolute": (lambda p: rewrite(p, add=[(EVIL, b"x")]), rf"entry '{EVIL}' would be written outside"),
    "drive": (lambda p: rewrite(p, add=[("C:/evil", b"x")]), r"entry 'C:/evil' would be written outside"),
    "backslash": (lambda p: rewrite(p, add=[("resources\\..\\..\\evil", b"x")]), r"entry 'resources\\\\\.\.\\\\\.\.\\\\evil' would be written outside"),
    "symlink": (lambda p: rewrite(p, add=[symlink("resources/passwd", "/etc/passwd")]),
                r"refused, archive entry 'resources/passwd' is a symbolic link"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_fmu_is_one_line_naming_field_file_and_fault_before_extraction(tmp_path, temp_root, case):
    make, expected = CASES[case]
    path = make(tmp_path / "bad.fmu")
    message = run(tmp_path, path)
    assert message.startswith("loops.0.plant.fmu: ") and "bad.fmu" in message
    assert re.search(expected, message), message
    assert leftovers(temp_root) == []
    assert not Path(EVIL).exists() and not (tmp_path / "evil").exists() and not (tmp_path.parent / "evil").exists()


def test_missing_fmu_file(tmp_path, temp_root):
    message = run(tmp_path, tmp_path / "nowhere.fmu")
    assert message == f"loops.0.plant.fmu: FMU file {str(tmp_path / 'nowhere.fmu')!r} not found"


def test_bad_fmu_exit_code_2_with_one_line(tmp_path, temp_root, capsys):
    path = rewrite(tmp_path / "bad.fmu", add=[("../evil", b"x")])
    yaml = tmp_path / "bad.yaml"
    yaml.write_text(EXPERIMENT.format(fmu=path, isolate="true"))  # isolated: refused before a process starts
    assert main(["run", str(yaml), "--out", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cosim: error: loops.0.plant.fmu: ") and "\n" not in err and "'../evil'" in err
    assert not (tmp_path / "out").exists() and leftovers(temp_root) == []


def test_zip_bomb_caps(tmp_path, temp_root, monkeypatch):
    assert cosim.fmu.description.MAX_UNCOMPRESSED == 1 << 30 and cosim.fmu.description.MAX_ENTRIES == 10000
    monkeypatch.setattr(cosim.fmu.description, "MAX_UNCOMPRESSED", 4 << 20)  # the same check, on 4 MiB instead of 1 GiB
    path = rewrite(tmp_path / "bad.fmu", add=[("resources/zeros", bytes(8 << 20))])
    assert path.stat().st_size < 200_000
    assert "refused, the archive unpacks to 8 MiB (at most 4 MiB)" in run(tmp_path, path)
    monkeypatch.setattr(cosim.fmu.description, "MAX_ENTRIES", 20)
    path = rewrite(tmp_path / "bad.fmu", add=[(f"resources/{i}", b"") for i in range(30)])
    assert "refused, the archive has 3" in run(tmp_path, path) and leftovers(temp_root) == []


def test_a_binary_that_does_not_load_leaves_no_folder(tmp_path, temp_root):
    path = rewrite(tmp_path / "bad.fmu", drop={"binaries/linux64/ncs_lti.so"},
                   add=[("binaries/linux64/ncs_lti.so", b"\x7fELF but not really")])
    message = run(tmp_path, path)
    assert "cannot load bad.fmu" in message and leftovers(temp_root) == []
    message = run(tmp_path, path, isolate=True)  # the child's error, here, and its folder gone too
    assert "cannot load bad.fmu" in message and leftovers(temp_root) == []


def test_failed_initialisation_and_half_loaded_experiments_leave_no_folder(tmp_path, temp_root):
    A, B, C = [[0.0]], [[1.0]], [[1.0]]
    with pytest.raises(FMUError, match="failed to initialise"):
        FMUModel(build_fmu(2), ["u[1]"], ["y[1]"], lti_start_values(A, B, C) | {"nx": 9})
    assert leftovers(temp_root) == []
    # the plant loads, the controller does not: the plant's folder goes too
    text = EXPERIMENT.format(fmu=build_fmu(2), isolate="true").replace(
        "controller: {fmu: pi_controller}", "controller: {fmu: pi_controller, parameters: {fault_kind: 9}}")
    with pytest.raises(Exception, match=r"loops\.0\.controller\.parameters\.fault_kind: expected one of 0 none"):
        run_experiment(parse_experiment(text, "x.yaml")[0], tmp_path / "o", progress=False, plots=False)
    assert leftovers(temp_root) == [] and not (tmp_path / "o").exists()


@pytest.mark.parametrize("isolate", [False, True])
def test_interrupted_run_leaves_no_folder(tmp_path, temp_root, monkeypatch, isolate):
    def interrupted(scenario, duration, progress=True):
        scenario.rti.run(300_000_000)  # [ns]
        assert leftovers(temp_root)  # the FMUs are extracted while the run goes
        raise KeyboardInterrupt

    monkeypatch.setattr(cosim.run, "simulate", interrupted)
    text = EXPERIMENT.format(fmu="robot_joint", isolate=str(isolate).lower()).replace(", input: 'u[1]', output: 'y[1]'", "")
    with pytest.raises(KeyboardInterrupt):
        run_experiment(parse_experiment(text, "x.yaml")[0], tmp_path / "out", progress=False, plots=False)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "interrupted" and leftovers(temp_root) == []


def test_a_corrupt_entry_fails_extraction_halfway_and_leaves_no_folder(tmp_path, temp_root):
    path = rewrite(tmp_path / "bad.fmu")
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("sources/lti_core.c")  # after the binary: extraction has begun
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    for i in range(start + 100, start + 140):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))
    message = run(tmp_path, path)
    assert re.search(r"bad\.fmu: cannot be extracted \(", message), message
    assert leftovers(temp_root) == []
