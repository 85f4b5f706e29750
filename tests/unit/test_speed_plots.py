"""Display decimation of the dashboard (analysis.plots.envelope_decimate): peaks kept, sizes bounded."""
import numpy as np
import pytest

from analysis.plots import envelope_decimate


def test_short_trace_is_passed_through():
    t = np.arange(10.0)
    y = t ** 2
    td, yd = envelope_decimate(t, y, bins=5)
    assert np.array_equal(td, t) and np.array_equal(yd, y)


def test_envelope_keeps_every_bin_extremum_and_the_ends():
    n, bins = 10_001, 100
    t = np.linspace(0.0, 1.0, n)
    rng = np.random.default_rng(1)
    y = np.sin(2 * np.pi * 3 * t) + 0.1 * rng.standard_normal(n)
    y[4321] = 7.5                       # a one-sample spike (an overshoot) must survive
    y[8765] = -6.25
    td, yd = envelope_decimate(t, y, bins=bins)
    assert td.size <= 2 * bins + 2 and td.size >= bins
    assert np.all(np.diff(td) > 0)                              # time order, no duplicates
    assert td[0] == t[0] and td[-1] == t[-1]
    assert yd.max() == 7.5 and yd.min() == -6.25
    edges = np.linspace(0, n, bins + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):                     # each bin's min and max are samples kept
        inside = (td >= t[a]) & (td <= t[b - 1])
        assert yd[inside].max() == y[a:b].max() and yd[inside].min() == y[a:b].min()
    # the kept samples are samples of the trace (no interpolation)
    k = np.searchsorted(t, td)
    assert np.array_equal(y[k], yd)


def test_bins_validated():
    with pytest.raises(ValueError, match="bins = 0"):
        envelope_decimate(np.arange(5.0), np.arange(5.0), bins=0)
