"""The network kernel compiled (mypyc, setup.py) and its pure-Python fallback
(``NCS_COSIM_PURE_PYTHON=1``): the network and loop tests pass on the Python sources too, and
both give the same results, byte for byte."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

import network

ROOT = Path(__file__).resolve().parents[1]
PURE = {**os.environ, "NCS_COSIM_PURE_PYTHON": "1"}
FALLBACK_TESTS = ["tests/network", "tests/cosim/test_loop.py", "tests/cosim/test_packet_network.py",
                  "tests/cosim/test_rti.py"]


def test_the_switch_runs_the_python_sources():
    code = "import network, network.dcf, network.events; print(network.COMPILED, network.dcf.__file__, network.events.__file__)"
    out = subprocess.run([sys.executable, "-c", code], env=PURE, capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "()" and out[1].endswith("dcf.py") and out[2].endswith("events.py")


def test_the_network_and_loop_tests_pass_on_the_python_sources():
    if network.PURE_PYTHON:
        pytest.skip("this run is the pure-Python one already")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *FALLBACK_TESTS], cwd=ROOT,
                       env=PURE, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-4000:]


def _messages(path: Path) -> list:
    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]


@pytest.mark.skipif(not network.COMPILED, reason="the kernel is not compiled here (NCS_COSIM_PURE_PYTHON at install)")
def test_compiled_and_python_kernels_give_the_same_results(tmp_path):
    """The paper's grid over DCF with its middle relay down and up again (the faults' paths),
    20 s: report.json and every trace message the same on both kernels."""
    events = "network.events=[{at: 6, down: n6}, {at: 12, up: n6}, {at: 14, until: 16, loss: {model: bernoulli, p: 0.5}}]"
    cmd = [sys.executable, "-m", "cosim.cli", "run", str(ROOT / "experiments" / "paper" / "grid_optimal.yaml"), "-q",
           "--set", "duration=20", "--set", events]
    for name, env in (("compiled", os.environ), ("python", PURE)):
        subprocess.run(cmd + ["--out", str(tmp_path / name)], env=env, check=True, cwd=ROOT)
    a, b = tmp_path / "compiled", tmp_path / "python"
    assert (a / "report.json").read_bytes() == (b / "report.json").read_bytes()
    assert json.loads((a / "report.json").read_text())["events"]
    assert _messages(a / "trace.mcap") == _messages(b / "trace.mcap")
