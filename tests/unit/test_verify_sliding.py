"""The sizing verification's moving-point sliding rows (design.verify, issue 11 follow-up), the refinement that
answers a failing one (design.refine) and the margins-only keyword of analysis.describing.describing_margins.

Fixed example: the default envelope optimum of ``ehsa size`` (main at 84bee7a, 7.466 g) at its hot corner,
MIL-PRF-83282 135 °C 20/0.3 MPa, where the centred sliding linearisation (the NLP's) gives PM 68.66° / GM
10.05 dB and the moving point of the 50 mm/s ramp (the margin report's) 67.58° / 9.83 dB.
"""
import copy
from types import SimpleNamespace

import numpy as np
import pytest

from analysis import margins
from analysis.margin_envelope import Corner as EnvCorner
from analysis.margin_envelope import corner_margins
from analysis.sliding_check import sliding_loops
from design import SizingProblem, load_requirements
from design.refine import MOVING_STEP, _actions
from design.report import corner_row
from design.requirements import Corner
from design.verify import SLIDING_MOVING, verify_corner

HOT = Corner(temperature=408.15, supply_pressure=20e6, return_pressure=0.3e6)
COLD = Corner(temperature=233.15, supply_pressure=17e6, return_pressure=0.7e6)
OPTIMUM = {"D_piston": 0.007046742970073739, "d_rod": 0.003046743010060165, "L_la": 0.01053522881200437,
           "K_spring": 1623.5112839688904, "F_spring0": 45.64834248516949, "d_jet": 0.00022307118991604112,
           "K_p": 22.944067081601226, "K_i": 284.2691152285325, "D_pipe": 0.0024}


def _problem(corner, **req_values):
    req = load_requirements()
    req.corners = [corner]
    for k, v in req_values.items():
        setattr(req, k, v)
    return SizingProblem(req)


def _rows(rec):
    return {c["name"]: c for c in rec["checks"]}


@pytest.fixture(scope="module")
def hot():
    pb = _problem(HOT)
    ps = pb.base.with_values(**OPTIMUM)
    return pb, ps, verify_corner(pb, ps, 0, run_nonlinear=False)


def test_moving_point_rows_are_the_margin_reports_sliding_margins(hot):
    """The rows equal a direct sliding_loops + analysis.margins computation at the corner and the margin report's
    own sliding row for the same design (the same moving point, not the centred one)."""
    pb, ps, rec = hot
    rows = _rows(rec)
    cond = pb.corner_conditions[0]
    s = sliding_loops(cond, cond.apply(ps), pb.model_options("rest"))
    assert s["point"] == "moving"
    mo = margins.analyse(s["open"], loop=True)
    pm, gm = rows[f"phase_margin_deg:{SLIDING_MOVING}"], rows[f"gain_margin_db:{SLIDING_MOVING}"]
    assert pm["value"] == pytest.approx(mo.phase_margin_deg, rel=1e-9)
    assert gm["value"] == pytest.approx(mo.gain_margin_db, rel=1e-9)
    assert pm["point"] == gm["point"] == "moving" and pm["note"] is None and pm["passed"] and gm["passed"]
    assert "moving point, 50 mm/s ramp" in pm["requirement"]
    report = corner_margins(EnvCorner("MIL-PRF-83282", 135.0, 20.0, 0.3), "sliding",
                            params=ps.with_values(**OPTIMUM))
    assert report["sliding_point"] == "moving"
    assert pm["value"] == pytest.approx(report["phase_margin_deg"], rel=1e-9)
    assert gm["value"] == pytest.approx(report["gain_margin_db"], rel=1e-9)
    # the fixed example's figures, and the centred rows (the NLP's linearisation) differ from them by more than
    # the verification's tolerances: the moving rows are not a copy of the centred ones
    assert pm["value"] == pytest.approx(67.58, abs=0.05) and gm["value"] == pytest.approx(9.834, abs=0.01)
    cen_pm, cen_gm = rows["phase_margin_deg:sliding"]["value"], rows["gain_margin_db:sliding"]["value"]
    assert cen_pm == pytest.approx(68.66, abs=0.05) and cen_gm == pytest.approx(10.05, abs=0.01)
    assert cen_pm - pm["value"] > 0.8 and cen_gm - gm["value"] > 0.15
    mp = rec["regimes"][SLIDING_MOVING]["moving_point"]
    assert mp["v"] == pytest.approx(0.05, rel=0.05)          # the rod slides at the ramp speed there
    # the per-corner table: the point is named, PM/GM are the worst of rest, centred and moving sliding
    row = corner_row(rec, ["sliding"], ["rest", "sliding"])
    assert row["sliding_point"] == "moving"
    assert row["phase_margin_deg"] == pm["value"] and row["gain_margin_db"] == gm["value"]


