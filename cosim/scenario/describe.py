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


# what each kind of pydantic error expected, as a phrase after "expected"; {noun} is the
# field's kind of value: "a time in seconds", "an integer", "a number" ...
_EXPECTED = {
    "greater_than": "{noun} > {gt}",
    "greater_than_equal": "{noun} >= {ge}",
    "less_than": "{noun} < {lt}",
    "less_than_equal": "{noun} <= {le}",
    "float_parsing": "{noun}",
    "float_type": "{noun}",
    "float_from_int": "{noun}",
    "finite_number": "a finite number",
    "int_parsing": "an integer",
    "int_type": "an integer",
    "int_from_float": "an integer",
    "bool_parsing": "true or false",
    "bool_type": "true or false",
    "string_type": "a string",
    "dict_type": "a mapping",
    "model_type": "a mapping",
    "model_attributes_type": "a mapping",
    "list_type": "a list",
    "tuple_type": "a list",
    "literal_error": "{expected}",
    "too_short": "at least {min_length} item(s)",
    "too_long": "at most {max_length} item(s)",
    "string_too_short": "a non-empty string",
    "string_too_long": "at most {max_length} characters",
    "string_pattern_mismatch": "a name without '/', backslashes or control characters",
}
_NOUNS = {"s": "a time in seconds", "m": "a distance in metres", "bit/s": "a data rate in bit/s",
          "bytes": "a size in bytes"}
# how pydantic names a member of a union in an error's location: literal['optimal'],
# constrained-float, tuple[float, float], function-after[...] — not a field of the file
_MEMBER = re.compile(r"^(?:[a-z]+(?:-[a-z]+)*\[.*\]|(?:constrained-|lax-|strict-)?(?:float|int|str|bool|none|list|dict))$")


def describe(error: ValidationError, filename: str, root: yaml.Node | None, raw: dict, overrides=(), model=None) -> str:
    """The first validation error as one line: file:line: field: what was expected.

    Unknown keys are reported before the missing fields they were probably meant to be; a
    value that fits none of a field's forms names them all (``'optimal' or a time in
    seconds``), bounds with the field's unit, and an unknown key every valid key.
    """
    model = model or Experiment
    errors = sorted(error.errors(), key=lambda e: e["type"] != "extra_forbidden")
    err = errors[0]
    loc = _field_loc(err["loc"], raw)
    kind, msg = err["type"], err["msg"]
    field = ".".join(str(p) for p in loc) or "(top level)"
    info = _walk(loc, raw, model)[1]
    if kind == "extra_forbidden":
        parent, key = loc[:-1], str(loc[-1])
        known = _known_fields(parent, raw, model)
        hint = difflib.get_close_matches(key, known, n=1)
        shown = sorted(known)
        expected = f"did you mean {hint[0]!r}?" if hint else (f"expected one of: {', '.join(shown)}" if shown
                                                               else "no keys are allowed here")
        text = f"unknown key {key!r} ({expected})"
        field = ".".join(str(p) for p in parent) or "(top level)"
    elif kind == "missing":
        u = _unit_of(info)
        text = "missing required field" + (f" ({_NOUNS[u]})" if u else "")
    elif kind == "union_tag_invalid" or (loc[:1] == ["network"] and kind == "union_tag_not_found"):
        given = err.get("input", {}).get("kind") if isinstance(err.get("input"), dict) else err.get("input")
        text = f"expected {_or([repr(k) for k in sorted(_NETWORK_KINDS)])}, got {_short(given)}"
        field = "network.kind"
    elif len(err["loc"]) > len(loc) and _MEMBER.match(str(err["loc"][-1])):
        # a union: one error per form the value could have taken
        forms = [e for e in errors if _field_loc(e["loc"], raw) == loc and len(e["loc"]) > len(loc)]
        phrases = [p for e in forms for p in (_literals(e) if e["type"] == "literal_error" else [_phrase(e, info)])]
        text = (f"expected {_or(phrases)}" if any(phrases) else msg.removeprefix("Value error, ")) + \
            f", got {_short(err.get('input'))}"
    elif kind in _EXPECTED:
        text = f"expected {_phrase(err, info)}, got {_short(err.get('input'))}"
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


