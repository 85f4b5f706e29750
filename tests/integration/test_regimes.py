"""Small-signal regimes of the linearisation (rest / sliding) and the describing-function response
against the nonlinear sine sweep (issue 11, item 1)."""
from __future__ import annotations

import numpy as np
import pytest

from analysis.linearise import closed_loop, open_loop, operating_point, regime_options
from analysis.margins import analyse


def test_regime_options():
    assert regime_options("rest") == {}
    assert regime_options("rest", {"friction_law": "tanh"}) == {"friction_law": "tanh"}
    assert regime_options("sliding") == {"friction_law": "viscous"}
    with pytest.raises(ValueError, match="regime 'moving' is unknown"):
        regime_options("moving")
    with pytest.raises(ValueError, match="friction_law 'tanh'"):
        regime_options("sliding", {"friction_law": "tanh"})


def test_sliding_drops_the_bristle_and_lowers_the_margins():
    rest, slid = open_loop(), open_loop(regime="sliding")
    # the rest loop has the bristle folded into x, the sliding model has none: same state count
    assert rest.nstates == slid.nstates
    assert "z_fr" not in slid.state_labels
    mr, ms = analyse(rest).to_dict(), analyse(slid).to_dict()
    # 20 °C, 17 MPa: rest 6.0 dB / 56.6° at 211 Hz, sliding 5.3 dB / 49.4° at 232 Hz
    assert mr["gain_margin_db"] == pytest.approx(6.0, abs=0.05)
    assert mr["phase_margin_deg"] == pytest.approx(56.6, abs=0.1)
    assert ms["gain_margin_db"] == pytest.approx(5.28, abs=0.05)
    assert ms["phase_margin_deg"] == pytest.approx(49.4, abs=0.1)
    assert ms["gain_crossover_hz"] == pytest.approx(231.9, rel=0.005)


def test_sliding_closed_loop_has_no_presliding_plateau():
    # at rest the bristle spring σ₀ in parallel with the loop stiffness gives the −0.6 dB plateau;
    # sliding, only γ = 1e-4 N·s/m acts and |T| = 1 at low frequency
    from analysis.margins import frequency_response
    w = 2 * np.pi * np.array([2.0, 20.0])
    Tr = frequency_response(closed_loop(), w)
    Ts = frequency_response(closed_loop(regime="sliding"), w)
    assert 20 * np.log10(abs(Tr[1])) == pytest.approx(-0.60, abs=0.02)
    assert 20 * np.log10(abs(Ts[1])) == pytest.approx(0.0, abs=0.02)


def test_regime_must_match_the_operating_point():
    op = operating_point(drive="open")
    with pytest.raises(ValueError, match="regime 'sliding' needs an operating point"):
        open_loop(op=op, regime="sliding")


# ------------------------------------------------------------------------------------------------
# describing function against the nonlinear sine sweep (thesis method: closed loop driven by V_set,
# in-loop open loop V_F/B / err from the same run; analysis.frequency)
# ------------------------------------------------------------------------------------------------

AMPLITUDES = (0.02, 0.2, 5.0)       # small (6 µm of rod, pre-sliding), intermediate (57 µm), the thesis's 5 V
FREQS = (5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 300.0, 420.0)   # up to the phase crossover (425–446 Hz)
TOL_DB, TOL_DEG = 1.0, 10.0


def _gap(G_ref, G):
    r = np.asarray(G, complex) / np.asarray(G_ref, complex)
    return 20 * np.log10(np.abs(r)), np.degrees(np.angle(r))


@pytest.fixture(scope="module")
def sweeps():
    """Nonlinear sine sweeps at the three amplitudes (≈ 20 s serial), computed once for the module."""
    from analysis.frequency import frequency_response
    out = {}
    for a in AMPLITUDES:
        d = frequency_response(FREQS, a, on_error="raise")
        out[a] = d
    return out


