"""The network kernel (network/events.py, network/dcf.py) compiled with mypyc at install;
``NCS_COSIM_PURE_PYTHON=1`` at install builds nothing, at run time imports the Python sources
(network/__init__.py). Everything else is in pyproject.toml."""

import hashlib
import json
import os

from setuptools import setup
from setuptools.command.build_ext import build_ext

KERNEL = ["network/events.py", "network/dcf.py"]  # network.KERNEL, as paths (network is not importable here)
BUILT_FROM = "network/kernel_sources.json"  # each compiled module's source digest


class BuildKernel(build_ext):
    """build_ext that records what it compiled: network/__init__.py runs a source edited since
    as Python (a rebuild that leaves the C unchanged would leave old file times)."""

    def run(self):
        super().run()
        if not self.extensions:
            return  # (NCS_COSIM_PURE_PYTHON: nothing compiled, nothing to record)
        digests = {path: hashlib.sha256(open(path, "rb").read()).hexdigest() for path in KERNEL}
        with open(os.path.join("." if self.inplace else self.build_lib, BUILT_FROM), "w") as f:
            json.dump(digests, f, indent=1)


def ext_modules():
    if os.environ.get("NCS_COSIM_PURE_PYTHON"):
        return []
    from mypyc.build import mypycify

    # the kernel type-checks on its own; what it imports stays interpreted
    return mypycify(["--follow-imports=silent", "--ignore-missing-imports", *KERNEL], opt_level="3",
                    group_name="network.kernel")


setup(ext_modules=ext_modules(), cmdclass={"build_ext": BuildKernel})
