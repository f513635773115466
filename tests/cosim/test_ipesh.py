"""cosim.control.ipesh against the project's LTI FMU, and its A = 0 limits.

Independent truth: the FMU's C core integrates x' = A x + B u over a doStep and averages
y = C x + D u over it by its own block matrix exponential; its ``y_avg`` is the IPESH
output ȳ(k) = C_d x(k) + D_d u(k), its ``x`` the state Φ x(k) + Γ u(k) (paper eqs. 6–7).
"""

import numpy as np
import pytest

from cosim.fmu.instance import FMUModel
from cosim.control.ipesh import IPESHCache, integrals, ipesh
from fmus import build_fmu, lti_start_values

TOL = 1e-12


def random_system(rng, nx):
    M = rng.standard_normal((nx, nx)) / np.sqrt(nx)
    A = M - (np.max(np.linalg.eigvals(M).real) + rng.uniform(-0.5, 0.5)) * np.eye(nx)  # stable or not
    nu, ny = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    return A, rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx)), rng.standard_normal((ny, nu))


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("seed", range(6))
def test_fmu_average_output_and_state_equal_ipesh(fmi, seed):
    rng = np.random.default_rng(100 + seed)
    nx = 1 + seed % 4
    A, B, C, D = random_system(rng, nx)
    if seed == 5:
        A = np.zeros((nx, nx))  # singular A: the same formulas, no special case
    x = rng.standard_normal(nx)
    ny, nu = C.shape[0], B.shape[1]
    names_y = [f"y_avg[{i + 1}]" for i in range(ny)] + [f"x[{i + 1}]" for i in range(nx)]
    model = FMUModel(build_fmu(fmi), [f"u[{j + 1}]" for j in range(nu)], names_y, lti_start_values(A, B, C, D, x0=x))
    try:
        t = 0.0
        for _ in range(5):  # consecutive steps of random lengths, each one IPESH step
            T = float(rng.uniform(1e-3, 1.0))
            u = rng.standard_normal(nu)
            for j in range(nu):
                model.u[j] = u[j]
            model.step(t, T)
            d = ipesh(A, B, C, D, T)
            y_avg = d.Cd @ x + d.Dd @ u
            x = d.Phi @ x + d.Gamma @ u
            got = np.array(model.y)
            scale = max(1.0, np.max(np.abs(np.concatenate([y_avg, x]))))
            np.testing.assert_allclose(got[:ny], y_avg, rtol=0, atol=TOL * scale)
            np.testing.assert_allclose(got[ny:], x, rtol=0, atol=TOL * scale)
            t += T
    finally:
        model.close()


@pytest.mark.parametrize("T", [1e-3, 0.0125, 0.37, 2.0])
def test_zero_A_limits_are_exact(T):
    rng = np.random.default_rng(7)
    n, m, p = 3, 2, 2
    B, C, D = rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    d = ipesh(np.zeros((n, n)), B, C, D, T)
    assert np.array_equal(d.Phi, np.eye(n))
    np.testing.assert_allclose(d.Gamma, T * B, rtol=1e-15, atol=0)
    np.testing.assert_allclose(d.Cd, C, rtol=1e-15, atol=0)
    np.testing.assert_allclose(d.Dd, D + C @ B * T / 2, rtol=1e-15, atol=1e-16)


def test_paper_controller_is_tustin():
    # A = 0: D_d = Dc + Cc T/2, Φ = 1, Γ = T — the bilinear (Tustin) PI controller
    T = 0.0125
    d = ipesh(0.0, 1.0, 32.1, 8.2, T)
    assert (d.Phi[0, 0], d.Gamma[0, 0], d.Cd[0, 0]) == (1.0, T, 32.1)
    assert d.Dd[0, 0] == pytest.approx(8.2 + 32.1 * T / 2, rel=1e-15)


def test_integrals_against_quadrature():
    from scipy.integrate import quad_vec
    from scipy.linalg import expm

    rng = np.random.default_rng(3)
    A, T = rng.standard_normal((3, 3)), 0.7
    E, F1, F2 = integrals(A, T)
    np.testing.assert_allclose(E, expm(A * T), rtol=1e-13)
    np.testing.assert_allclose(F1, quad_vec(lambda s: expm(A * s), 0, T, epsabs=1e-14)[0], rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(F2, quad_vec(lambda s: (T - s) * expm(A * s), 0, T, epsabs=1e-14)[0], rtol=1e-11, atol=1e-13)


def test_cache_returns_the_same_matrices():
    cache = IPESHCache([[-1.0]], [[1.0]], [[2.0]], [[0.5]])
    a, b = cache.at(0.01), cache.at(0.01)
    assert a is b
    assert np.array_equal(a.Dd, ipesh([[-1.0]], [[1.0]], [[2.0]], [[0.5]], 0.01).Dd)
