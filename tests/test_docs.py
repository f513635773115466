"""The documentation: a short README, no development history in the prose or the code's
comments, a field reference that is the schema's, a strict MkDocs build, and shell blocks
marked runnable that run as written.

A runnable block is a ```sh fence right after an HTML comment ``<!-- runnable -->`` in
README.md or docs/. The blocks run in order, each distinct block once, from a copy of the
repository tree, with ``cosim run`` and ``cosim network`` shortened to ``--duration 2``."""

import ast
import importlib.util
import io
import os
import re
import shutil
import subprocess
import sys
import tokenize
import types
import typing
from pathlib import Path

import pytest
from pydantic import BaseModel

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PROSE = [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]
CODE_DIRS = ("cosim", "benchmarks", "tests", "network", "fmus")
RUNNABLE = re.compile(r"<!-- runnable -->\s*\n```(?:sh|bash)\n(.*?)\n```", re.S)
SETUP_RUN = "python3 -m venv .venv && .venv/bin/pip install -q -e . && .venv/bin/cosim run experiments/single_hop.yaml"
SETUP_TEST = "python3 -m venv .venv && .venv/bin/pip install -q -e '.[test,ns3]' && .venv/bin/python -m pytest -q"

# development history: work periods, tracker numbers, what someone tried
HISTORY = [re.compile(p, re.I) for p in (
    r"\bsessions?\b",
    r"\bissues? #?\d+",
    r"\bissue #",
    r"\bwe tried\b",
    r"\bleft alone\b",
    r"\bthe issue(?:'s)?\b",
)]
PROSE_HISTORY = [re.compile(r"(?<![.\w])v1\b")]  # an earlier version's numbers (in code, v1 is a symbol)


def gen_reference() -> types.ModuleType:
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------- (a) the front door


def test_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 210
    # the two set-up commands, verbatim (CI runs the second: .ci/run), the main job first
    blocks = re.findall(r"```sh\n(.*?)\n```", text, re.S)
    assert blocks[0] == SETUP_RUN
    assert blocks[1] == SETUP_TEST
    assert SETUP_TEST in (ROOT / ".ci" / "run").read_text()


# ---------------------------------------------------------------- (b) no history


def _hits(text: str, where: str, patterns=HISTORY) -> list[str]:
    return [f"{where}: {m.group(0)!r} in {line.strip()[:100]!r}"
            for line in text.splitlines() for p in patterns for m in [p.search(line)] if m]


def test_no_development_history_in_the_prose():
    hits = [h for path in PROSE
            for h in _hits(path.read_text(encoding="utf-8"), str(path.relative_to(ROOT)), HISTORY + PROSE_HISTORY)]
    assert not hits, "\n".join(hits)


