"""The sliding small-signal regime checked nonlinearly in its own regime (issue 11, item 1).

The full nonlinear model (LuGre friction) slides along a 50 mm/s set-point ramp (2.5·v_Stribeck) with a
small superposed set-point sine; the ramp alone is subtracted and the fundamental of the difference is
compared with the sliding (viscous-law) linearisation at the ramp's state in the middle of the fit window
(analysis.sliding_check, analysis.linearise.trajectory_point) and with the centred sliding linearisation
of the margin report.  Target: 1 dB and 10° up to the phase crossover (≈ 414 Hz at the moving point).
"""
from __future__ import annotations

import numpy as np
import pytest

from analysis.sliding_check import SlidingRamp, reference_run, sliding_check, sliding_margins
from analysis.simulation import Conditions
from ehsa_sym.parameters import ParameterSet

# set amplitudes [V]: the sine's rod velocity reaches ≈ 8 %, 30 % and 72 % of the ramp speed (at 350 Hz,
# the closed-loop peak).  The thesis's 5 V (1.7 mm of rod) reverses the rod at any frequency: it has
# no sliding regime.
AMPLITUDES = (0.003, 0.015, 0.04)
FREQS = (20.0, 30.0, 50.0, 100.0, 200.0, 300.0, 350.0, 420.0)   # one whole period fits from 20 Hz on
TOL_DB, TOL_DEG = 1.0, 10.0
HOT = Conditions(temperature=408.15)


@pytest.fixture(scope="module")
def check():
    return sliding_check(FREQS, AMPLITUDES)


@pytest.fixture(scope="module")
def margins():
    return sliding_margins()


def _points(check, amplitude):
    pts = [p for p in check["points"] if p["amplitude_v"] == amplitude]
    assert len(pts) == len(FREQS)
    return pts


def _max_gap(pts, key):
    g = np.array([p[key] for p in pts])
    return float(np.max(np.abs(g[:, 0]))), float(np.max(np.abs(g[:, 1])))


def test_the_rod_slides_throughout_without_reversal(check):
    for p in check["points"]:
        assert p["v_ramp"] == pytest.approx(0.05, rel=2e-3)            # the ramp speed, held
        assert not p["reverses"] and p["v_min"] > 0
        assert p["sine_velocity"] < p["v_ramp"]                      # the sine's velocity stays below the ramp's
    # the largest amplitude dips to ≈ 12 mm/s (0.6·v_Stribeck) at 350 Hz, the smallest stays at 47 mm/s
    v_min = {a: min(p["v_min"] for p in _points(check, a)) for a in AMPLITUDES}
    assert v_min[0.003] > 0.045 and 0.008 < v_min[0.04] < 0.016


@pytest.mark.parametrize("amplitude", AMPLITUDES)
def test_moving_point_sliding_linearisation_matches_in_its_own_regime(check, margins, amplitude):
    pts = _points(check, amplitude)
    # the grid reaches the phase crossover of the sliding loop at the moving point
    assert max(FREQS) >= margins["moving"]["phase_crossover_hz"]
    for loop in ("closed", "open"):
        db, deg = _max_gap(pts, f"gap_moving_{loop}")
        assert db <= TOL_DB and deg <= TOL_DEG, (loop, amplitude, db, deg)


def test_superposition_measures_a_linear_response(check):
    # 3 mV and 15 mV give the same normalised response (superposition holds); at 20 Hz the closed
    # loop follows the set point (|T| = 0 dB: the PI's integral action on the moving rod)
    for p3, p15 in zip(_points(check, 0.003), _points(check, 0.015)):
        r = p15["closed"] / p3["closed"]
        assert abs(20 * np.log10(abs(r))) < 0.1 and abs(np.degrees(np.angle(r))) < 0.5, p3["f_hz"]
        assert p3["distortion"] < 0.05
    T20 = _points(check, 0.003)[0]["closed"]
    assert abs(20 * np.log10(abs(T20))) < 0.05
    # the small amplitude matches the moving-point model to a few hundredths of a dB
    assert _max_gap(_points(check, 0.003), "gap_moving_closed")[0] < 0.05


