"""Writes docs/reference/experiment.md: every field of the experiment file and of the sweep
file, generated from their pydantic models (:class:`cosim.scenario.experiment.Experiment`,
its ``generate:`` block, :class:`cosim.sweep.spec.SweepFile`).

Each row: the field's path (``loops.N.`` is a loop's index, as ``--set`` takes it), its type
with its bounds, its default, its unit where the model's docstring or the field's source
comment states one, and its description — the field's comment and the clauses of its
model's docstring that name it.

    python docs/gen_reference.py            # rewrites docs/reference/experiment.md
    python docs/gen_reference.py --check    # exit 1 if the file is not what it would write
"""

from __future__ import annotations

import argparse
import enum
import functools
import inspect
import re
import sys
import types
import typing
from pathlib import Path

import annotated_types
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "reference" / "experiment.md"
UNIT = re.compile(r"\[(s|m|bit/s|bytes|m/s|rad/s)\]")


# ---------------------------------------------------------------- what a model says of its fields


@functools.cache
def _comments(model: type[BaseModel]) -> dict[str, str]:
    """The trailing ``# comment`` of each field's line in the model's own source (read once
    per model: ``inspect.getsource`` re-parses the whole module each call; callers only read it)."""
    try:
        source = inspect.getsource(model)
    except (OSError, TypeError):
        return {}
    found = {}
    for line in source.splitlines():
        m = re.match(r"\s{4}(\w+)\s*:.*?#\s*(.+)$", line)
        if m and m.group(1) in model.__annotations__:
            found[m.group(1)] = m.group(2).strip()
    return found


def _clauses(doc: str, fields) -> list[str]:
    """The docstring as clauses: sentences, split again where a semicolon or a comma is
    followed by another field's name (values in backquotes, like ``auto``, do not split)."""
    text = " ".join(doc.split())
    names = "|".join(re.escape(f) for f in sorted(fields, key=len, reverse=True)) or "(?!)"
    sentences = re.split(r"(?<=\.)\s+(?=[A-Z`(])", text)
    out = []
    for sentence in sentences:
        out += re.split(rf"[;,]\s+(?=``(?:{names})``)", sentence)
    return [p.strip() for p in out if p.strip()]


def _doc(model: type[BaseModel]) -> str:
    return inspect.cleandoc(model.__doc__) if model.__doc__ and model.__doc__ is not BaseModel.__doc__ else ""


def _first_paragraph(model: type[BaseModel]) -> str:
    return " ".join(_doc(model).split("\n\n")[0].split())


def comment_of(model: type[BaseModel], name: str) -> str | None:
    for cls in model.__mro__:
        if isinstance(cls, type) and issubclass(cls, BaseModel) and name in _comments(cls):
            return _comments(cls)[name]
    return None


def _unit(said: list[str], comment_first: bool, mention: re.Pattern) -> str:
    """The unit the field's own words give: ``name`` [s] (or ``name`` s) in the docstring,
    a source comment that starts with one, or a clause on the field "in metres"."""
    for i, text in enumerate(said):
        if i == 0 and comment_first:
            m = re.match(r"\[?(s|m|bytes|bit/s)\]?(\s|$)", text) or UNIT.search(text)
            if m:
                return m.group(1)
            continue
        for hit in mention.finditer(text):
            after = text[hit.end():]
            near = after[:after.find("``")] if "``" in after else after
            m = UNIT.search(near[:45]) or re.match(r"\s*(s)(?:econds)?\b", near)
            if m:
                return m.group(1)
        if "in metres" in text:
            return "m"
    return ""


