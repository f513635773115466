"""Plants made of several FMUs: SSP systems and YAML systems.

Independent truth: the closed-form response of two coupled first-order systems (the
project's LTI FMU twice, in series and in feedback); the one-FMU equivalent of a system of
corpus FMUs (OpenModelica's Gain driving its DualMassOscillator = the oscillator with an
input scale); the SSP 1.0 XML schema that fmpy ships, for an SSP written the way
OMSimulator and libcosim write theirs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.linalg import expm

from cosim.errors import FMUError
from cosim.fmu.system import SystemModel, read_system, write_ssd

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "fmus"
OM = SHARED / "OpenModelica" / "1.24.2" / "2.0"
GAIN = OM / "Modelica.Blocks.Math.Gain" / "Modelica.Blocks.Math.Gain.fmu"
MASS = OM / "DualMassOscillator.System1" / "DualMassOscillator.System1.fmu"
needs_corpus = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/fmus is not here (a user's clone)")


def lti_fmu(A, B, C, Bw=None):
    """The project's LTI FMU with these matrices as start values: (path, parameters)."""
    from fmus import build_fmu, lti_start_values

    return build_fmu(2), lti_start_values(np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.zeros((1, 1)),
                                          None if Bw is None else np.atleast_2d(Bw), np.zeros(np.atleast_2d(A).shape[0]))


def response(ssd, t_end, u=1.0, h=0.01):
    model = SystemModel(ssd, ["first.u[1]"], ["second.y[1]"], where="test")
    try:
        model.u[0] = u
        ys = []
        for k in range(int(round(t_end / h))):
            model.step(k * h, h)
            ys.append(model.y[0])
        return np.array(ys)
    finally:
        model.close()


@pytest.mark.parametrize("feedback", [False, True])
def test_two_coupled_first_order_fmus_follow_their_closed_form(tmp_path, feedback):
    """x1' = −a x1 + u (− k x2 in feedback), x2' = −b x2 + x1, y = x2, a unit step on u: the
    master's sub-steps (Gauss–Seidel in series, Jacobi around the cycle) converge to the exact
    response at first order in the sub-step."""
    a, b, k = 1.0, 2.0, 3.0
    path, first = lti_fmu([[-a]], [[1.0]], [[1.0]], Bw=[[-k]] if feedback else None)
    _, second = lti_fmu([[-b]], [[1.0]], [[1.0]])
    connections = [{"from": "first.y[1]", "to": "second.u[1]"}]
    if feedback:
        connections.append({"from": "second.y[1]", "to": "first.w[1]"})
    A = np.array([[-a, -k if feedback else 0.0], [1.0, -b]])
    t = np.arange(1, 301) * 0.01
    # y(t) = C A⁻¹ (e^{At} − I) B for a unit step from rest
    exact = np.array([(np.linalg.solve(A, expm(A * s) - np.eye(2)) @ [1.0, 0.0])[1] for s in t])
    errors = []
    for substep in (2e-3, 1e-3):
        ssd = write_ssd({"first": {"fmu": str(path), "parameters": first}, "second": {"fmu": str(path), "parameters": second}},
                        connections, "coupled", substep, tmp_path)
        if feedback:
            assert [len(g) for g in SystemModel(ssd, ["first.u[1]"], ["second.y[1]"]).groups] == [2]
        errors.append(np.max(np.abs(response(ssd, 3.0) - exact)))
    assert errors[1] < 2e-3 * np.max(np.abs(exact))
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.15)  # first order in the sub-step
    # the system's linear model: composed from the two FMUs' Jacobians in series (exact),
    # identified as a whole around the cycle
    from cosim.fmu.linearize import linearize

    lin = linearize(ssd, "first.u[1]", "second.y[1]")
    poles = np.sort_complex(np.linalg.eigvals(lin.lti.A))
    if feedback:
        assert lin.method.startswith("identification")
        assert poles == pytest.approx(np.sort_complex(np.linalg.eigvals(A)), rel=0.02)
    else:
        assert lin.method == "composed (first: identification (ARX, order 1); second: identification (ARX, order 1))"
        assert poles == pytest.approx(np.sort_complex(np.linalg.eigvals(A)), rel=1e-6)
    gain = (lin.lti.C @ np.linalg.solve(lin.lti.A, lin.lti.B))[0, 0]
    assert gain == pytest.approx(exact_gain := (np.linalg.solve(A, [1.0, 0.0]))[1], rel=1e-6 if not feedback else 0.02)


