"""What a newcomer meets first: the schema an editor checks files against, defaults that
are the documented recommendations, warnings before a long run, reasons instead of blanks
and error messages in the file's own terms."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import jsonschema
import pytest
import yaml
from pydantic import ValidationError

from cosim.cli import main
from cosim.scenario.experiment import Experiment, Wave
from cosim.scenario.loading import load_experiment, parse_experiment

ROOT = Path(__file__).resolve().parents[2]
EXPERIMENTS = ROOT / "experiments"
IDEAL = EXPERIMENTS / "one_loop_ideal.yaml"
CORPUS = ROOT / "tests" / "bad_experiments"
BUNDLED = sorted(EXPERIMENTS.rglob("*.yaml"))
SWEEPS = [p for p in BUNDLED if p.parent.name == "sweeps"]


# ---------------------------------------------------------------- the schema


def schema(name: str) -> dict:
    return json.loads((ROOT / "schema" / name).read_text())


class Yaml12(yaml.SafeLoader):
    """YAML as an editor reads it (1.2): ``2.0e6`` is a number, not PyYAML's 1.1 string."""


Yaml12.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
                             list("-+0123456789."))


def read(path: Path):
    return yaml.load(path.read_text(), Loader=Yaml12)


@pytest.mark.parametrize("argv,name", [([], "experiment.json"), (["--sweep"], "sweep.json")])
def test_the_committed_schemas_are_what_cosim_schema_prints(argv, name, capsys):
    assert main(["schema", *argv]) == 0
    printed = capsys.readouterr().out
    assert printed == (ROOT / "schema" / name).read_text(), f"schema/{name} is stale: cosim schema {' '.join(argv)} > schema/{name}"
    jsonschema.Draft202012Validator.check_schema(json.loads(printed))


def test_the_schema_carries_the_docs_and_units():
    s = schema("experiment.json")
    assert s["description"].startswith("An experiment file")
    assert s["$defs"]["Sampling"]["description"].startswith("How the loop's sampling time")
    assert s["properties"]["duration"]["unit"] == "s" and s["properties"]["duration"]["description"] == "in seconds"
    assert s["$defs"]["PacketNetwork"]["properties"]["tx_range"]["unit"] == "m"
    assert "from" in s["$defs"]["Metrics"]["properties"]


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: str(p.relative_to(EXPERIMENTS)))
def test_every_bundled_file_names_its_schema_and_passes_it(path):
    name = "sweep.json" if path in SWEEPS else "experiment.json"
    first = path.read_text().splitlines()[0]
    assert first == f"# yaml-language-server: $schema={os.path.relpath(ROOT / 'schema' / name, path.parent)}"
    jsonschema.validate(read(path), schema(name))


# the error kinds a JSON Schema can express: types, bounds, literals, keys, patterns, sizes
# (not finiteness, the references between fields or what the loader checks beyond the schema)
SCHEMA_KINDS = {"extra_forbidden", "literal_error", "union_tag_invalid", "greater_than", "greater_than_equal", "less_than",
                "less_than_equal", "float_parsing", "float_type", "int_parsing", "int_type", "int_from_float",
                "bool_parsing", "bool_type", "string_type", "dict_type", "model_type", "model_attributes_type", "list_type",
                "tuple_type", "too_short", "too_long", "string_too_short", "string_too_long", "string_pattern_mismatch"}


def schema_errors() -> list[str]:
    """The corpus files whose every validation error is one of SCHEMA_KINDS."""
    names = []
    for path in sorted(CORPUS.glob("*.yaml")):
        if path.name.startswith("syntax_") or path.name == "expected.yaml":
            continue  # the YAML reader's refusals, before any schema
        raw = yaml.safe_load(path.read_text())
        if not isinstance(raw, dict) or "generate" in raw:
            continue  # the generator's input is checked first, by its own model
        try:
            Experiment.model_validate(raw)
        except ValidationError as e:
            if {err["type"] for err in e.errors()} <= SCHEMA_KINDS:
                names.append(path.name)
    return names


SCHEMA_ERRORS = schema_errors()


def test_the_schema_errors_of_the_corpus_are_many_and_of_every_kind():
    kinds = {name.split("_", 1)[0] for name in SCHEMA_ERRORS}
    assert len(SCHEMA_ERRORS) >= 30 and {"unknown", "type", "range", "cap", "mac", "name"} <= kinds, SCHEMA_ERRORS


@pytest.mark.parametrize("name", SCHEMA_ERRORS)
def test_the_schema_rejects_what_the_loader_rejects_as_a_schema_error(name):
    data = read(CORPUS / name)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(data, schema("experiment.json"))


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


# ---------------------------------------------------------------- error messages


