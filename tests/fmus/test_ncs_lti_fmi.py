"""FMI conformance and behaviour of the ncs_lti FMU (FMI 2.0 and 3.0 CS)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import zipfile
from ctypes import byref

import numpy as np
import pytest
import fmpy
import scipy.linalg as sl
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime
from fmpy.fmi3 import fmi3Boolean, fmi3False, fmi3Float64
from fmpy.validation import validate_fmu

from fmus import lti_start_values

A2 = np.array([[0.0, 1.0], [-2.0, -0.3]])
B2 = np.array([[0.0], [1.0]])
C2 = np.array([[1.0, 0.0]])
D2 = np.array([[0.5]])
SV2 = lti_start_values(A2, B2, C2, D2, x0=[1.0, 0.0])


def zoh_reference(A, B, x0, u, t):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    return (sl.expm(M * t) @ np.concatenate([x0, u]))[:n]


# ---------------------------------------------------------------- validation

def test_validate_fmu_reports_no_problems(fmu_paths, fmi_version):
    assert validate_fmu(str(fmu_paths[fmi_version])) == []


def test_model_description_structure(fmu_paths, fmi_version):
    md = read_model_description(str(fmu_paths[fmi_version]), validate=True)
    assert md.variableNamingConvention == "structured"
    cs = md.coSimulation
    assert cs.modelIdentifier == "ncs_lti"
    assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert not cs.needsExecutionTool
    names = {v.name: v for v in md.modelVariables}
    assert len([n for n in names if n.startswith("A[")]) == 64
    assert names["nx"].type in ("Integer", "Int32") and names["nx"].variability == "fixed"
    assert names["fault_time"].start in ("-1.0", -1.0)
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps["y[1]"] == ["u[1]", "u[2]", "u[3]", "u[4]"]
    assert deps["y_avg[1]"] == [] and deps["x[8]"] == []
    initial = {u.variable.name: [d.name for d in u.dependencies] for u in md.initialUnknowns}
    assert set(initial) == {v.name for v in md.modelVariables if v.causality == "output"}
    assert initial["x[3]"] == ["nx", "x0[3]"]
    assert "u[2]" in initial["y_avg[2]"] and "D[2,1]" in initial["y[2]"]


def test_archive_ships_sources(fmu_paths, fmi_version):
    with zipfile.ZipFile(fmu_paths[fmi_version]) as zf:
        names = set(zf.namelist())
    front = f"sources/fmi{fmi_version}_lti.c"
    assert {"modelDescription.xml", "sources/lti_core.c", "sources/lti_core.h", front} <= names
    binary = "binaries/linux64/ncs_lti.so" if fmi_version == 2 else "binaries/x86_64-linux/ncs_lti.so"
    assert binary in names
    assert ("sources/buildDescription.xml" in names) == (fmi_version == 3)


def test_shipped_sources_compile_standalone(fmu_paths, fmi_version, tmp_path):
    """An importer can rebuild the binary from sources/ plus the standard FMI headers."""
    with zipfile.ZipFile(fmu_paths[fmi_version]) as zf:
        zf.extractall(tmp_path)
        md = zf.read("modelDescription.xml").decode()
    src = tmp_path / "sources"
    listed = ["lti_core.c", f"fmi{fmi_version}_lti.c"]
    listing = md if fmi_version == 2 else (src / "buildDescription.xml").read_text()
    assert all(f'name="{n}"' in listing for n in listed)
    inc = os.path.join(os.path.dirname(fmpy.__file__), "c-code")
    out = tmp_path / "rebuilt.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-std=c99", "-I", inc, "-o", str(out),
                    *(str(src / n) for n in listed), "-lm"], check=True, capture_output=True)
    assert out.stat().st_size > 0


# ------------------------------------------------------------ simulate_fmu

def test_simulate_fmu_runs(fmu_paths, fmi_version):
    res = simulate_fmu(str(fmu_paths[fmi_version]), start_values={**SV2, "u[1]": 0.7}, stop_time=2.0,
                       output_interval=0.1, output=["x[1]", "x[2]", "y[1]", "y_avg[1]"])
    x_end = zoh_reference(A2, B2, np.array([1.0, 0.0]), np.array([0.7]), 2.0)
    assert res["time"][-1] == pytest.approx(2.0)
    np.testing.assert_allclose([res["x[1]"][-1], res["x[2]"][-1]], x_end, atol=1e-12)
    assert res["y[1]"][-1] == pytest.approx(x_end[0] + 0.5 * 0.7, abs=1e-12)


def test_simulate_fmu_rejects_bad_dimension(fmu_paths, fmi_version):
    logged = []

    def logger(*args):  # FMI 2: (env, name, status, category, msg); FMI 3: (env, status, category, msg)
        logged.append(args[-1].decode())

    # An explicit logger (FMI 2) re-registers fmpy's process-wide logger proxy for this
    # call, so a proxy left dangling by another test in this process cannot crash it.
    with pytest.raises(Exception, match="fmi.SetInt"):
        simulate_fmu(str(fmu_paths[fmi_version]), start_values={"nx": 9}, stop_time=0.1, logger=logger)
    assert any("nx" in m and "0..8" in m for m in logged), logged


# -------------------------------------------------------------------- state

def _drive(f, steps):
    out = []
    for k, h in enumerate(steps):
        f.set({"u[1]": np.sin(k)})
        f.step(h)
        out.append(f.get(["x[1]", "x[2]", "y[1]", "y_avg[1]", "time"]))
    return np.array(out)


def test_get_set_state_round_trip(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2)
    _drive(f, [0.1, 0.25])
    t_saved = f.t
    s = f.get_state()
    first = _drive(f, [0.1, 0.3, 0.05])
    f.set_state(s)
    f.t = t_saved
    assert f.get(["time"])[0] == t_saved
    again = _drive(f, [0.1, 0.3, 0.05])
    np.testing.assert_array_equal(first, again)
    f.free_state(s)


def test_a_state_from_before_a_promised_step_is_refused(open_lti, fmi_version):
    """doStep(noSetFMUStatePriorToCurrentPoint=true) promises no restore to before its
    start (FMI 2 and 3): the FMU refuses one with Error and names both times."""
    f = open_lti(fmi_version, SV2)
    s = f.get_state()
    f.fmu.doStep(0.0, 0.1, True)
    f.fmu.doStep(0.1, 0.1, True)
    with pytest.raises(FMICallException):
        f.set_state(s)
    assert any("noSetFMUStatePriorToCurrentPoint at t=0.1" in m for _, m in f.messages), f.messages


def test_serialize_deserialize_into_other_instance(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2)
    _drive(f, [0.2, 0.2, 0.7])
    s = f.get_state()
    blob = f.serialize(s)
    assert isinstance(blob, bytes) and len(blob) > 0
    t_saved = f.t
    first = _drive(f, [0.1, 0.4])

    g = open_lti(fmi_version, SV2)
    s2 = g.deserialize(blob)
    g.set_state(s2)
    g.t = t_saved
    np.testing.assert_array_equal(first, _drive(g, [0.1, 0.4]))
    assert g.serialize(g.get_state()) == f.serialize(f.get_state())  # byte-identical snapshots


def test_state_from_other_dimensions_is_rejected(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2)
    blob = f.serialize(f.get_state())
    g = open_lti(fmi_version, lti_start_values(-np.eye(3), np.ones((3, 1)), np.ones((1, 3))))
    with pytest.raises(FMICallException):
        g.deserialize(blob)
    assert any("dimensions" in m for _, m in g.messages)
    with pytest.raises(FMICallException):
        g.deserialize(blob[:-1])


# ------------------------------------------------------------- bad usage

def test_out_of_range_dimension_is_an_error(open_lti, fmi_version):
    f = open_lti(fmi_version, init=False)
    with pytest.raises(FMICallException):
        f.set({"nx": 9})
    assert any("nx" in m and "0..8" in m for _, m in f.messages), f.messages
    for name, bad in (("nu", 0), ("ny", 5), ("nw", -1), ("fault_kind", 9)):
        with pytest.raises(FMICallException):
            f.set({name: bad})
    assert f.get_int(["nx", "nu", "ny", "nw"]) == [1, 1, 1, 1]  # rejected values were not stored
    f.initialize()


def test_parameters_are_fixed_after_initialization(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2)
    for change in ({"A[1,1]": 1.0}, {"nx": 1}, {"x0[1]": 2.0}):
        with pytest.raises(FMICallException):
            f.set(change)
    f.set({"u[1]": 1.0, "w[1]": 2.0})  # inputs stay settable
    with pytest.raises(FMICallException):
        f.set({"y[1]": 1.0})


@pytest.mark.parametrize("h", [0.0, -0.1, float("nan"), float("inf")])
def test_non_positive_step_is_rejected(open_lti, fmi_version, h):
    f = open_lti(fmi_version, SV2)
    with pytest.raises(FMICallException):
        f.fmu.doStep(0.0, h)
    assert any("step size" in m for _, m in f.messages)


def test_do_step_before_initialization_is_rejected(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2, init=False)
    with pytest.raises(FMICallException):
        f.fmu.doStep(0.0, 0.1)


def test_reset_restores_start_values(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2)
    f.step(0.5)
    f.fmu.reset()
    assert f.get_int(["nx"]) == [1]
    assert f.get(["A[1,2]", "x[1]", "time", "fault_time"]).tolist() == [0.0, 0.0, 0.0, -1.0]


def test_fmi3_do_step_flags(open_lti):
    f = open_lti(3, SV2)
    event, terminate, early, last = f.fmu.doStep(0.0, 0.25)
    assert (event, terminate, early) == (False, False, False)
    assert last == 0.25


def test_start_time_is_honoured(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2, start_time=3.0)
    f.step(0.5)
    assert f.get(["time"])[0] == 3.5


# ------------------------------------------------------------ fault injection

def _faulty(open_lti, version, kind, fault_time=0.5):
    return open_lti(version, {**SV2, "fault_kind": kind, "fault_time": fault_time, "u[1]": 1.0})


def test_fault_error(open_lti, fmi_version):
    f = _faulty(open_lti, fmi_version, 1)
    for _ in range(4):
        f.step(0.125)  # exact binary steps: t reaches 0.5 exactly
    with pytest.raises(FMICallException) as e:
        f.step(0.125)
    assert e.value.status == 3
    assert any("injected fault 'error'" in m for _, m in f.messages)


def test_fault_discard_keeps_time(open_lti, fmi_version):
    f = _faulty(open_lti, fmi_version, 2)
    for _ in range(4):
        f.step(0.125)
    x_before = f.get(["x[1]", "x[2]"])
    if fmi_version == 2:
        with pytest.raises(FMICallException) as e:
            f.fmu.doStep(0.5, 0.125)
        assert f.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.5
    else:
        flags = [fmi3Boolean() for _ in range(3)]
        last = fmi3Float64(-1.0)
        with pytest.raises(FMICallException) as e:
            f.fmu.fmi3DoStep(f.fmu.component, 0.5, 0.125, fmi3False, *map(byref, flags), byref(last))
        assert last.value == 0.5
    assert e.value.status == 2
    np.testing.assert_array_equal(f.get(["x[1]", "x[2]"]), x_before)
    assert f.get(["time"])[0] == 0.5


def test_fault_nan_outputs(open_lti, fmi_version):
    f = _faulty(open_lti, fmi_version, 3)
    outs = ["x[1]", "y[1]", "y_avg[1]"]
    for _ in range(4):
        f.step(0.125)
        assert np.all(np.isfinite(f.get(outs)))
    f.step(0.125)
    assert np.all(np.isnan(f.get(outs)))
    f.step(0.125)  # stays NaN, steps keep succeeding
    assert np.all(np.isnan(f.get(outs)))


def test_negative_fault_time_means_never(open_lti, fmi_version):
    f = _faulty(open_lti, fmi_version, 1, fault_time=-1.0)
    for _ in range(10):
        f.step(0.25)


def test_fault_abort_kills_process(fmu_paths, fmi_version):
    script = textwrap.dedent(f"""
        from fmpy import simulate_fmu
        simulate_fmu({str(fmu_paths[fmi_version])!r}, stop_time=1.0, output_interval=0.1,
                     start_values={{"fault_kind": 4, "fault_time": 0.3}})
        print("survived")
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0 and "survived" not in res.stdout
    assert "injected fault 'abort'" in res.stderr


def test_fault_time_tolerates_rounding_in_summed_steps(open_lti, fmi_version):
    """Eight steps of 0.1 sum to 0.7999999999999999: that step still starts 'at' 0.8."""
    f = _faulty(open_lti, fmi_version, 1, fault_time=0.8)
    for _ in range(8):
        f.step(0.1)
    assert f.t < 0.8
    with pytest.raises(FMICallException):
        f.step(0.1)


def test_communication_point_must_match_fmu_time(open_lti, fmi_version):
    f = open_lti(fmi_version, SV2)
    f.step(0.25)
    with pytest.raises(FMICallException):
        f.fmu.doStep(0.3, 0.1)
    assert any("currentCommunicationPoint" in m for _, m in f.messages)
    f.fmu.doStep(0.25 + 1e-15, 0.25)  # rounding-level differences are adopted
    assert f.get(["time"])[0] == 0.25 + 1e-15 + 0.25
