"""Passivity of discrete-time LTI systems, and what IPESH preserves (paper Sec. IV-A).

A discrete system x(k+1) = Φ x(k) + Γ u(k), y(k) = C_d x(k) + D_d u(k) with transfer
function H(z) = C_d (zI − Φ)^{-1} Γ + D_d is passive (positive real) iff

1. no pole lies outside the unit circle (checked on the eigenvalues of Φ: a realization
   with a hidden unstable mode is reported non-passive);
2. every pole z0 on the unit circle is simple and its residue R = lim (z − z0) H(z) makes
   K = R z0^{-1} Hermitian positive semidefinite (the bilinear map z = (1 + s)/(1 − s)
   carries this to the continuous residue condition);
3. H(e^{jω}) + H(e^{jω})* ⪰ 0 for ω ∈ [0, π] away from those poles (for SISO: Re H ≥ 0).

Condition 3 is checked on a dense grid (uniform, log-refined towards ω = 0 and towards
each pole on the circle, whose δ-neighbourhood is excluded; the pole term there only adds
the constant −K to H + H*), then refined around the worst grid point. The residues come
from ε z0 H(z0 (1 ± ε)): their mean is R, their difference exposes a double pole.

Facts (paper/NOTES): IPESH (Φ, Γ, C_d, D_d of :func:`cosim.control.ipesh.ipesh`) keeps a passive
plant passive at every T — with a ZOH input the supply ∫ u y dt over a step is T u_k ȳ_k,
which the averaged output ȳ_k carries exactly. The robot joint 0.3413/s becomes
0.3413 T (z + 1) / (2 (z − 1)): lossless (Re H ≡ 0). The same plant with a ZOH input
and an ideal end-of-step sampler, H(z) = 0.3413 T/(z − 1), has Re H ≡ −0.3413 T/2: not
passive. The PI controller under IPESH has Re H ≡ D_c = 8.2: strictly passive.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
from scipy.linalg import expm
from scipy.optimize import minimize_scalar

from cosim.control.ipesh import Discrete, ipesh

UNIT_TOL = 1e-9  # |λ| within this of 1: a pole on the unit circle


def zoh(A, B, C, D, T: float) -> Discrete:
    """Zero-order hold on the input and an ideal sampler at the end of the step:
    Φ = e^{AT}, Γ = ∫0^T e^{As} ds B, C_d = C, D_d = D (not passivity-preserving)."""
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return Discrete(E[:n, :n], E[:n, n:], C, D)


def _parts(sys) -> tuple[np.ndarray, ...]:
    Phi, Gamma, Cd, Dd = (np.atleast_2d(np.asarray(m, dtype=complex if np.iscomplexobj(m) else float)) for m in sys)
    if Dd.shape[0] != Dd.shape[1]:
        raise ValueError(f"passivity needs as many outputs as inputs, got D of shape {Dd.shape}")
    return Phi, Gamma, Cd, Dd


def transfer(sys, z) -> np.ndarray:
    """H(z) = C_d (zI − Φ)^{-1} Γ + D_d at the points ``z`` (array), shape (len(z), p, p)."""
    z = np.atleast_1d(np.asarray(z, dtype=complex))
    return _transfer(sys, z - 1)


def _transfer(sys, dz: np.ndarray) -> np.ndarray:
    """H at z = 1 + dz, from ((z − 1) I + (I − Φ)): accurate for z near 1, where z − 1 is
    small and forming z first would lose its digits (e.g. e^{jω} − 1 for tiny ω)."""
    Phi, Gamma, Cd, Dd = _parts(sys)
    n = Phi.shape[0]
    if n == 0 or Gamma.size == 0:
        return np.broadcast_to(Dd.astype(complex), (len(dz),) + Dd.shape).copy()
    Mz = dz[:, None, None] * np.eye(n) + (np.eye(n) - Phi)
    X = np.linalg.solve(Mz, np.broadcast_to(Gamma, (len(dz),) + Gamma.shape))
    return Cd @ X + Dd


def _on_circle(sys, w: np.ndarray) -> np.ndarray:
    """H(e^{jω}) with e^{jω} − 1 = −2 sin²(ω/2) + j sin ω (no cancellation)."""
    return _transfer(sys, -2 * np.sin(w / 2) ** 2 + 1j * np.sin(w))


class CirclePole(NamedTuple):
    z0: complex
    residue: np.ndarray  # R = lim (z − z0) H(z)
    K: np.ndarray  # R / z0: must be Hermitian ⪰ 0
    double: float  # size of the (z − z0)^{-2} coefficient: must vanish


def circle_poles(sys, eps: float = 1e-6) -> list[CirclePole]:
    """The eigenvalues of Φ on the unit circle (distinct up to 1e-7), with their residues."""
    Phi = _parts(sys)[0]
    lam = np.linalg.eigvals(Phi) if Phi.size else np.array([])
    on = [l for l in lam if abs(abs(l) - 1) <= UNIT_TOL]
    distinct: list[complex] = []
    for l in on:
        l = complex(l) / abs(l)
        if l.imag >= -1e-12 and all(abs(l - d) > 1e-7 for d in distinct):  # real system: ω ∈ [0, π]
            distinct.append(complex(round(l.real, 15), max(l.imag, 0.0)))
    out = []
    for z0 in distinct:
        Hp, Hm = transfer(sys, [z0 * (1 + eps), z0 * (1 - eps)])
        a, b = z0 * eps * Hp, -z0 * eps * Hm  # = ±R2/(z0 ε) + R + O(ε)
        R = (a + b) / 2
        R2 = (a - b) / 2 * z0 * eps
        out.append(CirclePole(z0, R, R / z0, float(np.linalg.norm(R2))))
    return out


def _grid(poles: Sequence[complex], n: int, delta: float) -> np.ndarray:
    w = [np.linspace(0.0, math.pi, n), np.geomspace(1e-7, 1.0, n // 4)]
    for z0 in poles:
        th = math.atan2(z0.imag, z0.real)
        off = np.geomspace(delta, 1.0, n // 4)
        w += [th + off, th - off]
    w = np.concatenate(w)
    w = w[(w >= 0) & (w <= math.pi)]
    for z0 in poles:
        th = math.atan2(z0.imag, z0.real)
        w = w[np.abs(w - th) >= delta]
    return np.unique(w)


def _min_eig(sys, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(λ_min(H + H*), ‖H‖₂) at the frequencies w."""
    H = _on_circle(sys, w)
    herm = H + np.conj(np.swapaxes(H, 1, 2))
    return np.linalg.eigvalsh(herm)[:, 0], np.linalg.norm(H, ord=2, axis=(1, 2))


