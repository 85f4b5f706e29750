"""CLI behaviour found by a new user's review (session 4): files readable by a CSV reader, output paths checked
before any computation, operating conditions not silently dropped from --params, options that would be ignored
refused, files of different regimes kept apart."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from ehsa.cli import main
from ehsa.cli.bode import _write_csv, output_stem
from ehsa_sym.parameters import ParameterSet


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _assert_one_line_error(rc, err, *needles):
    assert rc == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ehsa: error:"), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_bode_csv_label_with_a_comma_keeps_six_fields(tmp_path):
    f = np.array([1.0, 10.0])
    G = np.array([1.0 + 0.5j, 0.1 - 0.2j])
    path = tmp_path / "b.csv"
    _write_csv(path, [{"f": f, "G": G, "label": "describing function, 5 V"}, {"f": f, "G": G, "label": "linearised"}])
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["curve", "f_hz", "magnitude_db", "phase_deg", "re", "im"]
    assert all(len(r) == 6 for r in rows)
    assert rows[1][0] == "describing function, 5 V"
    assert float(rows[1][1]) == 1.0
    assert float(rows[1][2]) == pytest.approx(20 * np.log10(abs(G[0])), rel=1e-8)
    assert float(rows[2][5]) == pytest.approx(-0.2)


def test_regimes_write_files_of_their_own():
    stems = {output_stem("open"), output_stem("open", "sliding"), output_stem("open", "describing", 5.0),
             output_stem("open", "describing", 0.2)}
    assert len(stems) == 4
    assert output_stem("closed") == "bode_closed"               # the rest regime keeps its documented name
    assert output_stem("open", "describing", 0.2) == "bode_open_describing_0p2V"


def test_bode_sliding_csv_is_read_back_by_a_csv_reader(tmp_path, capsys):
    rc, out, err = _run(["bode", "--loop", "open", "--regime", "sliding", "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    path = tmp_path / "bode_open_sliding.csv"
    rows = list(csv.reader(path.open()))
    assert len(rows) > 100 and all(len(r) == 6 for r in rows)
    assert {r[0] for r in rows[1:]} == {"linearised, sliding"}
    assert "regime sliding" in out.splitlines()[0]
    assert not (tmp_path / "bode_open.csv").exists()


@pytest.mark.parametrize("make", ["file", "file_parent"])
def test_an_output_path_that_cannot_be_a_directory_is_refused_before_any_work(tmp_path, capsys, make):
    f = tmp_path / "afile"
    f.write_text("keep me")
    out = f if make == "file" else f / "sub"
    rc, _, err = _run(["report", "margins", "--quick", "--out", str(out)], capsys)
    _assert_one_line_error(rc, err, "--out", "not a directory")
    assert f.read_text() == "keep me"


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs Linux /proc")
def test_an_output_path_where_nothing_can_be_created_exits_2(capsys):
    rc, _, err = _run(["bode", "--out", "/proc/ehsa-nope", "--json"], capsys)
    _assert_one_line_error(rc, err, "--out /proc/ehsa-nope", "cannot write")


def test_export_fmu_refuses_a_directory_as_its_file(tmp_path, capsys):
    rc, _, err = _run(["export", "fmu", "--out", str(tmp_path)], capsys)
    _assert_one_line_error(rc, err, "is a directory")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("key,value,option,envelope_option", [
    ("T", 233.15, "--temperature", "--temperatures"), ("p_s", 2e7, "--supply-pressure", "--pressures"),
    ("p_r", 0.7e6, "--return-pressure", "--return-pressures")])
def test_operating_conditions_in_a_params_file_are_refused_not_dropped(tmp_path, capsys, key, value, option,
                                                                       envelope_option):
    pf = tmp_path / "p.json"
    pf.write_text(json.dumps({key: value}))
    rc, _, err = _run(["bode", "--params", str(pf), "--out", str(tmp_path / "o")], capsys)
    _assert_one_line_error(rc, err, key, option)
    assert not (tmp_path / "o").exists()
    rc, _, err = _run(["report", "margins", "--quick", "--params", str(pf), "--out", str(tmp_path / "o")], capsys)
    _assert_one_line_error(rc, err, key, envelope_option)


def test_a_design_params_file_without_conditions_still_works(tmp_path, capsys):
    pf = tmp_path / "p.json"
    pf.write_text(json.dumps({"K_p": 20.0}))
    rc, out, err = _run(["bode", "--loop", "open", "--params", str(pf), "--out", str(tmp_path), "--json"], capsys)
    assert rc == 0, err
    assert json.loads(out)["gain_margin_db"] is not None


@pytest.mark.parametrize("argv,needle", [
    (["--quick", "--temperatures", "20"], "--temperatures with --quick"),
    (["--quick", "--fluids", "MIL-PRF-5606"], "--fluids with --quick"),
    (["--regimes", "rest", "--amplitudes", "0.2"], "--amplitudes is only meaningful"),
])
def test_report_margins_refuses_options_it_would_ignore(tmp_path, capsys, argv, needle):
    rc, _, err = _run(["report", "margins", *argv, "--out", str(tmp_path / "o")], capsys)
    _assert_one_line_error(rc, err, needle)
    assert not (tmp_path / "o").exists()


def test_bode_sliding_refuses_a_sine_sweep_overlay(tmp_path, capsys):
    rc, _, err = _run(["bode", "--regime", "sliding", "--method", "both", "--out", str(tmp_path)], capsys)
    _assert_one_line_error(rc, err, "--regime sliding", "analysis.sliding_check")


@pytest.mark.parametrize("value", [True, False, "2"])
def test_a_boolean_or_quoted_parameter_value_is_not_a_number(value):
    with pytest.raises(ValueError, match="k_amp.*not a number"):
        ParameterSet({"k_amp": value})


def test_a_dimensionless_range_is_printed_without_a_dash():
    with pytest.raises(ValueError) as exc:
        ParameterSet({"k_amp": -5})
    assert str(exc.value) == "parameter 'k_amp' = -5 is outside the valid range [0.1, 2]"


def test_a_pipe_two_velocity_coefficient_below_its_discharge_coefficient_names_the_parameter_given():
    # found by the property test: the message named only Cd_jet_dev2, which the user had not set
    with pytest.raises(ValueError) as exc:
        ParameterSet({"Cv_jet_dev2": -0.25})
    msg = str(exc.value)
    assert "'Cv_jet_dev2' = -0.25" in msg and "Cd_jet_dev2" in msg
    lim = float(msg.rsplit("≥ ", 1)[1])
    ParameterSet({"Cv_jet_dev2": lim + 1e-9})                   # the stated limit is the real one
    with pytest.raises(ValueError):
        ParameterSet({"Cv_jet_dev2": lim - 1e-3})


def test_supply_pressure_trend_reason_names_where_it_is_taken():
    # the quick corner set: 17 and 20 MPa only at −40 / 135 °C, at 20 °C the nominal 17 MPa alone
    from analysis import margin_envelope as me
    rows = []
    for t_c, p_s, bw in ((-40.0, 17.0, 5.0), (-40.0, 20.0, 6.0), (20.0, 17.0, 30.0), (135.0, 17.0, 40.0),
                         (135.0, 20.0, 44.0)):
        rows.append({"regime": "rest", "fluid": me.NOMINAL["fluid"], "return_mpa": me.NOMINAL["return_mpa"],
                     "temperature_c": t_c, "supply_mpa": p_s, "bandwidth_hz": bw})
    tr = me.envelope_trends({"rows": rows})
    assert tr["temperature (rest)"]["status"] == "confirmed"
    sp = tr["supply pressure (rest)"]
    assert sp["status"] == "not checked"
    assert "at 20 °C" in sp["reason"] and "1 case " in sp["reason"], sp["reason"]
    # with a second supply pressure at 20 °C it is checked
    rows.append(dict(rows[2], supply_mpa=20.0, bandwidth_hz=33.0))
    assert me.envelope_trends({"rows": rows})["supply pressure (rest)"]["status"] == "confirmed"


def test_validate_prints_a_dash_for_reported_figures_and_mm_for_the_jet_pipe(tmp_path, capsys):
    rc, out, _ = _run(["validate", "--only", "jet_pipe", "--out", str(tmp_path)], capsys)
    assert rc in (0, 1)
    assert "None" not in out
    row = [ln for ln in out.splitlines() if "xjp_step_1V" in ln][0]
    assert row.rstrip().endswith(" mm") and "0.0104" in row, row
