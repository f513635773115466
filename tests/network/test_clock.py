"""The networks' boundary time: float seconds to integer nanoseconds, one rounding rule."""

import random
from math import inf, nextafter

from network.clock import latest, to_ns


def test_to_ns_rounds_sums_of_airtimes_to_the_instant_they_end_at():
    # 0.1 + 0.2 is 0.30000000000000004; ten 1.344-ms slots end at 0.013439999999999999
    assert to_ns(0.1 + 0.2) == 300_000_000
    t = 0.0
    for _ in range(10):
        t += 0.001344
    assert t < 0.01344 and to_ns(t) == 13_440_000
    assert to_ns(0.0) == 0 and type(to_ns(1.5)) is int


def test_latest_is_the_last_float_of_a_nanosecond():
    rng = random.Random(3)
    for n in [0, 1, 2, 999_999_999, 10**12 + 7] + [rng.randrange(10**13) for _ in range(2000)]:
        t = latest(n)
        assert to_ns(t) <= n < to_ns(nextafter(t, inf)), n
    assert latest(-1) < 0.0 <= latest(0)
