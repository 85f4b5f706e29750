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
