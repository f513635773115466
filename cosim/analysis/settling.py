"""When a sampling time has settled: the report's "settled at" of a loop, and per network event."""

from __future__ import annotations

import numpy as np


def settle_time(t, T, band: float = 0.05, tail: float = 0.2) -> float | None:
    """First time after which T_h (sampled at times t) stays within ±band of its final value
    (None: never).

    The final value is the median of T_h over the last ``tail`` of the run, not its last
    sample: a last sample at the edge of the measurement noise would shift the band.
    """
    if not len(t):
        return None
    t, T = np.asarray(t), np.asarray(T)
    final = float(np.median(T[t >= t[0] + (1 - tail) * (t[-1] - t[0])]))
    outside = np.nonzero(np.abs(T - final) > band * final)[0]
    if not len(outside):
        return float(t[0])
    return None if outside[-1] + 1 >= len(t) else float(t[outside[-1] + 1])
