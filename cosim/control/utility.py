"""The utility function of one loop: U(z) = RMS_continuous / RMS_discrete(T) (paper eq. 13).

Plant x_p' = A_p x_p + B_p u + B_w w, y = C_p x_p (strictly proper), w white noise of PSD
Q (eq. 8); controller x_c' = A_c x_c + B_c e, u = C_c x_c + D_c e, e = r − y with r = 0.
The RMS is that of the plant output y (``output``) or of a plant state (``state``).

* RMS_continuous: A_cl P + P A_clᵀ + B_wcl Q B_wclᵀ = 0 (eq. 10, its transpose fixed),
  RMS = sqrt(c P cᵀ).
* RMS_discrete(T): the true sampled-data covariance at the sampling instants (the
  meaningful reading of eq. 11; the literal one gives U ≡ 1, see paper/NOTES). The loop is
  the one ``cosim/federates/loop.py`` runs without wave variables over an ideal network: at t_k the
  plant senses y_k = C_p x_p(k), the controller steps with e_k = −y_k held and sends its
  step-averaged (IPESH, eqs. 6–7) output u_k = C_d x_c(k) + D_d e_k, which the plant holds
  over [t_k, t_k + T]::

      x_p(k+1) = Φ_p x_p(k) + Γ_p u_k + w_k,   Φ_p = e^{A_p T}, Γ_p = ∫0^T e^{A_p s} ds B_p
      x_c(k+1) = Φ_c x_c(k) + Γ_c e_k,         (Φ_c, Γ_c, C_d, D_d) = IPESH(controller, T)

  E[w_k w_kᵀ] = Q_d = ∫0^T e^{A_p s} B_w Q B_wᵀ e^{A_pᵀ s} ds from one block exponential
  (Van Loan, ``noise="continuous"``, default), or with ``noise="held"`` the zero-order-held
  noise the co-simulation applies (variance Q/T, cosim.federates.signals.WhiteNoise):
  Q_d = Γ_w Q Γ_wᵀ / T. Both coincide for an integrator plant (the robot joint). Then
  Φ_cl P Φ_clᵀ + Q_d,cl = P (eq. 12), RMS = sqrt(c P cᵀ).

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
from scipy.linalg import expm, null_space
from scipy.optimize import brentq

from cosim.errors import ConfigError

PACKET_BITS = 8 * 260  # the paper's 260-byte packets


def integrals(A: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e^{AT}, F1, F2) as :func:`cosim.control.ipesh.integrals` (same block matrix), uncached."""
    n = A.shape[0]
    M = np.zeros((3 * n, 3 * n))
    M[:n, :n], M[:n, n:2 * n], M[n:2 * n, 2 * n:] = A * T, np.eye(n) * T, np.eye(n) * T
    E = expm(M)
    return E[:n, :n], E[:n, n:2 * n], E[:n, 2 * n:]


def one_blas_thread():
    """A context with one BLAS thread: the utility's matrices are 2×2 … 10×10, and idle
    OpenBLAS threads on a loaded machine make each product ~30× slower (threadpoolctl)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def _mat(m) -> np.ndarray:
    return np.atleast_2d(np.asarray(m, dtype=float))


def _system(sys, plant: bool) -> tuple[np.ndarray, ...]:
    """(A, B, C, D[, Bw]) from an object with those attributes (cosim.fmu.models.LTI) or a tuple."""
    if isinstance(sys, (tuple, list)):
        A, B, C, D, *rest = sys
        Bw = rest[0] if rest else None
    else:
        A, B, C, D, Bw = sys.A, sys.B, sys.C, getattr(sys, "D", None), getattr(sys, "Bw", None)
    A, B, C = _mat(A), _mat(B), _mat(C)
    D = np.zeros((C.shape[0], B.shape[1])) if D is None else _mat(D)
    if not plant:
        return A, B, C, D
    if Bw is None or np.size(Bw) == 0:
        Bw = B  # no disturbance input: the disturbance enters with the input (the paper's)
    return A, B, C, D, _mat(Bw).reshape(A.shape[0], -1)


class LoopError(ValueError):
    """A loop that cannot be closed as given; ``field`` is the endpoint field to change."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


