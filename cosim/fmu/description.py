"""An FMU's model description, read and checked before anything is loaded.

:func:`read_fmu` holds the pre-run checks (the archive is safe to extract, FMI 2.0 or 3.0,
co-simulation or model exchange, a binary for this platform; a schema-breaking description
that loads gets one warning line); :func:`check_start_value` those of a start value against
its variable's causality, variability and size; :func:`element` and the helpers below find a
loop's input or output — FMI 3 array elements ``u[1]`` included — with a near-match hint
when the name is wrong. Every error is one line naming the experiment's field.
"""

from __future__ import annotations

import difflib
import math
import os
import stat
import zipfile
from pathlib import Path

from fmpy import read_model_description

from cosim.errors import FMUError


REAL_TYPES = ("Real", "Float64", "Float32")
SIGNAL_TYPES = ("Real", "Float64")  # a loop's signals travel as doubles (FMI 3 Float32 would need its own buffers)


def read_fmu(path: str | Path, where: str = ""):
    """The model description of an FMU this host can run, after the pre-run checks: the
    file is an FMU, FMI 2.0 or 3.0, co-simulation or model exchange, with a binary for
    this platform. Raises FMUError naming ``where``."""
    from fmpy import platform, platform_tuple

    path = Path(path)
    where = where or path.name
    if not path.is_file():
        raise FMUError(f"{where}: FMU file {str(path)!r} not found")
    check_archive(path, where)
    from xml.etree import ElementTree

    try:
        with zipfile.ZipFile(path) as archive:
            text = archive.read("modelDescription.xml")
    except Exception as e:
        raise FMUError(f"{where}: {path}: not a readable FMU ({_first_line(e)})") from None
    try:
        version = ElementTree.fromstring(text).get("fmiVersion") or "?"
    except ElementTree.ParseError as e:
        raise FMUError(f"{where}: {path}: modelDescription.xml is not well-formed XML ({_first_line(e)})") from None
    if not (version.startswith("2.") or version.startswith("3.")):
        raise FMUError(f"{where}: {path.name} is FMI {version}; supported are FMI 2.0 and 3.0 (re-export it as FMI 2 or 3)")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as e:  # fmpy raises many kinds (zip, XML, attributes)
        raise FMUError(f"{where}: {path}: not a readable FMU ({_first_line(e)})") from None
    _schema_warning(path, where, version)
    kinds = [k for k in (md.coSimulation, md.modelExchange) if k is not None]
    if not kinds:
        what = "scheduled execution only" if getattr(md, "scheduledExecution", None) is not None else "neither co-simulation nor model exchange"
        raise FMUError(f"{where}: {path.name} is {what}; supported are co-simulation and model exchange")
    folder = platform if version.startswith("2.") else platform_tuple
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    kind = kinds[0]
    binary = f"binaries/{folder}/{kind.modelIdentifier}.so"
    if binary not in names:
        have = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
        sources = any(n.startswith("sources/") and n.endswith(".c") for n in names)
        hint = ("it has C sources: compile them with `fmpy compile` or re-export" if sources
                else "re-export it for this platform")
        raise FMUError(f"{where}: {path.name} has no binary for this platform ({binary} missing; it has "
                       f"{', '.join(have) or 'no binaries'}); {hint}")
    return md


_SCHEMA_CHECKED: set[tuple] = set()


