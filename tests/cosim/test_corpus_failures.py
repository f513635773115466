"""Real FMUs of ../shared/fmus that cannot be a loop's plant: one stderr line naming the
field and what to do, exit 2; and the reference about the plant's operating point."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
SHARED = Path(__file__).resolve().parents[3] / "shared" / "fmus"
needs_corpus = pytest.mark.skipif(not SHARED.is_dir(), reason=f"{SHARED} not found (the third-party FMUs live beside the project)")


def experiment(tmp_path, plant: dict, duration, **reference) -> list[str]:
    """The single hop's first loop on ``plant``: the arguments of ``cosim`` that run it."""
    d = yaml.safe_load((ROOT / "experiments" / "single_hop.yaml").read_text())
    d["loops"] = d["loops"][:1]
    d["loops"][0]["plant"] = {"node": "n1", **plant}
    d["reference"].update(reference)
    tmp_path.mkdir(parents=True, exist_ok=True)
    exp = tmp_path / "e.yaml"
    exp.write_text(yaml.safe_dump(d))
    return ["run", str(exp), "--out", str(tmp_path / "run"), "--duration", str(duration), "-q", "--force"]


def errors(stderr: str) -> list[str]:
    return [l for l in stderr.splitlines() if l.strip() and not l.startswith("cosim: warning")]


def cosim_run(tmp_path, plant: dict, duration=0.5, **reference):
    p = subprocess.run([sys.executable, "-m", "cosim.cli", *experiment(tmp_path, plant, duration, **reference)],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=600)
    return p.returncode, errors(p.stderr)


def cosim_run_here(capfd, tmp_path, plant: dict, duration=0.5, **reference):
    """As :func:`cosim_run`, through ``cosim.cli.main`` in this process (for a test of what
    the run gives, not of the process): the exit code and stderr's lines, the FMU's own
    writes to file descriptor 2 included."""
    from cosim.cli import main

    capfd.readouterr()
    rc = main(experiment(tmp_path, plant, duration, **reference))
    return rc, errors(capfd.readouterr().err)


def refused(tmp_path, plant: dict) -> str:
    rc, lines = cosim_run(tmp_path, plant)
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("cosim: error: "), (rc, lines)
    return lines[0]


@needs_corpus
def test_a_missing_shared_library_is_named_with_what_to_do(tmp_path):
    line = refused(tmp_path, {"fmu": str(SHARED / "more/JModelica.org_1.15_cs_PID_Controller.fmu"),
                              "input": "loadTorque.tau_constant", "output": "inertia1.phi"})
    assert "loops.0.plant.fmu: cannot load JModelica.org_1.15_cs_PID_Controller.fmu" in line
    assert "libgfortran.so.3, which is not installed" in line and "install it" in line


@needs_corpus
def test_a_missing_fmi_function_is_named(tmp_path):
    line = refused(tmp_path, {"fmu": str(SHARED / "more/EDALab_HIFSuite_2017.05_antlia_cs_uart.fmu"),
                              "input": "paddr", "output": "prdata"})
    assert "loops.0.plant.fmu: cannot load" in line and "does not export fmi2DeSerializeFMUstate" in line
    assert "re-export" in line


@needs_corpus
@pytest.mark.parametrize("fmu", ["more/Simulink_R2024b_cs_StateInitExample.fmu", "reference/2.0/VanDerPol.fmu"])
def test_no_real_input_is_said_as_such(tmp_path, fmu):
    out = {"more/Simulink_R2024b_cs_StateInitExample.fmu": "Integrator_out1"}.get(fmu, "x0")
    line = refused(tmp_path, {"fmu": str(SHARED / fmu), "output": out})
    assert f"loops.0.plant.input: {Path(fmu).name} has no Real input variable (it has no inputs at all)" in line
    assert "re-export it with a Real input" in line


@needs_corpus
def test_reference_is_about_the_operating_point_of_a_corpus_plant(tmp_path):
    """Dymola's pendulum starts at s = 0.5: its output v there is y_op; the run's reference
    is the sine around it, and around 0 with about: zero."""
    from cosim.fmu.linearize import linearize

    path = SHARED / "Dymola/2022x/2.0/SpringPendulumExtForce1D/SpringPendulumExtForce1D.fmu"
    y_op = linearize(path, "extForce", "spring.flange_b.s").lti.y_op
    assert abs(y_op - 0.5) < 1e-9
    from cosim.federates.signals import loop_reference
    from cosim.fmu.models import resolve_loop
    from cosim.scenario.loading import load_experiment

    for about, offset in (("operating_point", y_op), ("zero", 0.0)):
        exp, _ = load_experiment(ROOT / "experiments" / "single_hop.yaml",
                                 [f"loops.0.plant.fmu={path}", "loops.0.plant.input=extForce",
                                  "loops.0.plant.output=spring.flange_b.s", f"reference.about={about}"])
        ref = loop_reference(exp, resolve_loop(exp.loops[0], "loops.0")[0])
        assert ref.offset == pytest.approx(offset) and ref(exp.reference.period / 4) == pytest.approx(offset + 1.0)


def test_builtin_lti_with_x0_runs_its_sine_about_c_x0(tmp_path, capfd):
    """A built-in lti plant starting at x0 = 2 (y = 0.5 x): r is the sine around 1, or 0."""
    plant = {"fmu": "lti", "parameters": {"A": [[-1.0]], "B": [[1.0]], "C": [[0.5]], "D": [[0.0]], "x0": [2.0]}}
    for about, offset in (("operating_point", 1.0), ("zero", 0.0)):
        rc, lines = cosim_run_here(capfd, tmp_path / about, plant, duration=2.0, about=about, period=1.0)
        assert rc in (0, 1) and not lines, lines
        from mcap.reader import make_reader

        with open(tmp_path / about / "run" / "trace.mcap", "rb") as f:
            rs = [json.loads(m.data)["r"] for _, ch, m in make_reader(f).iter_messages() if ch.topic.startswith("/loop")
                  and "r" in json.loads(m.data)]
        assert rs and abs(sum(rs) / len(rs) - offset) < 0.15 and max(rs) == pytest.approx(offset + 1.0, abs=0.05)


@needs_corpus
def test_a_plant_is_told_the_runs_stop_time(tmp_path, capfd):
    """20-sim's Body_Block stops at its DefaultExperiment's 5 s ("Exceeded model finish time:
    5 > 5") unless setupExperiment gives it the run's stop time; told it, it runs 8 s. Its
    encoder counts whole steps: identified at ±0.1 (at ±0.001 it does not move)."""
    plant = {"fmu": str(SHARED / "more/20sim_unknown_cs_Body_Block.fmu"), "input": "servo_left_input",
             "output": "encoder_left_output", "linearization": {"amplitude": 0.1}}
    rc, lines = cosim_run_here(capfd, tmp_path, plant, duration=8)
    assert rc == 0, lines
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["status"] == "completed" and report["models"]["loop1"]["plant"]["response"] == "observer"