def _field_loc(loc: tuple, raw: Any) -> list:
    """An error's location as the file's path: without the network's kind tag and the union
    members (unless the file has a key of that name there: a node called ``float``)."""
    path, node = [], raw
    for i, p in enumerate(loc):
        is_key = isinstance(node, dict) and p in node
        if not is_key and (_is_union_tag(loc, i) or (isinstance(p, str) and _MEMBER.match(p))):
            continue
        path.append(p)
        try:
            node = node[p]
        except (KeyError, IndexError, TypeError):
            node = None
    return path


def _literals(err: dict) -> list[str]:
    """The values of a literal error's "'x', 'y' or 'z'", one by one."""
    return re.findall(r"'[^']*'|[^,' ]+(?= or |, |$)", str((err.get("ctx") or {}).get("expected", "")))


def _phrase(err: dict, info: Any) -> str:
    """What one error expected, in the field's terms (its unit, integer or number)."""
    kind = err["type"]
    if kind not in _EXPECTED:
        return ""
    ctx = {k: format(v, "g") if isinstance(v, float) else v for k, v in (err.get("ctx") or {}).items()}
    u = _unit_of(info)
    noun = _NOUNS[u] if u else ("an integer" if _is_int(info) else "a number")
    phrase = _EXPECTED[kind].format(noun=noun, **ctx)
    if kind in ("float_parsing", "int_parsing") and u and re.match(r"\s*[-+.\d]", str(err.get("input"))):
        phrase += " (a plain number, no unit)"
    return phrase


def _or(phrases: list[str]) -> str:
    """'a', 'b' or 'c'."""
    parts = list(dict.fromkeys(p for p in phrases if p))
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " or " + parts[-1]


def _unit_of(info: Any) -> str | None:
    """The unit a field declares (:func:`cosim.scenario.experiment.unit`), also inside a union."""
    import typing

    if info is None:
        return None
    extra = getattr(info, "json_schema_extra", None)
    if isinstance(extra, dict) and "unit" in extra:
        return extra["unit"]
    stack = [getattr(info, "annotation", None)]
    while stack:
        a = stack.pop()
        for m in getattr(a, "__metadata__", ()):
            extra = getattr(m, "json_schema_extra", None)
            if isinstance(extra, dict) and "unit" in extra:
                return extra["unit"]
        stack += typing.get_args(a)
    return None


def _is_int(info: Any) -> bool:
    import typing

    a = getattr(info, "annotation", None)
    while typing.get_origin(a) is typing.Annotated:
        a = typing.get_args(a)[0]
    return a is int


def _overlaps(a: list[str], b: list[str]) -> bool:
    """One dotted path is a prefix of the other, a ``*`` part matching any."""
    return all(x == y or "*" in (x, y) for x, y in zip(a, b))


def _is_union_tag(loc: tuple, i: int) -> bool:
    return i > 0 and loc[i - 1] == "network" and loc[i] in _NETWORK_KINDS


def _walk(loc: list, raw: Any, model: Any) -> tuple[Any, Any]:
    """The model reached along ``loc`` and the field info of its last key (None where the
    path leaves the models, e.g. at a mapping's own key)."""
    node, info = raw, None
    for key in loc:
        if isinstance(node, (list, dict)):
            try:
                node = node[key]
            except (KeyError, IndexError, TypeError):
                node = None
        if isinstance(key, int):
            continue
        info = _fields(model).get(key)
        if info is None:
            return None, None
        model = _model_of(info.annotation, node)
    return model, info


def _known_fields(parent: list, raw: dict, model: Any = None) -> list[str]:
    return list(_fields(_walk(parent, raw, model or Experiment)[0]))


def _fields(model: Any) -> dict[str, Any]:
    """A model's fields by the keys a file uses (the alias, e.g. ``from``, where there is one)."""
    return {info.alias or name: info for name, info in getattr(model, "model_fields", {}).items()}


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