def test_centred_sliding_linearisation_against_the_moving_point(check, margins):
    # the margin report's centred sliding model (jet pipe at null, rod centred, at rest) against the
    # sliding model at the ramp's state (jet pipe ≈ 76 µm, rod at 1.9 mm on the spring, 50 mm/s):
    # at 3 mV the centred model is within 0.73 dB / 7.6° of the nonlinear response (350–420 Hz)
    db, deg = _max_gap(_points(check, 0.003), "gap_centred_closed")
    assert 0.6 < db < TOL_DB and 6.0 < deg < TOL_DEG
    # and its margins differ little: GM 5.28 vs 5.31 dB, PM 49.4° vs 48.9° (both below rest: 6.0 dB, 56.6°)
    ms, mm, mr = margins["sliding"], margins["moving"], margins["rest"]
    assert abs(ms["gain_margin_db"] - mm["gain_margin_db"]) < 0.1
    assert abs(ms["phase_margin_deg"] - mm["phase_margin_deg"]) < 1.0
    assert mm["gain_margin_db"] == pytest.approx(5.31, abs=0.05)
    assert mm["phase_margin_deg"] == pytest.approx(48.9, abs=0.3)
    assert mr["gain_margin_db"] - mm["gain_margin_db"] > 0.6 and mr["phase_margin_deg"] - mm["phase_margin_deg"] > 7
    pt = margins["moving_point"]
    assert pt["v"] == pytest.approx(0.05, rel=2e-3) and pt["x"] == pytest.approx(1.9e-3, rel=0.01)
    assert pt["x_jp"] == pytest.approx(76e-6, rel=0.02)


@pytest.mark.xfail(strict=True, reason=(
    "the centred sliding model (jet pipe at null) is not the operating condition of a sliding rod: on the "
    "50 mm/s ramp the jet pipe sits at 76 µm and the 40 mV sine takes it to 119 µm, near its stop; at 40 mV "
    "the nonlinear closed loop is 1.31 dB (420 Hz) and 11.3° (350 Hz) off the centred model, 0.96 dB / 3.6° "
    "off the moving-point one"))
def test_centred_sliding_linearisation_at_the_large_amplitude(check):
    db, deg = _max_gap(_points(check, 0.04), "gap_centred_closed")
    assert db <= TOL_DB and deg <= TOL_DEG


@pytest.fixture(scope="module")
def beyond():
    return sliding_check((300.0, 350.0, 420.0), (0.05,))


def test_at_50_mV_the_jet_pipe_reaches_its_stop(beyond):
    P = ParameterSet()
    stop = P["k_jp_sat"] * P["x_jp_max"]
    peak = max(p["x_jp_peak"] for p in beyond["points"])
    assert peak > P["x_jp_max"] and peak == pytest.approx(stop, rel=0.02)
    assert not any(p["reverses"] for p in beyond["points"])          # still sliding (6–10 mm/s at the minimum)


@pytest.mark.xfail(strict=True, reason=(
    "at 50 mV the sine takes the jet pipe, biased to 76 µm by the ramp's flow, onto its stop (120 µm): the "
    "closed loop falls 2.0 dB / 7.1° below the moving-point sliding model at 350 Hz (in-loop open loop "
    "1.03 dB). It is the stop, not the friction: without the Stribeck hump (a_stribeck = 0) the gap at 350 Hz "
    "is the same to 0.015 dB, although the rod dips to 6 mm/s"))
def test_sliding_linearisation_beyond_the_jet_pipe_stop(beyond):
    for loop in ("closed", "open"):
        db, deg = _max_gap(beyond["points"], f"gap_moving_{loop}")
        assert db <= TOL_DB and deg <= TOL_DEG


def test_bad_input():
    with pytest.raises(ValueError, match=r"rate = 0.2 m/s is outside the valid range \(0, 0.09\] m/s"):
        reference_run(ramp=SlidingRamp(rate=0.2))
    with pytest.raises(ValueError, match="x_end = 0.004 m is outside the valid range"):
        reference_run(ramp=SlidingRamp(x_end=4e-3))
    with pytest.raises(ValueError, match=r"frequency = 5 Hz is outside the valid range \[19.\d, 5e3\] Hz"):
        sliding_check((5.0,), (0.003,))
    with pytest.raises(ValueError, match=r"amplitude = 2 V is outside the valid range \(0, 1\] V"):
        sliding_check((100.0,), (2.0,))
    # at −40 °C the rod cannot reach 50 mm/s (jet pipe on its stop): refused, not measured
    with pytest.raises(ValueError, match="rate = 0.05 m/s is more than the rod follows at -40 °C"):
        reference_run(Conditions(temperature=233.15))


@pytest.fixture(scope="module")
def hot():
    return sliding_check(FREQS, AMPLITUDES, HOT)


