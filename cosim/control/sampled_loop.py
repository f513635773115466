"""The sampled-data loop of one plant and its controller, computed exactly.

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

:class:`_SampledLoop` also refuses a loop that cannot be closed (:class:`LoopError`, with
poles and margins) and reduces it to the part the output sees (T-invariant subspaces).
:mod:`cosim.control.utility` tabulates the ratio of the two RMS as U(z).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm, null_space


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


def continuous_rms(plant, controller, Q=1.0, output: int = 0, state: int | None = None) -> float:
    """RMS of y (or of plant state ``state``) in the continuous closed loop (eq. 10)."""
    return _SampledLoop(plant, controller, Q, output, state).continuous_rms()


def discrete_rms(plant, controller, T: float, Q=1.0, output: int = 0, state: int | None = None,
                 noise: str = "continuous") -> float:
    """RMS at the sampling instants of the sampled-data loop at T (eqs. 11–12; inf if unstable)."""
    return math.sqrt(_SampledLoop(plant, controller, Q, output, state, noise).variance(T)[0])