def describe_field(model: type[BaseModel], name: str) -> tuple[str, str]:
    """(description, unit) of one field of ``model``."""
    info = model.model_fields[name]
    said = []
    if info.description:
        said.append(info.description)
    tag = f"``{name}``"
    mention = re.compile(rf"``<?{re.escape(name)}(``|>|:)")  # ``name``, ``<name>…``, ``name: value``
    # the model and the models it inherits from (a network kind's ``capacity`` is NetworkBase's)
    for cls in [c for c in model.__mro__ if isinstance(c, type) and issubclass(c, BaseModel)
                and c.__module__ != "pydantic.main" and name in getattr(c, "__annotations__", {})
                or c is model]:
        comment = _comments(cls).get(name)
        if comment and comment not in said:
            said.append(comment)
        found = [c for c in _clauses(_doc(cls), model.model_fields) if mention.search(c) and c not in said]
        said += sorted(found, key=lambda c: mention.search(c).start())  # the field's own clause first
    unit = _unit(said, comment_first=bool(comment_of(model, name)), mention=mention)
    description = " ".join(p if p.endswith((".", ";", ":", "?", "!")) else p + "." for p in said).replace("``", "`")
    return description, unit


# ---------------------------------------------------------------- types and defaults


def _bounds(metadata) -> str:
    """The constraints of a field (``annotated_types`` markers, also inside a nested ``Field``)."""
    flat = []
    for m in metadata:
        flat += list(m.metadata) if isinstance(m, FieldInfo) else [m]
    out = []
    for m in flat:
        for cls, attr, sign in ((annotated_types.Gt, "gt", ">"), (annotated_types.Ge, "ge", "≥"),
                                (annotated_types.Lt, "lt", "<"), (annotated_types.Le, "le", "≤")):
            if isinstance(m, cls):
                v = getattr(m, attr)
                out.append(f"{sign} {v:g}" if isinstance(v, float) else f"{sign} {v}")
        if isinstance(m, annotated_types.MinLen) and m.min_length:
            out.append(f"at least {m.min_length}")
        if isinstance(m, annotated_types.MaxLen):
            out.append(f"at most {m.max_length}")
    return ", ".join(dict.fromkeys(out))


def type_name(annotation, metadata=()) -> str:
    """A reader's name for a field's type: `"a" | "b"`, `number > 0`, `list of …`."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        base, *meta = args
        return type_name(base, tuple(meta) + tuple(metadata))
    bounds = _bounds(metadata)
    suffix = f" {bounds}" if bounds and not bounds.startswith(("at ",)) else (f" ({bounds})" if bounds else "")
    if origin is typing.Literal:
        return " \\| ".join(f'`{a!r}`'.replace("'", '"') for a in args)
    if origin in (typing.Union, types.UnionType):
        names = [type_name(a) for a in args if a is not type(None)]
        if type(None) in args:
            names.append("`null`")
        return " \\| ".join(names)
    if origin is list:
        return f"list of {type_name(args[0])}{suffix}"
    if origin is dict:
        return f"mapping {type_name(args[0])} → {type_name(args[1])}{suffix}"
    if origin is tuple:
        return "[" + ", ".join(type_name(a) for a in args) + "]"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "object"
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return " \\| ".join(f"`{e.value!r}`" for e in annotation)
    simple = {float: "number", int: "integer", bool: "boolean", str: "string", type(None): "`null`"}
    if annotation in simple:
        return simple[annotation] + suffix
    if annotation is typing.Any:
        return "any"
    return str(annotation).replace("typing.", "")


def default_text(info: FieldInfo) -> str:
    if info.default_factory is not None:
        value = info.default_factory()
    elif info.default is PydanticUndefined:
        return "required"
    else:
        value = info.default
    if isinstance(value, BaseModel):
        return "(its fields' defaults)"
    if value is None:
        return "`null`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, float):
        return f"`{value:g}`"
    if isinstance(value, (dict, list)) and not value:
        return "`{}`" if isinstance(value, dict) else "`[]`"
    return f"`{value!r}`"


# ---------------------------------------------------------------- the walk


def _models_in(annotation) -> list[tuple[type[BaseModel], str]]:
    """The models a field holds, each with the path step it adds ('' for a direct object,
    'N' for list items, 'KEY' for mapping values)."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        return _models_in(args[0])
    if origin in (typing.Union, types.UnionType):
        return [m for a in args for m in _models_in(a)]
    if origin is list:
        return [(m, "N" + (f".{s}" if s else "")) for m, s in _models_in(args[0])]
    if origin is dict:
        return [(m, "KEY" + (f".{s}" if s else "")) for m, s in _models_in(args[1])]
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [(annotation, "")]
    return []


