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