class _SampledLoop:
    """The exact computations: the continuous loop and the sampled-data loop at any T.

    The loop is built and checked with python-control: plant and controller as
    ``control.StateSpace``, the closed loop (r, w) → (y, e) by ``control.interconnect``
    (states: plant, then controller), its stability, Lyapunov equations and margins.
    Before the stability check and the Lyapunov equations the loop is reduced to the part
    the measured output sees and the noise reaches — an unobservable position behind a
    velocity output, or a plant zero that cancels the controller's integrator, adds a
    closed-loop pole at 0 that no output shows, and must not make a stable loop unstable.
    The reductions are by subspaces that hold for every T (the unobservable subspace and
    the noise-reachable one, each checked invariant under the sampled loop), so that the
    sampled loop's closed-form T-derivatives hold in the reduced coordinates too.
    """

    def __init__(self, plant, controller, Q=1.0, output: int = 0, state: int | None = None,
                 noise: str = "continuous") -> None:
        import control as ct

        Ap, Bp, Cp, Dp, Bw = _system(plant, True)
        Ac, Bc, Cc, Dc = _system(controller, False)
        if np.any(Dp != 0):
            raise LoopError("plant.output", f"the plant must be strictly proper (D_p = 0): y(t_k) = C_p x_p(k), but its output follows its "
                             f"input directly (D_p = {float(Dp.flat[0]):.4g}): choose an output the input reaches through "
                             f"the plant's dynamics")
        if not Ap.size or not np.any(np.abs(_markov(Ap, Bp[:, :1], Cp[:1])) > 1e-12 * max(1.0, float(np.abs(Ap).max(initial=0)))):
            raise LoopError("plant.input", "the plant's output does not depend on its input (the transfer function u → y is 0): "
                            "choose an input that drives the output")
        if Cp.shape[0] != Bc.shape[1] or Cc.shape[0] != Bp.shape[1]:
            raise ValueError(f"plant ({Bp.shape[1]} in, {Cp.shape[0]} out) and controller "
                             f"({Bc.shape[1]} in, {Cc.shape[0]} out) do not close a loop")
        if noise not in ("continuous", "held"):
            raise ValueError(f"noise must be 'continuous' or 'held', got {noise!r}")
        self.Ap, self.Bp, self.Cp, self.Bw = Ap, Bp, Cp, Bw
        self.Ac, self.Bc, self.Cc, self.Dc = Ac, Bc, Cc, Dc
        self.np, self.nc = Ap.shape[0], Ac.shape[0]
        Q = np.asarray(Q, dtype=float)
        self.Q = Q * np.eye(Bw.shape[1]) if Q.ndim == 0 else Q
        self.M = Bw @ self.Q @ Bw.T
        self.noise = noise
        n = self.np + self.nc
        self.c = np.zeros(n)
        if state is None:
            self.c[: self.np] = Cp[output]
        else:
            self.c[state] = 1.0
        nu, nw, ny = Bp.shape[1], Bw.shape[1], Cp.shape[0]
        self.plant = ct.ss(Ap, np.hstack([Bp, Bw]), Cp, np.zeros((ny, nu + nw)),
                           inputs=[f"u{i}" for i in range(nu)] + [f"w{i}" for i in range(nw)],
                           outputs=[f"y{i}" for i in range(ny)], name="plant")
        self.controller = ct.ss(Ac, Bc, Cc, Dc, inputs=[f"e{i}" for i in range(ny)],
                                outputs=[f"u{i}" for i in range(nu)], name="controller")
        error = [ct.summing_junction(inputs=[f"r{i}", f"-y{i}"], outputs=f"e{i}", name=f"error{i}") for i in range(ny)]
        self.closed = ct.interconnect([self.plant, self.controller, *error],
                                      inplist=[f"r{i}" for i in range(ny)] + [f"w{i}" for i in range(nw)],
                                      outlist=[f"y{i}" for i in range(ny)] + [f"e{i}" for i in range(ny)])
        self.Acl = np.asarray(self.closed.A)
        Bwcl = np.asarray(self.closed.B)[:, ny:]
        self._reduce(Bwcl)
        Ar = self.W.T @ self.Acl @ self.W
        poles = np.linalg.eigvals(Ar) if Ar.size else np.zeros(0)
        self._Bwr = self.W.T @ Bwcl
        if poles.size and np.max(poles.real) >= 0:
            what = "the continuous closed loop is not asymptotically stable"
            minimal = ct.minreal(ct.ss(Ar, self._Bwr, (self.c @ self.W)[None, :], 0), verbose=False)
            if not minimal.nstates or np.max(np.linalg.eigvals(np.asarray(minimal.A)).real) < 0:
                what += (" in the part the noise and the output reach (its minimal realization is stable: an unstable "
                         "mode cancels between plant and controller, which the sampled loop does not keep)")
            raise LoopError("controller.parameters", self.instability(what))

    def _reduce(self, Bwcl) -> None:
        """W: an orthonormal basis of the coordinates kept (the quotient by the unobservable
        subspace of (A_cl, c), then the noise-reachable part of what is left), each used
        only if the sampled loop leaves it invariant at three sampling times."""
        import control as ct

        n = self.Acl.shape[0]
        W = np.eye(n)
        probe = [self._matrices(T, 0, noise=False, reduced=False)[0][0] for T in (1e-3, 1e-2, 1e-1)]
        N = null_space(ct.obsv(self.Acl, self.c[None, :]), rcond=1e-10)
        if N.shape[1] and all(_invariant(F, N) for F in probe):
            W = null_space(N.T)  # the quotient: N is invariant and unseen, the rest is autonomous
        A_q = W.T @ self.Acl @ W
        R = _orth(ct.ctrb(A_q, W.T @ Bwcl)) if W.shape[1] else W[:, :0]
        if 0 < R.shape[1] < W.shape[1] and all(_invariant(W.T @ F @ W, R) for F in probe):
            W = W @ R  # the noise never leaves R: the rest carries no variance
        self.W = W

    def instability(self, what: str) -> str:
        """``what`` with the closed-loop poles and the continuous loop's margins."""
        poles = np.linalg.eigvals(self.Acl)
        text = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" if abs(p.imag) > 1e-12 else f"{p.real:.4g}" for p in poles)
        m = loop_margins(self.controller * self.plant[:, : self.Bp.shape[1]])
        gm = "inf" if math.isinf(m["gain_margin_db"]) else f"{m['gain_margin_db']:.3g} dB"
        return (f"{what} (closed-loop poles {text}; gain margin {gm}, phase margin {m['phase_margin_deg']:.3g} deg): "
                f"give the controller gains that stabilise this plant (controller.parameters)")

    def continuous_rms(self) -> float:
        """sqrt(c P cᵀ), A_cl P + P A_clᵀ + B_wcl Q B_wclᵀ = 0 (eq. 10, transpose fixed), in
        the reduced coordinates (python-control's Lyapunov solver)."""
        import control as ct

        cr = self.c @ self.W
        if not cr.size:
            return 0.0
        P = ct.lyap(self.W.T @ self.Acl @ self.W, _sym(self._Bwr @ self.Q @ self._Bwr.T))
        return math.sqrt(float(cr @ P @ cr))

    def phi(self, T: float) -> np.ndarray:
        """Φ_cl at T in the reduced coordinates."""
        return self._matrices(T, 0, noise=False)[0][0]

    def spectral_radius(self, T: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.phi(T)))))

    def _matrices(self, T: float, order: int, noise: bool = True, reduced: bool = True):
        """[Φ_cl, dΦ_cl/dT, ...] and [Q_d,cl, dQ_d,cl/dT, ...] up to ``order`` (≤ 2)."""
        Ap, Bp, Cp, Ac, Bc, Cc, Dc = self.Ap, self.Bp, self.Cp, self.Ac, self.Bc, self.Cc, self.Dc
        Ep, F1p, _ = integrals(Ap, T)
        Ec, F1c, F2c = integrals(Ac, T)
        # d/dT e^{AT} = A e^{AT}, dF1/dT = e^{AT}, dF2/dT = F1
        Php = [Ep, Ap @ Ep, Ap @ Ap @ Ep]
        Gp = [F1p @ Bp, Ep @ Bp, Ap @ Ep @ Bp]
        Phc = [Ec, Ac @ Ec, Ac @ Ac @ Ec]
        Gc = [F1c @ Bc, Ec @ Bc, Ac @ Ec @ Bc]
        Cd = [Cc @ F1c / T]
        Cd.append((Cc @ Ec - Cd[0]) / T)  # from T C_d = C F1
        Cd.append((Cc @ Ac @ Ec - 2 * Cd[1]) / T)
        Dd = [Dc + Cc @ F2c @ Bc / T]
        Dd.append((Cc @ F1c @ Bc - (Dd[0] - Dc)) / T)  # from T (D_d − D) = C F2 B
        Dd.append((Cc @ Ec @ Bc - 2 * Dd[1]) / T)
        binom = ((1,), (1, 1), (1, 2, 1))
        Phi, Qd = [], []
        for k in range(order + 1):
            GD = sum(b * Gp[j] @ Dd[k - j] for j, b in enumerate(binom[k]))
            GC = sum(b * Gp[j] @ Cd[k - j] for j, b in enumerate(binom[k]))
            Phi.append(np.block([[Php[k] - GD @ Cp, GC], [-Gc[k] @ Cp, Phc[k]]]))
        for k, q in enumerate(self._plant_noise(T, Ep, F1p)[: order + 1] if noise else []):
            S = np.zeros_like(Phi[0])
            S[: self.np, : self.np] = q
            Qd.append(S)
        W = self.W if reduced else None
        if W is not None and W.shape[0] != W.shape[1]:
            Phi, Qd = [W.T @ F @ W for F in Phi], [W.T @ S @ W for S in Qd]
        return Phi, Qd

    def _plant_noise(self, T, Ep, F1p):
        """Q_d of the plant over one step and its first two T-derivatives."""
        Ap, M = self.Ap, self.M
        if self.noise == "continuous":
            n = self.np  # Van Loan: expm([[−A, M], [0, Aᵀ]] T) = [[·, G12], [0, G22]], Q_d = G22ᵀ G12
            V = np.zeros((2 * n, 2 * n))
            V[:n, :n], V[:n, n:], V[n:, n:] = -Ap, M, Ap.T
            E = expm(V * T)
            Qd = E[n:, n:].T @ E[:n, n:]
            d1 = Ep @ M @ Ep.T  # the integrand at s = T
            return [(Qd + Qd.T) / 2, d1, Ap @ d1 + d1 @ Ap.T]
        G0, G1, G2 = F1p @ self.Bw, Ep @ self.Bw, Ap @ Ep @ self.Bw  # Γ_w and its T-derivatives
        Q = self.Q
        S0 = G0 @ Q @ G0.T
        S1 = G1 @ Q @ G0.T + G0 @ Q @ G1.T
        S2 = G2 @ Q @ G0.T + 2 * G1 @ Q @ G1.T + G0 @ Q @ G2.T
        return [S0 / T, S1 / T - S0 / T**2, S2 / T - 2 * S1 / T**2 + 2 * S0 / T**3]

    def variance(self, T: float, order: int = 0) -> list[float]:
        """[v, dv/dT, d²v/dT²] (up to ``order``), v = c P cᵀ of eq. 12; inf if unstable."""
        Phi, Qd = self._matrices(T, order)
        F = Phi[0]
        c = self.c @ self.W
        if not F.size:
            return [0.0] * (order + 1)
        if np.max(np.abs(np.linalg.eigvals(F))) >= 1.0:
            return [math.inf] + [math.nan] * order
        import control as ct

        P = [ct.dlyap(F, _sym(Qd[0]))]
        if order >= 1:  # differentiate P = Φ P Φᵀ + Q_d: same equation, new right-hand side
            F1 = Phi[1]
            R1 = F1 @ P[0] @ F.T
            P.append(ct.dlyap(F, _sym(R1 + R1.T + Qd[1])))
        if order >= 2:
            F2 = Phi[2]
            R2 = F2 @ P[0] @ F.T + F1 @ P[0] @ F1.T + 2 * F1 @ P[1] @ F.T
            P.append(ct.dlyap(F, _sym(R2 + R2.T + Qd[2])))
        return [float(c @ p @ c) for p in P]

    def utility_s(self, T: float, rc: float) -> tuple[float, float, float]:
        """(U, dU/ds, d²U/ds²) at T, s = ln z = ln L − ln T (so dT/ds = −T)."""
        v, v1, v2 = self.variance(T, 2)
        if not math.isfinite(v):
            return 0.0, math.nan, math.nan
        U = rc / math.sqrt(v)
        UT = -0.5 * U * v1 / v
        UTT = U * (0.75 * (v1 / v) ** 2 - 0.5 * v2 / v)
        return U, -T * UT, T * UT + T * T * UTT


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
        U, Uz, Uzz = data.T
        Uq, Uqq = w * Uz, w * Uz + w * w * Uzz  # d/dq = w d/dz
        self._q, self._grid = q, data
        self._U = _Hermite(q, U, Uq)
        self._Uq = _Hermite(q, Uq, Uqq)
        i0, i1 = _longest_run((Uzz < 0) & (Uz > 0))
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


