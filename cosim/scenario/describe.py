"""A pydantic validation error as the project's one line: the file, the line, the field by
its dotted path and what was expected (the nearest valid key for an unknown one)."""

from __future__ import annotations

import difflib
import re
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from cosim.scenario.experiment import _NETWORK_KINDS, Experiment
from cosim.scenario.locations import yaml_line


_EXPECTED = {
    "greater_than": "expected a number > {gt}",
    "greater_than_equal": "expected a number >= {ge}",
    "less_than": "expected a number < {lt}",
    "less_than_equal": "expected a number <= {le}",
    "float_parsing": "expected a number",
    "float_type": "expected a number",
    "finite_number": "expected a finite number",
    "int_parsing": "expected an integer",
    "int_type": "expected an integer",
    "int_from_float": "expected an integer",
    "bool_parsing": "expected true or false",
    "bool_type": "expected true or false",
    "string_type": "expected a string",
    "dict_type": "expected a mapping",
    "model_type": "expected a mapping",
    "list_type": "expected a list",
    "literal_error": "expected {expected}",
    "too_short": "expected at least {min_length} item(s)",
    "too_long": "expected at most {max_length} item(s)",
    "string_too_short": "expected a non-empty string",
    "string_too_long": "expected at most {max_length} characters",
    "string_pattern_mismatch": "expected a name without '/', backslashes or control characters",
    "tuple_type": "expected a list",
    "list_type": "expected a list",
    "float_from_int": "expected a number",
}


def describe(error: ValidationError, filename: str, root: yaml.Node | None, raw: dict, overrides=(), model=None) -> str:
    """The first validation error as one line: file:line: field: what was expected.

    Unknown keys are reported before the missing fields they were probably meant to be.
    """
    errors = sorted(error.errors(), key=lambda e: e["type"] != "extra_forbidden")
    err = errors[0]
    loc = [p for i, p in enumerate(err["loc"]) if not _is_union_tag(err["loc"], i)]
    kind, msg = err["type"], err["msg"]
    field = ".".join(str(p) for p in loc) or "(top level)"
    if kind == "extra_forbidden":
        parent, key = loc[:-1], str(loc[-1])
        known = _known_fields(parent, raw, model or Experiment)
        hint = difflib.get_close_matches(key, known, n=1)
        shown = sorted(known)
        listed = ", ".join(shown[:12]) + (f", ... ({len(shown)} keys)" if len(shown) > 12 else "")
        expected = f"did you mean {hint[0]!r}?" if hint else (f"expected one of: {listed}" if shown else "no keys are allowed here")
        text = f"unknown key {key!r} ({expected})"
        field = ".".join(str(p) for p in parent) or "(top level)"
    elif kind == "missing":
        text = "missing required field"
    elif kind == "union_tag_invalid" or (loc[:1] == ["network"] and kind == "union_tag_not_found"):
        text = f"expected kind one of {sorted(_NETWORK_KINDS)}, got {err.get('input', {}).get('kind') if isinstance(err.get('input'), dict) else err.get('input')!r}"
        field = "network.kind"
    elif kind in _EXPECTED:
        text = _EXPECTED[kind].format(**err.get("ctx", {})) + f", got {_short(err.get('input'))}"
    else:
        msg = msg.removeprefix("Value error, ")
        text = f"{msg}, got {_short(err.get('input'))}" if "input" in err and kind != "value_error" else msg
        inner = re.match(r"^([A-Za-z_][\w]*(?:\.\w+)+): (.+)$", text) if kind == "value_error" else None
        if inner:  # a model-level check naming the field it is about: locate that field
            loc = loc + [int(p) if p.isdigit() else p for p in inner.group(1).split(".")]
            field, text = ".".join(str(p) for p in loc), inner.group(2)
    dotted = ".".join(str(p) for p in loc)
    for item in overrides:
        path = item.partition("=")[0]
        if _overlaps(dotted.split("."), path.split(".")):
            return f"--set {item}: {field}: {text}"
    line = yaml_line(root, loc)
    where = f"{filename}:{line}" if line else filename
    return f"{where}: {field}: {text}"


def _overlaps(a: list[str], b: list[str]) -> bool:
    """One dotted path is a prefix of the other, a ``*`` part matching any."""
    return all(x == y or "*" in (x, y) for x, y in zip(a, b))


def _is_union_tag(loc: tuple, i: int) -> bool:
    return i > 0 and loc[i - 1] == "network" and loc[i] in _NETWORK_KINDS


def _known_fields(parent: list, raw: dict, model: Any = None) -> list[str]:
    model = model or Experiment
    node: Any = raw
    for key in parent:
        if isinstance(node, (list, dict)):
            try:
                node = node[key]
            except (KeyError, IndexError, TypeError):
                node = None
        if isinstance(key, int):
            continue
        annotation = model.model_fields[key].annotation if key in getattr(model, "model_fields", {}) else None
        model = _model_of(annotation, node)
    return list(getattr(model, "model_fields", {}))


def _model_of(annotation: Any, node: Any) -> Any:
    """The pydantic model behind a field annotation (through list[], Optional, unions)."""
    import typing

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    models = []
    for a in args:
        m = _model_of(a, node)
        if m is not None:
            models.append(m)
    if len(models) > 1 and isinstance(node, dict):  # a discriminated union: pick by kind
        for m in models:
            kind = m.model_fields.get("kind")
            if kind is not None and node.get("kind") in typing.get_args(kind.annotation):
                return m
    return models[0] if models else None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
