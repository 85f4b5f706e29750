"""`ehsa size` with the moving-point sliding rows (issue 11 follow-up): the outputs name the linearisation point
of the sliding margins, and the JSON, the report and the printed table agree with the verification's rows."""
import json

import pytest

from ehsa.cli import main


def test_size_outputs_name_the_sliding_point_and_carry_the_moving_point_rows(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["size", "--single-point", "--no-nonlinear", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 1          # without the nonlinear re-check the optimum is not called verified
    summary = json.loads((out / "size.json").read_text())
    ver = summary["verification"]
    rows = {c["name"]: c for c in ver["checks"]}
    pm, gm = rows["phase_margin_deg:sliding_moving@1"], rows["gain_margin_db:sliding_moving@1"]
    # at 20 °C the rod follows the 50 mm/s ramp: the moving point, not the centred one
    assert pm["point"] == gm["point"] == "moving" and pm["passed"] and gm["passed"]
    assert pm["value"] != rows["phase_margin_deg:sliding@1"]["value"]
    cen = ver["corners"][0]["regimes"]
    assert cen["sliding_moving"]["phase_margin_deg"] == pm["value"]
    # the per-corner table: the point, and PM/GM the worst of every margin row of the corner
    row = summary["corner_table"][0]
    assert row["sliding_point"] == "moving"
    margin_rows = [c for n, c in rows.items() if n.startswith("phase_margin_deg:")]
    assert row["phase_margin_deg"] == min(c["value"] for c in margin_rows)
    assert summary["phase_margin_deg"] == row["phase_margin_deg"]
    assert "sliding pt" in text and "moving/moving" in text
    assert "phase_margin_deg:sliding_moving" in text
    report = (out / "design_report.md").read_text()
    assert "| sliding pt |" in report and "moving / moving" in report


@pytest.mark.slow
def test_refine_raises_the_sliding_target_by_the_moving_point_gap_and_the_refined_design_passes():
    """The 16 default corners with bandwidth 75 Hz, PM 66°, GM 9.6 dB (mass objective): the first optimum's
    centred sliding GM passes (9.71 dB at 135 °C 20/0.7 MPa) but the moving point's fails (9.47 dB, below 9.6 −
    0.1); one refine round raises the NLP's sliding GM target by that gap plus 0.1 dB, and every linear check of
    the re-solved design passes, the moving-point rows included (measured 2026-12-15: 9.47 → 9.67 dB worst)."""
    from design import load_requirements
    from design.refine import size_and_verify
    req = load_requirements()
    req.bandwidth_hz, req.phase_margin_deg, req.gain_margin_db = 75.0, 66.0, 9.6
    sv = size_and_verify(req, refine=2, run_nonlinear=False)
    assert sv["result"].success
    first = sv["rounds"][0]
    assert "gain_margin_db:sliding_moving" in first["action"] and "raised by" in first["action"]
    up = sv["problem"].req.nlp_margin_raise["sliding"]["gain_margin_db"]
    assert 0.2 < up < 0.6                       # the measured gap (≈ 0.24 dB) plus the 0.1 dB step
    assert sv["problem"].req.gain_margin_db == 9.6      # the verification's own target is unchanged
    ver = sv["verification"]
    failed = [c for c in ver["checks"] if not c["passed"]]
    assert not failed, failed
    moving = [c for c in ver["checks"] if c["name"].startswith("gain_margin_db:sliding_moving")]
    assert len(moving) == 16 and min(c["value"] for c in moving) >= 9.5
    assert sum(c["point"] == "moving" for c in moving) >= 12    # the −40 °C MIL-PRF-83282 corners may be centred