def _describing(a):
    from analysis.describing import describing_response
    r = describing_response(FREQS, a)
    assert all(r["converged"])
    return r


@pytest.mark.slow
@pytest.mark.parametrize("amplitude", AMPLITUDES)
def test_describing_closed_loop_matches_the_sine_sweep(sweeps, amplitude):
    db, deg = _gap(sweeps[amplitude]["cl"], _describing(amplitude)["cl"])
    assert np.max(np.abs(db)) < TOL_DB, dict(zip(FREQS, np.round(db, 2)))
    assert np.max(np.abs(deg)) < TOL_DEG, dict(zip(FREQS, np.round(deg, 1)))


@pytest.mark.slow
@pytest.mark.parametrize("amplitude", AMPLITUDES)
def test_describing_open_loop_matches_the_sine_sweep(sweeps, amplitude):
    db, deg = _gap(sweeps[amplitude]["ol"], _describing(amplitude)["ol"])
    assert np.max(np.abs(db)) < TOL_DB, dict(zip(FREQS, np.round(db, 2)))
    assert np.max(np.abs(deg)) < TOL_DEG, dict(zip(FREQS, np.round(deg, 1)))


ONSET = (8.0, 8.8, 9.2, 10.0, 11.3, 12.0, 13.5, 15.0, 17.0)   # 5 V: the onset of PI saturation, fine grid


@pytest.mark.slow
def test_describing_follows_the_onset_of_saturation_at_5v():
    """5 V on a fine grid across the onset of PI saturation, both loops within 1 dB / 10° of the sweep; the
    fundamental-only balance (harmonics=1, the earlier DF) misses the in-loop open loop there by > 3 dB
    (its 4.6 dB / 18.6° gap), so this test fails without the odd harmonics and the receiver-flow DF."""
    from analysis.describing import describing_response
    from analysis.frequency import frequency_response
    nl = frequency_response(ONSET, 5.0, on_error="raise")
    df = describing_response(ONSET, 5.0)
    assert all(df["converged"])
    for key in ("cl", "ol"):
        db, deg = _gap(nl[key], df[key])
        assert np.max(np.abs(db)) < TOL_DB, (key, dict(zip(ONSET, np.round(db, 2))))
        assert np.max(np.abs(deg)) < TOL_DEG, (key, dict(zip(ONSET, np.round(deg, 1))))
    one = describing_response(ONSET, 5.0, harmonics=1)
    db1, _ = _gap(nl["ol"], one["ol"])
    assert np.max(np.abs(db1)) > 3.0


@pytest.mark.slow
def test_linearisations_miss_the_sweep_where_the_describing_function_holds(sweeps):
    """The reason for the describing function: at 0.2 V the rest linearisation is 7.5 dB off the in-loop
    open loop at 5 Hz (the spring cage's preload and the sliding seal), and at 5 V the closed loop is
    12–31 dB below the linearisation from 50 Hz on, the PI output being saturated."""
    from analysis.margins import frequency_response as lin_fr
    w = 2 * np.pi * np.array(FREQS)
    L = lin_fr(open_loop(), w)
    T = lin_fr(closed_loop(), w)
    db, _ = _gap(sweeps[0.2]["ol"], L)
    assert abs(db[0]) > 5.0
    db5, _ = _gap(sweeps[5.0]["cl"], T)
    assert np.min(db5[3:]) > 10.0          # linear |T| above the nonlinear one by > 10 dB from 50 Hz


