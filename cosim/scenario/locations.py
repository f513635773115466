"""Where in an experiment file a problem is: ``file:line: field: text`` from the dotted
field path and the YAML node tree (or the ``--set`` that put the value there). The lowest
layer of the schema's error messages, shared by the schema, the budget and the sweeps."""

from __future__ import annotations

import yaml


def locate(filename: str, root: yaml.Node | None, loc: tuple | list, text: str, line_loc=None, overrides=()) -> str:
    """``file:line: field: text`` for a problem at the dotted ``loc`` (``--set …`` if an
    override put the value there); the line is that of ``line_loc`` if given."""
    loc = list(loc)
    dotted = ".".join(str(p) for p in loc)
    field = dotted or "(top level)"
    for item in overrides:
        path = item.partition("=")[0]
        if path and (dotted == path or dotted.startswith(path + ".") or path.startswith(dotted + ".")):
            return f"--set {item}: {field}: {text}"
    line = yaml_line(root, list(line_loc) if line_loc is not None else loc)
    return f"{filename}:{line}: {field}: {text}" if line else f"{filename}: {field}: {text}"


def yaml_line(root: yaml.Node | None, loc: list) -> int | None:
    """1-based line of the YAML node at ``loc``, or of the deepest ancestor that exists."""
    node, line = root, (root.start_mark.line + 1 if root is not None else None)
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            match = [v for k, v in node.value if getattr(k, "value", None) == str(key)]
            if not match:
                # a key of its own (e.g. unknown key) is at its key node
                keys = [k for k, _ in node.value if getattr(k, "value", None) == str(key)]
                return keys[0].start_mark.line + 1 if keys else line
            node = match[0]
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and key < len(node.value):
            node = node.value[key]
        else:
            return line
        line = node.start_mark.line + 1
    return line
