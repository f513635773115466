"""The utility function of one loop: U(z) = RMS_continuous / RMS_discrete(T) (paper eq. 13).

The two RMS are those of :mod:`cosim.control.sampled_loop` (the continuous closed loop,
eq. 10, and the true sampled-data covariance at the sampling instants, eqs. 11–12).

Rate: z = L / T [bit/s per flow], L = 8 × ``network.packet_size`` (2080 bit by default).
U does not depend on the scale of Q (a ratio of two RMS proportional to sqrt(Q)).

Accuracy: :class:`LoopUtility` evaluates U, U_z, U_zz exactly (closed-form T-derivatives of
the IPESH matrices, of Q_d and of the Lyapunov equation) on ``n_grid`` = 200 nodes uniform in
q = ln(z − L/T_stab) and interpolates with cubic Hermite splines: U from (U, U_q), U' from
(U_q, U_qq), U'^{-1} from (ln U', q). For the paper's loop (robot_joint + pi_controller,
T ∈ [1 ms, 0.95 T_stab]) the max relative errors against the exact computation are 3e-9
(U), 1.1e-8 (U'), 1.1e-6 (U'') and 6e-9 (the rate from U'^{-1}); the tests assert ≤ 1e-7,
1e-6 and 1e-6. Building one takes ~0.1 s, dU_inv ~1 µs a call.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import NamedTuple

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import brentq

from cosim.control.sampled_loop import _SampledLoop, one_blas_thread
from cosim.errors import ConfigError

PACKET_BITS = 8 * 260  # the paper's 260-byte packets


class _Hermite:
    """A cubic Hermite interpolant (values and slopes at the nodes; O(h⁴)), with a scalar
    path in plain Python (bisect + Horner, ~1 µs) beside scipy's vectorised one."""

    def __init__(self, x, y, dy) -> None:
        self.spline = CubicHermiteSpline(x, y, dy)
        self.x = np.asarray(x).tolist()
        self.coef = [tuple(col) for col in self.spline.c.T.tolist()]
        self.last = len(self.coef) - 1

    def scalar(self, x: float) -> float:
        i = bisect_right(self.x, x) - 1
        i = 0 if i < 0 else (self.last if i > self.last else i)
        a, b, c, d = self.coef[i]
        h = x - self.x[i]
        return ((a * h + b) * h + c) * h + d