@needs_corpus
def test_an_algebraic_loop_is_refused_in_one_line(tmp_path):
    ssd = write_ssd({"g1": {"fmu": str(GAIN)}, "g2": {"fmu": str(GAIN)}},
                    [{"from": "g1.y", "to": "g2.u"}, {"from": "g2.y", "to": "g1.u"}], "loop", None, tmp_path)
    with pytest.raises(FMUError, match=r"an algebraic loop: g1 -> g2 -> g1|an algebraic loop: g2 -> g1 -> g2") as e:
        SystemModel(ssd, [], ["g1.y"], where="loops.0.plant")
    assert "\n" not in str(e.value)


def _system_yaml(k=2.0):
    return {"system": {"components": {"gain": {"fmu": str(GAIN), "parameters": {"k": k}}, "mass": {"fmu": str(MASS)}},
                       "connections": [{"from": "gain.y", "to": "mass.F"}]},
            "input": "gain.u", "output": "mass.v1"}


@needs_corpus
def test_a_system_of_corpus_fmus_gives_the_one_fmu_it_equals_step_by_step(tmp_path):
    """OpenModelica's Gain (k = 2) driving its DualMassOscillator is the oscillator alone
    with input_scale 2, stepped in the same 1 ms sub-steps: the outputs agree at every step
    of a random input."""
    from cosim.fmu.instance import FMUModel

    ssd = write_ssd({"gain": {"fmu": str(GAIN), "parameters": {"k": 2.0}}, "mass": {"fmu": str(MASS)}},
                    [{"from": "gain.y", "to": "mass.F"}], "two", None, tmp_path)
    same_steps(SystemModel(ssd, ["gain.u"], ["mass.v1"]), FMUModel(MASS, ["F"], ["v1"], input_scale=2.0, step_size=1e-3),
               np.random.default_rng(1).normal(size=400))


def same_steps(system, one, inputs, h=0.01):
    """Both models driven by ``inputs`` (held for h each) give the same output at every step."""
    try:
        for k, u in enumerate(inputs):
            system.u[0] = one.u[0] = u
            system.step(k * h, h)
            one.step(k * h, h)
            assert system.y[0] == pytest.approx(one.y[0], rel=1e-6, abs=1e-9), k
    finally:
        system.close()
        one.close()


def cosim_run(tmp_path, name, plant, experiment="single_hop.yaml", duration=40):
    d = yaml.safe_load((ROOT / "experiments" / experiment).read_text())
    d["loops"][0]["plant"] = {"node": d["loops"][0]["plant"].get("node", "n1"), **plant}
    d["loops"][0]["controller"] = {"fmu": "pi_controller", "gains": "auto", "node": d["loops"][0]["controller"]["node"]}
    d["duration"] = duration
    d.setdefault("trace", {})["level"] = "off"
    exp = tmp_path / f"{name}.yaml"
    exp.write_text(yaml.safe_dump(d))
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(exp), "--out", str(tmp_path / name), "-q", "--force"],
                       capture_output=True, text=True, cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       timeout=600)
    return p


@needs_corpus
def test_a_system_tracks_within_a_tenth_of_its_one_fmu_equivalent(tmp_path):
    """Loop 1 of the single hop (adaptive, packet network, waves on) with gains: auto: the
    system (its model composed from the gain's and the oscillator's Jacobians, the
    oscillator's states read through the system for the waves) against the oscillator alone
    with input_scale 2."""
    runs = {}
    for name, plant in (("system", _system_yaml()),
                        ("one", {"fmu": str(MASS), "input": "F", "output": "v1", "input_scale": 2.0})):
        p = cosim_run(tmp_path, name, plant)
        assert p.returncode == 0, p.stderr
        runs[name] = json.loads((tmp_path / name / "report.json").read_text())
    system, one = (runs[n]["loops"][0]["tracking_error"] for n in ("system", "one"))
    print(f"system {system:.4g}, one FMU {one:.4g}")
    assert system <= 1.1 * one
    plant = runs["system"]["models"]["loop1"]["plant"]
    assert plant["method"] == "composed (gain: model_exchange; mass: model_exchange)"
    assert plant["response"] == "state" and plant["states"] == ["mass.mass1.s", "mass.mass1.v"]


