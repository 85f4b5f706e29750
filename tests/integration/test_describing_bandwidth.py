"""The describing-function bandwidth has the rest regime's definition (relative to the unit DC gain of the PI loop),
not "relative to the lowest test frequency": where the closed loop cannot follow the amplitude at f_min, the search
goes down in frequency instead of reporting a bandwidth that only looks fine."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.describing import DF_BANDWIDTH_F_FLOOR, describing_margins, describing_response
from analysis.simulation import Conditions


def _level_db(f, amplitude, cond):
    r = describing_response(np.array([f]), amplitude, cond, loop="closed")
    return 20 * math.log10(abs(r["cl"][0]))


def test_df_bandwidth_is_where_the_closed_loop_is_3db_below_the_command():
    cond = Conditions()
    d = describing_margins(0.2, cond, points=40)
    assert not d["bandwidth_upper_bound"] and d["bandwidth_f_min_hz"] == 1.0
    # the oracle: the DF closed loop evaluated at the reported bandwidth is −3.01 dB (absolute, not re 1 Hz)
    assert _level_db(d["bandwidth_hz"], 0.2, cond) == pytest.approx(-10 * math.log10(2), abs=0.1)
    # and the loop is below the command already at 1 Hz (≈ −1.6 dB at 0.2 V): relative to it the bandwidth
    # would be higher, which is why the two definitions differ here
    assert _level_db(1.0, 0.2, cond) < -0.5
    assert d["bandwidth_rel_f_min_hz"] > d["bandwidth_hz"] * 1.05   # the campaign's definition, re 1 Hz


def test_df_bandwidth_searches_below_f_min_where_the_loop_cannot_follow():
    cond = Conditions(temperature=233.15)                      # MIL-PRF-83282 at −40 °C
    d = describing_margins(0.2, cond, points=24)
    assert _level_db(1.0, 0.2, cond) < -6.0                    # cannot follow 0.2 V even at 1 Hz
    assert DF_BANDWIDTH_F_FLOOR <= d["bandwidth_f_min_hz"] < 1.0
    assert not d["bandwidth_upper_bound"]
    assert DF_BANDWIDTH_F_FLOOR < d["bandwidth_hz"] < 1.0
    assert _level_db(d["bandwidth_hz"], 0.2, cond) == pytest.approx(-10 * math.log10(2), abs=0.2)
    assert d["resonance_peak_db"] < 0                          # the peak is |T| itself, below the command here


# ------------------------------------------------------------------------------------------------------------
# the crossovers below f_min (MIL-PRF-83282 at −40 °C), checked against the nonlinear sine test
# ------------------------------------------------------------------------------------------------------------

COLD = Conditions(temperature=233.15)


def _nonlinear(f, amplitude, cond):
    from analysis.frequency import response_point
    p = response_point(f, amplitude, cond, mode="closed")
    assert p["ok"]
    return complex(*p["cl"]), complex(*p["ol"])


def _gap(nl, df):
    r = nl / df
    return abs(20 * math.log10(abs(r))), abs(math.degrees(math.atan2(r.imag, r.real)))


@pytest.fixture(scope="module")
def cold_margins():
    return describing_margins(0.5, COLD, points=24)


def test_df_gain_crossover_is_found_below_f_min(cold_margins):
    d = cold_margins
    # at 0.5 V the DF open loop is already below 0 dB at 1 Hz (−0.09 dB): the crossover lies below f_min,
    # where the integral action lifts |L| again (before: reported "—", counted as not limiting)
    assert d["gain_crossover_hz"] is not None and 0.5 < d["gain_crossover_hz"] < 1.0          # 0.94 Hz
    assert d["phase_margin_deg"] == pytest.approx(161.1, abs=1.0)
    assert d["margin_f_min_hz"] < d["gain_crossover_hz"]
    assert d["all_converged"] and d["not_converged_hz"] == [] and d["search_stopped_hz"] is None
    # above the PI corner K_i/(2π·K_p) = 0.0062 Hz, where the anti-windup (not described) would matter
    assert d["pi_corner_hz"] == pytest.approx(0.00622, rel=1e-3) and not d["crossover_below_pi_corner"]
    # the oracle: the DF open loop at the reported crossover is 0 dB and its phase is PM − 180°
    r = describing_response(np.array([d["gain_crossover_hz"], 1.0]), 0.5, COLD, loop="open")
    assert r["mag_db"][0] == pytest.approx(0.0, abs=0.05)
    assert math.degrees(np.angle(r["ol"][0])) + 180.0 == pytest.approx(d["phase_margin_deg"], abs=0.5)
    # the bandwidth is reached too, with every balance converged (0.0082 Hz; it stopped at 0.03 Hz before)
    assert not d["bandwidth_upper_bound"] and 0.005 < d["bandwidth_hz"] < 0.012


@pytest.mark.parametrize("amplitude, f", [(0.05, 0.1), (0.5, 0.3)])
def test_low_frequency_df_point_matches_the_nonlinear_sine(amplitude, f):
    # −40 °C below 1 Hz: DF against the thesis's sine test (closed loop V_set → x_volt and in-loop OL from
    # the same run); measured 0.05 V, 0.1 Hz: CL 0.09 dB, OL 0.18 dB / 3.3°; 0.5 V, 0.3 Hz: 0.03 / 0.05 dB, ≤ 1.0°
    r = describing_response(np.array([f, 0.56, 1.0]), amplitude, COLD)
    assert all(r["converged"])
    cl, ol = _nonlinear(f, amplitude, COLD)
    for nl, df in ((cl, r["cl"][0]), (ol, r["ol"][0])):
        db, deg = _gap(nl, df)
        assert db < 1.0 and deg < 10.0, (amplitude, f, db, deg)


def test_non_converged_balances_are_left_out_and_listed(monkeypatch):
    import analysis.describing as D
    real = D._balance_harmonics
    bad = {}

    def failing(lp, ports, w, A, start, harmonics, **kw):
        out = real(lp, ports, w, A, start, harmonics, **kw)
        f = w / (2 * math.pi)
        if 250 < f < 500 and not bad:           # one frequency of the grid, near the phase crossover
            bad[f] = out[0]
            return out[0], out[1], out[2], False
        return out
    monkeypatch.setattr(D, "_balance_harmonics", failing)
    d = D.describing_margins(0.5, points=40, return_response=True)
    assert len(bad) == 1 and d["not_converged_hz"] == pytest.approx(list(bad)) and not d["all_converged"]
    # the margins come from the converged frequencies only: the same as with that frequency removed
    r = d["response"]
    keep = np.array(r["converged"])
    from analysis.frequency import sampled_margins
    ref = sampled_margins(r["f_hz"][keep], r["ol"][keep])
    assert d["gain_margin_db"] == pytest.approx(ref["gain_margin_db"], rel=1e-12)
    assert d["phase_margin_deg"] == pytest.approx(ref["phase_margin_deg"], rel=1e-12)
    assert ref["gain_margin_db"] != sampled_margins(r["f_hz"], r["ol"])["gain_margin_db"]


# strict xfails: where the DF is not within 1 dB / 10° of the sine test at −40 °C (docs/linearisation.md §8)

@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "−40 °C, 0.5 V: the nonlinear loop is below the DF, the gap growing with frequency: in-loop OL −0.35 / "
    "−0.47 / −1.00 / −1.39 / −1.14 dB at 1 / 2 / 4 / 8 / 16 Hz (phase within 1.4°), closed loop −0.20 … −1.01 dB. "
    "The rod is rate-limited near stall (the jet pipes on their stops, the 100 N spring preload and the seal "
    "against ≈ 170 N) and its motion is not sinusoidal (5 V, 1 Hz: velocity peaks of 10.4 mm/s on a 1.28 mm/s "
    "fundamental; the static spring's fundamental leads the rod's by 22°). Measured: the balance does not "
    "converge in its harmonic count (DF − sweep, in-loop OL at 4 / 8 Hz: K = 1: +7.5 / +8.8 dB, K = 7: +1.0 / "
    "+1.4, K = 11: +1.9 / +0.7, K = 15: +1.4 / +0.6), the sine test is settled (40 periods skipped: within "
    "0.02 dB) but not periodic at 8 Hz (period-to-period change 1e-3); the missing element is not identified"))
def test_cold_df_at_half_a_volt_matches_the_sine_up_to_16_hz():
    fs = [4.0, 8.0, 16.0]
    r = describing_response(np.array(fs), 0.5, COLD)
    for k, f in enumerate(fs):
        cl, ol = _nonlinear(f, 0.5, COLD)
        for nl, df in ((cl, r["cl"][k]), (ol, r["ol"][k])):
            db, deg = _gap(nl, df)
            assert db < 1.0 and deg < 10.0, (f, db, deg)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "−40 °C, 5 V: the DF overestimates the rate-limited loop by 3–9 dB (in-loop OL −3.97 / −5.90 / −8.99 / "
    "−8.50 dB at 0.3 / 0.5 / 1 / 2 Hz, closed loop −2.95 … −7.53 dB): the DF gain crossover (0.099 Hz, PM 156°) "
    "lies above the nonlinear one; the sine test at 0.1 Hz fails in IDAS (too much work), so it is not measured"))
def test_cold_df_at_five_volts_matches_the_sine_below_1_hz():
    r = describing_response(np.array([0.5, 1.0]), 5.0, COLD)
    cl, ol = _nonlinear(0.5, 5.0, COLD)
    for nl, df in ((cl, r["cl"][0]), (ol, r["ol"][0])):
        db, deg = _gap(nl, df)
        assert db < 1.0 and deg < 10.0, (db, deg)
