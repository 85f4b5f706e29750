"""Unit tests of the envelope margin report's bookkeeping (analysis.margin_envelope): corners, worst cases,
targets at the worst case, trends, input checks -- on hand-made rows, no model evaluation."""
import math

import pytest

from analysis import margin_envelope as me


def _row(fluid="MIL-PRF-83282", t=20.0, ps=17.0, pr=0.3, regime="rest", amp=None, **fig):
    c = me.Corner(fluid, t, ps, pr)
    base = {"phase_margin_deg": 70.0, "gain_margin_db": 12.0, "bandwidth_hz": 100.0, "resonance_peak_db": 1.0,
            "gain_crossover_hz": 50.0, "phase_crossover_hz": 300.0, "resonance_hz": 90.0, "closed_loop_stable": True}
    base.update(fig)
    return {"fluid": fluid, "temperature_c": t, "supply_mpa": ps, "return_mpa": pr, "label": c.label,
            "regime": regime, "amplitude_v": amp, **base}


def test_default_envelope_is_the_requirement_table():
    corners = me.envelope_corners()
    assert len(corners) == 3 * 8 * 2 * 2
    assert {c.fluid for c in corners} == {"MIL-PRF-83282", "MIL-PRF-5606", "MIL-PRF-87257"}
    assert min(c.temperature_c for c in corners) == -40.0 and max(c.temperature_c for c in corners) == 135.0
    assert {c.supply_mpa for c in corners} == {17.0, 20.0} and {c.return_mpa for c in corners} == {0.3, 0.7}
    cond = me.Corner("MIL-PRF-5606", -40.0, 20.0, 0.7).conditions()        # SI at the model's edge
    assert cond.temperature == pytest.approx(233.15) and cond.supply_pressure == 20e6
    assert cond.return_pressure == pytest.approx(0.7e6)


def test_quick_corners_are_the_extremes_and_the_nominal():
    q = me.quick_corners()
    assert len(q) == 9
    assert me.Corner(**me.NOMINAL) in q
    assert {(c.temperature_c, c.supply_mpa, c.return_mpa) for c in q[:8]} == {
        (t, s, r) for t in (-40.0, 135.0) for s in (17.0, 20.0) for r in (0.3, 0.7)}


@pytest.mark.parametrize("kwargs, words", [
    ({"fluids": ["MIL-X-1"]}, ["MIL-X-1", "valid"]),
    ({"temperatures_c": [200.0]}, ["200", "°C"]),
    ({"temperatures_c": [float("nan")]}, ["nan"]),
    ({"supply_mpa": [0.2]}, ["supply pressure", "0.2", "(0.5, 40]"]),
    ({"return_mpa": [18.0], "supply_mpa": [17.0]}, ["return pressure", "18"]),
    ({"supply_mpa": [17.0], "return_mpa": [4.0, 0.3], "temperatures_c": [20.0]}, []),
    ({"supply_mpa": []}, ["supply_mpa", "empty"]),
])
def test_bad_envelope_factors_are_named(kwargs, words):
    if not words:
        assert len(me.envelope_corners(**kwargs)) == 3 * 2       # a valid corner list
        return
    with pytest.raises(ValueError) as e:
        me.envelope_corners(**kwargs)
    for w in words:
        assert w in str(e.value)


def test_bad_regime_amplitude_workers():
    c = me.Corner(**me.NOMINAL)
    with pytest.raises(ValueError, match="regime 'resting'"):
        me.corner_margins(c, "resting")
    with pytest.raises(ValueError, match=r"amplitude 0 V .*\(0, 10\]"):
        me.corner_margins(c, "describing", 0.0)
    with pytest.raises(ValueError, match=r"amplitude 12 V"):
        me.margin_envelope([c], regimes=["describing"], amplitudes_v=[12])
    with pytest.raises(ValueError, match="workers"):
        me.margin_envelope([c], regimes=["rest"], workers=0)


