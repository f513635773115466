"""Delay statistics in bounded memory: count, sum, max and quantiles of a stream of delays.

A run delivers millions of packets; keeping every delay for an exact 95th percentile made
memory grow with the simulated time. :class:`DelaySketch` keeps instead a histogram on
logarithmic bins — the mapping of DDSketch (Masson, Rim & Lee, "DDSketch: a fast and
fully-mergeable quantile sketch with relative-error guarantees", VLDB 2019): bin i holds
the values in (γ^(i−1), γ^i], γ = (1 + α)/(1 − α), and stands for 2γ^i/(γ + 1), which is
within a relative ``α`` of all of them. Its memory is set by the *range* of the delays
(ln(max/min)/ln γ bins: 3,500 for 1 ms – 1 s at α = 0.1 %), not by their number.

:meth:`quantile` interpolates linearly between the estimated order statistics as
``numpy.percentile`` does between the exact ones, so it is within ``α`` (relative) of
``numpy.percentile`` of the same values. Count, sum, mean, min and max are exact (the sum
compensated: ``math.fsum`` of the running sum and each block).

Values arrive one at a time into a small buffer and are binned a block at a time with
numpy (≈ 0.1 µs per value, against ≈ 2 µs for a per-value pure-Python sketch). Every
figure is a function of the sequence of values alone — not of when it was read — so a run
and its replay agree to the bit.
"""

from __future__ import annotations

import math
from array import array

import numpy as np

RELATIVE_ACCURACY = 1e-3   # α
ZERO = 1e-12               # [s] delays at or below this count as 0 (an ideal channel's)
_BLOCK = 512               # values buffered before binning (4 kB)


class DelaySketch:
    """Count, exact sum / min / max, and α-accurate quantiles of non-negative values."""

    __slots__ = ("alpha", "count", "_sum", "_min", "_max", "_zeros", "_counts", "_offset", "_buf", "_inv_log_gamma",
                 "_gamma")

    def __init__(self, alpha: float = RELATIVE_ACCURACY) -> None:
        if not 0 < alpha < 1:
            raise ValueError(f"relative accuracy must be in (0, 1), got {alpha}")
        self.alpha = alpha
        self._gamma = (1 + alpha) / (1 - alpha)
        self._inv_log_gamma = 1.0 / math.log(self._gamma)
        self.count = 0
        self._sum = 0.0
        self._min = math.inf
        self._max = -math.inf
        self._zeros = 0
        self._counts = np.zeros(0, dtype=np.int64)   # bins offset, offset + 1, …
        self._offset = 0
        self._buf = array("d")

    def add(self, x: float) -> None:
        self.count += 1
        buf = self._buf
        buf.append(x)
        if len(buf) == _BLOCK:
            self._flush()

    def extend(self, values) -> None:
        for x in values:
            self.add(x)

    # ------------------------------------------------------------------ exact figures

    @property
    def sum(self) -> float:
        return math.fsum((self._sum, *self._buf)) if self._buf else self._sum

    @property
    def mean(self) -> float | None:
        return self.sum / self.count if self.count else None

    @property
    def max(self) -> float | None:
        if not self.count:
            return None
        return max(self._max, max(self._buf)) if self._buf else self._max

    @property
    def min(self) -> float | None:
        if not self.count:
            return None
        return min(self._min, min(self._buf)) if self._buf else self._min

    def __len__(self) -> int:
        return self.count

    # ------------------------------------------------------------------ quantiles

    def quantile(self, q: float) -> float | None:
        """The q-quantile (0 ≤ q ≤ 1) as ``numpy.percentile(values, 100 q)`` would give it, within α."""
        if not self.count:
            return None
        if not 0 <= q <= 1:
            raise ValueError(f"quantile must be in [0, 1], got {q}")
        zeros, counts, offset = self._binned()
        rank = q * (self.count - 1)
        lo = math.floor(rank)
        a, b = self._order_statistic(lo, zeros, counts, offset), self._order_statistic(min(lo + 1, self.count - 1),
                                                                                        zeros, counts, offset)
        value = a + (rank - lo) * (b - a)
        # the bins' representatives may lie outside the exact range: clip to it
        return min(max(value, self.min), self.max)

    def merge(self, other: "DelaySketch") -> None:
        """Add every value of ``other`` (same α) to this sketch."""
        if other.alpha != self.alpha:
            raise ValueError("cannot merge sketches of different relative accuracy")
        self._flush()
        zeros, counts, offset = other._binned()
        if counts.size:
            self._counts, self._offset = _combined(self._counts, self._offset, counts, offset)
        self._zeros += zeros
        self.count += other.count
        self._sum = math.fsum((self._sum, other.sum))
        if other.count:
            self._min, self._max = min(self._min, other.min), max(self._max, other.max)

    # ------------------------------------------------------------------ bins

    def _bin(self, v: np.ndarray) -> tuple[int, np.ndarray]:
        """(number of zeros, bin index of each positive value)."""
        pos = v[v > ZERO]
        return v.size - pos.size, np.ceil(np.log(pos) * self._inv_log_gamma).astype(np.int64)

    def _flush(self) -> None:
        buf = self._buf
        if not buf:
            return
        v = np.frombuffer(buf, dtype=np.float64)
        self._zeros, self._counts, self._offset = self._binned()
        self._sum = math.fsum((self._sum, *buf))
        self._min, self._max = min(self._min, float(v.min())), max(self._max, float(v.max()))
        del v
        self._buf = array("d")

    def _binned(self) -> tuple[int, np.ndarray, int]:
        """(zeros, counts, offset) including the buffered values, without changing the sketch."""
        if not self._buf:
            return self._zeros, self._counts, self._offset
        zeros, idx = self._bin(np.frombuffer(self._buf, dtype=np.float64))
        counts, offset = self._counts, self._offset
        if idx.size:
            lo = int(idx.min())
            counts, offset = _combined(counts, offset, np.bincount(idx - lo), lo)
        return self._zeros + zeros, counts, offset

    def _order_statistic(self, k: int, zeros: int, counts: np.ndarray, offset: int) -> float:
        """The estimated k-th smallest value (0-based)."""
        if k < zeros:
            return 0.0
        i = int(np.searchsorted(np.cumsum(counts), k - zeros, side="right"))
        return 2 * self._gamma ** (offset + i) / (self._gamma + 1)


def _combined(a: np.ndarray, a_offset: int, b: np.ndarray, b_offset: int) -> tuple[np.ndarray, int]:
    """Bin counts a (first bin a_offset) plus b (first bin b_offset), as a new dense store."""
    if not a.size:
        return b.astype(np.int64, copy=True), b_offset
    lo = min(a_offset, b_offset)
    hi = max(a_offset + a.size, b_offset + b.size)
    out = np.zeros(hi - lo, dtype=np.int64)
    out[a_offset - lo:a_offset - lo + a.size] += a
    out[b_offset - lo:b_offset - lo + b.size] += b
    return out, lo
