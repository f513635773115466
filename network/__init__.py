"""Network models of the co-simulation: the simple channels and the packet-level wireless
simulator that stands in for ns-2. Nothing here imports ``cosim``.

The event kernel and the DCF (:data:`KERNEL`) are compiled with mypyc at install (setup.py)
when a C compiler is there; ``NCS_COSIM_PURE_PYTHON=1`` runs their Python sources instead —
the same results, bit for bit (benchmarks/same_results.py) — and, set at install, builds
nothing. :data:`COMPILED` says which modules run compiled.
"""

import importlib.abc
import importlib.util
import os
import sys

KERNEL = ("network.events", "network.dcf")
PURE_PYTHON = bool(os.environ.get("NCS_COSIM_PURE_PYTHON"))


class _Sources(importlib.abc.MetaPathFinder):
    """Finds the kernel's .py files ahead of their compiled extension modules."""

    def find_spec(self, name, path, target=None):
        if name in KERNEL:
            return importlib.util.spec_from_file_location(name, os.path.join(os.path.dirname(__file__),
                                                                             name.rpartition(".")[2] + ".py"))
        return None


if PURE_PYTHON:
    sys.meta_path.insert(0, _Sources())

from .channels import Channel, FixedChannel, IdealChannel  # noqa: E402
from . import dcf as _dcf, events as _events  # noqa: E402

COMPILED = tuple(m.__name__ for m in (_events, _dcf) if not m.__file__.endswith(".py"))

__all__ = ["Channel", "FixedChannel", "IdealChannel", "COMPILED", "KERNEL", "PURE_PYTHON"]
