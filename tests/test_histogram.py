import numpy as np

from common.runtime.histogram import Histogram


def test_percentiles_match_numpy_within_a_bin():
    rng = np.random.default_rng(0)
    x = rng.gamma(3.0, 100e-6, 20000)
    h = Histogram(1e-6, 0.1)
    for v in x:
        h.add(float(v))
    for p in (50, 99, 99.9):
        # nearest-rank percentile, within one bin
        ranked = np.sort(x)[int(np.ceil(p / 100 * len(x))) - 1]
        assert abs(h.percentile(p) - ranked) <= 1.0e-6
    assert h.max == x.max() and h.count == len(x)
    s = h.summary(1e6)
    assert set(s) == {"p50", "p99", "p999", "max", "count"}


def test_overflow_and_empty():
    h = Histogram(1e-3, 0.01)
    assert h.percentile(50) is None and h.summary()["max"] is None
    h.add(5.0)
    assert h.percentile(99) == 5.0
