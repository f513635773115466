"""What a newcomer meets first: the schema an editor checks files against, defaults that
are the documented recommendations, warnings before a long run, reasons instead of blanks
and error messages in the file's own terms."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.scenario.experiment import Wave
from cosim.scenario.loading import load_experiment, parse_experiment

ROOT = Path(__file__).resolve().parents[2]
EXPERIMENTS = ROOT / "experiments"
IDEAL = EXPERIMENTS / "one_loop_ideal.yaml"


# ---------------------------------------------------------------- defaults


def test_the_wave_fill_defaults_to_the_recommended_energy_hold():
    # docs/results.md recommends energy_hold; every bundled experiment that sets a fill sets it
    assert Wave().fill == "energy_hold"
    text = IDEAL.read_text().replace("network: {kind: ideal}", "network: {kind: fixed, delay: 0.002, loss: 0.1}")
    experiment, _ = parse_experiment(text, "exp.yaml")
    assert "fill" not in text and experiment.loops[0].wave.fill == "energy_hold"


# ---------------------------------------------------------------- --set with *


def test_set_with_a_star_sets_every_loop_as_in_sweeps():
    experiment, _ = load_experiment(EXPERIMENTS / "single_hop.yaml", ["loops.*.sampling.period=0.02"])
    assert [lp.sampling.period for lp in experiment.loops] == [0.02, 0.02, 0.02]
    generated, _ = load_experiment(EXPERIMENTS / "large" / "grid_50_loops.yaml", ["loops.*.sampling.period=0.2"])
    assert len(generated.loops) == 50 and {lp.sampling.period for lp in generated.loops} == {0.2}


def test_cosim_run_takes_a_star_in_set(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(IDEAL), "--duration", "0.5", "--set", "loops.*.sampling.period=0.05",
                 "--set", "trace.level=off", "--out", str(out), "-q"])
    assert code == 0, capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    assert report["loops"][0]["sampling_time"] == 0.05


def test_a_bad_value_under_a_star_names_the_override(capsys):
    code = main(["run", str(EXPERIMENTS / "single_hop.yaml"), "--set", "loops.*.sampling.period=-1", "-q"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1
    assert err.startswith("cosim: error: --set loops.*.sampling.period=-1: loops.0.sampling.period: "), err
