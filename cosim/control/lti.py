"""The linear time-invariant model every layer above shares: plant and controller
matrices, and the operating point a linearized FMU holds about."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LTI:
    """x' = A x + B u + Bw w, y = C x + D u — in deviations from an operating point.

    A linearized FMU holds about (x_op, u_op, y_op), where it moves at f_op = x'(x_op, u_op)
    (0 at a steady state): x' = f_op + A (x − x_op) + B (u − u_op) + Bw (w − w_op),
    y = y_op + C (x − x_op) + D (u − u_op), in the loop's units. Built-ins: all zero.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Bw: np.ndarray
    x0: np.ndarray
    x_op: np.ndarray | None = None
    u_op: float = 0.0
    w_op: float = 0.0
    y_op: float = 0.0
    f_op: np.ndarray | None = None