@pytest.mark.parametrize("override,message", [
    # a value that fits none of a field's forms: every form, never the schema library's names for them
    ("loops.0.sampling.delay_requirement=optimum",
     "loops.0.sampling.delay_requirement: expected 'optimal' or a time in seconds, got 'optimum'"),
    ("loops.0.sampling.phase=-1", "loops.0.sampling.phase: expected 'aligned', 'random' or a time in seconds >= 0, got -1"),
    # bounds and types in the field's unit
    ("duration=-3", "duration: expected a time in seconds > 0, got -3"),
    ("network.tx_range=0", "network.tx_range: expected a distance in metres > 0, got 0"),
    ("network.capacity=2 Mbit/s", "network.capacity: expected a data rate in bit/s (a plain number, no unit), got '2 Mbit/s'"),
    ("network.packet_size=0", "network.packet_size: expected a size in bytes > 0, got 0"),
    ("network.dcf.cw_min=0", "network.dcf.cw_min: expected an integer >= 1, got 0"),
    ("network.kind=wifi", "network.kind: expected 'fixed', 'ideal', 'ns3' or 'packet', got 'wifi'"),
    # every valid key, none cut off
    ("loops.0.plant.colour=red", "loops.0.plant: unknown key 'colour' (expected one of: disturbance, fmi, fmu, gains, input, "
     "input_scale, interface, isolate, linearization, node, output, output_scale, output_timing, parameters, ssp, states, system)"),
])
def test_error_messages_name_the_allowed_forms_and_units(override, message, capsys):
    code = main(["run", str(EXPERIMENTS / "single_hop.yaml"), "--set", override, "-q"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.strip() == f"cosim: error: --set {override}: {message}"
    assert "literal[" not in err and "constrained-" not in err and "keys)" not in err


# ---------------------------------------------------------------- reasons instead of blanks


def test_a_run_shorter_than_the_metrics_window_says_why_it_has_no_tracking_error(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(EXPERIMENTS / "single_hop.yaml"), "--duration", "5", "--set", "trace.level=off",
                 "--out", str(out)])
    printed = capsys.readouterr().out
    why = "run shorter than the metrics window: it starts at 20 s, the run ends at 5 s (metrics.from sets the start)"
    assert code == 0
    assert f"tracking error: {why}" in printed.splitlines()  # once, for every loop
    report = json.loads((out / "report.json").read_text())
    assert all(lp["tracking_error"] is None and lp["missing"] == {"tracking_error": why} for lp in report["loops"])
    assert f"- tracking error: {why}" in (out / "report.md").read_text()


def test_metrics_from_sets_the_window(tmp_path):
    exp, _ = load_experiment(IDEAL, ["duration=2", "trace.level=off", "metrics.from=1"])
    assert exp.metrics_from == 1 and exp.reference.period == 20
    from cosim.run import run_experiment

    report = run_experiment(exp, tmp_path / "run", progress=False, plots=False)
    assert report["metrics_from"] == 1
    assert report["loops"][0]["tracking_error"] is not None and "missing" not in report["loops"][0]
    default, _ = load_experiment(IDEAL)
    assert default.metrics_from == default.reference.period  # the rule without metrics.from


def test_a_sweep_of_short_variants_says_why_it_drew_no_plot(tmp_path, capsys):
    sweep = tmp_path / "short.yaml"
    sweep.write_text(f"name: short\nbase: {IDEAL}\nset: {{duration: 1, trace.level: 'off'}}\n"
                     "grid: {loops.*.sampling.period: [0.05, 0.1]}\n")
    code = main(["sweep", str(sweep), "--workers", "1", "--out", str(tmp_path / "out")])
    printed = capsys.readouterr().out
    why = ("no sweep.png: no completed variant has a tracking error: run shorter than the metrics window: "
           "it starts at 20 s, the run ends at 1 s (metrics.from sets the start)")
    assert code == 0 and not (tmp_path / "out" / "sweep.png").exists()
    assert f"  {why}" in printed.splitlines()
    assert why.replace("no sweep.png", "No sweep.png") in (tmp_path / "out" / "sweep.md").read_text()


# ---------------------------------------------------------------- a long run says so


def test_a_run_of_more_than_a_minute_says_so_before_it_starts(tmp_path, capsys, monkeypatch):
    import cosim.run

    started = []

    def run_experiment(*args, **kwargs):  # stands in for the hour-long run: stopped at once
        started.append(capsys.readouterr().err)
        raise KeyboardInterrupt

    monkeypatch.setattr(cosim.run, "run_experiment", run_experiment)
    code = main(["run", str(EXPERIMENTS / "single_hop.yaml"), "--set", "duration=60000", "-q", "--out", str(tmp_path / "o")])
    assert code == 130 and len(started) == 1
    notice = started[0].splitlines()  # printed before the run began, under -q too
    assert len(notice) == 1 and notice[0].startswith("cosim: this run is estimated at ≈ ") and " min wall (" in notice[0]


def test_the_long_run_notice_is_for_runs_over_about_a_minute():
    from cosim.scenario import budget

    short, _ = load_experiment(EXPERIMENTS / "single_hop.yaml")
    long, _ = load_experiment(EXPERIMENTS / "single_hop.yaml", ["duration=60000"])
    assert budget.estimate(short).wall_time < budget.LONG_RUN < budget.estimate(long).wall_time
    assert budget.long_run_notice(budget.estimate(short)) is None
    assert "Ctrl-C stops it" in budget.long_run_notice(budget.estimate(long))


def test_no_plots_writes_the_trace_and_the_report_and_no_figure(tmp_path):
    out = tmp_path / "run"
    assert main(["run", str(ROOT / "experiments" / "single_hop.yaml"), "--duration", "1", "--out", str(out), "-q",
                 "--no-plots"]) == 0
    assert (out / "report.json").is_file() and (out / "report.md").is_file() and (out / "trace.mcap").is_file()
    assert not list(out.glob("*.png"))
