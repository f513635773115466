"""A sweep file: its schema, and its expansion into variants (overrides and seeds), each
validated by :func:`cosim.scenario.loading.load_experiment` before anything runs."""

from __future__ import annotations

import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from cosim.errors import ConfigError
from cosim.scenario.loading import expand_path
from cosim.scenario.locations import yaml_line

METRICS = ("tracking_error", "sampling_time", "delay", "loss", "utilization")
VARIANT_FILE = "variant.json"
TABLE_COLUMNS_HEAD = ["variant"]
TABLE_COLUMNS_TAIL = ["seed", "status", "error", "loop", *METRICS, "wall_time"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Plot(_Strict):
    """``x``: the swept path on the plot's x axis. ``y``: the metric plotted (mean over the
    loops)."""

    x: str
    y: Literal[METRICS] = "tracking_error"


Overrides = dict[Annotated[str, Field(min_length=1)], Any]


class SweepFile(_Strict):
    """A sweep: one experiment run over overrides and seeds, each variant in its own process.

    ``base``: the experiment file, relative to the sweep file. ``name``: the default output
    folder is ``sweeps/<name>``. ``set``: {path: value} applied to every variant. ``grid``:
    {path: [values]}, the cartesian product. ``variants``: a list of {path: value}, crossed
    with the grid. ``seeds``: crossed with the rest. ``plot``: what ``sweep.png`` shows.
    A path is a ``--set`` path; ``*`` is every element (``loops.*.sampling.period``).
    """

    base: str
    name: Annotated[str, Field(min_length=1)] | None = None
    set: Overrides = Field(default_factory=dict)
    grid: dict[Annotated[str, Field(min_length=1)], Annotated[list[Any], Field(min_length=1)]] | None = None
    variants: Annotated[list[Annotated[Overrides, Field(min_length=1)]], Field(min_length=1)] | None = None
    seeds: Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=1)] | None = None
    plot: Plot | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "SweepFile":
        if self.grid is None and self.variants is None and self.seeds is None:
            raise ValueError("nothing to sweep: give grid, variants and/or seeds")
        swept = self.swept_keys()
        if self.seeds is not None and ("seed" in (self.grid or {}) or any("seed" in v for v in self.variants or ())):
            raise ValueError("the seed is swept by seeds: and by grid/variants at once; keep one")
        if self.seeds is not None and len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: repeated seed in {self.seeds}")
        overlap = set(self.grid or ()) & {k for v in self.variants or () for k in v}
        if overlap:
            raise ValueError(f"{sorted(overlap)[0]!r} is swept by both grid and variants; keep one")
        fixed = set(self.set) & set(swept)
        if fixed:
            raise ValueError(f"set.{sorted(fixed)[0]} is also swept; remove it from set")
        if self.plot is not None and self.plot.x not in swept:
            raise ValueError(f"plot.x {self.plot.x!r} is not swept (expected one of: {', '.join(swept)})")
        return self

    def swept_keys(self) -> list[str]:
        """The varied paths, in file order: grid, then variants, then ``seed``."""
        keys = list(self.grid or ())
        for v in self.variants or ():
            keys += [k for k in v if k not in keys]
        if self.seeds is not None and "seed" not in keys:
            keys.append("seed")
        return keys


def sweep_schema() -> dict[str, Any]:
    """The sweep file's JSON Schema (``cosim schema --sweep``)."""
    from cosim.scenario.schema import DIALECT

    return {"$schema": DIALECT, **SweepFile.model_json_schema()}


@dataclass
class Variant:
    index: int
    name: str  # its directory under OUT
    swept: dict[str, Any]  # the varied paths and their values
    overrides: list[str]  # PATH=VALUE, `set` then `swept`: what load_experiment applies
    experiment: dict[str, Any]  # the resolved experiment (model_dump(mode="json"))


@dataclass
class Sweep:
    path: Path
    name: str
    base: Path
    spec: SweepFile
    variants: list[Variant]
    plot_x: str | None
    plot_y: str


@dataclass
class SweepResult:
    out: Path
    sweep: Sweep
    records: list[dict[str, Any]]  # per variant: variant.json's content plus `skipped`, `again` (what changed)
    files: list[Path] = field(default_factory=list)
    interrupted: bool = False
    no_plot: str | None = None  # why there is no sweep.png

    def count(self, status: str) -> int:
        return sum(r["status"] == status for r in self.records)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] not in ("completed", "not run")]


# ---------------------------------------------------------------- the sweep file


