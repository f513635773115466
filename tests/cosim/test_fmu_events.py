"""FMUs with events stepped by the master's FMU layer, model exchange (its own CVode loop)
and co-simulation, against fmpy's ``simulate_fmu`` on the Reference FMUs (Modelica
Association) — the bouncing ball's state events, the stair's time events, and inputs that
jump at a communication point, discrete ones among them (settable in event mode only).

Independent truth: fmpy's own simulation loop at the same communication points. Our values
at t_k are the outputs after the step ending there — its own events at t_k handled, as a
co-simulation FMU does — and before the next input is applied. fmpy's result repeats a
time with an event: its last row at t_k is after the FMU's events, its first before the
input's jump.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.errors import SimulationError
from cosim.fmu.instance import FMUModel

REFERENCE = Path(__file__).resolve().parents[3] / "shared" / "fmus" / "reference"
pytestmark = pytest.mark.skipif(not REFERENCE.is_dir(), reason="../shared/fmus (the Reference FMUs) is not there")
H = 0.01
RTOL = 1e-10


def at_points(result, name: str, n: int, row: int) -> np.ndarray:
    """fmpy's ``name`` at t_k = k·H: the ``row`` (0 first, -1 last) of the rows at t_k."""
    t = result["time"]
    return np.array([result[name][np.nonzero(np.abs(t - k * H) < 1e-9)[0][row]] for k in range(n + 1)])


def reference(path: Path, kind: str, outputs: list[str], n: int, inputs=None):
    import fmpy

    result = fmpy.simulate_fmu(path, fmi_type="ModelExchange" if kind == "ME" else "CoSimulation", stop_time=n * H,
                               output_interval=H, output=outputs, input=inputs, relative_tolerance=RTOL)
    return {name: at_points(result, name, n, 0 if inputs is not None else -1) for name in outputs}


@pytest.mark.parametrize("version", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", ["ME", "CS"])
def test_the_bouncing_balls_state_events(version, kind):
    path, n = REFERENCE / version / "BouncingBall.fmu", 300
    with FMUModel(path, [], ["h", "v"], kind=kind, rtol=RTOL) as model:
        ys = [list(model.y)]
        for k in range(n):
            model.step(k * H, H)
            ys.append(list(model.y))
    ys = np.array(ys)
    ref = reference(path, kind, ["h", "v"], n)
    assert np.sum(np.diff(np.sign(ref["v"])) > 0) >= 2  # bounces happened
    np.testing.assert_allclose(ys[:, 0], ref["h"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(ys[:, 1], ref["v"], rtol=0, atol=1e-5 if kind == "ME" else 1e-6)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", ["ME", "CS"])
def test_the_stairs_time_events(version, kind):
    """A step of the counter every second, until it asks to terminate (at 10, near t = 9 s)."""
    path, n = REFERENCE / version / "Stair.fmu", 800
    with FMUModel(path, [], [], kind=kind, rtol=RTOL) as model:
        vr = next(v.valueReference for v in model.model_description.modelVariables if v.name == "counter")
        get = model._slave.getInteger if version == "2.0" else model._slave.getInt32  # an integer output: fmpy's getter
        counts = [get([vr])[0]]
        for k in range(n):
            model.step(k * H, H)
            counts.append(get([vr])[0])
        with pytest.raises(SimulationError, match=r"Stair: the FMU asked to terminate"):
            for k in range(n, n + 200):
                model.step(k * H, H)
    ref = reference(path, kind, ["counter"], n)["counter"]
    assert ref[-1] >= 8  # one step a second
    np.testing.assert_array_equal(counts, ref)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
@pytest.mark.parametrize("kind", ["ME", "CS"])
def test_inputs_that_jump_continuous_and_discrete(version, kind):
    """Both inputs step from 0 to 1 at t = 1 s; the discrete one may only be set in event
    mode (the Reference FMU refuses it otherwise), so the jump goes through the event iteration."""
    path, n = REFERENCE / version / "Feedthrough.fmu", 200
    inputs, outputs = ["Float64_continuous_input", "Float64_discrete_input"], ["Float64_continuous_output", "Float64_discrete_output"]
    with FMUModel(path, inputs, outputs, kind=kind, rtol=RTOL) as model:
        ys = [list(model.y)]
        for k in range(n):
            model.u[0] = model.u[1] = 1.0 if k * H >= 1.0 - 1e-12 else 0.0
            model.step(k * H, H)
            ys.append(list(model.y))
    ys = np.array(ys)
    signal = np.array([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 1.0), (n * H, 1.0, 1.0)],
                      dtype=[("time", float)] + [(name, float) for name in inputs])
    ref = reference(path, kind, outputs, n, signal)
    for j, name in enumerate(outputs):
        assert ref[name][101] == 1.0 and ref[name][100] == 0.0
        np.testing.assert_allclose(ys[:, j], ref[name], rtol=0, atol=1e-6)