class LoopUtility:
    """U(z) of one loop, tabulated once for fast U, U' and U'^{-1} (see the module docstring).

    ``LoopUtility(plant, controller, Q=1, packet_bits=2080, T_min=1e-3, T_max=1.0,
    n_grid=200, output=0, state=None, noise="continuous", stability_margin=0.05)``

    ``plant`` / ``controller``: :class:`cosim.fmu.models.LTI` or tuples (A, B, C, D[, Bw]).
    The domain is z ∈ [z_min, z_max], z_max = L/T_min, z_min = L/T_hi with
    T_hi = min(T_max, (1 − stability_margin)·T_stab), T_stab the first T at which the
    sampled loop turns unstable (U → 0 there). Inside it U, dU, d2U use the splines; above
    z_max they fall back to the exact computation (slow); below z_min they follow the
    tangent at z_min (a concave, increasing, C¹ extension — the true U vanishes at
    L/T_stab). :meth:`dU_inv` clamps to the concave part of the domain
    (:meth:`concave_range`; all of it for the paper's loop).
    """

    def __init__(self, plant, controller, Q=1.0, *, packet_bits: float = PACKET_BITS, T_min: float = 1e-3,
                 T_max: float = 1.0, n_grid: int = 200, output: int = 0, state: int | None = None,
                 noise: str = "continuous", stability_margin: float = 0.05, name: str = "") -> None:
        if not 0 < T_min < T_max:
            raise ValueError(f"need 0 < T_min < T_max, got {T_min}, {T_max}")
        with one_blas_thread():
            self._build(plant, controller, Q, packet_bits, T_min, T_max, n_grid, output, state, noise, stability_margin, name)

    def _build(self, plant, controller, Q, packet_bits, T_min, T_max, n_grid, output, state, noise, stability_margin, name) -> None:
        self.name = name
        self.packet_bits = float(packet_bits)
        self.loop = _SampledLoop(plant, controller, Q, output, state, noise)
        self.rms_continuous = self.loop.continuous_rms()
        self.T_stab = self._stability_limit(T_min, T_max)
        T_hi = T_max if self.T_stab is None else min(T_max, (1 - stability_margin) * self.T_stab)
        if T_hi <= T_min:
            raise ValueError(f"the sampled loop is unstable already at T = {T_min:g} s")
        self.z_min, self.z_max = self.rate(T_hi), self.rate(T_min)
        # Nodes uniform in q = ln(z − z_0), z_0 = L/T_stab (0 if always stable): U behaves
        # like sqrt(z − z_0) near the stability limit, which is smooth in q; far from it q ≈ ln z.
        self._z0 = z0 = 0.0 if self.T_stab is None else self.rate(self.T_stab)
        q = np.linspace(math.log(self.z_min - z0), math.log(self.z_max - z0), n_grid)
        w = np.exp(q)
        z = z0 + w
        data = np.array([self.exact(zi) for zi in z])
        if not np.isfinite(data).all():
            bad = float(self.period(z[~np.isfinite(data).all(axis=1)][0]))
            raise ValueError(f"U is not finite at T = {bad:.4g} s (the sampled loop's covariance does not converge there)")
        U, Uz, Uzz = data.T
        Uq, Uqq = w * Uz, w * Uz + w * w * Uzz  # d/dq = w d/dz
        self._q, self._grid = q, data
        self._U = _Hermite(q, U, Uq)
        self._Uq = _Hermite(q, Uq, Uqq)
        # U' must fall strictly from node to node for its inverse: where U is nearly linear
        # (or U' is rounding noise) Uzz < 0 can hold while U' repeats or rises between nodes
        i0, i1 = _longest_run((Uzz < 0) & (Uz > 0), Uz)
        if i1 - i0 < 2:
            raise ValueError("U is not increasing and concave anywhere on the domain: no U'^{-1}")
        # U'^{-1}: q as a function of h = ln U'(z), which decreases where U is concave
        h = np.log(Uz[i0:i1])
        hq = w[i0:i1] * Uzz[i0:i1] / Uz[i0:i1]
        self._inv = _Hermite(h[::-1], q[i0:i1][::-1], 1 / hq[::-1])
        self._h_lo, self._h_hi = float(h[-1]), float(h[0])
        self._zc = (float(z[i0]), float(z[i1 - 1]))

    def _stability_limit(self, T_min: float, T_max: float) -> float | None:
        """The first T (60-point log scan, then brentq) with spectral radius of Φ_cl ≥ 1."""
        Ts = np.geomspace(T_min, T_max, 60)
        bad = next((i for i, T in enumerate(Ts) if self.loop.spectral_radius(T) >= 1), None)
        if bad == 0:
            raise ValueError(f"the sampled loop is unstable already at T = {T_min:g} s")
        if bad is None:
            return None
        return brentq(lambda T: self.loop.spectral_radius(T) - 1, Ts[bad - 1], Ts[bad], xtol=1e-12)

    # ---------------------------------------------------------------- conversions

    def period(self, z):
        """T = L / z [s]."""
        return self.packet_bits / z

    def rate(self, T):
        """z = L / T [bit/s]."""
        return self.packet_bits / T

    # ---------------------------------------------------------------- fast path

    def U(self, z):
        """U(z), eq. 13 (z in bit/s); scalar or array."""
        return self._eval(z, self._U.scalar, lambda q, w: self._U.spline(q), 0)

    def dU(self, z):
        """dU/dz [per bit/s]."""
        return self._eval(z, self._scalar_dU, lambda q, w: self._Uq.spline(q) / w, 1)

    def d2U(self, z):
        """d²U/dz² (the derivative of the U' spline: less accurate than U')."""
        return self._eval(z, lambda q: float(self._d2(q, math.exp(q))), self._d2, 2)

    def _d2(self, q, w):
        return (self._Uq.spline(q, 1) - self._Uq.spline(q)) / (w * w)

    def _scalar_dU(self, q: float) -> float:
        return self._Uq.scalar(q) * math.exp(-q)

    def _eval(self, z, scalar, vector, which: int):
        if np.ndim(z) == 0:
            z = float(z)
            if self.z_min <= z <= self.z_max:
                return scalar(math.log(z - self._z0))
            return self._outside(z)[which]
        z = np.asarray(z, dtype=float)
        inside = (z >= self.z_min) & (z <= self.z_max)
        out = np.empty_like(z)
        w = z[inside] - self._z0
        out[inside] = vector(np.log(w), w)
        out[~inside] = [self._outside(zi)[which] for zi in z[~inside]]
        return out

    def _outside(self, z: float) -> tuple[float, float, float]:
        if z > self.z_max:
            return self.exact(z)
        # Below z_min: the tangent at z_min, not the true U (0 at the stability limit,
        # undefined beyond). It keeps U increasing, concave and C¹ for optimizers.
        U, dU, _ = self._grid[0]
        return U + dU * (z - self.z_min), dU, 0.0

    def dU_inv(self, kappa: float) -> float:
        """The rate z with U'(z) = κ, clamped to :meth:`concave_range` (κ ≤ 0: its top).

        It maximizes U(z) − κ z over the concave range (the rate update of the online
        algorithm). Scalar; ~1 µs.
        """
        if kappa <= 0:
            return self._zc[1]
        h = math.log(kappa)
        if h >= self._h_hi:
            return self._zc[0]
        if h <= self._h_lo:
            return self._zc[1]
        return self._z0 + math.exp(self._inv.scalar(h))

    def concave_range(self) -> tuple[float, float]:
        """(z_lo, z_hi): the longest run of grid nodes where U_zz < 0 (exact U_zz)."""
        return self._zc

    # ---------------------------------------------------------------- exact (slow)

    def exact(self, z: float) -> tuple[float, float, float]:
        """(U, dU/dz, d²U/dz²) at z from the Lyapunov equations (no interpolation)."""
        U, Us, Uss = self.loop.utility_s(self.period(z), self.rms_continuous)
        return U, Us / z, (Uss - Us) / (z * z)

    def rms_discrete(self, T: float) -> float:
        """RMS at the sampling instants of the sampled-data loop (eq. 12); inf if unstable."""
        return math.sqrt(self.loop.variance(T)[0])