def test_a_moving_point_row_below_its_target_fails_while_the_centred_one_passes(hot):
    """Targets between the two linearisations (PM 68.3°, GM 10.0 dB; tolerances 0.5° / 0.1 dB): the centred rows
    (68.66° / 10.05 dB) pass, the moving-point rows (67.58° / 9.83 dB) fail and the corner is not verified; the
    refinement raises the NLP's sliding targets by the measured gap plus MOVING_STEP and leaves the verification's
    targets alone."""
    _, ps, rec0 = hot
    pb = _problem(HOT, phase_margin_deg=68.3, gain_margin_db=10.0)
    rec = verify_corner(pb, ps, 0, run_nonlinear=False)
    rows = _rows(rec)
    assert rows["phase_margin_deg:sliding"]["passed"] and rows["gain_margin_db:sliding"]["passed"]
    assert not rows[f"phase_margin_deg:{SLIDING_MOVING}"]["passed"]
    assert not rows[f"gain_margin_db:{SLIDING_MOVING}"]["passed"]
    assert not rec["linear_ok"]
    # the same figures as at the default targets: only the judgement moved
    assert rows[f"phase_margin_deg:{SLIDING_MOVING}"]["value"] == pytest.approx(
        _rows(rec0)[f"phase_margin_deg:{SLIDING_MOVING}"]["value"], rel=1e-9)
    ver = {"corners": [rec], "checks": []}
    res = SimpleNamespace(aux={"bandwidth_target_hz": pb.req.bandwidth_hz, "slew_fraction": 1.0}, params=ps)
    req_before = copy.deepcopy(pb.req)
    _, req2, actions, unfixable, _ = _actions(pb, res, ver, {}, pb.req)
    assert not unfixable and len(actions) == 2
    gap_pm = rows["phase_margin_deg:sliding"]["value"] - rows[f"phase_margin_deg:{SLIDING_MOVING}"]["value"]
    gap_gm = rows["gain_margin_db:sliding"]["value"] - rows[f"gain_margin_db:{SLIDING_MOVING}"]["value"]
    up = req2.nlp_margin_raise["sliding"]
    assert up["phase_margin_deg"] == pytest.approx(gap_pm + MOVING_STEP["phase_margin_deg"], rel=1e-12)
    assert up["gain_margin_db"] == pytest.approx(gap_gm + MOVING_STEP["gain_margin_db"], rel=1e-12)
    assert req2.phase_margin_deg == 68.3 and req2.gain_margin_db == 10.0      # the verification's targets
    assert pb.req.nlp_margin_raise == req_before.nlp_margin_raise == {}     # the caller's copy untouched
    # a second round never raises by less than the previous raise plus the step
    _, req3, _, _, _ = _actions(pb, res, ver, {}, req2)
    assert req3.nlp_margin_raise["sliding"]["phase_margin_deg"] == pytest.approx(
        up["phase_margin_deg"] + MOVING_STEP["phase_margin_deg"], rel=1e-12)


def test_the_nlp_imposes_the_raised_sliding_targets_only_in_the_sliding_regime():
    req = load_requirements()
    req.corners = [HOT]
    req.nlp_margin_raise = {"sliding": {"phase_margin_deg": 5.0, "gain_margin_db": 1.5}}
    pb = SizingProblem(req)
    lb = {(n, c): lo for n, c, lo in zip(pb.gname, pb.gcorner, pb.lbg)}
    assert lb[("phase_margin:sliding", 0)] == pytest.approx(-np.cos(np.radians(65.0)), rel=1e-12)
    assert lb[("phase_margin:rest", 0)] == pytest.approx(-np.cos(np.radians(60.0)), rel=1e-12)
    assert lb[("gain_margin:sliding", 0)] == pytest.approx(-10 ** (-9.5 / 20), rel=1e-12)
    assert lb[("gain_margin:rest", 0)] == pytest.approx(-10 ** (-8.0 / 20), rel=1e-12)