def _schema_warning(path: Path, where: str, version: str) -> None:
    """One warning line, once per file and process, when the model description breaks the
    FMI schema but loads (Dymola 2023x's FMI 3 annotations): the FMU runs as it is."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key in _SCHEMA_CHECKED:
        return
    _SCHEMA_CHECKED.add(key)
    try:
        read_model_description(str(path), validate=True)
    except Exception as e:
        lines = [l.strip(" -") for l in str(e).splitlines() if l.strip(" -")]
        first = lines[1] if len(lines) > 1 else (lines[0] if lines else type(e).__name__)
        more = f" and {len(lines) - 2} more" if len(lines) > 2 else ""
        import sys

        print(f"cosim: warning: {where}: {path.name}: modelDescription.xml does not follow the FMI {version} schema "
              f"({first}{more}); loaded without validation", file=sys.stderr)


MAX_UNCOMPRESSED = 1 << 30  # bytes: an FMU larger than 1 GiB unpacked is refused (zip bomb)
MAX_ENTRIES = 10000


def check_archive(path: Path, where: str) -> list[zipfile.ZipInfo]:
    """The entries of the FMU archive ``path`` after the checks that precede any
    extraction: a zip file holding modelDescription.xml, every entry a regular file or
    folder whose name stays inside the extraction folder (no ``..``, absolute, drive or
    backslash forms, no symbolic links), at most :data:`MAX_ENTRIES` entries and
    :data:`MAX_UNCOMPRESSED` bytes unpacked. Raises FMUError naming ``where`` and the file."""
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
    except zipfile.BadZipFile:
        raise FMUError(f"{where}: {path}: not an FMU (not a zip archive)") from None
    except OSError as e:
        raise FMUError(f"{where}: {path}: cannot be read ({_first_line(e)})") from None
    if len(infos) > MAX_ENTRIES:
        raise FMUError(f"{where}: {path}: refused, the archive has {len(infos)} entries (at most {MAX_ENTRIES})")
    total = 0
    for info in infos:
        name = info.filename
        if _unsafe_name(name):
            raise FMUError(f"{where}: {path}: refused, archive entry {name!r} would be written outside the extraction folder")
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise FMUError(f"{where}: {path}: refused, archive entry {name!r} is a symbolic link")
        if info.create_system == 3 and stat.S_IFMT(mode) not in (0, stat.S_IFREG, stat.S_IFDIR):
            raise FMUError(f"{where}: {path}: refused, archive entry {name!r} is not a regular file or folder")
        if info.flag_bits & 0x1:
            raise FMUError(f"{where}: {path}: refused, archive entry {name!r} is encrypted")
        total += info.file_size
    if total > MAX_UNCOMPRESSED:
        raise FMUError(f"{where}: {path}: refused, the archive unpacks to {total / 2**20:.0f} MiB "
                       f"(at most {MAX_UNCOMPRESSED / 2**20:.0f} MiB)")
    if "modelDescription.xml" not in {i.filename for i in infos}:
        raise FMUError(f"{where}: {path}: not an FMU (the archive has no modelDescription.xml)")
    return infos


def _unsafe_name(name: str) -> bool:
    """An archive name that is absolute, has a drive or a backslash, or climbs with ``..``."""
    if not name or "\\" in name or "\0" in name or name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return True
    return any(part == ".." for part in name.split("/"))


def extract_archive(path: Path, infos: list[zipfile.ZipInfo], folder: str) -> None:
    """Extract the checked entries of ``path`` into ``folder``, no byte beyond the sizes
    the archive declares (zipfile stops every entry at its declared size and checks its CRC)."""
    root = os.path.realpath(folder)
    with zipfile.ZipFile(path) as archive:
        for info in infos:
            target = os.path.realpath(os.path.join(root, info.filename))
            if os.path.commonpath([root, target]) != root:  # defensive: check_archive refused these
                raise FMUError(f"{path}: archive entry {info.filename!r} escapes the extraction folder")
            archive.extract(info, root)


def check_start_value(var, value, where: str, fmu: str, variables: dict | None = None, structural: dict | None = None) -> None:
    """A start value must go to a variable the importer may set before initialisation:
    an input, or a non-constant parameter / variable with initial exact or approx. An FMI 3
    array takes a list (nested lists for a matrix, row-major) of its size (checked when
    ``variables`` are given; ``structural``: the structural parameters the experiment sets)."""
    if var.variability == "constant":
        raise FMUError(f"{where}: {fmu}: {var.name!r} is a constant and cannot be set")
    if var.causality == "calculatedParameter":
        raise FMUError(f"{where}: {fmu}: {var.name!r} is a calculated parameter (computed by the FMU from the others)")
    if var.causality == "independent":
        raise FMUError(f"{where}: {fmu}: {var.name!r} is the independent variable (time)")
    if var.causality in ("output", "local") and (var.initial or "calculated") == "calculated":
        raise FMUError(f"{where}: {fmu}: {var.name!r} is a {var.causality} the FMU calculates (no start value to set); "
                       f"set a parameter or an input instead")
    kind = var.type
    dims = getattr(var, "dimensions", None)
    if isinstance(value, (list, tuple)) or dims:
        if not dims:
            raise FMUError(f"{where}: {fmu}: {var.name!r} is a scalar {kind}, expected one value, got a list")
        if kind not in REAL_TYPES or not isinstance(value, (list, tuple)):
            raise FMUError(f"{where}: {fmu}: {var.name!r} is an array of {kind}; expected a list of numbers "
                           f"(nested lists for a matrix, row-major), got {value!r}")
        import numpy as np

        try:
            flat = np.asarray(value, dtype=float).ravel()
        except (TypeError, ValueError):
            raise FMUError(f"{where}: {fmu}: {var.name!r}: expected a list of numbers (rows of equal length), got {value!r}") from None
        if not np.all(np.isfinite(flat)):
            raise FMUError(f"{where}: {fmu}: {var.name!r}: entries must be finite numbers")
        if variables is not None:
            size = math.prod(array_shape(var, variables, structural or {}))
            if flat.size != size:
                raise FMUError(f"{where}: {fmu}: {var.name!r} has {size} elements (shape "
                               f"{array_shape(var, variables, structural or {})}), got {flat.size} values")
        return
    if kind in REAL_TYPES:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise FMUError(f"{where}: {fmu}: {var.name!r} is {kind}, expected a finite number, got {value!r}")
    elif kind == "Boolean":
        if not isinstance(value, bool):
            raise FMUError(f"{where}: {fmu}: {var.name!r} is Boolean, expected true or false, got {value!r}")
    elif kind == "String":
        if not isinstance(value, str):
            raise FMUError(f"{where}: {fmu}: {var.name!r} is a String, expected text, got {value!r}")
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value:
        raise FMUError(f"{where}: {fmu}: {var.name!r} is {kind}, expected an integer, got {value!r}")


def variable_names(path: str | Path, causality: str | None = None) -> list[str]:
    md = read_model_description(str(path), validate=False)
    return [v.name for v in md.modelVariables if causality is None or v.causality == causality]


def _lookup(variables: dict, name: str, causalities: tuple[str, ...], where: str, role: str, fmu: str):
    var = variables.get(name)
    if var is None or var.causality not in causalities:
        candidates = [n for n, v in variables.items() if v.causality in causalities]
        close = difflib.get_close_matches(name, candidates, n=3)
        if not close:  # a physical word may be in the description ("torque" for tau)
            close = [n for n in candidates if name.lower() in (variables[n].description or "").lower()][:3]
        if var is not None:
            hint = f"it is {'an' if var.causality[0] in 'aeiou' else 'a'} {var.causality}"
        elif close:
            hint = "did you mean " + " or ".join(repr(c) for c in close) + "?"
        elif not candidates:
            hint = f"it has no {'/'.join(causalities)} variables at all"
        else:
            shown = ", ".join(candidates[:12]) + (" ..." if len(candidates) > 12 else "")
            hint = f"its {'/'.join(causalities)} variables are: {shown}"
        raise FMUError(f"{where}: {fmu} has no {role} variable {name!r} ({hint})")
    return var


def _tolerance(md) -> float | None:
    """The defaultExperiment's relative tolerance, if the FMU gives one."""
    d = md.defaultExperiment
    try:
        return float(d.tolerance) if d is not None and d.tolerance not in (None, "") else None
    except (TypeError, ValueError):
        return None