def _longest_run(mask, falling=None) -> tuple[int, int]:
    """[i0, i1): the longest run of True in ``mask`` (along which ``falling``, if given,
    strictly decreases)."""
    best, start = (0, 0), None
    for i, m in enumerate(list(mask) + [False]):
        if start is not None and (not m or (falling is not None and not falling[i] < falling[i - 1])):
            best, start = max(best, (start, i), key=lambda r: r[1] - r[0]), None
        if m and start is None:
            start = i
    return best


# -------------------------------------------------------------------- functions


def utility(plant, controller, T: float, Q=1.0, output: int = 0, state: int | None = None,
            noise: str = "continuous") -> float:
    """U at sampling time T, eq. 13, computed exactly (0 if the sampled loop is unstable)."""
    loop = _SampledLoop(plant, controller, Q, output, state, noise)
    return loop.continuous_rms() / math.sqrt(loop.variance(T)[0])


class Concavity(NamedTuple):
    z_lo: float
    z_hi: float
    T_lo: float
    T_hi: float
    everywhere: bool  # concave on the whole domain [z_min, z_max]


def concavity(u: LoopUtility, n: int = 1000) -> Concavity:
    """Where U is concave in z (exact U_zz < 0 on ``n`` log-spaced rates over the domain)."""
    zs = np.geomspace(u.z_min, u.z_max, n)
    mask = np.array([u.exact(z)[2] < 0 for z in zs])
    i0, i1 = _longest_run(mask)
    if i1 == i0:
        return Concavity(math.nan, math.nan, math.nan, math.nan, False)
    z_lo, z_hi = float(zs[i0]), float(zs[i1 - 1])
    return Concavity(z_lo, z_hi, u.period(z_hi), u.period(z_lo), bool(mask.all()))


class TableUtility:
    """U(z) from a user's table of (T, U): the least-squares fit U = 1 − c·T^p (c, p > 0).

    That form is increasing and concave in z = L/T for every c, p > 0 (what the rate update
    needs), tends to 1 as T → 0 like eq. 13, and has U'^{-1} in closed form.
    """

    def __init__(self, periods, values, *, packet_bits: float = PACKET_BITS, name: str = "") -> None:
        T, U = np.asarray(periods, float), np.asarray(values, float)
        if np.any(U >= 1) or np.any(U <= 0):
            raise ConfigError(f"{name}: utility values must lie in (0, 1) to fit U = 1 − c·T^p, got {U.tolist()}")
        slope, intercept = np.polyfit(np.log(T), np.log(1 - U), 1)
        if slope <= 0:
            raise ConfigError(f"{name}: utility values must decrease as the period grows, got {U.tolist()} at {T.tolist()}")
        self.name, self.packet_bits = name, float(packet_bits)
        self.c, self.p = float(math.exp(intercept)), float(slope)
        fit = 1 - self.c * T**self.p
        self.fit_error = float(np.max(np.abs(fit - U)))
        self.z_min, self.z_max = self.rate(float(T.max())), self.rate(float(T.min()))
        self.T_stab = None

    def period(self, z):
        return self.packet_bits / z

    def rate(self, T):
        return self.packet_bits / T

    def U(self, z):
        return 1 - self.c * (self.packet_bits / np.asarray(z, float)) ** self.p if np.ndim(z) else \
            1 - self.c * (self.packet_bits / z) ** self.p

    def dU(self, z):
        return self.c * self.p * self.packet_bits**self.p * np.asarray(z, float) ** (-self.p - 1) if np.ndim(z) else \
            self.c * self.p * self.packet_bits**self.p * z ** (-self.p - 1)

    def d2U(self, z):
        return -(self.p + 1) * self.dU(z) / z

    def exact(self, z: float) -> tuple[float, float, float]:
        return float(self.U(z)), float(self.dU(z)), float(self.d2U(z))

    def dU_inv(self, kappa: float) -> float:
        if kappa <= 0:
            return self.z_max
        z = (self.c * self.p * self.packet_bits**self.p / kappa) ** (1 / (self.p + 1))
        return min(max(z, self.z_min), self.z_max)

    def concave_range(self) -> tuple[float, float]:
        return self.z_min, self.z_max
