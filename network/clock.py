"""Time at the networks' boundary: integer nanoseconds.

The co-simulation's logical time (:mod:`cosim.federates.rti`) and ns-3's clock are integer
nanoseconds: a sampling instant and an arrival computed from it compare exactly. The Python
packet network's kernel (:mod:`network.events`) keeps float seconds inside, as its MACs add
airtimes that are no whole number of nanoseconds; every kernel time that crosses into logical
time goes through :func:`to_ns`, and the kernel runs "up to logical time n" as up to
:func:`latest`\\ (n). Rounding to the nearest nanosecond (ns-3's resolution) and not down: a
sum of airtimes meant to end at an instant lands a few ulps either side of it (far below
0.5 ns), and counts as at the instant.
"""

from __future__ import annotations

from math import inf, nextafter


class CausalityError(RuntimeError):
    """Something was to happen in the past of the clock it was handed to."""


def to_ns(t: float) -> int:
    """Seconds to integer nanoseconds, to the nearest (the one rounding rule)."""
    return round(t * 1e9)


def latest(n: int) -> float:
    """The latest float time t [s] with ``to_ns(t) <= n``: the kernel's events that belong to
    logical times up to n are those at or before it (``to_ns`` never decreases with t)."""
    t = (n + 0.5) / 1e9
    while round(t * 1e9) > n:
        t = nextafter(t, -inf)
    while round(nextafter(t, inf) * 1e9) <= n:
        t = nextafter(t, inf)
    return t
