"""Reading an experiment file: safe YAML (limits on size, depth and aliases), ``--set``
overrides, ``generate:`` expansion, the schema, the semantic checks and the budget — every
problem one :class:`~cosim.errors.ConfigError` line naming the file, line and field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from cosim.errors import ConfigError
from cosim.scenario.describe import _short, describe as _describe
from cosim.scenario.experiment import Experiment
from cosim.scenario.generate import expand_loops
from cosim.scenario.locations import locate


def load_experiment(path: str | Path, overrides: list[str] = (), force: bool = False) -> tuple[Experiment, dict]:
    """Load, override and validate an experiment file; return the model and the raw dict.

    ``overrides`` are ``PATH=VALUE`` strings: PATH is dotted (``loops.0.sampling.period``),
    VALUE is parsed as a YAML scalar or flow collection. ``force`` skips the resource
    budget (:mod:`cosim.scenario.budget`).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: {size / 1e6:.0f} MB: an experiment file is at most {MAX_FILE_BYTES // 10**6} MB "
                              f"(use generate: for many loops)")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such experiment file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read: {e}".splitlines()[0]) from None
    return parse_experiment(text, str(path), overrides, force=force)


MAX_FILE_BYTES = 16 * 10**6   # bytes of YAML text
MAX_DEPTH = 64                # nesting of mappings and sequences
MAX_NODES = 10**6             # YAML nodes, aliases expanded (a "billion laughs" file stops here)


def read_yaml(text: str, filename: str = "<string>") -> tuple[yaml.Node | None, Any]:
    """Safe YAML: (the node tree, for line numbers; the plain data). Any problem — syntax,
    a tag that would construct an object, a duplicate key, nesting or alias expansion past
    the limits — is one ConfigError line."""
    if len(text) > MAX_FILE_BYTES:
        raise ConfigError(f"{filename}: {len(text) / 1e6:.0f} MB of YAML: at most {MAX_FILE_BYTES // 10**6} MB")
    loader = None
    try:
        loader = yaml.SafeLoader(text)  # reads (and checks the characters of) the text at once
        root = loader.get_single_node()
        if root is not None:
            _check_tree(root, filename)
        raw = loader.construct_document(root) if root is not None else None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        context = getattr(e, "context", None) or ""
        if context.startswith("expected"):  # e.g. "expected a single document in the stream, but found another document"
            problem = f"{context}, {problem}"
        if isinstance(e, yaml.constructor.ConstructorError) and "could not determine a constructor" in problem:
            problem = f"{problem.split('for the tag')[-1].strip()} tag: only plain YAML data is accepted"
        raise ConfigError(f"{filename}{where}: invalid YAML: {' '.join(problem.split())}") from None
    except RecursionError:
        raise ConfigError(f"{filename}: invalid YAML: nested too deeply") from None
    except ValueError as e:  # e.g. an integer of more than 4300 digits
        raise ConfigError(f"{filename}: invalid YAML: {str(e).splitlines()[0]}") from None
    finally:
        if loader is not None:
            loader.dispose()
    return root, raw