def frequency_margin(sys, n: int = 4000, delta: float = 1e-6) -> tuple[float, float, float]:
    """(min over ω of λ_min(H + H*), the ω of it, min over ω of λ_min/(1 + ‖H‖₂))."""
    poles = [p.z0 for p in circle_poles(sys)]
    w = _grid(poles, n, delta)
    lam, norm = _min_eig(sys, w)
    i = int(np.argmin(lam))
    best, at, worst = float(lam[i]), float(w[i]), float(np.min(lam / (1 + norm)))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    if hi > lo:  # the minimum may fall between grid points
        r = minimize_scalar(lambda x: float(_min_eig(sys, np.array([x]))[0][0]), bounds=(lo, hi),
                            method="bounded", options={"xatol": 1e-12})
        if r.fun < best:
            best, at = float(r.fun), float(r.x)
            l, nm = _min_eig(sys, np.array([at]))
            worst = min(worst, float(l[0] / (1 + nm[0])))
    return best, at, worst


def passivity_margin(sys, n: int = 4000, delta: float = 1e-6) -> float:
    """min over ω ∈ [0, π] of λ_min(H(e^{jω}) + H(e^{jω})*) (condition 3; 2·min Re H for SISO).

    ``sys`` is a :class:`cosim.control.ipesh.Discrete` or a tuple (Φ, Γ, C_d, D_d). ≥ 0 for a
    passive system; 0 for a lossless one; its value says nothing about conditions 1–2.
    """
    return frequency_margin(sys, n, delta)[0]


def is_passive(sys, tol: float = 1e-9, n: int = 4000, delta: float = 1e-6) -> bool:
    """Conditions 1–3 of the module docstring, to a relative tolerance ``tol``: condition 3
    is λ_min(H + H*) ≥ −tol·(1 + ‖H‖₂) at every ω (rounding in H + H* scales with ‖H‖,
    which is large next to a pole on the circle)."""
    return _verdict(sys, tol, n, delta)[0]


def _verdict(sys, tol: float, n: int, delta: float) -> tuple[bool, float]:
    """(passive, passivity margin)."""
    Phi = _parts(sys)[0]
    best, _, worst = frequency_margin(sys, n, delta)
    if Phi.size and np.max(np.abs(np.linalg.eigvals(Phi))) > 1 + UNIT_TOL:
        return False, best
    for p in circle_poles(sys):
        scale = 1.0 + float(np.linalg.norm(p.residue))
        K = p.K
        if (p.double > 1e-6 * scale or np.linalg.norm(K - K.conj().T) > 1e-6 * scale
                or np.linalg.eigvalsh((K + K.conj().T) / 2)[0] < -1e-6 * scale):
            return False, best
    return worst >= -tol, best


def check_ipesh_passivity(A, B, C, D, periods: Sequence[float], method: str = "ipesh", tol: float = 1e-9) -> list[dict]:
    """Per sampling time T: {period, passive, margin} of the discretized (A, B, C, D).

    ``method``: ``ipesh`` (:func:`cosim.control.ipesh.ipesh`) or ``zoh`` (:func:`zoh`, end-of-step
    sampler) for contrast.
    """
    make = {"ipesh": ipesh, "zoh": zoh}.get(method)
    if make is None:
        raise ValueError(f"method must be 'ipesh' or 'zoh', got {method!r}")
    rows = []
    for T in periods:
        passive, margin = _verdict(make(A, B, C, D, float(T)), tol, 4000, 1e-6)
        rows.append({"period": float(T), "passive": passive, "margin": margin})
    return rows