def test_worst_case_and_where():
    rows = [_row(t=-40.0, phase_margin_deg=80.0, gain_margin_db=20.0, bandwidth_hz=5.0, resonance_peak_db=0.0),
            _row(t=135.0, regime="sliding", phase_margin_deg=40.0, gain_margin_db=None, resonance_peak_db=6.0),
            _row(t=20.0, regime="describing", amp=0.5, gain_margin_db=4.0, bandwidth_hz=None),
            {**_row(t=50.0, phase_margin_deg=1.0), "error": "RuntimeError: x"}]          # failed: never the worst
    w = me.worst_cases(rows)
    assert w["phase_margin_deg"]["value"] == 40.0
    assert w["phase_margin_deg"]["where"]["temperature_c"] == 135.0
    assert w["phase_margin_deg"]["where"]["regime"] == "sliding"
    assert w["gain_margin_db"]["value"] == 4.0                       # None (no crossing) is infinite
    assert w["gain_margin_db"]["where"]["amplitude_v"] == 0.5
    assert "describing 0.5 V" in w["gain_margin_db"]["where"]["label"]
    assert w["bandwidth_hz"]["value"] == 5.0 and w["bandwidth_hz"]["where"]["temperature_c"] == -40.0
    assert w["resonance_peak_db"]["value"] == 6.0                    # the peak's worst is the largest


def test_passes_treats_missing_margin_as_infinite():
    assert me._passes(None, 8.0) and me._passes(8.5, 8.0) and not me._passes(8.0, 8.0)


def test_bandwidth_trend_known_cases():
    up = me.bandwidth_trend([-40, 20, 135], [10.0, 100.0, 99.5], +1)   # −0.5 % step: noise
    assert up["status"] == "confirmed" and up["overall_change_pct"] == pytest.approx(895.0)
    assert me.bandwidth_trend([-40, 20, 135], [10.0, 100.0, 95.0], +1)["status"] == "not confirmed"
    down = me.bandwidth_trend([8, 2, 5], [40.0, 60.0, 50.0], -1)      # sorted by the factor first
    assert down["status"] == "confirmed" and down["values"] == [2, 5, 8]
    assert me.bandwidth_trend([1], [3.0], +1)["status"] == "not checked"


def test_json_safe_is_strict_json():
    import json
    import numpy as np
    d = me.json_safe({"a": float("nan"), "b": (1, np.float64(2.5)), "c": [float("inf")], 3: np.int64(4)})
    assert json.loads(json.dumps(d, allow_nan=False)) == {"a": None, "b": [1, 2.5], "c": [None], "3": 4}
    assert math.isnan(float("nan"))


def _rep(rows):
    w = me.worst_cases(rows)
    t = {k: {"target": tg, "worst": w[k]["value"], "where": w[k]["where"], "pass": me._passes(w[k]["value"], tg)}
         for k, tg in (("phase_margin_deg", me.PM_TARGET_DEG), ("gain_margin_db", me.GM_TARGET_DB))}
    return {"targets": t, "worst": w, "worst_by_regime": {"describing": w}, "nominal": [], "rows": rows,
            "regimes": ["sliding", "describing"], "amplitudes_v": [0.5, 5.0], "n_corners": 2,
            "n_evaluations": len(rows), "n_failed": 0, "elapsed_s": 1.0,
            "factors": {"fluids": ["MIL-PRF-83282"], "temperatures_c": [-40.0, 20.0], "supply_mpa": [17.0],
                        "return_mpa": [0.3, 0.7]}}


def test_markdown_lists_df_convergence_and_the_centred_sliding_fallback():
    rows = [_row(t=-40.0, regime="describing", amp=0.5, df_not_converged_hz=[0.0123, 0.0147], df_f_min_hz=0.0068,
                 df_crossover_below_pi_corner=False),
            _row(t=-40.0, pr=0.7, regime="describing", amp=5.0, df_not_converged_hz=[], df_f_min_hz=0.0018,
                 df_crossover_below_pi_corner=True, gain_crossover_hz=0.002, phase_margin_deg=101.1),
            _row(t=-40.0, regime="sliding", sliding_point="centred", sliding_note="the rod cannot follow"),
            _row(t=20.0, regime="sliding", sliding_point="moving")]
    for r in rows:
        r.update(pm_pass=me._passes(r["phase_margin_deg"], 60.0), gm_pass=me._passes(r["gain_margin_db"], 8.0))
    md = me.to_markdown(_rep(rows))
    assert "## Describing function: convergence" in md and "down to 0.0018 Hz" in md
    assert "| MIL-PRF-83282, -40 °C, 17/0.3 MPa | 0.5 V | 0.0123, 0.0147 |" in md
    assert "* MIL-PRF-83282, -40 °C, 17/0.7 MPa, 5 V: crossover 0.002 Hz, PM 101.1°" in md
    assert md.count("sliding (centred)") == 1          # the moving-point row is plain "sliding"
    rows[0]["df_not_converged_hz"] = []
    assert "Every harmonic balance converged (2 describing rows)." in me.to_markdown(_rep(rows))
