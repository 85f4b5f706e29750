"""The fast nonlinear frequency campaign (issue 14): the steady-state estimate on sequences with a known
limit and transient, the continuation chains of run_campaign (order, states handed on, cache keys, a
failure inside a chain), and one continued point against the tight reference."""
import math

import numpy as np
import pytest

from analysis import frequency as FR

R_INF = 0.7 * np.exp(-0.9j)


def _geometric(q, n=12, c=0.02 + 0.01j):
    j = np.arange(n)
    return R_INF + c * q ** j


# ------------------------------------------------------------------------------------------------
# transient_estimate: oracle sequences
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("q", [0.3, 0.6, 0.9])
def test_geometric_transient_measured_factor_and_exact_bound(q):
    R = _geometric(q)
    for m in (2, 5):
        est, qm = FR.transient_estimate(R, m, 3)
        assert qm == pytest.approx(q, rel=1e-9)
        true = abs(R[m] - R_INF) / abs(R[m + 2])
        # for a real positive q the bound d/(1 − q) is the exact transient of the window's first period
        assert est == pytest.approx(true, rel=1e-9)


def test_oscillating_geometric_transient_is_bounded():
    q = 0.6 * np.exp(0.7j)                       # a decaying oscillation from period to period
    R = _geometric(q)
    est, qm = FR.transient_estimate(R, 4, 3)
    assert qm == pytest.approx(q, rel=1e-9)
    true = abs(R[4] - R_INF) / abs(R[6])
    assert true <= est <= 3 * true              # |1 − q| / (1 − |q|) = 1.67 over-estimate here


def test_growing_response_is_never_settled():
    est, qm = FR.transient_estimate(_geometric(1.2, c=1e-9), 5, 3)
    assert est == math.inf and abs(qm) == pytest.approx(1.2)


def test_noise_floor_assumes_the_default_factor():
    rng = np.random.default_rng(1)
    R = R_INF * (1 + 1e-7 * (rng.standard_normal(12) + 1j * rng.standard_normal(12)))
    est, qm = FR.transient_estimate(R, 6, 3)
    assert qm is None                            # the ratios of changes disagree: not geometric
    d = np.max(np.abs(np.diff(R[6:9]))) / abs(R[8])
    assert est == pytest.approx(d / (1 - FR.SETTLE_Q_DEFAULT), rel=1e-12)


def test_short_sequence_and_window_bounds():
    R = _geometric(0.5, n=4)
    est, qm = FR.transient_estimate(R, 0, 3)     # 2 changes only: q not measurable → default
    assert qm is None
    assert est == pytest.approx(abs(R[1] - R[0]) / abs(R[2]) / (1 - FR.SETTLE_Q_DEFAULT), rel=1e-12)
    with pytest.raises(ValueError, match="window"):
        FR.transient_estimate(R, 2, 3)
    with pytest.raises(ValueError, match="window"):
        FR.transient_estimate(R, 0, 1)           # a one-period window needs the period before it


def test_period_ratios_are_exact_for_a_distorted_periodic_signal():
    f, N = 50.0, 40
    w = 2 * math.pi * f
    t = np.arange(3 * N + 1) / (f * N)
    u = np.sin(w * t)
    y = np.real(R_INF * -1j * np.exp(1j * w * t)) + 0.3 * np.sin(3 * w * t + 0.4) + 0.1 * np.cos(2 * w * t) + 0.05
    R = FR._period_ratios(t, u, y, w, N, range(3))
    assert np.allclose(R, R_INF, rtol=1e-12, atol=0)


