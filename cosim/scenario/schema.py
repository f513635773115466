"""The JSON Schema of the experiment and sweep files, for editors (yaml-language-server's
``# yaml-language-server: $schema=…`` line) and validators: pydantic's schema of the
models, the docstrings as descriptions, with ``generate:`` in place of ``loops:`` allowed
(the sweep file's: :func:`cosim.sweep.spec.sweep_schema`).

The schema checks the form of each field (types, bounds, keys, literals); the loader
(:mod:`cosim.scenario.loading`) checks beyond it (references between fields, finiteness,
the resource budget, the geometry)."""

from __future__ import annotations

import inspect
import json
from typing import Any

from cosim.scenario.experiment import Experiment, Generate

DIALECT = "https://json-schema.org/draft/2020-12/schema"


class _ExperimentFile(Experiment):
    """What a file may hold: the experiment, with ``loops`` or ``generate`` (expanded into loops)."""

    loops: Any = None
    generate: Generate | None = None


def experiment_schema() -> dict[str, Any]:
    """The experiment file's schema (``cosim schema``)."""
    schema = _ExperimentFile.model_json_schema()
    loops = Experiment.model_json_schema()
    props = schema["properties"]
    props["loops"] = loops["properties"]["loops"]
    schema["$defs"] = dict(sorted((schema["$defs"] | loops["$defs"]).items()))
    props["generate"] = {"$ref": "#/$defs/Generate"}
    schema["title"] = "Experiment"
    schema["description"] = inspect.cleandoc(Experiment.__doc__ or "")
    schema["oneOf"] = [{"required": ["loops"]}, {"required": ["generate"]}]  # one or the other, not both
    return {"$schema": DIALECT, **schema}


def schema_text(schema: dict[str, Any]) -> str:
    """A schema as the committed ``schema/*.json`` files hold it."""
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"
