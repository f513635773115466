"""Time series kept in bounded memory for the report's plots and figures.

The trace on disk holds every sample; what stays in memory is every ``stride``-th row of
the stream, at most ``capacity`` rows: when the buffer fills, every other row is dropped
and the stride doubles. The rows kept are then exactly rows 0, s, 2s, … of the stream
(s a power of two) — the same thinning the plots used to apply to the whole record — so a
run of up to ``capacity`` rows keeps all of them, and a longer one stays uniformly sampled
at between capacity/2 and capacity rows.
"""

from __future__ import annotations

from array import array

CAPACITY = 16384   # rows: 128 kB per column


class DecimatedSeries:
    """Columns of float64 (``array('d')``) holding every :attr:`stride`-th row offered."""

    __slots__ = ("names", "columns", "capacity", "stride", "offered")

    def __init__(self, names: tuple[str, ...], capacity: int = CAPACITY) -> None:
        if capacity < 2 or capacity % 2:
            raise ValueError(f"capacity must be an even number >= 2, got {capacity}")
        self.names = names
        self.columns = tuple(array("d") for _ in names)
        self.capacity = capacity
        self.stride = 1
        self.offered = 0   # rows offered so far (kept or not)

    def add(self, *row: float) -> None:
        n = self.offered
        self.offered = n + 1
        if n % self.stride:
            return
        for column, x in zip(self.columns, row):
            column.append(x)
        if len(self.columns[0]) == self.capacity:
            self._halve()

    def _halve(self) -> None:
        for column in self.columns:
            del column[1::2]
        self.stride *= 2

    def __len__(self) -> int:
        return len(self.columns[0])

    def column(self, name: str) -> array:
        return self.columns[self.names.index(name)]