@pytest.mark.parametrize("n", [1, 2, 3, 20])
def test_dft_fundamental_is_exact_for_a_distorted_periodic_signal_with_a_drift_where_the_trend_fit_is_not(n):
    """y = Re(R·(−j)·e^{jωt}) + harmonics + offset + a linear drift over n whole periods: the DFT with
    the end-point line removed returns R exactly; the least-squares fit a·cos + b·sin + c + d·t is biased
    by the harmonics' leak through the trend column (≈ 0.24 / 2.8e-2 / 1.1e-2 / 2.3e-4 for 1 / 2 / 3 / 20
    periods here, falling as 1/n²)."""
    f, N = 50.0, 40
    w = 2 * math.pi * f
    t = np.arange(n * N + 1) / (f * N)
    u = np.sin(w * t)
    y = np.real(R_INF * -1j * np.exp(1j * w * t)) + 0.3 * np.sin(3 * w * t + 0.4) + 0.1 * np.cos(2 * w * t) \
        + 0.05 + 2.0 * t
    U, _ = FR.fundamental_dft(t, u, w, 0, n * N)
    Y, dist = FR.fundamental_dft(t, y, w, 0, n * N)
    assert U == pytest.approx(-1j, abs=1e-13)                       # sin ωt = Re(−j·e^{jωt})
    assert abs(Y / U / R_INF - 1) < 1e-12
    assert dist == pytest.approx(math.hypot(0.3, 0.1) / abs(R_INF), rel=1e-9)   # harmonic RMS / fundamental RMS
    Ut, _ = FR._fit_smooth(t[:-1], u[:-1], w)
    Yt, _ = FR._fit_smooth(t[:-1], y[:-1], w)
    assert abs(Yt / Ut / R_INF - 1) > 1e-4                          # the old fit's bias, for contrast
    with pytest.raises(ValueError, match="samples up to"):
        FR.fundamental_dft(t, y, w, 0, n * N + 1)                    # the window's end sample is needed


# ------------------------------------------------------------------------------------------------
# continuation chains in run_campaign
# ------------------------------------------------------------------------------------------------

def test_continuation_chains_cover_the_grid_in_order_and_balance_the_cost():
    fs = FR.default_frequencies()
    for n in (1, 2, 3, 5):
        ch = FR.continuation_chains(fs, n)
        assert len(ch) == n
        assert [f for c in ch for f in c[::-1]] == [float(f) for f in fs]   # contiguous, complete
        assert all(list(c) == sorted(c, reverse=True) for c in ch)           # each run from the top down
        up = FR.continuation_chains(fs, n, descending=False)
        assert [c[::-1] for c in up] == ch
        cost = [sum(FR.point_cost(f) for f in c) for c in ch]
        assert max(cost) < 1.6 * sum(cost) / n
    assert len(FR.continuation_chains([1.0, 2.0], 5)) == 2


def test_point_cost_follows_the_fixed_criterion():
    fit = FR.FitSettings()
    # 1 Hz: 5 + 3 periods; 1 kHz: 50 + 20 periods at 1000^-0.3 of the per-period cost
    assert FR.point_cost(1.0) == pytest.approx(8.0)
    assert FR.point_cost(1000.0, fit) == pytest.approx(70 * 1000.0 ** -0.3)


class _FakePoints:
    """response_point stand-in: records (f, initial_state) and hands on a state naming its frequency."""

    def __init__(self, fail_at=None, unsettled=()):
        self.calls, self.fail_at, self.unsettled = [], fail_at, set(unsettled)

    def __call__(self, f, amplitude, conditions=None, params=None, mode="closed", model_options=None, fit=None,
                 start=None, *, initial_state=None, return_state=False):
        self.calls.append((float(f), initial_state))
        if self.fail_at is not None and abs(f - self.fail_at) < 1e-9:
            raise RuntimeError("IDAS failed (test)")
        pt = {"f_hz": float(f), "ok": True, "cl": [1.0 / (1 + f), -0.01 * f], "ol": [2.0, 0.0],
              "start": "continued" if initial_state is not None else "equilibrium",
              "settle": {"criterion": "fixed (not settled)" if float(f) in self.unsettled else "settled"}}
        if return_state:
            pt["_final_state"] = (np.array([float(f), 2.0]), np.array([-float(f)]))   # (x, z) naming f
        return pt


