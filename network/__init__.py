"""Network models of the co-simulation: the simple channels and the packet-level wireless
simulator that stands in for ns-2. Nothing here imports ``cosim``.

The event kernel and the DCF (:data:`KERNEL`) are compiled with mypyc at install (setup.py)
when a C compiler is there; ``NCS_COSIM_PURE_PYTHON=1`` runs their Python sources instead —
the same results, bit for bit (benchmarks/same_results.py) — and, set at install, builds
nothing. A source edited after the build runs as Python too (with a warning) until
``pip install -e .`` rebuilds it (network/kernel_sources.json: what was compiled).
:data:`COMPILED` says which modules run compiled.
"""

import hashlib
import importlib.abc
import importlib.util
import json
import os
import sys
import warnings

KERNEL = ("network.events", "network.dcf")
PURE_PYTHON = bool(os.environ.get("NCS_COSIM_PURE_PYTHON"))
_HERE = os.path.dirname(__file__)


def _built_from() -> dict:
    """The source digests the compiled modules were built from (setup.py), {} if unknown."""
    try:
        with open(os.path.join(_HERE, "kernel_sources.json")) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


class _Sources(importlib.abc.MetaPathFinder):
    """Finds a kernel module's .py file ahead of its compiled extension module when the
    pure-Python switch is on, or the source is not the one it was compiled from."""

    def find_spec(self, name, path, target=None):
        if name not in KERNEL:
            return None
        stem = name.rpartition(".")[2]
        source = os.path.join(_HERE, stem + ".py")
        if not PURE_PYTHON:
            built = _built_from().get(f"network/{stem}.py")
            if built is None:
                return None  # (compiled or not, the usual import decides)
            with open(source, "rb") as f:
                if hashlib.sha256(f.read()).hexdigest() == built:
                    return None
            warnings.warn(f"{source} changed since it was compiled: running the source (pip install -e . rebuilds it)",
                          stacklevel=2)
        return importlib.util.spec_from_file_location(name, source)


sys.meta_path.insert(0, _Sources())

from . import dcf as _dcf, events as _events  # noqa: E402
from .channels import Channel, FixedChannel, IdealChannel  # noqa: E402

COMPILED = tuple(m.__name__ for m in (_events, _dcf) if not m.__file__.endswith(".py"))

__all__ = ["Channel", "FixedChannel", "IdealChannel", "COMPILED", "KERNEL", "PURE_PYTHON"]
