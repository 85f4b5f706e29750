"""Settle detection of the closed-mode sine test (analysis.frequency._closed_loop_run), on synthetic runs
whose steady-state ratio and transient are known by construction."""
import math

import numpy as np
import pytest

from analysis import frequency as FR

F = 2.0                      # Hz
W = 2 * math.pi * F
N = 40
RATIO = 0.8 * np.exp(-0.3j)  # the steady-state x_volt / v_set


class _Run:
    """A fake simulate(): v_set = sin ωt, x_volt = Re(RATIO·(1 + A·e^{−(t+t0)/τ})·(−j)·e^{jωt})."""

    def __init__(self, periods, t0, amp, tau):
        self.t = np.arange(periods * N + 1) / (F * N)
        tt = self.t + t0
        self._s = {"v_set": np.sin(W * self.t),
                   "x_volt": np.real(RATIO * (1 + amp * np.exp(-tt / tau)) * (-1j) * np.exp(1j * W * self.t))}
        self.t_end_abs = t0 + self.t[-1]

    def __getitem__(self, k):
        return self._s[k]

    def final_state(self):
        return (self.t_end_abs,), ()


def _runner(amp, tau):
    calls = []

    def run(periods, init):
        t0 = 0.0 if init is None else init[0][0]
        calls.append((periods, t0))
        return _Run(periods, t0, amp, tau)
    return run, calls


def _fit_window(res, k, n_fit):
    k0, k1 = k * N, (k + n_fit) * N
    tw = res.t[k0:k1]
    Vs, _ = FR._fit_smooth(tw, res["v_set"][k0:k1], W)
    Xv, _ = FR._fit_smooth(tw, res["x_volt"][k0:k1], W)
    return Xv / Vs


def test_settled_response_takes_the_short_skip_and_the_exact_ratio():
    run, calls = _runner(amp=0.5, tau=0.01)          # gone (e^-50) after one 0.5 s period
    fit = FR.FitSettings()
    res, k, info = FR._closed_loop_run(run, None, W, N, 5, 3, fit, F)
    assert info["criterion"] == "settled" and k == 1      # max(1 period, ceil(0.05 s · 2 Hz) = 1)
    assert calls == [(4, 0.0)]                            # one run of 1 + 3 periods, not 5 + 3
    assert abs(_fit_window(res, k, 3) / RATIO - 1) < 1e-12


def test_unsettled_response_continues_to_the_fixed_skip():
    run, calls = _runner(amp=0.5, tau=0.5)           # e^-2 per second: still moving after one period
    fit = FR.FitSettings()
    res, k, info = FR._closed_loop_run(run, None, W, N, 5, 3, fit, F)
    assert info["criterion"].startswith("fixed") and k == 5
    assert info["period_spread_at_short_skip"] > FR.SETTLE_TOL
    # first 1 + 3 periods, then the remaining 5 − 1 periods from the first run's last state (t = 2 s)
    assert calls[0] == (4, 0.0) and calls[1][0] == 4 and calls[1][1] == pytest.approx(2.0)
    assert len(res.t) == 8 * N + 1 and np.allclose(np.diff(res.t), 1 / (F * N))
    # the joined run equals one continuous run over the fixed 5 + 3 periods
    ref = _Run(8, 0.0, 0.5, 0.5)
    assert np.allclose(res["x_volt"], ref["x_volt"], atol=1e-14)
    assert _fit_window(res, 5, 3) == pytest.approx(_fit_window(ref, 5, 3), rel=1e-12)


def test_no_detection_when_the_fixed_skip_is_already_the_minimum():
    run, calls = _runner(amp=0.5, tau=0.01)
    fit = FR.FitSettings()
    f = 200.0                                         # ceil(0.05 s · 200 Hz) = 10 periods = n_skip
    res, k, info = FR._closed_loop_run(run, None, 2 * math.pi * f, N, 10, 4, fit, f)
    assert info["criterion"] == "fixed" and k == 10 and calls == [(14, 0.0)]