def test_chain_hands_each_final_state_to_the_next_frequency(monkeypatch, tmp_path):
    fake = _FakePoints()
    monkeypatch.setattr(FR, "response_point", fake)
    fs = [1.0, 2.0, 5.0, 10.0, 100.0, 1000.0]
    res = FR.run_campaign([FR.Case()], fs, workers=1, cache_dir=tmp_path, progress=False, chains_per_case=2)
    chains = FR.continuation_chains(fs, 2)
    assert len(chains) == 2 and len(fake.calls) == len(fs)
    by_f = dict(fake.calls)
    assert FR.CHAIN_PREDICTOR == "previous"
    for ch in chains:
        assert by_f[ch[0]] is None                                   # a chain starts from the equilibrium
        for a, b in zip(ch[:-1], ch[1:]):                            # …and continues from the point before
            x, z = by_f[b]
            assert list(x) == [a, 2.0] and list(z) == [-a]
    pts = res[0]["points"]
    assert [p["f_hz"] for p in pts] == fs and all("_final_state" not in p for p in pts)
    assert res[0]["n_failed"] == 0
    # all cached now: nothing recomputed
    fake.calls.clear()
    again = FR.run_campaign([FR.Case()], fs, workers=1, cache_dir=tmp_path, progress=False, chains_per_case=2)
    assert fake.calls == [] and again[0]["n_cached"] == len(fs) and again[0]["points"] == pts
    # another split is another history: a chain whose points' histories changed is recomputed, one
    # whose history is the same (the same frequencies from the same start) is not
    old = {f: tuple(c[:c.index(f) + 1]) for c in chains for f in c}
    new_chains = FR.continuation_chains(fs, 3)
    changed = [c for c in new_chains if any(old[f] != tuple(c[:c.index(f) + 1]) for f in c)]
    assert changed and len(changed) < len(new_chains)
    FR.run_campaign([FR.Case()], fs, workers=1, cache_dir=tmp_path, progress=False, chains_per_case=3)
    assert sorted(f for f, _ in fake.calls) == sorted(f for c in changed for f in c)


def test_the_secant_predictor_needs_two_settled_points_else_the_previous_state(monkeypatch):
    fake = _FakePoints(unsettled=[30.0])
    monkeypatch.setattr(FR, "response_point", fake)
    monkeypatch.setattr(FR, "CHAIN_PREDICTOR", "secant")
    fs = [1.0, 3.0, 10.0, 30.0, 100.0]
    FR.run_campaign([FR.Case()], fs, workers=1, cache_dir=None, progress=False, chains_per_case=1)
    by_f = dict(fake.calls)
    assert by_f[100.0] is None and list(by_f[30.0][0]) == [100.0, 2.0]
    assert list(by_f[10.0][0]) == [30.0, 2.0]            # 30 Hz did not settle: its state as it is
    assert list(by_f[3.0][0]) == [10.0, 2.0]             # 30 Hz still one of the last two
    r = math.log(1.0 / 3.0) / math.log(3.0 / 10.0)      # 10 and 3 Hz settled: the secant again
    assert by_f[1.0][0] == pytest.approx([3.0 + r * (3.0 - 10.0), 2.0], rel=1e-12)
    assert FR.predicted_start(5.0, []) is None


def test_a_chain_is_taken_from_the_cache_only_whole(monkeypatch, tmp_path):
    fake = _FakePoints()
    monkeypatch.setattr(FR, "response_point", fake)
    fs = [1.0, 3.0, 10.0]
    FR.run_campaign([FR.Case()], fs, workers=1, cache_dir=tmp_path, progress=False, chains_per_case=1)
    assert [f for f, _ in fake.calls] == [10.0, 3.0, 1.0]            # one chain, from the top down
    files = sorted((tmp_path / "freq").glob("*.json"))
    assert len(files) == 3
    key, desc = FR._point_key(FR.Case(), 1.0, None, None, None, None, chain=[10.0, 3.0, 1.0])
    (tmp_path / "freq" / f"{key}.json").unlink()                     # the last point lost
    fake.calls.clear()
    FR.run_campaign([FR.Case()], fs, workers=1, cache_dir=tmp_path, progress=False, chains_per_case=1)
    assert [f for f, _ in fake.calls] == [10.0, 3.0, 1.0]            # the whole chain again, from its start
    assert desc["chain"] == [repr(10.0), repr(3.0), repr(1.0)] and "criterion" in desc