@pytest.mark.slow
@pytest.mark.parametrize("amplitude", AMPLITUDES)
def test_hot_sliding_linearisation_matches_in_its_own_regime(hot, amplitude):
    # 135 °C, 17 MPa: the same check (40 mV dips to 7 mm/s at 350 Hz: 0.93 dB / 3.8°)
    pts = _points(hot, amplitude)
    assert not any(p["reverses"] for p in pts)
    for loop in ("closed", "open"):
        db, deg = _max_gap(pts, f"gap_moving_{loop}")
        assert db <= TOL_DB and deg <= TOL_DEG, (loop, db, deg)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "at 135 °C the centred sliding model misses the sliding rod's closed loop already at 3 mV: 1.07 dB at "
    "420 Hz and 10.6° at 350 Hz (the moving-point model: 0.04 dB, 0.2°); the jet pipe at 78 µm instead of "
    "the null changes the loop near its closed-loop peak. The open loop stays within 0.44 dB / 3.7°, the "
    "margins within 0.07 dB / 0.9°"))
def test_hot_centred_sliding_linearisation_at_the_small_amplitude(hot):
    db, deg = _max_gap(_points(hot, 0.003), "gap_centred_closed")
    assert db <= TOL_DB and deg <= TOL_DEG


@pytest.mark.slow
def test_hot_margins_sliding_against_rest():
    # 135 °C, 17 MPa: rest 5.52 dB / 53.7°, centred sliding 4.78 / 46.0, moving-point sliding 4.85 / 45.1;
    # 135 °C, 20 / 0.7 MPa (the hot corner): 4.85 / 48.7, 4.16 / 41.3, 4.20 / 40.4
    for cond, want in ((HOT, ((5.52, 53.7), (4.78, 46.0), (4.85, 45.1))),
                       (Conditions(temperature=408.15, supply_pressure=20e6, return_pressure=0.7e6),
                        ((4.85, 48.7), (4.16, 41.3), (4.20, 40.4)))):
        m = sliding_margins(cond)
        for key, (gm, pm) in zip(("rest", "sliding", "moving"), want):
            assert m[key]["gain_margin_db"] == pytest.approx(gm, abs=0.05), (cond, key)
            assert m[key]["phase_margin_deg"] == pytest.approx(pm, abs=0.3), (cond, key)


@pytest.mark.slow
def test_the_check_detects_a_reversing_rod():
    # at the hot high-pressure corner the loop is livelier: 40 mV at 350 Hz reverses the rod (v_min < 0)
    r = sliding_check((350.0,), (0.04,), Conditions(temperature=408.15, supply_pressure=20e6, return_pressure=0.7e6))
    assert r["points"][0]["reverses"] and r["v_min"] < 0


def test_the_report_sliding_model_is_the_validated_moving_point(check):
    # `ehsa report margins` and `ehsa bode --regime sliding` use sliding_loops: the moving point of this very
    # check, so its closed loop meets the target where the centred model does not (40 mV: 1.31 dB / 11.3°
    # centred, strict xfail above) — same nonlinear data, same tolerance
    from analysis.margins import frequency_response
    from analysis.sliding_check import sliding_loops
    s = sliding_loops()
    assert s["point"] == "moving" and s["note"] is None and s["rate"] == 0.05
    assert s["moving_point"]["v"] == pytest.approx(0.05, rel=2e-3)
    for p in _points(check, 0.04):
        w = np.array([2 * np.pi * p["f_hz"]])
        for loop, G in (("closed", s["closed"]), ("open", s["open"])):
            r = p[loop] / complex(frequency_response(G, w)[0])
            db, deg = abs(20 * np.log10(abs(r))), abs(np.degrees(np.angle(r)))
            assert db <= TOL_DB and deg <= TOL_DEG, (loop, p["f_hz"], db, deg)


def test_the_report_sliding_model_falls_back_to_the_centred_point_where_the_rod_cannot_slide():
    from analysis.linearise import open_loop
    from analysis.margins import analyse
    from analysis.sliding_check import sliding_loops
    cold = Conditions(temperature=233.15)
    s = sliding_loops(cold)
    assert s["point"] == "centred" and s["moving_point"] is None
    assert "more than the rod follows at -40 °C" in s["note"]
    ref = analyse(open_loop(cold, None, regime="sliding"))
    assert analyse(s["open"]).phase_margin_deg == pytest.approx(ref.phase_margin_deg, rel=1e-9)