def test_where_the_rod_cannot_follow_the_ramp_the_row_is_the_centred_point_and_says_so():
    """The thesis design at −40 °C 17/0.7 MPa: the rod does not follow the 50 mm/s ramp, so the rows are at the
    centred point (the margin report's fallback), equal to the NLP-consistent centred rows, labelled with the
    reason; a failure there cannot be answered by a gap (reported)."""
    pb = _problem(COLD)
    ps = pb.params_of(np.ones(len(pb.names)))
    rec = verify_corner(pb, ps, 0, run_nonlinear=False)
    rows = _rows(rec)
    mv = rows[f"phase_margin_deg:{SLIDING_MOVING}"]
    assert mv["point"] == "centred" and "more than the rod follows" in mv["note"]
    assert "centred point" in mv["requirement"]
    assert mv["value"] == pytest.approx(rows["phase_margin_deg:sliding"]["value"], rel=1e-9)
    assert rows[f"gain_margin_db:{SLIDING_MOVING}"]["value"] == pytest.approx(
        rows["gain_margin_db:sliding"]["value"], rel=1e-9)
    assert corner_row(rec, ["sliding"], ["rest", "sliding"])["sliding_point"] == "centred"
    failed = copy.deepcopy(rec)
    for c in failed["checks"]:
        c["passed"] = not c["name"].endswith(SLIDING_MOVING)
    res = SimpleNamespace(aux={"bandwidth_target_hz": pb.req.bandwidth_hz, "slew_fraction": 1.0}, params=ps)
    _, req2, actions, unfixable, _ = _actions(pb, res, {"corners": [failed], "checks": []}, {}, pb.req)
    assert not actions and not req2.nlp_margin_raise and len(unfixable) == 2
    assert all("does not follow the ramp" in u for u in unfixable)


# ---- describing_margins(bandwidth=False) ------------------------------------------------------------------

def test_margins_only_describing_margins_skip_the_bandwidth_search_and_keep_the_margins(monkeypatch):
    """The thesis design at −40 °C 17/0.7 MPa and 0.05 V (fundamental only, 160 points from 0.1 Hz as the
    verification runs it): the DF closed loop is below −3 dB at 0.1 Hz, so the full call extends its grid below
    0.1 Hz for the bandwidth; margins-only does not, and gives the same margins with the bandwidth keys None."""
    import importlib
    adf = importlib.import_module("analysis.describing")
    dv = importlib.import_module("design.verify")       # (design.verify the attribute is the function)
    pb = _problem(COLD)
    cond = pb.corner_conditions[0]
    ps = cond.apply(pb.params_of(np.ones(len(pb.names))))
    kw = dict(model_options=pb.model_options("rest"), f_min=dv.DF_F_MIN, f_max=2000.0, points=dv.DF_POINTS,
              harmonics=1)
    full = adf.describing_margins(0.05, cond, ps, **kw)
    only = adf.describing_margins(0.05, cond, ps, bandwidth=False, **kw)
    assert full["n_frequencies"] > only["n_frequencies"] == dv.DF_POINTS     # the full call searched below
    assert full["bandwidth_hz"] is not None and full["bandwidth_hz"] < dv.DF_F_MIN
    for key in ("phase_margin_deg", "gain_margin_db", "gain_crossover_hz", "phase_crossover_hz"):
        assert only[key] == pytest.approx(full[key], rel=1e-12), key
    assert only["phase_margin_deg"] == pytest.approx(117.1, abs=0.5)
    assert only["gain_margin_db"] == pytest.approx(22.69, abs=0.1)
    for key in ("bandwidth_hz", "bandwidth_upper_bound", "bandwidth_f_min_hz", "bandwidth_rel_f_min_hz"):
        assert only[key] is None, key
    assert only["margin_f_min_hz"] == pytest.approx(dv.DF_F_MIN)
    # and the verification asks for margins only
    seen = []
    monkeypatch.setattr(adf, "describing_margins", lambda a, *args, **k: seen.append(k) or {"a": a})
    assert dv.describing_figures(ps, cond, [0.05, 0.5]) == {0.05: {"a": 0.05}, 0.5: {"a": 0.5}}
    assert [k["bandwidth"] for k in seen] == [False, False]


def test_a_moving_point_linearisation_that_fails_is_a_failed_row_with_the_error(hot, monkeypatch):
    import importlib
    dv = importlib.import_module("design.verify")
    pb, ps, _ = hot

    def broken(*a, **k):
        raise RuntimeError("ramp run broke\nsecond line")
    monkeypatch.setattr(dv, "moving_point_figures", broken)
    rec = dv.verify_corner(pb, ps, 0, run_nonlinear=False)
    rows = _rows(rec)
    for name in ("phase_margin_deg", "gain_margin_db"):
        r = rows[f"{name}:{SLIDING_MOVING}"]
        assert not r["passed"] and r["value"] is None and r["note"] == "RuntimeError: ramp run broke"
    assert rows["phase_margin_deg:sliding"]["passed"] and not rec["linear_ok"]
    res = SimpleNamespace(aux={"bandwidth_target_hz": pb.req.bandwidth_hz, "slew_fraction": 1.0}, params=ps)
    _, _, actions, unfixable, _ = _actions(pb, res, {"corners": [rec], "checks": []}, {}, pb.req)
    assert not actions and all("linearisation failed (RuntimeError: ramp run broke)" in u for u in unfixable)
