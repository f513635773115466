"""Bad input never gets far: every file of tests/bad_experiments/ makes ``cosim run`` print
one line ``cosim: error: <file>:<line>: <field>: <what was expected>``, exit 2 and write
nothing; and the loader, fuzzed, raises nothing but ConfigError.

The corpus is grouped by the file names' first word (``syntax_``, ``unknown_``, ``type_``,
``range_``, ``ref_``, ``net_``, ``cap_``, ``mac_``, ``dup_``, ``budget_``, ``name_``);
``expected.yaml`` holds each file's expected substring and, where known, its line.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.cli import main
from cosim.errors import ConfigError
from cosim.scenario.loading import parse_experiment

ROOT = Path(__file__).resolve().parents[2]
CORPUS = ROOT / "tests" / "bad_experiments"
EXPECTED = yaml.safe_load((CORPUS / "expected.yaml").read_text())
FILES = sorted(p.name for p in CORPUS.glob("*.yaml") if p.name != "expected.yaml")
CATEGORIES = {"syntax", "unknown", "type", "range", "ref", "net", "cap", "mac", "dup", "budget", "name"}


def category(name: str) -> str:
    return name.split("_", 1)[0]


def tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


def test_the_corpus_covers_every_category():
    counts = Counter(category(name) for name in FILES)
    print(f"\n{len(FILES)} bad experiment files: " + ", ".join(f"{c} {n}" for c, n in sorted(counts.items())))
    assert len(FILES) >= 40
    assert set(counts) == CATEGORIES, set(counts) ^ CATEGORIES
    assert all(n >= 3 for n in counts.values()), counts
    assert sorted(EXPECTED) == FILES  # every file has its expectation, and only those


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    """An empty working directory and an empty parent for --out: both must stay empty."""
    cwd, parent = tmp_path / "cwd", tmp_path / "runs"
    cwd.mkdir()
    parent.mkdir()
    monkeypatch.chdir(cwd)
    return cwd, parent


def check(name: str, code: int, stderr: str, stdout: str, sandbox) -> None:
    cwd, parent = sandbox
    want = EXPECTED[name]
    path = CORPUS / name
    lines = stderr.splitlines()
    assert code == 2, (name, code, stderr)
    assert len(lines) == 1, stderr
    line = lines[0]
    prefix = f"cosim: error: {path}:" + (f"{want['line']}:" if "line" in want else "")
    assert line.startswith(prefix), (line, prefix)
    assert want["error"] in line, (line, want["error"])
    assert "Traceback" not in stderr and stdout == ""
    assert tree(parent) == [] and tree(cwd) == []  # no --out directory, no partial one, nothing executed


@pytest.mark.parametrize("name", FILES)
def test_each_bad_file_is_one_line_exit_2_and_writes_nothing(name, sandbox, capsys):
    code = main(["run", str(CORPUS / name), "--out", str(sandbox[1] / "out"), "-q"])
    captured = capsys.readouterr()
    check(name, code, captured.err, captured.out, sandbox)


SUBPROCESS_CASES = ["syntax_python_object.yaml", "unknown_key_perod.yaml", "net_unroutable_pair.yaml",
                    "budget_million_nodes.yaml", "dup_node_name.yaml"]


def test_the_real_cli_in_a_subprocess(sandbox):
    """The entry point as a user runs it (in parallel: each start costs about a second)."""
    procs = {name: subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(CORPUS / name), "--out",
                                     str(sandbox[1] / "out"), "-q"], cwd=sandbox[0], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True) for name in SUBPROCESS_CASES}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        check(name, proc.returncode, err, out, sandbox)


# ---------------------------------------------------------------- fuzzing the loader

BASES = [(ROOT / "experiments" / name).read_text() for name in
         ("single_hop_fixed.yaml", "single_hop.yaml", "multi_hop_grid.yaml", "one_loop_ideal.yaml")]
BASES.append((ROOT / "experiments" / "large" / "grid_50_loops.yaml").read_text()
             .replace("rows: 10, cols: 10", "rows: 4, cols: 4").replace("count: 50", "count: 4"))
RAW = [yaml.safe_load(text) for text in BASES]

SCALARS = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-10, max_value=100),
    st.sampled_from([0, -1, 2**31, 2**63, 10**18, 10**400, 10**6, 10**9]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e-300, 1e300, -0.0, 5e-324, 1e-6]),
    st.text(max_size=12),
    st.sampled_from(["10s", "fast", "", "n1", "n99", "loop1", "auto", "optimal", "packet", "../x", "a/b", "off", "~",
                     "*", "!!python/object/apply:os.system ['true']", "0x10", "1e3", ".inf", "null"]),
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                      max_leaves=6)
FRAGMENTS = st.sampled_from([
    "\t", ":", ": :", "- ", "[", "]", "{", "}", "&a", "*a", "*nope", "!!python/object:os.system", "!!binary x", "? ",
    "---\n", "...\n", "%YAML 1.1\n", "'", '"', "#", "|\n", ">\n", "<<: *a\n", "\x00", "\ufeff", "\x85", "key: [" * 40,
    "a: &a [*a]\n", "\n  - ", "10s", "1e999", "-.inf", "0o17", "2001-12-14", "=", "\\", "\udcff"])


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated(draw):
    """One mutation of a bundled experiment: YAML text (and --set overrides) to load."""
    i = draw(st.integers(0, len(BASES) - 1))
    kind = draw(st.sampled_from(["delete", "rename", "retype", "retype", "fragment", "bytes", "override"]))
    if kind in ("fragment", "bytes"):
        text = BASES[i]
        at = draw(st.integers(0, len(text)))
        if kind == "fragment":
            piece = draw(FRAGMENTS)
        else:
            piece = draw(st.binary(max_size=12)).decode(draw(st.sampled_from(["utf-8", "latin-1"])), errors="replace")
        cut = draw(st.integers(0, 8))
        return text[:at] + piece + text[at + cut:], []
    raw = yaml.safe_load(BASES[i])
    paths = [p for p in _paths(raw) if p]
    path = draw(st.sampled_from(paths))
    if kind == "override":
        value = draw(st.one_of(SCALARS.map(lambda v: yaml.safe_dump(v, default_flow_style=True).strip()
                                           .removesuffix("...").strip()), st.text(max_size=10)))
        dotted = ".".join(map(str, path)) if draw(st.booleans()) else draw(st.text(max_size=12))
        return BASES[i], [f"{dotted}={value}"]
    parent = raw
    for key in path[:-1]:
        parent = parent[key]
    key = path[-1]
    if kind == "delete":
        del parent[key]
    elif kind == "rename" and isinstance(parent, dict):
        parent[draw(st.text(max_size=10))] = parent.pop(key)
    else:
        parent[key] = draw(VALUES)
    return yaml.safe_dump(raw, sort_keys=draw(st.booleans()), default_flow_style=draw(st.sampled_from([None, True]))), []


COUNT = {"examples": 0, "valid": 0}


@settings(max_examples=600, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(mutated())
def test_the_loader_raises_only_config_errors(case):
    text, overrides = case
    COUNT["examples"] += 1
    try:
        experiment, _ = parse_experiment(text, "fuzz.yaml", overrides)
    except ConfigError as e:
        message = str(e)
        assert message and "\n" not in message and "Traceback" not in message
        return
    COUNT["valid"] += 1
    assert experiment.loops and experiment.duration > 0


def test_fuzz_count():
    """Runs after the fuzz test (file order): how many examples it tried, how many loaded."""
    if COUNT["examples"]:
        print(f"\nfuzzed the loader with {COUNT['examples']} examples, {COUNT['valid']} of them valid")
