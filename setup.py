"""The network kernel (network/events.py, network/dcf.py) compiled with mypyc at install;
``NCS_COSIM_PURE_PYTHON=1`` at install builds nothing, at run time imports the Python sources
(network/__init__.py). Everything else is in pyproject.toml."""

import os

from setuptools import setup

KERNEL = ["network/events.py", "network/dcf.py"]


def ext_modules():
    if os.environ.get("NCS_COSIM_PURE_PYTHON"):
        return []
    from mypyc.build import mypycify

    # the kernel type-checks on its own; what it imports stays interpreted
    return mypycify(["--follow-imports=silent", "--ignore-missing-imports", *KERNEL], opt_level="3",
                    group_name="network.kernel")


setup(ext_modules=ext_modules())
