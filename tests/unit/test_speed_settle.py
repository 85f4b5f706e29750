"""Steady-state criterion of the closed-mode sine test (analysis.frequency._steady_state_run), on synthetic
runs whose steady-state ratio and transient are known by construction."""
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

    def __init__(self, periods, t0, amp, tau, f=F):
        w = 2 * math.pi * f
        self.t = np.arange(periods * N + 1) / (f * N)
        tt = self.t + t0
        self._s = {"v_set": np.sin(w * self.t),
                   "x_volt": np.real(RATIO * (1 + amp * np.exp(-tt / tau)) * (-1j) * np.exp(1j * w * self.t))}
        self.t_end_abs = t0 + self.t[-1]

    def __getitem__(self, k):
        return self._s[k]

    def final_state(self):
        return (self.t_end_abs,), ()


def _runner(amp, tau, f=F):
    calls = []

    def run(periods, init):
        t0 = 0.0 if init is None else init[0][0]
        calls.append((periods, t0))
        return _Run(periods, t0, amp, tau, f)
    return run, calls


def _fit_window(res, k, n_fit, w=W):
    k0, k1 = k * N, (k + n_fit) * N
    assert k1 < len(res.t)                            # the DFT needs the window's end sample
    Vs, _ = FR.fundamental_dft(res.t, res["v_set"], w, k0, k1)
    Xv, _ = FR.fundamental_dft(res.t, res["x_volt"], w, k0, k1)
    return Xv / Vs


def test_settled_window_length():
    assert FR.settled_window(1.0) == 2 and FR.settled_window(100.0) == 2
    assert FR.settled_window(1000.0) == 5 and FR.settled_window(401.0) == 3     # ceil(5 ms · f)


def test_settled_response_takes_the_short_skip_and_the_exact_ratio():
    run, calls = _runner(amp=0.5, tau=0.01)          # gone (e^-50) after one 0.5 s period
    res, k, n_fit, info = FR._steady_state_run(run, None, W, N, 5, 3, F)
    # the window [0, 2) holds the transient of period 0 (changes ≈ 0.5 ≫ tol): rejected; one more
    # period, window [1, 3): settled (changes e^-50), fitted over the settled window's 2 periods
    assert info["criterion"] == "settled" and k == 1 and n_fit == FR.settled_window(F) == 2
    assert calls == [(2, 0.0), (1, pytest.approx(1.0))]   # 2 + 1 periods, not 5 + 3
    assert abs(_fit_window(res, k, n_fit) / RATIO - 1) < 1e-12


def test_unsettled_response_continues_to_the_fixed_skip():
    run, calls = _runner(amp=0.5, tau=2.0)           # e^-0.25 a period: q = 0.78, still 0.1 after 8 periods
    res, k, n_fit, info = FR._steady_state_run(run, None, W, N, 5, 3, F)
    assert info["criterion"].startswith("fixed") and k == 5 and n_fit == 3
    assert info["transient_estimate_at_end"] > FR.SETTLE_TOL
    # first the 2-period settled window, then one period (0.005 s < one period) at a time, each from
    # the last state, up to the fixed criterion's 5 + 3 periods, whose window is then taken
    assert calls == [(2, 0.0)] + [(1, pytest.approx(0.5 * j)) for j in range(2, 8)]
    assert len(res.t) == 8 * N + 1 and np.allclose(np.diff(res.t), 1 / (F * N))
    # the joined run equals one continuous run over the fixed 5 + 3 periods
    ref = _Run(8, 0.0, 0.5, 2.0)
    assert np.allclose(res["x_volt"], ref["x_volt"], atol=1e-14)
    assert res.final_state()[0][0] == pytest.approx(4.0)
    ref_r = FR.fundamental_dft(ref.t, ref["x_volt"], W, 5 * N, 8 * N)[0] / \
        FR.fundamental_dft(ref.t, ref["v_set"], W, 5 * N, 8 * N)[0]
    assert _fit_window(res, 5, 3) == pytest.approx(ref_r, rel=1e-12)


def test_slow_geometric_transient_is_followed_until_its_estimate_is_below_the_tolerance():
    # τ = 0.1 s at 2 Hz: the per-period factor e^-5 = 6.7e-3 is measured (4 changes agree); relative
    # transient 0.5·e^-(t/τ) falls below 2e-6 at t ≈ 1.24 s, i.e. in period 2 (1.0–1.5 s)
    run, calls = _runner(amp=0.5, tau=0.1)
    res, k, n_fit, info = FR._steady_state_run(run, None, W, N, 20, 3, F)
    assert info["criterion"] == "settled"
    exact = abs(_fit_window(res, k, n_fit) / RATIO - 1)
    assert exact <= FR.SETTLE_TOL
    # a window one period earlier is not settled: the method stops at the first window within the bound
    assert abs(_fit_window(res, k - 1, n_fit) / RATIO - 1) > FR.SETTLE_TOL
    assert k < 20 and info["periods_simulated"] < 23


def test_slow_decay_of_a_continued_run_settles_in_few_periods():
    # a start already close to the orbit (a continuation: 1e-4 off, τ = 0.2 s, q = e^-2.5 a period)
    run, calls = _runner(amp=1e-4, tau=0.2)
    res, k, n_fit, info = FR._steady_state_run(run, None, W, N, 5, 3, F)
    assert info["criterion"] == "settled" and info["periods_simulated"] < 8
    assert abs(_fit_window(res, k, n_fit) / RATIO - 1) <= FR.SETTLE_TOL


def test_detection_off_runs_the_fixed_criterion():
    run, calls = _runner(amp=0.5, tau=0.01)
    res, k, n_fit, info = FR._steady_state_run(run, None, W, N, 10, 4, 200.0, tol=-1.0)
    assert info["criterion"] == "fixed" and k == 10 and n_fit == 4 and calls == [(14, 0.0)]
