"""`ehsa size` with the moving-point sliding rows (issue 11 follow-up): the outputs name the linearisation point
of the sliding margins, and the JSON, the report and the printed table agree with the verification's rows."""
import json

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
