"""Experiment files: the schema, --set overrides, and one-line errors that name file, line, field."""

from pathlib import Path

import pytest

from cosim.errors import ConfigError
from cosim.scenario.loading import load_experiment, parse_experiment

ROOT = Path(__file__).resolve().parents[2]
SINGLE_HOP = (ROOT / "experiments" / "single_hop_fixed.yaml").read_text()


def error_of(text, overrides=()):
    with pytest.raises(ConfigError) as info:
        parse_experiment(text, "exp.yaml", list(overrides))
    message = str(info.value)
    assert "\n" not in message
    return message


def test_bundled_experiments_load():
    for path in (ROOT / "experiments").glob("*.yaml"):
        experiment, _ = load_experiment(path)
        assert experiment.loops


def test_single_hop_has_the_paper_parameters():
    e, _ = load_experiment(ROOT / "experiments" / "single_hop_fixed.yaml")
    assert e.duration == 180 and len(e.loops) == 3
    assert e.network.capacity == 2e6 and e.network.packet_size == 260
    assert [lp.plant.disturbance is not None for lp in e.loops] == [False, True, True]
    assert all(lp.plant.fmu == "robot_joint" and lp.controller.fmu == "pi_controller" for lp in e.loops)


@pytest.mark.parametrize("old,new,expected", [
    ("period: 0.0125}", "perod: 0.0125}", "exp.yaml:25: loops.0.sampling: unknown key 'perod' (did you mean 'period'?)"),
    ("duration: 180 ", "duration: -3 ", "exp.yaml:7: duration: expected a time in seconds > 0"),
    ("delay: 0.005", "delay: fast", "exp.yaml:15: network.delay: expected a time in seconds, got 'fast'"),
    ("kind: fixed", "kind: wifi", "exp.yaml:14: network.kind: expected 'fixed', 'ideal', 'ns3' or 'packet', got 'wifi'"),
    ("name: loop2", "name: loop1", "loops: duplicate loop name 'loop1'"),
    ("loss: 0.0", "loss: 1.5", "exp.yaml:16: network.loss: expected a number < 1"),
    ("policy: fixed", "policy: sometimes", "loops.0.sampling.policy: expected 'fixed' or 'adaptive', got 'sometimes'"),
    ("loops:", "loops: [", "exp.yaml:22: invalid YAML"),
    ("seed: 1", "seed: !!python/object/apply:os.system ['true']", "invalid YAML"),
])
def test_bad_fields_give_one_line_with_file_line_and_field(old, new, expected):
    assert old in SINGLE_HOP
    assert expected in error_of(SINGLE_HOP.replace(old, new, 1))


def test_set_overrides_any_field_by_its_dotted_path():
    e, _ = parse_experiment(SINGLE_HOP, "exp.yaml", ["loops.0.sampling.period=0.01", "network.delay=0.02", "seed=9"])
    assert e.loops[0].sampling.period == 0.01 and e.network.delay == 0.02 and e.seed == 9
    assert e.loops[1].sampling.period == 0.0125


@pytest.mark.parametrize("override,expected", [
    ("seed=abc", "--set seed=abc: seed: expected an integer"),
    ("loops.7.sampling.period=1", "'loops.7' is not an index of a list of 3"),
    ("nosuch=1", "unknown key 'nosuch'"),
    ("noequals", "expected PATH=VALUE"),
])
def test_bad_overrides(override, expected):
    assert expected in error_of(SINGLE_HOP, [override])


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such experiment file"):
        load_experiment(tmp_path / "nope.yaml")


@pytest.mark.parametrize("old,new,expected", [
    ("seed: 1\n", "seed: 1\nseed: 2\n", "exp.yaml:9: invalid YAML: duplicate key 'seed' (first at line 8)"),
    ("name: single_hop_fixed", "name: ../out", "exp.yaml:6: name: expected a name without '/'"),
    ("seed: 1", "seed: &a [*a]", "invalid YAML"),
    ("seed: 1", "seed: 1" + "0" * 5000, "exp.yaml: invalid YAML: Exceeds the limit (4300 digits)"),
    ("packet_size: 260", "packet_size: 70000", "network.packet_size: expected a size in bytes <= 65535"),
])
def test_unsafe_or_ambiguous_yaml_is_refused(old, new, expected):
    assert old in SINGLE_HOP
    assert expected in error_of(SINGLE_HOP.replace(old, new, 1))


def test_error_messages_stay_one_line_and_indices_are_ascii():
    assert "\n" not in error_of(SINGLE_HOP, ["seed='\n\n'"])
    assert "is not an index" in error_of(SINGLE_HOP, ["loops.\u0663.sampling.period=1"])  # an Arabic-Indic 3