def test_a_failure_restarts_the_chain_from_the_equilibrium_and_is_not_cached(monkeypatch, tmp_path):
    fake = _FakePoints(fail_at=10.0)
    monkeypatch.setattr(FR, "response_point", fake)
    fs = [1.0, 3.0, 10.0, 30.0]
    res = FR.run_campaign([FR.Case()], fs, workers=1, cache_dir=tmp_path, progress=False, chains_per_case=1)
    pts = res[0]["points"]
    assert [p["ok"] for p in pts] == [True, True, False, True] and "IDAS failed" in pts[2]["error"]
    assert dict(fake.calls)[3.0] is None and list(dict(fake.calls)[1.0][0]) == [3.0, 2.0]
    assert pts[0]["continued_after_failure"] and pts[1]["continued_after_failure"]
    assert len(list((tmp_path / "freq").glob("*.json"))) == 1       # only the point before the failure


def test_a_failed_predicted_start_is_run_again_from_the_previous_state(monkeypatch, tmp_path):
    from analysis.simulation import SimulationError
    fake = _FakePoints()
    done = set()

    def picky(f, *a, initial_state=None, **k):
        if initial_state is not None and float(initial_state[0][0]) not in done:
            fake.calls.append((float(f), initial_state))
            raise SimulationError("IDAS: no consistent initial state (test)")
        done.add(float(f))
        return fake(f, *a, initial_state=initial_state, **k)

    monkeypatch.setattr(FR, "response_point", picky)
    monkeypatch.setattr(FR, "CHAIN_PREDICTOR", "secant")
    res = FR.run_campaign([FR.Case()], [1.0, 3.0, 10.0], workers=1, cache_dir=None, progress=False,
                          chains_per_case=1)
    pts = res[0]["points"]
    assert all(p["ok"] for p in pts) and "start_retry" in pts[0] and "start_retry" not in pts[1]
    assert [f for f, _ in fake.calls] == [10.0, 3.0, 1.0, 1.0]       # 1 Hz: predicted (failed), then previous
    assert list(fake.calls[-1][1][0]) == [3.0, 2.0]


def test_no_continuation_runs_independent_points(monkeypatch, tmp_path):
    fake = _FakePoints()
    monkeypatch.setattr(FR, "response_point", fake)
    FR.run_campaign([FR.Case()], [1.0, 2.0, 4.0], workers=1, cache_dir=None, progress=False, continuation=False)
    assert sorted(f for f, _ in fake.calls) == [1.0, 2.0, 4.0] and all(s is None for _, s in fake.calls)
    with pytest.raises(ValueError, match="chains_per_case"):
        FR.run_campaign([FR.Case()], [1.0], cache_dir=None, progress=False, chains_per_case=0)


# ------------------------------------------------------------------------------------------------
# a fixed case against the tight reference
# ------------------------------------------------------------------------------------------------

def test_settled_chain_point_agrees_with_the_tight_reference():
    """Base case (5 V, 20 °C, 17 MPa), a real descending chain of three thesis frequencies, 1000 → 838 →
    702 Hz (the campaign's default: each test from the final state of the one before), against a tight
    reference at 702 Hz (rtol 1e-8, skip max(10 periods, 0.15 s) = 106 periods from the equilibrium,
    then the fixed criterion's 15-period window, the same DFT fit).  The continued 702 Hz test settles
    (its estimated transient ≤ SETTLE_TOL) before the fixed criterion's 50 periods (28), and its ratio is
    within the tolerance of the reference."""
    case = FR.Case(5.0, 20.0)
    fs = [float(f) for f in FR.default_frequencies()[39:36:-1]]
    assert fs[0] == pytest.approx(1000.0) and abs(fs[2] - 701.7) < 0.1
    ref_fit = FR.FitSettings(skip_periods=10, min_skip=0.15, rtol=1e-8, atol=1e-9)
    tol = FR.SETTLE_TOL
    try:
        FR.SETTLE_TOL = -1.0                    # the fixed criterion of ref_fit
        ref = complex(*FR.response_point(fs[2], case.amplitude, case.conditions(), fit=ref_fit)["cl"])
    finally:
        FR.SETTLE_TOL = tol
    pts = FR._chain_worker((case, fs, None, None, None, None))
    assert [p["start"] for p in pts] == ["equilibrium", "continued", "continued"]
    st = pts[2]["settle"]
    n_skip, n_fit = FR.FitSettings().windows(fs[2])
    assert st["criterion"] == "settled" and st["periods_simulated"] < n_skip + n_fit, st   # measured 28 of 50
    e = abs(complex(*pts[2]["cl"]) / ref - 1)
    assert e < FR.SETTLE_TOL, (e, st)