def _discriminator(model: type[BaseModel]) -> str | None:
    kind = model.model_fields.get("kind")
    if kind is not None and typing.get_origin(kind.annotation) is typing.Literal and kind.is_required():
        return typing.get_args(kind.annotation)[0]
    return None


def rows(model: type[BaseModel], prefix: str = ""):
    """(path, model, field name, FieldInfo) of every field under ``model``, depth first;
    a field holding several models (a union: the network kinds) is followed into each."""
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        yield path, model, name, info
        for sub, step in _models_in(info.annotation):
            yield from rows(sub, f"{path}.{step}." if step else f"{path}.")


def _table(entries) -> list[str]:
    out = ["| field | type | default | unit | description |", "|---|---|---|---|---|"]
    for path, model, name, info in entries:
        description, unit = describe_field(model, name)
        models = _models_in(info.annotation)
        kinds = [_discriminator(m) for m, _ in models]
        if len(models) > 1 and all(kinds):  # a union told apart by ``kind``
            kind = "object, by `kind`"
            description = (description + " " if description else "") + "One of " + ", ".join(
                f"`kind: {k}`" for k in kinds) + " (a section each, below)."
        else:
            kind = type_name(info.annotation, tuple(info.metadata))
            if not description and models:
                description = " ".join(_first_paragraph(m).replace("``", "`") for m, _ in models if _first_paragraph(m))
        cells = [f"`{path}`", kind, default_text(info), unit, description.replace("|", "\\|")]
        out.append("| " + " | ".join(c.replace("\n", " ") for c in cells) + " |")
    return out


def sections() -> list[tuple[str, str, list]]:
    """(heading, intro, rows) per section of the page: the experiment's top level and each
    of its blocks, each network kind on its own, ``generate:``, the sweep file."""
    from cosim.scenario.experiment import Experiment, Generate
    from cosim.sweep.spec import SweepFile

    out = []
    top = [r for r in rows(Experiment) if "." not in r[0]]
    out.append(("The experiment file: top level", _first_paragraph(Experiment), top))
    for name, info in Experiment.model_fields.items():
        models = _models_in(info.annotation)
        if not models:
            continue
        if len(models) > 1:  # the network: one section per kind
            for sub, _ in models:
                kind = _discriminator(sub)
                out.append((f"`{name}` (kind: {kind})", _first_paragraph(sub).replace("``", "`"),
                            list(rows(sub, f"{name}."))))
        else:
            sub, step = models[0]
            out.append((f"`{name}`", _first_paragraph(sub).replace("``", "`"),
                        list(rows(sub, f"{name}.{step}." if step else f"{name}."))))
    gen = list(rows(Generate, "generate."))
    out.append(("`generate` (instead of `loops`)", _first_paragraph(Generate).replace("``", "`"), gen))
    out.append(("The sweep file", _first_paragraph(SweepFile).replace("``", "`"), list(rows(SweepFile))))
    return out


HEADER = """# Experiment and sweep file reference

<!-- generated by docs/gen_reference.py from the pydantic models; do not edit by hand -->

Every field of an experiment file (`cosim run`, `cosim network`, `cosim utility`) and of a
sweep file (`cosim sweep`), generated from the schema itself
(`cosim/scenario/experiment.py`, `cosim/sweep/spec.py`). A path is what `--set` takes:
`loops.N.` is the loop at index N (from 0), `KEY` a key of your choosing (a node, a flow, a
parameter), and in a sweep `loops.*.` is every loop. *required* fields have no default. An
unknown key is an error that names the nearest valid one. For what the fields do together,
see [the experiment file](../experiment-file.md).
"""


def render() -> str:
    parts = [HEADER]
    for heading, intro, entries in sections():
        parts.append(f"## {heading}\n")
        if intro:
            parts.append(intro + "\n")
        parts.append("\n".join(_table(entries)) + "\n")
    return "\n".join(parts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is out of date")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        if current != text:
            print(f"{args.out} is out of date: run python docs/gen_reference.py", file=sys.stderr)
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
