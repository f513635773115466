"""DelaySketch (network/sketch.py) against numpy on the same values, and its memory bound;
DecimatedSeries (cosim/federates/series.py) against slicing the whole stream."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cosim.federates.series import DecimatedSeries
from network.sketch import RELATIVE_ACCURACY, DelaySketch

QUANTILES = (0.0, 0.05, 0.5, 0.95, 0.99, 1.0)


def filled(values) -> DelaySketch:
    d = DelaySketch()
    d.extend(values)
    return d


def assert_matches_numpy(d: DelaySketch, values) -> None:
    v = np.asarray(values, dtype=float)
    assert d.count == v.size
    assert d.max == v.max() and d.min == v.min()
    assert d.sum == math.fsum(v) or d.sum == pytest.approx(math.fsum(v), rel=1e-15)
    for q in QUANTILES:
        exact = float(np.percentile(v, 100 * q))
        assert abs(d.quantile(q) - exact) <= RELATIVE_ACCURACY * exact + 1e-15, q


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.just(0.0), st.floats(1e-7, 1e3)), min_size=1, max_size=3000))
def test_quantiles_within_the_relative_accuracy_of_numpy(values):
    assert_matches_numpy(filled(values), values)


@pytest.mark.parametrize("n", [1, 511, 512, 513, 100_000])
def test_long_streams_and_block_edges(n):
    rng = np.random.default_rng(n)
    values = np.concatenate([rng.exponential(0.004, n // 2), 0.002 + rng.gamma(2.0, 0.01, n - n // 2)])
    rng.shuffle(values)
    assert_matches_numpy(filled(values.tolist()), values)


def test_reading_does_not_change_the_result():
    rng = np.random.default_rng(1)
    values = rng.lognormal(-5, 1, 5000).tolist()
    read, quiet = DelaySketch(), DelaySketch()
    for i, x in enumerate(values):
        read.add(x)
        quiet.add(x)
        if i % 777 == 0:
            read.quantile(0.95), read.sum, read.max
    for q in QUANTILES:
        assert read.quantile(q) == quiet.quantile(q)
    assert read.sum == quiet.sum and read.count == quiet.count


def test_merge_is_the_sketch_of_the_union():
    rng = np.random.default_rng(2)
    a, b = rng.exponential(0.01, 3000).tolist(), (0.5 + rng.exponential(0.2, 700)).tolist()
    merged = filled(a)
    merged.merge(filled(b))
    union = filled(a + b)
    assert merged.count == union.count and merged.max == union.max and merged.min == union.min
    for q in QUANTILES:
        assert merged.quantile(q) == pytest.approx(union.quantile(q), rel=1e-12)
    assert_matches_numpy(merged, a + b)


def test_memory_is_set_by_the_range_not_the_count():
    rng = np.random.default_rng(3)
    d = DelaySketch()
    sizes = []
    for _ in range(20):
        d.extend((0.001 + rng.exponential(0.01, 10_000)).tolist())
        sizes.append(d._counts.size)
    bound = math.log(d.max / d.min) / math.log((1 + RELATIVE_ACCURACY) / (1 - RELATIVE_ACCURACY)) + 2
    assert max(sizes) <= bound and len(d._buf) < 512
    assert d.count == 200_000


def test_empty():
    d = DelaySketch()
    assert d.count == 0 and d.quantile(0.95) is None and d.max is None and d.mean is None and d.sum == 0.0


@pytest.mark.parametrize("n", [0, 1, 15, 16, 17, 1000])
def test_decimated_series_keeps_every_stride_th_row(n):
    s = DecimatedSeries(("i", "sq"), capacity=16)
    for i in range(n):
        s.add(float(i), float(i * i))
    i, sq = (np.asarray(c) for c in s.columns)
    assert np.array_equal(i, np.arange(n, dtype=float)[::s.stride])
    assert np.array_equal(sq, i * i)
    assert len(s) < 16 and s.offered == n
    if n >= 16:
        assert len(s) >= 8 and s.stride > 1