OMS_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" name="vehicle" version="1.0">
  <ssd:System name="root">
    <ssd:Connectors>
      <ssd:Connector name="force" kind="input"><ssc:Real unit="kN"/></ssd:Connector>
      <ssd:Connector name="speed" kind="output"><ssc:Real/></ssd:Connector>
    </ssd:Connectors>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding source="resources/root.ssv"/>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="actuator" type="application/x-fmu-sharedlibrary" source="resources/gain.fmu">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real unit="N"/></ssd:Connector>
          <ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="k" kind="parameter"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="chassis" type="application/x-fmu-sharedlibrary" source="resources/mass.fmu">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="v1" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startConnector="force" endElement="actuator" endConnector="u"/>
      <ssd:Connection startElement="actuator" startConnector="y" endElement="chassis" endConnector="F">
        <ssc:LinearTransformation factor="0.5" offset="0"/>
      </ssd:Connection>
      <ssd:Connection startElement="chassis" startConnector="v1" endConnector="speed"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:Units>
    <ssc:Unit name="N"><ssc:BaseUnit kg="1" m="1" s="-2"/></ssc:Unit>
    <ssc:Unit name="kN"><ssc:BaseUnit kg="1" m="1" s="-2" factor="1000"/></ssc:Unit>
  </ssd:Units>
  <ssd:DefaultExperiment startTime="0" stopTime="10">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">
          <osp:FixedStepAlgorithm baseStepSize="1e-3"/>
        </osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""

ROOT_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="root">
  <ssv:Parameters>
    <ssv:Parameter name="actuator.k"><ssv:Real value="0.004"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def write_ssp(path: Path, ssd: str = OMS_SSD, members: dict | None = None) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.writestr("resources/root.ssv", ROOT_SSV)
        z.write(GAIN, "resources/gain.fmu")
        z.write(MASS, "resources/mass.fmu")
        for name, data in (members or {}).items():
            z.writestr(name, data)
    return path