def _markov(A, B, C) -> np.ndarray:
    """The Markov parameters C Aᵏ B, k < n: all 0 iff the transfer function is 0."""
    out, M = [], B
    for _ in range(A.shape[0]):
        out.append(C @ M)
        M = A @ M
    return np.concatenate(out) if out else np.zeros(0)


def _sym(M: np.ndarray) -> np.ndarray:
    """M's symmetric part: python-control refuses a covariance off symmetry by rounding."""
    return (M + M.T) / 2


def _invariant(F: np.ndarray, V: np.ndarray, tol: float = 1e-9) -> bool:
    """F maps span(V) (orthonormal columns) into itself."""
    FV = F @ V
    return float(np.linalg.norm(FV - V @ (V.T @ FV))) <= tol * max(1.0, float(np.linalg.norm(F)))


def _orth(M: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """An orthonormal basis of the range of M (SVD; columns below rcond·σ_max dropped)."""
    U, sv, _ = np.linalg.svd(M, full_matrices=False)
    return U[:, : int(np.sum(sv > rcond * (sv[0] if sv.size else 0.0)))] if sv.size and sv[0] > 0 else U[:, :0]


def loop_margins(L) -> dict[str, float]:
    """Gain margin [dB], phase margin [deg] and their crossovers [rad/s] of the loop transfer
    ``L`` (a ``control`` system), by ``control.stability_margins``; inf where nothing crosses."""
    import control as ct

    gm, pm, _, wpc, wgc, _ = ct.stability_margins(L)
    if not math.isfinite(wpc) or gm < 1e-6:
        gm, wpc = math.inf, math.nan  # the phase reaches −180° only at ω → 0 (a double integrator): no crossing
    return {"gain_margin_db": 20 * math.log10(gm) if math.isfinite(gm) else math.inf,
            "phase_margin_deg": float(pm), "phase_crossover": float(wpc), "gain_crossover": float(wgc)}


def _longest_run(mask) -> tuple[int, int]:
    """[i0, i1): the longest run of True in ``mask``."""
    best, start = (0, 0), None
    for i, m in enumerate(list(mask) + [False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            best, start = max(best, (start, i), key=lambda r: r[1] - r[0]), None
    return best


# -------------------------------------------------------------------- functions


def continuous_rms(plant, controller, Q=1.0, output: int = 0, state: int | None = None) -> float:
    """RMS of y (or of plant state ``state``) in the continuous closed loop (eq. 10)."""
    return _SampledLoop(plant, controller, Q, output, state).continuous_rms()


def discrete_rms(plant, controller, T: float, Q=1.0, output: int = 0, state: int | None = None,
                 noise: str = "continuous") -> float:
    """RMS at the sampling instants of the sampled-data loop at T (eqs. 11–12; inf if unstable)."""
    return math.sqrt(_SampledLoop(plant, controller, Q, output, state, noise).variance(T)[0])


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
