"""The experiment's independent random streams: one per purpose, all from its seed.

Each stream is ``numpy.random.SeedSequence(seed, spawn_key=(stream, ...))``, so adding a
consumer to one purpose never shifts the numbers another purpose draws.
"""

from __future__ import annotations

import numpy as np

STREAM_NETWORK, STREAM_DISTURBANCE, STREAM_PHASE = 0, 1, 2  # the packet network, the plants' noise, the loops' phases


def rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