def test_describing_fast_check():
    """Default-tier check (a few sine tests): 0.2 V at 50 Hz and at 300 Hz (PI output saturated), 5 V at
    12 Hz (the onset of saturation, where the fundamental-only balance was 4.3 dB / 18.6° off the in-loop
    open loop) and at 50 Hz (rate-limited) — closed and in-loop open loop within 1 dB / 10°."""
    from analysis.describing import describing_response
    from analysis.frequency import frequency_response
    for a, fs in ((0.2, (50.0, 300.0)), (5.0, (12.0, 50.0))):
        nl = frequency_response(fs, a, on_error="raise")
        df = describing_response(fs, a)
        assert all(df["converged"])
        for key in ("cl", "ol"):
            db, deg = _gap(nl[key], df[key])
            assert np.max(np.abs(db)) < TOL_DB, (a, key, db)
            assert np.max(np.abs(deg)) < TOL_DEG, (a, key, deg)
        if a == 0.2:
            assert nl["points"][1]["saturated"]           # the check does cover a saturated point


def test_rest_regime_matches_the_sweep_at_its_own_amplitude():
    """The rest linearisation in its own regime: 0.2 mV (0.06 µm of rod, far inside pre-sliding).  Already at
    2 mV (0.7 µm) the bristle stiffness is 1.8 % below σ₀ near the 420 Hz phase crossover, and the closed
    loop there, near its resonance, is 0.46 dB above the rest linearisation (the describing function
    follows it to 0.001 dB)."""
    from analysis.frequency import frequency_response
    from analysis.margins import frequency_response as lin_fr
    fs = (5.0, 100.0, 420.0)
    nl = frequency_response(fs, 0.0002, on_error="raise")
    w = 2 * np.pi * np.array(fs)
    for key, sys in (("cl", closed_loop()), ("ol", open_loop())):
        db, deg = _gap(nl[key], lin_fr(sys, w))
        assert np.max(np.abs(db)) < 0.1, (key, db)
        assert np.max(np.abs(deg)) < 1.0, (key, deg)


# ------------------------------------------------------------------------------------------------
# CLI: ehsa bode --regime / --amplitude
# ------------------------------------------------------------------------------------------------

def test_cli_bode_regimes(tmp_path, capsys):
    """In-process CLI (ehsa.cli.main): the JSON keeps its keys and adds regime and amplitude; bad
    regime/amplitude combinations are one line on stderr and exit 2."""
    import json

    from ehsa.cli import main
    base = None
    for regime, extra in (("rest", []), ("sliding", []), ("describing", ["--amplitude", "0.2"])):
        capsys.readouterr()
        rc = main(["bode", "--loop", "open", "--regime", regime, *extra, "--json", "--out", str(tmp_path / regime)])
        out = capsys.readouterr()
        assert rc == 0, out.err
        d = json.loads(out.out)
        if base is None:
            base = set(d)
        assert base - {"regime", "amplitude"} <= set(d)          # every key of the rest regime is kept
        assert d["regime"] == regime
        if regime == "rest":
            assert d["amplitude"] is None and d["gain_margin_db"] == pytest.approx(6.0, abs=0.05)
        elif regime == "sliding":
            # at the sliding rod's state on the 50 mm/s ramp (centred sliding model: 49.4°)
            assert d["amplitude"] is None and d["phase_margin_deg"] == pytest.approx(48.87, abs=0.1)
        else:
            # DF at 0.2 V: GM 8.47 dB, PM 62.25° (nonlinear sweep: 8.43 dB, 61.9°; the fundamental-only DF
            # had 8.38 dB, 61.2°)
            assert d["amplitude"] == 0.2
            assert d["gain_margin_db"] == pytest.approx(8.47, abs=0.15)
            assert d["phase_margin_deg"] == pytest.approx(62.25, abs=0.5)
            assert d["describing"]["n_not_converged"] == 0
    for bad in (["--amplitude", "0.2"], ["--regime", "describing", "--amplitude", "0"],
                ["--regime", "describing", "--loop", "jet-pipe"], ["--regime", "describing", "--x-set", "1"],
                ["--regime", "moving"]):
        capsys.readouterr()
        rc = main(["bode", *bad, "--out", str(tmp_path / "x")])
        err = capsys.readouterr().err
        assert rc == 2, (bad, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (bad, err)