def comments_and_docstrings(source: str) -> list[tuple[int, str]]:
    """(line, text) of every comment and docstring of a Python source."""
    out = [(tok.start[0], tok.string) for tok in tokenize.generate_tokens(io.StringIO(source).readline)
           if tok.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                out.append((node.body[0].lineno, doc))
    return out


def test_no_development_history_in_code_comments_and_docstrings():
    hits = []
    for folder in CODE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for line, text in comments_and_docstrings(path.read_text(encoding="utf-8")):
                hits += _hits(text, f"{path.relative_to(ROOT)}:{line}")
    assert not hits, "\n".join(hits)


def test_the_history_check_sees_what_it_should():
    # the words put together here, so that this file does not itself speak of history
    session, issue = "sess" + "ion", "iss" + "ue"
    source = f'"""Fixed in {session} 13."""\nx = 1  # see {issue} 17\ny = "{issue} 5 in a string is code"\n'
    found = [h for line, text in comments_and_docstrings(source) for h in _hits(text, str(line))]
    assert len(found) == 2


# ---------------------------------------------------------------- (c) the field reference


def test_field_reference_is_the_one_the_schema_generates(tmp_path):
    out = tmp_path / "experiment.md"
    assert gen_reference().main(["--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == (DOCS / "reference" / "experiment.md").read_text(encoding="utf-8"), \
        "docs/reference/experiment.md is out of date: run python docs/gen_reference.py"


def _models(annotation) -> list[tuple[type[BaseModel], str]]:
    """Independent of the generator: the models a field's type holds, with the path step."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _models(args[0])
    if origin in (typing.Union, types.UnionType):
        return [m for a in args for m in _models(a)]
    if origin is list:
        return [(m, ".".join(filter(None, ("N", s)))) for m, s in _models(args[0])]
    if origin is dict:
        return [(m, ".".join(filter(None, ("KEY", s)))) for m, s in _models(args[1])]
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [(annotation, "")]
    return []


def _paths(model: type[BaseModel], prefix: str) -> set[str]:
    found = set()
    for name, info in model.model_fields.items():
        path = prefix + name
        found.add(path)
        for sub, step in _models(info.annotation):
            found |= _paths(sub, f"{path}.{step}." if step else f"{path}.")
    return found


def _sections(text: str) -> dict[str, str]:
    parts = re.split(r"^## (.+)$", text, flags=re.M)
    return {parts[i]: parts[i + 1] for i in range(1, len(parts), 2)}


def test_field_reference_covers_every_field_of_the_schema():
    from cosim.scenario.experiment import Experiment, Generate
    from cosim.sweep.spec import SweepFile

    sections = _sections((DOCS / "reference" / "experiment.md").read_text(encoding="utf-8"))
    expected: dict[str, set[str]] = {"The experiment file: top level": set(Experiment.model_fields)}
    for name, info in Experiment.model_fields.items():
        models = _models(info.annotation)
        if len(models) > 1:  # a union: one section per kind
            for sub, _ in models:
                kind = typing.get_args(sub.model_fields["kind"].annotation)[0]
                expected[f"`{name}` (kind: {kind})"] = _paths(sub, f"{name}.")
        elif models:
            sub, step = models[0]
            expected[f"`{name}`"] = _paths(sub, f"{name}.{step}." if step else f"{name}.")
    expected["`generate` (instead of `loops`)"] = _paths(Generate, "generate.")
    expected["The sweep file"] = _paths(SweepFile, "")
    assert sum(len(v) for v in expected.values()) > 300
    for heading, paths in expected.items():
        assert heading in sections, f"no section {heading!r}"
        rows = set(re.findall(r"^\| `([^`]+)` \|", sections[heading], flags=re.M))
        assert paths <= rows, f"{heading}: not documented: {sorted(paths - rows)}"
        for row in sections[heading].splitlines()[2:]:
            if row.startswith("| `"):
                cells = re.split(r"(?<!\\)\|", row)
                assert cells[2].strip() and cells[3].strip(), f"{heading}: no type or default in {row}"


# ---------------------------------------------------------------- (d) the strict build


def test_the_docs_build_in_strict_mode(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-f", str(ROOT / "mkdocs.yml"),
                           "-d", str(tmp_path / "site")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (tmp_path / "site" / "reference" / "experiment" / "index.html").is_file()


# ---------------------------------------------------------------- (e) runnable commands


def runnable_blocks() -> list[tuple[str, str]]:
    """(where, block) of every runnable block, README first, each distinct block once."""
    seen, out = set(), []
    for path in PROSE:
        for block in RUNNABLE.findall(path.read_text(encoding="utf-8")):
            if block not in seen:
                seen.add(block)
                out.append((str(path.relative_to(ROOT)), block))
    return out


def shortened(block: str, seconds: float = 2) -> str:
    """The block with every `cosim run` / `cosim network` at --duration SECONDS."""
    lines = []
    for line in block.splitlines():
        parts = []
        for part in line.split("&&"):
            if re.match(r"\s*cosim (run|network)\b", part):
                if "--duration" in part:
                    part = re.sub(r"--duration[ =]\S+", f"--duration {seconds:g}", part)
                else:
                    part = part.rstrip() + f" --duration {seconds:g} "
            parts.append(part)
        lines.append("&&".join(parts))
    return "\n".join(lines)


def test_runnable_blocks_are_few_and_cover_the_front_door():
    blocks = runnable_blocks()
    assert 3 <= len(blocks) <= 8
    readme = [b for where, b in blocks if where == "README.md"]
    assert len(readme) >= 3
    assert all(line.startswith("cosim ") for _, b in blocks for line in b.splitlines())
    assert shortened("cosim run a.yaml --duration 60 --out x") == "cosim run a.yaml --duration 2 --out x"
    assert shortened("cosim fmu build --out d && cosim network a.yaml").endswith("cosim network a.yaml --duration 2 ")


def test_runnable_blocks_run_as_written(tmp_path):
    tree = tmp_path / "repo"
    shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(
        ".git", ".venv", "runs", "sweeps", "site", "__pycache__", "*.egg-info", "build", ".pytest_cache"))
    bin_dir = Path(sys.executable).parent
    env = os.environ | {"PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONPATH": str(tree),
                        "MPLBACKEND": "Agg"}
    if shutil.which("cosim", path=env["PATH"]) is None:
        pytest.skip(f"no cosim console script beside {sys.executable} (pip install -e .)")
    for where, block in runnable_blocks():
        script = shortened(block)
        done = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", script], cwd=tree, env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f"{where}:\n{script}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
