"""Identification of a co-simulation FMU from its input/output data (no states named).

Independent truth: the project's LTI FMU stepped with the matrices written here, whose
poles, DC gain −C A⁻¹ B + D and transfer function C (sI − A)⁻¹ B + D are closed forms;
ARX data generated from known coefficients; a 20-sim black box from ``../shared/fmus``
(skipped where it is absent) whose encoder output is quantized to whole counts.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import FMUError
from cosim.fmu import linearize as lz
from fmus import build_fmu, lti_start_values

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT / ".." / "shared" / "fmus"


def _transfer(A, B, C, D, s):
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
    return (C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D).item()


def _identify(A, B, C, D, fmi=2):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return lz.linearize(build_fmu(fmi), "u[1]", "y[1]", start_values=lti_start_values(A, B, C, D),
                            method="identification")


@pytest.mark.parametrize("fmi", [2, 3])
def test_first_order_with_feedthrough_is_one_pole_and_its_gain(fmi):
    """x' = −x + u, y = x + 0.5u: G(s) = 1/(s + 1) + 0.5, pole −1, G(0) = 1.5, D = 0.5."""
    A, B, C, D = [[-1.0]], [[1.0]], [[1.0]], [[0.5]]
    lin = _identify(A, B, C, D, fmi)
    lti = lin.lti
    assert lin.method == "identification (ARX, order 1)"
    assert np.linalg.eigvals(lti.A) == pytest.approx([-1.0], rel=1e-6)
    assert lti.D.item() == pytest.approx(0.5, rel=1e-9)
    assert (-lti.C @ np.linalg.solve(lti.A, lti.B) + lti.D).item() == pytest.approx(1.5, rel=1e-6)
    for s in (0.0, 1j, 10j, 100j):
        assert _transfer(lti.A, lti.B, lti.C, lti.D, s) == pytest.approx(1 / (s + 1) + 0.5, rel=1e-6)


def test_second_order_with_a_zero_and_feedthrough_is_identified_at_order_two():
    """x'' + 0.4x' + 4x = u, y = 2x + x' + 0.3u: G(s) = (s + 2)/(s² + 0.4s + 4) + 0.3, whose
    sampled response read at the step's end has output order 2 and input order 3."""
    A, B, C, D = [[0.0, 1.0], [-4.0, -0.4]], [[0.0], [1.0]], [[2.0, 1.0]], [[0.3]]
    lin = _identify(A, B, C, D)
    lti = lin.lti
    assert lin.method == "identification (ARX, order 2)"
    assert np.sort_complex(np.linalg.eigvals(lti.A)) == pytest.approx(np.sort_complex(np.roots([1, 0.4, 4])), rel=1e-6)
    assert lti.D.item() == pytest.approx(0.3, rel=1e-9)
    assert (-lti.C @ np.linalg.solve(lti.A, lti.B) + lti.D).item() == pytest.approx(2 / 4 + 0.3, rel=1e-6)
    for s in (0.0, 1j, 2j, 20j):
        assert _transfer(lti.A, lti.B, lti.C, lti.D, s) == pytest.approx((s + 2) / (s * s + 0.4 * s + 4) + 0.3, rel=1e-6)


def _arx_data(a, b, N=400, seed=3):
    """y(k) = Σ a_i y(k−i) + Σ b_i u(k−i) from rest, u = ±1e-3."""
    u = 1e-3 * np.random.default_rng(seed).choice([-1.0, 1.0], size=(N, 1))
    y = np.zeros(N + 1)
    for k in range(1, N + 1):
        y[k] = sum(a[i - 1] * y[k - i] for i in range(1, len(a) + 1) if k >= i)
        y[k] += sum(b[i - 1] * u[k - i, 0] for i in range(1, len(b) + 1) if k >= i)
    return y, u


@pytest.mark.parametrize("a, b", [
    ([1.94, -0.9405], [2e-3]),  # poles 0.99, 0.95; input order 1 < output order 2
    ([0.99], [0.51, -0.49]),  # one pole; input order 2: a feedthrough the jump did not show
])
def test_output_and_input_orders_are_the_datas(a, b):
    y, u = _arx_data(a, b)
    fa, fb, residual = lz._fit_arx(y, u, None)
    assert (len(fa), fb.shape[0]) == (len(a), len(b)) and residual < 1e-9
    assert fa == pytest.approx(a, rel=1e-9) and fb[:, 0] == pytest.approx(b, rel=1e-9)
    Phi, Gam, C, d = lz._realize(fa, fb, "loop1.plant", "p.fmu")
    assert np.sort(np.linalg.eigvals(Phi)) == pytest.approx(np.sort(np.roots([1.0, *(-np.array(a))])), rel=1e-9)
    # the one-step feedthrough of b(q)/a(q) is the residue at z = 0: −b_{na+1}/a_na
    assert d[0] == pytest.approx(-b[-1] / a[-1] if len(b) > len(a) else 0.0, abs=1e-12)


def test_a_pole_at_z_zero_is_a_one_line_error_not_a_scipy_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(FMUError) as e:
            lz._continuous(np.array([[0.9, 0.0], [0.0, 0.0]]), np.ones((2, 1)), 0.01, "loop1.plant", "p.fmu")
    assert str(e.value).startswith("loop1.plant.linearization: ") and "\n" not in str(e.value)


@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/fmus is not here (a user's clone)")
def test_a_quantized_20sim_output_is_a_one_line_error_not_a_scipy_warning():
    """The 20-sim line follower's encoder counts whole steps of the wheel angle: the ±1e-3
    excitation never moves it, and the identification says so instead of fitting y ≡ 0."""
    path = SHARED / "more" / "20sim_unknown_cs_Body_Block.fmu"
    if not path.is_file():
        pytest.skip(f"{path.name} is not in ../shared/fmus/more")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(FMUError) as e:
            lz.linearize(path, "servo_left_input", "encoder_left_output", method="identification", where="loop1.plant")
    message = str(e.value)
    assert message.startswith("loop1.plant.linearization.amplitude: encoder_left_output of 20sim_unknown_cs_Body_Block.fmu")
    assert "did not move" in message and "\n" not in message


def test_a_feedthrough_the_jump_does_not_show_is_found_in_the_data(monkeypatch):
    """An FMU that computes its outputs only in a step reads no jump when an input is set
    alone; y(k+1) = C x(k+1) + D u(k) still holds D, the residue of the ARX model at z = 0."""
    monkeypatch.setattr(lz.FMUModel, "set_inputs", lambda self, t: None)
    lin = _identify([[-1.0]], [[1.0]], [[1.0]], [[0.5]], 3)
    lti = lin.lti
    assert lin.method == "identification (ARX, order 1)"
    assert np.linalg.eigvals(lti.A) == pytest.approx([-1.0], rel=1e-6)
    assert lti.D.item() == pytest.approx(0.5, rel=1e-6)
    assert (-lti.C @ np.linalg.solve(lti.A, lti.B) + lti.D).item() == pytest.approx(1.5, rel=1e-6)