def element(variables: dict, name: str, causalities: tuple[str, ...], where: str, role: str, fmu: str):
    """(variable, indices or None) for ``name``: a variable, or ``v[i]`` / ``v[i,j]`` an
    element of the FMI 3 array variable ``v`` (1-based)."""
    if name not in variables and name.endswith("]") and "[" in name:
        base, _, rest = name[:-1].partition("[")
        var = variables.get(base)
        if var is not None and getattr(var, "dimensions", None):
            try:
                index = [int(i) for i in rest.split(",")]
            except ValueError:
                raise FMUError(f"{where}: {fmu}: {name!r}: expected integer indices, e.g. {base}[1]") from None
            if len(index) != len(var.dimensions):
                raise FMUError(f"{where}: {fmu}: {name!r}: {base} has {len(var.dimensions)} dimension(s), got {len(index)} index(es)")
            _lookup(variables, base, causalities, where, role, fmu)  # the causality check
            return var, index
    var = _lookup(variables, name, causalities, where, role, fmu)
    if getattr(var, "dimensions", None):
        first = ",".join("1" for _ in var.dimensions)
        raise FMUError(f"{where}: {fmu}: {name!r} is an array; a loop signal is one element of it, e.g. '{name}[{first}]'")
    return var, None


def array_shape(var, variables: dict, structural: dict) -> list[int]:
    """The shape of ``var`` ([] for a scalar): its dimensions' fixed sizes, or the values of
    the structural parameters they name (``structural``: those the experiment sets)."""
    by_vr = {v.valueReference: v for v in variables.values()}
    shape = []
    for d in getattr(var, "dimensions", None) or []:
        if d.start is not None:
            shape.append(int(d.start))
        else:
            p = by_vr[d.valueReference]
            shape.append(int(structural.get(p.name, p.start)))
    return shape


def flat_index(index: list[int] | None, shape: list[int], name: str, where: str, fmu: str) -> int | None:
    """Row-major position of the 1-based ``index`` in an array of ``shape``; FMUError outside."""
    if index is None:
        return None
    flat = 0
    for i, n in zip(index, shape):
        if not 1 <= i <= n:
            raise FMUError(f"{where}: {fmu}: {name!r}: index {i} outside 1..{n} (shape {shape})")
        flat = flat * n + (i - 1)
    return flat


def _layout(elements) -> tuple[list[int], int, list[int] | None]:
    """Unique value references, total values, and each element's position (None: one value
    per reference, in order — the plain scalar case)."""
    vrs, offsets, total, pos = [], {}, 0, []
    for var, index, size in elements:
        vr = var.valueReference
        if vr not in offsets:
            offsets[vr] = total
            vrs.append(vr)
            total += size
        pos.append(offsets[vr] + (index or 0))
    if total == len(elements) and pos == list(range(total)):
        return vrs, total, None
    return vrs, total, pos


def _first_line(e: BaseException) -> str:
    text = str(e).strip() or type(e).__name__
    return text.splitlines()[0]
