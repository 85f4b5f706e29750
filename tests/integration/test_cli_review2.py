"""CLI fixes from the second new-user review (session 6) that need the model: short runs (t_end ≤ 0.3 s) and
one-scenario validations, so the default tier stays fast."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from analysis import validation as V
from analysis.signals import Sine, Step, Table
from analysis.simulation import simulate
from ehsa.cli import main
from ehsa_sym import ParameterSet


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _one_line_error(rc, err, *needles):
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ehsa: error:"), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def _strict_json(text):
    def refuse(c):
        raise AssertionError(f"non-strict JSON constant {c}")
    return json.loads(text, parse_constant=refuse)


# ------------------------------------------------------------------------------------------- findings 3, 7
def test_simulate_scas_off_prints_strict_json_and_scas_off_figures(tmp_path, capsys):
    rc, out, err = _run(["simulate", "--input", "step", "--amplitude", "1.5", "--scas", "off", "--t-end", "0.3",
                         "--out", str(tmp_path), "--json"], capsys)
    assert rc == 0, err
    d = _strict_json(out)
    assert d["scas"] == "off"
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s", "steady_state_error_m"):
        assert key not in d                       # step figures against a set point SCAS off does not track
    # the solenoids take ≈ 150 ms to shut: the rod first follows the 1.5 mm set point, then recentres
    assert d["peak_position_m"] == pytest.approx(1.5e-3, abs=0.05e-3)
    assert abs(d["final_position_m"]) < 0.15 * 1.5e-3
    assert 0.15 < d["recentring_time_s"] < 0.3


def test_simulate_text_says_scas_off_and_prints_no_step_figures(tmp_path, capsys):
    rc, out, _ = _run(["simulate", "--amplitude", "1.5", "--scas", "off", "--t-end", "0.3", "--out", str(tmp_path)],
                      capsys)
    assert rc == 0
    assert out.splitlines()[0].startswith("SCAS off")
    assert "recentring time" in out and "rise time" not in out and "steady-state error" not in out
    assert "nan" not in out.lower()


def test_simulate_unsettled_step_is_null_in_json_and_a_dash_in_text(tmp_path, capsys):
    # 20 ms is too short for the 2 % band to be reached and left: settling is undefined (was NaN)
    rc, out, err = _run(["simulate", "--amplitude", "1.5", "--t-end", "0.012", "--out", str(tmp_path), "--json"],
                        capsys)
    assert rc == 0, err
    d = _strict_json(out)
    assert d["settling_time_s"] is None
    rc, out, _ = _run(["simulate", "--amplitude", "1.5", "--t-end", "0.012", "--out", str(tmp_path)], capsys)
    assert "settling time (2 %) — (not settled in the run)" in out and "nan" not in out.lower()


# ------------------------------------------------------------------------------------------------ finding 22
def test_simulate_sine_reports_amplitude_ratio_and_lag_not_a_steady_state_error(tmp_path, capsys):
    rc, out, err = _run(["simulate", "--input", "sine", "--amplitude", "0.5", "--frequency", "10", "--t-end",
                         "0.2", "--out", str(tmp_path), "--json"], capsys)
    assert rc == 0, err
    d = _strict_json(out)
    assert "steady_state_error_m" not in d
    # the oracle: a least-squares fit of sin/cos at 10 Hz to the CSV over the second half (one whole period)
    rows = list(csv.DictReader((tmp_path / "timeseries.csv").open()))
    t = np.array([float(r["t_s"]) for r in rows])
    m = t >= 0.1 - 1e-12
    w = 2 * np.pi * 10.0
    basis = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m]), np.ones(m.sum())])
    fit = {k: np.linalg.lstsq(basis, np.array([float(r[k]) for r in rows])[m], rcond=None)[0]
           for k in ("x_m", "x_set_m")}
    ratio = np.hypot(*fit["x_m"][:2]) / np.hypot(*fit["x_set_m"][:2])
    lag = np.degrees(np.arctan2(fit["x_set_m"][1], fit["x_set_m"][0]) - np.arctan2(fit["x_m"][1], fit["x_m"][0]))
    assert d["amplitude_ratio"] == pytest.approx(ratio, rel=1e-3)
    assert d["phase_lag_deg"] == pytest.approx(lag, abs=0.05)
    # 0.5 mm at 10 Hz, far below the loop's bandwidth: the rod follows (a 0.05 mm sine is damped more by the
    # spring cage and the seal: ≈ 0.81 at 20 Hz)
    assert 0.9 < d["amplitude_ratio"] < 1.05 and 0.0 < d["phase_lag_deg"] < 10.0


# ------------------------------------------------------------------------------------------------- finding 8
def test_simulate_refuses_a_set_point_beyond_the_end_stops_before_any_integration(monkeypatch):
    import analysis.simulation as S

    def no_integration(*a, **k):
        raise AssertionError("integrated")
    monkeypatch.setattr(S, "equilibrium", no_integration)
    P = ParameterSet()
    lim = P["k_LeM"] * P["L_la"]                                   # 1.05 · 3.35 mm = 3.5175 mm
    assert lim == pytest.approx(3.5175e-3)
    with pytest.raises(ValueError, match=r"set-point amplitude = 0\.004 m .*\[-0\.0035175, 0\.0035175\] m"):
        simulate(Step(4e-3), t_end=0.01)
    with pytest.raises(ValueError, match=r"set-point offset \+ amplitude = 0\.004 m"):
        simulate(Sine(1e-3, 10.0, offset=3e-3), t_end=0.01)
    with pytest.raises(ValueError, match=r"set-point value = 0\.0036 m"):
        simulate(Table((0.0, 0.1), (0.0, -3.6e-3)), t_end=0.01)
    # the range is that of the parameters in use: a 5 mm half stroke lets 4 mm through to the integration
    with pytest.raises(AssertionError, match="integrated"):
        simulate(Step(4e-3), t_end=0.01, params=P.with_values(L_la=5e-3))


def test_simulate_cli_amplitude_beyond_the_stroke_is_one_line_exit_2_and_no_files(tmp_path, capsys):
    for amp in ("50", "4mm"):
        rc, _, err = _run(["simulate", "--amplitude", amp, "--t-end", "0.05", "--out", str(tmp_path / "o")], capsys)
        _one_line_error(rc, err, "set-point amplitude", "±k_LeM·L_la = ±3.518 mm")
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------------------ finding 10
def test_simulate_negative_t_end_names_t_end(tmp_path, capsys):
    rc, _, err = _run(["simulate", "--t-end", "-1", "--out", str(tmp_path / "o")], capsys)
    _one_line_error(rc, err, "t_end = -1 s", "(0, 1e4]")


# ------------------------------------------------------------------------------------------------ finding 16
def test_simulate_rate_is_mm_per_s_at_the_cli_edge(tmp_path, capsys):
    from ehsa.cli.common import quantity
    q = quantity("velocity")
    assert q("50") == pytest.approx(0.05) and q("50mm/s") == pytest.approx(0.05) and q("0.05m/s") == 0.05
    # a 1 mm ramp at 50 mm/s takes 20 ms: at 15 ms the set point is at 0.75 mm (it was 50 m/s: at 1 mm at once)
    rc, _, err = _run(["simulate", "--input", "ramp", "--amplitude", "1", "--rate", "50", "--t-end", "0.03",
                       "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    rows = list(csv.DictReader((tmp_path / "timeseries.csv").open()))
    t = np.array([float(r["t_s"]) for r in rows])
    xs = np.array([float(r["x_set_m"]) for r in rows])
    assert np.interp(0.015, t, xs) == pytest.approx(0.75e-3, rel=0.02)


# ------------------------------------------------------------------------------------------------ finding 17
def test_timeseries_csv_names_carry_si_units(tmp_path, capsys):
    rc, _, err = _run(["simulate", "--amplitude", "0.5", "--t-end", "0.02", "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    for name in ("t_s", "x_m", "v_m_s", "x_set_m", "v_com_v", "i_sv_a", "torque_nm", "p1_pa", "p2_pa",
                 "q_supply_m3s", "f_spring_n", "x_jp1_m", "V1_m3", "s_va_frac"):
        assert name in header, name
    assert len(set(header)) == len(header)
    rows = list(csv.DictReader((tmp_path / "timeseries.csv").open()))
    assert float(rows[-1]["x_set_m"]) == pytest.approx(0.5e-3)            # SI inside: metres, not mm
    assert 1e6 < float(rows[-1]["p1_pa"]) < 17e6


# ------------------------------------------------------------------------------------------------- finding 4
def test_bode_says_unstable_and_gives_no_bandwidth_for_an_unstable_loop(tmp_path, capsys):
    pf = tmp_path / "kp.json"
    pf.write_text(json.dumps({"K_p": 1000}))
    rc, out, err = _run(["bode", "--params", str(pf), "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    assert "closed loop UNSTABLE   2 poles in the right half-plane" in out
    assert not [ln for ln in out.splitlines() if ln.startswith(("bandwidth (−3 dB)", "resonance peak"))]
    rc, out, _ = _run(["bode", "--params", str(pf), "--out", str(tmp_path), "--json"], capsys)
    d = _strict_json(out)
    assert d["closed_loop_stable"] is False and d["closed_loop_unstable_poles"] == 2
    assert d["bandwidth_hz"] is None and d["resonance_peak_db"] is None
    # the default loop is stable and keeps its figures
    rc, out, _ = _run(["bode", "--out", str(tmp_path)], capsys)
    assert "UNSTABLE" not in out and "bandwidth (−3 dB)      463.1" in out


# ------------------------------------------------------------------------------------------------ finding 11
def test_bode_rest_bandwidth_far_below_the_crossover_says_so(tmp_path, capsys):
    rc, out, err = _run(["bode", "--temperature", "-40", "--return-pressure", "0.7", "--out", str(tmp_path)], capsys)
    assert rc == 0, err
    note = [ln for ln in out.splitlines() if ln.startswith("note: this rest-regime bandwidth")]
    assert len(note) == 1 and "--regime sliding" in note[0] and "pre-sliding" in note[0]
    rc, out, _ = _run(["bode", "--out", str(tmp_path)], capsys)          # 463 Hz above a 211 Hz crossover
    assert "note: this rest-regime" not in out


# --------------------------------------------------------------------------------------------- findings 11–13
def test_report_margins_exit_1_when_a_target_fails_and_plateau_note(tmp_path, capsys):
    rc, out, err = _run(["report", "margins", "--quick", "--regimes", "rest,sliding", "--workers", "1",
                         "--out", str(tmp_path)], capsys)
    assert rc == 1, err                                   # worst PM 39.7° < 60°, GM 4.1 dB < 8 dB (sliding, 135 °C)
    assert "worst PM 39.7° (target > 60°)" in out and ": FAIL" in out
    assert "targets missed: PM, GM (exit 1)" in err
    lines = out.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("  worst bandwidth"))
    assert "rest" in lines[k] and "set by the seal's pre-sliding stiffness" in lines[k + 1]
    assert (tmp_path / "margins_envelope.json").exists()             # written either way


def test_report_margins_help_gives_the_real_points_default(capsys):
    with pytest.raises(SystemExit):
        main(["report", "margins", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default 30; the thesis's npunti is 40)" in text
    with pytest.raises(SystemExit):
        main(["bode", "--help"])
    assert "(default 40, as the thesis's npunti)" in " ".join(capsys.readouterr().out.split())


# ------------------------------------------------------------------------------------------------- finding 5
def test_validation_step_fails_when_the_rod_limit_cycles():
    """K_p = 1000: the closed loop is unstable and the rod limit-cycles (≈ 100 µm peak-to-peak), though its
    last sample lies within 7.5 µm of the set point; the step checks must fail, each with its reason."""
    res = V.step(params=ParameterSet({"K_p": 1000.0}))
    c = {k.id: k for k in res.checks}
    assert abs(c["step_ss_error"].model) > 30.0 and c["step_ss_error"].status == "fail"
    assert "not settled" in c["step_ss_error"].note
    assert c["step_settling_time"].status == "fail" and c["step_settling_time"].model is None
    assert all(k.note for k in res.checks if k.status == "fail")


# ------------------------------------------------------------------------------------------------ finding 21
def test_export_temperature_error_is_in_celsius(tmp_path, capsys):
    from analysis.export import find_compiler
    try:
        find_compiler()
    except Exception:                               # noqa: BLE001 - the check comes after the compiler's
        pytest.skip("no C compiler")
    rc, _, err = _run(["export", "fmu", "--temperature", "-60", "--out", str(tmp_path / "x.fmu")], capsys)
    _one_line_error(rc, err, "-60.00 °C", "[-40.0, 135.0] °C")


# ------------------------------------------------------------------------------------------------ finding 24
def test_sweep_refuses_an_empty_list_item(tmp_path, capsys):
    rc, _, err = _run(["sweep", "--amplitudes", "2,,5", "--out", str(tmp_path / "o")], capsys)
    _one_line_error(rc, err, "--amplitudes", "'2,,5' has an empty item")