def _check_tree(root: yaml.Node, filename: str) -> None:
    """Duplicate keys, nesting depth, recursive aliases and the size with aliases expanded."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: yaml.Node, depth: int) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        line = node.start_mark.line + 1
        if key in active:
            raise ConfigError(f"{filename}:{line}: invalid YAML: an alias refers to a node that contains it")
        if depth > MAX_DEPTH:
            raise ConfigError(f"{filename}:{line}: invalid YAML: nested deeper than {MAX_DEPTH} levels")
        total = 1
        if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
            active.add(key)
            if isinstance(node, yaml.MappingNode):
                seen: dict[tuple, int] = {}
                for k, _ in node.value:
                    if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                        if (k.tag, k.value) in seen:
                            raise ConfigError(f"{filename}:{k.start_mark.line + 1}: invalid YAML: duplicate key "
                                              f"{_short(k.value)} (first at line {seen[k.tag, k.value]})")
                        seen[k.tag, k.value] = k.start_mark.line + 1
                children = [c for pair in node.value for c in pair]
            else:
                children = node.value
            for child in children:
                total += size(child, depth + 1)
                if total > MAX_NODES:
                    raise ConfigError(f"{filename}:{line}: invalid YAML: more than {MAX_NODES:.0e} values with aliases "
                                      f"expanded")
            active.discard(key)
        sizes[key] = total
        return total

    size(root, 0)


def parse_experiment(text: str, filename: str = "<string>", overrides: list[str] = (),
                     force: bool = False) -> tuple[Experiment, dict]:
    """Validate an experiment given as YAML text (see :func:`load_experiment`).

    Beyond the schema: every node a loop or a route names exists, and the resources the
    run needs are within :mod:`cosim.scenario.budget`'s limits (unless ``force``). What needs the
    geometry — isolated nodes, connectivity — is :func:`check_network`.
    """
    root, raw = read_yaml(text, filename)
    if not isinstance(raw, dict):
        raise ConfigError(f"{filename}: expected a mapping of experiment fields at the top level")
    if "generate" in raw:  # overrides of the generated loops apply after the expansion
        for item in overrides:
            if not item.startswith("loops."):
                apply_override(raw, item, filename)
        expand_loops(raw, filename, root, overrides, force=force)
        overrides_left = [item for item in overrides if item.startswith("loops.")]
    else:
        overrides_left = overrides
    for item in overrides_left:
        apply_override(raw, item, filename)
    try:
        experiment = Experiment.model_validate(raw)
    except ValidationError as e:
        raise ConfigError(_describe(e, filename, root, raw, overrides)) from None
    except RecursionError:
        raise ConfigError(f"{filename}: a value is nested too deeply") from None
    from cosim.scenario import budget
    from cosim.scenario.network_checks import name_problem

    problem = name_problem(experiment)
    if problem is not None:
        raise ConfigError(locate(filename, root, *problem, overrides=overrides))
    if not force:
        budget.check(experiment, filename, root, overrides)
    return experiment, raw


def check_network(experiment: Experiment, filename: str = "<string>", text: str | None = None, overrides=()) -> None:
    """The checks that need the topology built: nodes out of range of everyone, loops whose
    plant and controller are not connected, explicit routes over missing links. A
    ConfigError line with file:line (``text`` is the file's YAML, for the lines)."""
    from cosim.scenario.network_checks import network_problem

    problem = network_problem(experiment)
    if problem is not None:
        root = None
        if text is not None:
            try:
                root = read_yaml(text, filename)[0]
            except ConfigError:
                pass
        raise ConfigError(locate(filename, root, *problem, overrides=overrides))


def expand_path(raw: Any, key: str, where: str = "", of: str = "the experiment") -> list[str]:
    """A dotted path with ``*`` parts, one per element of the list or mapping there:
    ``loops.*.sampling.period`` -> ``loops.0.sampling.period``, ``loops.1.sampling.period`` …"""
    if "*" not in key.split("."):
        return [key]
    paths: list[list[str]] = [[]]
    for part in key.split("."):
        if part != "*":
            paths = [p + [part] for p in paths]
            continue
        grown = []
        for p in paths:
            node = raw
            for k in p:
                node = node[int(k)] if isinstance(node, list) and k.isdigit() and int(k) < len(node) else (
                    node.get(k) if isinstance(node, dict) else None)
            if not isinstance(node, (list, dict)) or not node:
                raise ConfigError(f"{where or key}: '*' expects a list or mapping at {'.'.join(p) or '(top level)'} of {of}")
            grown += [p + [str(i)] for i in (range(len(node)) if isinstance(node, list) else node)]
        paths = grown
    return [".".join(p) for p in paths]


def apply_override(raw: dict, item: str, filename: str = "<string>") -> None:
    """Set one dotted ``PATH=VALUE`` in the raw experiment dict, creating mappings as needed;
    a ``*`` part sets it in every element of the list or mapping there (as in sweeps)."""
    path, sep, text = item.partition("=")
    if not sep or not path:
        raise ConfigError(f"--set {item!r}: expected PATH=VALUE, e.g. loops.0.sampling.period=0.01")
    if "*" in path.split("."):
        for each in expand_path(raw, path, f"--set {path}"):
            apply_override(raw, f"{each}={text}", filename)
        return
    try:
        value = read_yaml(text, "--set")[1] if text.strip() else ""
    except ConfigError:
        value = text
    keys = path.split(".")
    node: Any = raw
    for i, key in enumerate(keys):
        last = i == len(keys) - 1
        where = ".".join(keys[: i + 1])
        if isinstance(node, list):
            if not (key.isascii() and key.isdigit()) or int(key) >= len(node):
                raise ConfigError(f"--set {path}: {where!r} is not an index of a list of {len(node)}")
            key = int(key)
        elif isinstance(node, dict):
            if not last and key not in node:
                node[key] = {}
        else:
            raise ConfigError(f"--set {path}: {'.'.join(keys[:i])!r} is not a mapping or list")
        if last:
            node[key] = value
        else:
            node = node[key]