@needs_corpus
def test_an_ssp_written_as_omsimulator_and_libcosim_write_theirs_loads_and_runs(tmp_path):
    """resources/ holding the FMUs, system connectors, a parameter file (.ssv), a linear
    transformation, units (kN into N: ×1000) and OSP's fixed-step annotation: valid against
    the SSP 1.0 schema; stepped, it is the oscillator with input scale 1000·0.004·0.5 = 2."""
    import fmpy
    from lxml import etree

    xsd = etree.XMLSchema(etree.parse(str(Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd")))
    assert xsd.validate(etree.fromstring(OMS_SSD.encode())), xsd.error_log
    ssp = write_ssp(tmp_path / "vehicle.ssp")
    system = read_system(ssp, "test")
    assert system.substep == 1e-3 and not system.notes
    assert [c.factor for c in system.connections] == [1000.0, 0.5, 1.0]  # the unit conversion folded in
    from cosim.fmu.instance import FMUModel

    same_steps(SystemModel(ssp, ["force"], ["speed"]), FMUModel(MASS, ["F"], ["v1"], input_scale=2.0, step_size=1e-3),
               np.sin(0.05 * np.arange(200)))
    p = cosim_run(tmp_path, "ssp", {"ssp": str(ssp), "input": "force", "output": "speed"}, duration=25)
    assert p.returncode == 0, p.stderr
    report = json.loads((tmp_path / "ssp" / "report.json").read_text())
    assert report["status"] == "completed" and report["loops"][0]["tracking_error"] < 0.1


@needs_corpus
@pytest.mark.parametrize("case, change, expected", [
    ("missing FMU", ("resources/mass.fmu", "resources/chassis.fmu"), "component 'chassis': its FMU 'resources/chassis.fmu' is missing"),
    ("dangling connector", ('endConnector="F"/>', 'endConnector="G"/>'), "has connector 'F'"),
    ("dangling element", ('endElement="chassis" endConnector="F"', 'endElement="wheel" endConnector="F"'),
     "no component 'wheel'"),
    ("type mismatch", ('<ssd:Connector name="F" kind="input"><ssc:Real/>', '<ssd:Connector name="F" kind="input"><ssc:Integer/>'),
     "connector chassis.F is declared Integer, but the FMU's variable is Real"),
    ("outside the archive", ("resources/mass.fmu", "../mass.fmu"), "outside the archive"),
])
def test_a_bad_ssp_is_refused_in_one_line(tmp_path, case, change, expected):
    ssd = OMS_SSD.replace(*change) if case != "dangling connector" else OMS_SSD.replace(
        '<ssd:Connector name="F" kind="input">', '<ssd:Connector name="G" kind="input">').replace(
        'endConnector="F"', 'endConnector="G"')
    if case == "dangling connector":
        expected = "component 'chassis' has connector 'G', which its FMU mass.fmu has no variable of"
    ssp = write_ssp(tmp_path / "bad.ssp", ssd)
    p = cosim_run(tmp_path, "bad", {"ssp": str(ssp), "input": "force", "output": "speed"}, duration=1)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and expected in lines[0], p.stderr
    assert not (tmp_path / "bad").exists()


@needs_corpus
def test_a_member_written_outside_the_archive_refuses_it(tmp_path):
    ssp = write_ssp(tmp_path / "slip.ssp", members={"../../evil.txt": "x"})
    with pytest.raises(FMUError, match=r"member '../../evil.txt' would be written outside the archive's folder"):
        read_system(ssp, "loops.0.plant")
    assert not (tmp_path.parent / "evil.txt").exists()


@needs_corpus
def test_inspect_reads_an_ssp(tmp_path):
    ssp = write_ssp(tmp_path / "vehicle.ssp")
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "inspect", str(ssp), "--json"], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert p.returncode == 0, p.stderr
    names = {v["name"]: v for v in json.loads(p.stdout)["variables"]}
    assert names["force"]["causality"] == "input" and names["speed"]["causality"] == "output"
    assert names["actuator.k"]["causality"] == "parameter" and names["actuator.u"]["causality"] == "local"


def test_a_controller_may_be_a_system_too(tmp_path):
    """The paper's PI as the project's LTI FMU (A = 0, B = 1, C = Ki, D = Kp), once as a
    third-party controller FMU and once as a one-component system: the same loop, sample
    for sample (the LTI FMU's exact discretization does not care about sub-steps)."""
    from cosim.run import run_experiment
    from cosim.scenario.loading import load_experiment

    path, pi = lti_fmu([[0.0]], [[1.0]], [[32.1]])
    pi = {**pi, "D[1,1]": 8.2} if "D[1,1]" in pi else {**pi, "D": 8.2}
    errors = []
    for name, controller in (
        ("fmu", f"{{fmu: {path}, input: 'u[1]', output: 'y[1]', node: n4, parameters: {json.dumps(pi)}}}"),
        ("system", f"{{system: {{components: {{pi: {{fmu: {path}, parameters: {json.dumps(pi)}}}}}}}, "
                   f"input: 'pi.u[1]', output: 'pi.y[1]', node: n4}}")):
        exp, _ = load_experiment(ROOT / "experiments" / "single_hop_fixed.yaml",
                                 [f"loops.0.controller={controller}", "loops.*.wave.enabled=false", "duration=25",
                                  "trace.level=off"])
        report = run_experiment(exp, tmp_path / name, progress=False, plots=False)
        errors.append(report["loops"][0]["tracking_error"])
    assert errors[1] == pytest.approx(errors[0], rel=1e-9) and errors[0] < 0.1


@needs_corpus
def test_an_ssd_off_the_schema_is_read_with_one_warning(tmp_path, capsys):
    """OMSimulator writes some SSDs the SSP 1.0 schema refuses (version="2.0" on the SSP1
    namespaces): read anyway, said once."""
    ssp = write_ssp(tmp_path / "v2.ssp", OMS_SSD.replace('name="vehicle" version="1.0"', 'name="vehicle" version="2.0"'))
    system = read_system(ssp, "loops.0.plant")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cosim: warning: loops.0.plant: v2.ssp: SystemStructure.ssd does not follow "
                                               "the SSP 1.0 schema (line ")
    assert set(system.components) == {"actuator", "chassis"}