def value_text(value: Any) -> str:
    """VALUE of a ``PATH=VALUE`` override that YAML reads back as ``value`` (one line)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip()
    return text.removesuffix("...").strip()  # a scalar's document end marker


def _describe(error: ValidationError, filename: str, root: yaml.Node | None) -> str:
    err = sorted(error.errors(), key=lambda e: e["type"] != "extra_forbidden")[0]
    loc = tuple(p for p in err["loc"] if p != "[key]")
    field = ".".join(str(p) for p in loc) or "(top level)"
    kind = err["type"]
    if kind == "extra_forbidden":
        field = ".".join(str(p) for p in loc[:-1]) or "(top level)"
        text = f"unknown key {str(loc[-1])!r} (expected one of: {', '.join(SweepFile.model_fields)})"
    elif kind == "missing":
        text = "missing required field"
    elif kind == "too_short":
        text = "expected a non-empty list or mapping"
    elif kind == "literal_error":
        text = f"expected one of {', '.join(METRICS)}, got {err.get('input')!r}"
    elif kind == "value_error":
        text = err["msg"].removeprefix("Value error, ")
    else:
        text = f"{err['msg'][0].lower()}{err['msg'][1:]}, got {str(err.get('input'))[:60]!r}"
    line = yaml_line(root, loc)
    return f"{filename}{f':{line}' if line else ''}: {field}: {text}"


def load_sweep(path: str | Path, force: bool = False) -> Sweep:
    """Read and check a sweep file and every variant's experiment; raises ConfigError.
    ``force``: skip the resource budget (:mod:`cosim.scenario.budget`), as ``cosim run --force``."""
    from cosim.scenario.loading import load_experiment

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        raw = yaml.safe_load(text)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read: {e}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{where}: invalid YAML: {getattr(e, 'problem', None) or str(e).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping with base, grid/variants/seeds at the top level")
    try:
        spec = SweepFile.model_validate(raw)
    except ValidationError as e:
        raise ConfigError(_describe(e, str(path), root)) from None
    base = (path.parent / spec.base).resolve()
    if not base.is_file():
        raise ConfigError(f"{path}:{yaml_line(root, ('base',))}: base: experiment file {str(base)!r} not found "
                          f"(expected a path relative to the sweep file)")

    points = [dict(zip(spec.grid, combo)) for combo in itertools.product(*spec.grid.values())] if spec.grid else [{}]
    combos = [g | v for g in points for v in (spec.variants or [{}])]
    if spec.seeds is not None:
        combos = [c | {"seed": s} for c in combos for s in spec.seeds]
    width = max(3, len(str(len(combos) - 1)))
    try:
        base_raw = yaml.safe_load(base.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        base_raw = None  # load_experiment below names the problem

    def items(pairs: dict[str, Any]) -> list[str]:
        return [f"{p}={value_text(v)}" for k, v in pairs.items() for p in _expand(base_raw, k, path)]

    fixed = items(spec.set)
    variants: list[Variant] = []
    seen: dict[str, str] = {}
    for i, swept in enumerate(combos):
        ordered = dict(sorted(swept.items(), key=lambda kv: kv[0] != "seed"))  # seed first in the name
        pairs = [f"{k}={value_text(v)}" for k, v in ordered.items()]
        name = _dir_name(i, width, pairs)
        overrides = fixed + items(swept)
        try:
            experiment, _ = load_experiment(base, overrides, force=force)
        except ConfigError as e:
            msg = str(e).removeprefix("--set ")
            # the sweep file's line of the swept value the message is about
            j = i // len(spec.seeds or [0]) % len(spec.variants or [{}])
            locs = [("variants", j, k) if k in (spec.variants or [{}])[j] else ("grid", k) for k in swept if k != "seed"]
            hit = [loc for loc in locs if any(msg.startswith(p) for p in _expand(base_raw, loc[-1], path))]
            line = yaml_line(root, hit[0]) if hit else None
            raise ConfigError(f"{path}{f':{line}' if line else ''}: variant {name}: {msg}") from None
        resolved = experiment.model_dump(mode="json")
        key = json.dumps(resolved, sort_keys=True)
        if key in seen:
            raise ConfigError(f"{path}: variant {name} runs the same experiment as {seen[key]} (expected distinct variants)")
        seen[key] = name
        variants.append(Variant(i, name, swept, overrides, resolved))

    keys = spec.swept_keys()
    plot_x = spec.plot.x if spec.plot is not None else next((k for k in keys if k != "seed"), keys[0])
    plot_y = spec.plot.y if spec.plot is not None else "tracking_error"
    return Sweep(path, spec.name or path.stem, base, spec, variants, plot_x, plot_y)


def _expand(raw: Any, key: str, sweep_path: Path) -> list[str]:
    """``loops.*.sampling.period`` -> one path per loop of the base experiment."""
    return expand_path(raw, key, f"{sweep_path}: {key}", "the base experiment")


def _dir_name(index: int, width: int, pairs: list[str], limit: int = 100) -> str:
    """``v003-seed=2-loops.0.sampling.period=0.01``: the index keeps names unique once cut."""
    tail = re.sub(r"[^A-Za-z0-9._=+-]+", "_", "-".join(pairs).replace("*", "all")).strip("_")
    name = f"v{index:0{width}d}" + (f"-{tail}" if tail else "")
    return name[:limit].rstrip("-_.")


# ---------------------------------------------------------------- one variant (in a worker)
