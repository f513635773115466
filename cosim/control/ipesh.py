"""IPESH: the Inner Product Equivalent Sample and Hold discretization (paper Sec. IV-A).

Zero-order hold on the input and the *average* of the output over the step. For
x' = A x + B u, y = C x + D u and a step T, with F1 = ∫0^T e^{As} ds and
F2 = ∫0^T (T − s) e^{As} ds (both from one block-matrix exponential, no special case for
a singular A — Van Loan's construction)::

    Φ = e^{AT},  Γ = F1 B,  C_d = C F1 / T,  D_d = D + C F2 B / T

so x(k+1) = Φ x(k) + Γ u(k) and the step-averaged output is ȳ(k) = C_d x(k) + D_d u(k)
(paper eqs. 6–7). For A = 0: Φ = I, Γ = T B, C_d = C, D_d = D + C B T / 2. This is what
the project's LTI FMU computes over one ``doStep(T)``; its ``y_avg`` output *is* ȳ(k).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm


class Discrete(NamedTuple):
    Phi: np.ndarray
    Gamma: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray


_INTEGRALS: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
_INTEGRALS_SIZE = 64


def integrals(A: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e^{AT}, F1, F2) from expm([[A, I, 0], [0, 0, I], [0, 0, 0]] T).

    Remembered for the last few (A, T), as read-only arrays: the two ends of a loop sample
    with the same T_k, and the paper's plant and controller share A = 0, so a new sampling
    time costs one exponential instead of two.
    """
    key = (A.shape, A.dtype.str, A.tobytes(), T)
    hit = _INTEGRALS.get(key)
    if hit is None:
        n = A.shape[0]
        M = np.zeros((3 * n, 3 * n))
        M[:n, :n] = A
        M[:n, n:2 * n] = np.eye(n)
        M[n:2 * n, 2 * n:] = np.eye(n)
        E = expm(M * T)
        E.setflags(write=False)
        if len(_INTEGRALS) >= _INTEGRALS_SIZE:
            _INTEGRALS.clear()
        hit = _INTEGRALS[key] = (E[:n, :n], E[:n, n:2 * n], E[:n, 2 * n:])
    return hit


def ipesh(A, B, C, D, T: float) -> Discrete:
    """The IPESH discretization (Φ, Γ, C_d, D_d) of (A, B, C, D) at sampling time T."""
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
    Phi, F1, F2 = integrals(A, T)
    return Discrete(Phi, F1 @ B, C @ F1 / T, D + C @ F2 @ B / T)


class IPESHCache:
    """IPESH matrices of one system, cached per sampling time (T changes but repeats)."""

    def __init__(self, A, B, C, D, maxsize: int = 64) -> None:
        self.A, self.B, self.C, self.D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D))
        self.at = lru_cache(maxsize=maxsize)(self._compute)

    def _compute(self, T: float) -> Discrete:
        return ipesh(self.A, self.B, self.C, self.D, T)
