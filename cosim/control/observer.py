"""A steady-state Kalman filter (observer) for a plant whose state cannot be read: the state
estimate x̂(k) the wave variables' IPESH response C_d x̂(k) needs, from the plant's linear
model, the inputs the loop applied and the outputs it measured.

The model (:class:`cosim.control.lti.LTI`, in deviations from its operating point) in
absolute coordinates::

    x' = A x + B u + Bw w + g,    g = f_op − A x_op − B u_op − Bw w_op
    y  = C x + D u + h,           h = y_op − C x_op − D u_op

sampled over a step of T with u and w held (zero-order hold; F1 = ∫0^T e^{As} ds)::

    x(k) = Φ x(k−1) + Γ u(k−1) + Γ_w w(k−1) + F1 g,    Φ = e^{AT}, Γ = F1 B, Γ_w = F1 Bw

and read as an FMU's output is read: at the end of the step, the step's input still
applied, y(k) = C x(k) + D u(k−1) + h. The filter, in its current-estimate form::

    x̂⁻(k) = Φ x̂(k−1) + Γ u(k−1) + Γ_w w(k−1) + F1 g
    x̂(k)  = x̂⁻(k) + L (y(k) − C x̂⁻(k) − D u(k−1) − h)
    L     = P Cᵀ (C P Cᵀ + R)⁻¹,
    P     = Φ P Φᵀ − Φ P Cᵀ (C P Cᵀ + R)⁻¹ C P Φᵀ + Q     (the DARE; P the prior covariance)

(python-control's ``dlqe`` gives the predictor gain Φ L of the same P). L depends on T,
which adaptive sampling changes: Φ, Γ, Γ_w, F1 g and L are cached per T.

Noise covariances. The identified model is an ARX model, y(k) = Σ a_i y(k−i) + Σ b_i u(k−i)
+ e(k), whose equation error e(k) (the identification residual, and what the linear model
misses of a nonlinear FMU) enters its observer-form realization through the measured
state alone: Q = σ_e² N Nᵀ with N the input direction of that error in the model's own
coordinates, C (zI − Φ)⁻¹ N = z^{n−1} / det(zI − Φ) (N = e₁ in observer form; solved from the
observability matrix for any other realization). No sensor noise enters the loop — the
FMU's output is exact to its solver's tolerance — so R ≪ σ_e²: R = 1e-6 σ_e² (only the
ratio sets L; not 0, which keeps the Riccati equation well conditioned). With noise that
enters where the ARX error does and a near-exact measurement, the filter's poles lie near
z = 0 (|z| ≈ √(R/σ_e²) = 1e-3): an initial error dies in about n steps, and a model error
costs the prediction one step's worth of it, not an accumulated drift.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from cosim.control.ipesh import integrals

MEASUREMENT_NOISE = 1e-6  # R / σ_e²


def error_direction(Phi: np.ndarray, C: np.ndarray) -> np.ndarray:
    """N with C Φ^{k−1} N the impulse response of z^{n−1} / det(zI − Φ): the ARX equation
    error's input direction (e₁ in observer form), from the observability matrix."""
    n = Phi.shape[0]
    a = -np.poly(Phi)[1:]  # det(zI − Φ) = zⁿ − Σ a_i zⁿ⁻ⁱ
    m = np.zeros(n)
    m[0] = 1.0
    for k in range(1, n):
        m[k] = sum(a[i] * m[k - 1 - i] for i in range(k))
    O = np.vstack([C[:1] @ np.linalg.matrix_power(Phi, j) for j in range(n)])
    return np.linalg.lstsq(O, m, rcond=None)[0]


def kalman_gain(Phi: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The steady-state current-estimate gain L = P Cᵀ (C P Cᵀ + R)⁻¹ of x(k) = Φ x(k−1) + v,
    y = C x + e (cov v = Q, cov e = R), P from the DARE."""
    P = solve_discrete_are(Phi.T, C.T, Q, R)
    S = C @ P @ C.T + R
    return np.linalg.solve(S.T, (P @ C.T).T).T


class Observer:
    """x̂(k) of an LTI plant (see the module docstring) from y(k) and the input held over the
    step before; :meth:`update` once per instant. ``x0`` the estimate before the first
    measurement (default x_op: where an identified FMU started)."""

    def __init__(self, lti, x0=None, r: float = MEASUREMENT_NOISE) -> None:
        self.lti = lti
        n = lti.A.shape[0]
        self.n = n
        self.r = r
        x_op = np.zeros(n) if lti.x_op is None else np.asarray(lti.x_op, float)
        f_op = np.zeros(n) if lti.f_op is None else np.asarray(lti.f_op, float)
        B, Bw = lti.B[:, :1], lti.Bw[:, :1]
        C, D = lti.C[:1], float(lti.D[0, 0])
        self._C, self._D = C, D
        u_op, w_op = float(lti.u_op), float(lti.w_op)
        self._g = f_op - lti.A @ x_op - (B @ [u_op]) - (Bw @ [w_op] if Bw.shape[1] else 0.0)
        self._h = float(lti.y_op - C[0] @ x_op - D * u_op)
        self.x = np.array(x_op if x0 is None else x0, float).reshape(n)
        self._cache: dict[float, tuple] = {}

    def at(self, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Φ, Γ, Γ_w, F1 g, L) at the step T."""
        hit = self._cache.get(T)
        if hit is None:
            lti = self.lti
            Phi, F1, _ = integrals(lti.A, T)
            Gam = (F1 @ lti.B[:, :1]).ravel()
            Gamw = (F1 @ lti.Bw[:, :1]).ravel() if lti.Bw.shape[1] else np.zeros(self.n)
            N = error_direction(Phi, self._C)
            L = kalman_gain(Phi, self._C, np.outer(N, N), np.array([[self.r]])).ravel()
            if len(self._cache) > 256:
                self._cache.clear()
            hit = self._cache[T] = (Phi, Gam, Gamw, F1 @ self._g, L)
        return hit

    def correct(self, y: float, u: float, L: np.ndarray) -> np.ndarray:
        """x̂ ← x̂ + L (y − C x̂ − D u − h): the measurement y read with u applied."""
        self.x = self.x + L * (y - float(self._C[0] @ self.x) - self._D * u - self._h)
        return self.x

    def update(self, y: float, u: float, w: float, T: float) -> np.ndarray:
        """x̂(k) from x̂(k−1): predict over the step of T with u, w held, then correct with
        y(k) read at its end."""
        Phi, Gam, Gamw, e, L = self.at(T)
        self.x = Phi @ self.x + Gam * u + Gamw * w + e
        return self.correct(y, u, L)

    def first(self, y: float, u: float, T: float) -> np.ndarray:
        """x̂(0): the initial estimate corrected with the first measurement (no step before;
        the gain of the coming step T)."""
        return self.correct(y, u, self.at(T)[4])
