"""Integration tests of the envelope margin report (analysis.margin_envelope, `ehsa report margins`):
its rows are the linearisations they claim to be, the worst case is the worst row, the sliding regime is
the conservative one, and the files and the CLI behave."""
import json
import subprocess
import sys

import pytest

from analysis import margin_envelope as me
from analysis.linearise import closed_loop, open_loop, operating_point
from analysis.margins import analyse


@pytest.fixture(scope="module")
def quick_report():
    return me.margin_envelope(me.quick_corners(), regimes=("rest", "sliding"))


def test_nominal_rows_are_the_direct_linearisations(quick_report):
    nom = {r["regime"]: r for r in quick_report["nominal"]}
    assert set(nom) == {"rest", "sliding"}
    cond = me.Corner(**me.NOMINAL).conditions()
    from analysis.sliding_check import SlidingRamp, moving_point_loops, reference_run
    ramp = SlidingRamp()
    cl_mov, ol_mov = moving_point_loops(reference_run(cond, None, ramp),
                                        ramp.t_skip + 0.5 * (ramp.duration - ramp.t_skip))
    opts = {}
    for regime in ("rest", "sliding"):
        if regime == "rest":
            m_ol = analyse(open_loop(op=operating_point(cond, None, drive="open", model_options=opts)))
            m_cl = analyse(closed_loop(op=operating_point(cond, None, drive="closed", model_options=opts)), loop=False)
        else:   # the sliding rod's state on the check's 50 mm/s ramp (the validated moving point)
            m_ol, m_cl = analyse(ol_mov), analyse(cl_mov, loop=False)
        r = nom[regime]
        assert r["phase_margin_deg"] == pytest.approx(m_ol.phase_margin_deg, rel=1e-9)
        assert r["gain_margin_db"] == pytest.approx(m_ol.gain_margin_db, rel=1e-9)
        assert r["bandwidth_hz"] == pytest.approx(m_cl.bandwidth_hz, rel=1e-9)
        assert r["resonance_peak_db"] == pytest.approx(m_cl.resonance_peak_db, rel=1e-9)
    # the rest figures documented in docs/linearisation.md (GM 6.0 dB, PM 56.6°)
    assert nom["rest"]["gain_margin_db"] == pytest.approx(6.0, abs=0.05)
    assert nom["rest"]["phase_margin_deg"] == pytest.approx(56.6, abs=0.1)
    # the moving point's figures of docs/linearisation.md §8 (GM 5.31 dB, PM 48.9°; centred: 5.28 dB, 49.4°)
    assert nom["sliding"]["sliding_point"] == "moving" and nom["sliding"]["sliding_speed_m_per_s"] == 0.05
    assert nom["sliding"]["gain_margin_db"] == pytest.approx(5.31, abs=0.05)
    assert nom["sliding"]["phase_margin_deg"] == pytest.approx(48.9, abs=0.3)
    # at −40 °C the rod cannot slide at 50 mm/s: the centred sliding linearisation, with the reason
    cold = [r for r in quick_report["rows"] if r["regime"] == "sliding" and r["temperature_c"] == -40.0]
    assert cold and all(r["sliding_point"] == "centred" and "more than the rod follows" in r["sliding_note"]
                        for r in cold)
    md = me.to_markdown(quick_report)
    assert "sliding (centred)" in md
    # sliding: no bristle spring/damper on the rod, less damping → smaller margins, a higher peak
    assert nom["sliding"]["phase_margin_deg"] < nom["rest"]["phase_margin_deg"] - 3
    assert nom["sliding"]["gain_margin_db"] < nom["rest"]["gain_margin_db"]
    assert nom["sliding"]["resonance_peak_db"] > nom["rest"]["resonance_peak_db"]


def test_worst_case_is_the_worst_row_and_targets_follow(quick_report):
    rows = quick_report["rows"]
    assert quick_report["n_evaluations"] == 18 and quick_report["n_failed"] == 0
    pm = min(r["phase_margin_deg"] for r in rows)
    assert quick_report["worst"]["phase_margin_deg"]["value"] == pm
    w = quick_report["worst"]["phase_margin_deg"]["where"]
    hit = [r for r in rows if r["phase_margin_deg"] == pm][0]
    assert (w["temperature_c"], w["supply_mpa"], w["return_mpa"], w["regime"]) == \
        (hit["temperature_c"], hit["supply_mpa"], hit["return_mpa"], hit["regime"])
    t = quick_report["targets"]
    assert t["phase_margin_deg"]["pass"] is (pm > me.PM_TARGET_DEG)
    gm = min(r["gain_margin_db"] for r in rows if r["gain_margin_db"] is not None)
    assert t["gain_margin_db"]["worst"] == gm and t["gain_margin_db"]["pass"] is (gm > me.GM_TARGET_DB)
    # the worst of the whole envelope is never better than the nominal
    nominal_pm = min(r["phase_margin_deg"] for r in quick_report["nominal"])
    assert pm <= nominal_pm
    # per-regime worst cases are taken within the regime
    for regime, w in quick_report["worst_by_regime"].items():
        assert w["phase_margin_deg"]["value"] == min(r["phase_margin_deg"] for r in rows if r["regime"] == regime)


def test_files_written_whole(quick_report, tmp_path):
    files = me.write_report(quick_report, tmp_path / "rep")
    names = {f.name for f in files}
    assert {"margins_envelope.md", "margins_envelope.html", "margins_envelope.json",
            "margins_vs_temperature.png"} <= names
    md = (tmp_path / "rep" / "margins_envelope.md").read_text()
    assert "Targets of §3.2 at the worst case" in md and md.count("| MIL-PRF-83282") >= 18
    html = (tmp_path / "rep" / "margins_envelope.html").read_text()
    assert html.count("data:image/png;base64,") == 1 and "<table>" in html
    d = json.loads((tmp_path / "rep" / "margins_envelope.json").read_text())
    assert d["worst"]["phase_margin_deg"]["value"] == pytest.approx(quick_report["worst"]["phase_margin_deg"]["value"])
    assert not list((tmp_path / "rep").glob(".*.tmp"))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "ehsa", *args], capture_output=True, text=True, timeout=300)


def test_cli_json_and_bad_input(tmp_path):
    r = _cli("report", "margins", "--fluids", "83282", "--temperatures", "20", "--pressures", "17",
             "--return-pressures", "0.3", "--regimes", "rest,sliding", "--workers", "1",
             "--out", str(tmp_path / "r"), "--json")
    assert r.returncode == 1, r.stderr          # the nominal sliding PM (48.9°) misses the 60° target: exit 1
    assert len(r.stderr.strip().splitlines()) <= 2 and "Traceback" not in r.stderr
    d = json.loads(r.stdout)
    assert d["n_corners"] == 1 and d["n_evaluations"] == 2
    assert d["targets"]["phase_margin_deg"]["where"]["regime"] == "sliding"
    assert (tmp_path / "r" / "margins_envelope.html").exists()
    for bad in (["--regimes", "rest,fast"], ["--fluids", "MIL-X"], ["--temperatures", "-60"],
                ["--return-pressures", "18", "--pressures", "17"], ["--amplitudes", "0"],
                ["--params", str(tmp_path / "missing.json")]):
        r = _cli("report", "margins", *bad, "--out", str(tmp_path / "x"))
        assert r.returncode == 2, (bad, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, (bad, r.stderr)
    assert not (tmp_path / "x").exists()


def test_describing_rows_are_the_describing_margins():
    from analysis.describing import describing_margins
    c = me.Corner(**me.NOMINAL)
    rep = me.margin_envelope([c], regimes=("describing",), amplitudes_v=(0.2, 5.0))
    rows = {r["amplitude_v"]: r for r in rep["rows"]}
    direct = describing_margins(0.2, conditions=c.conditions())
    assert rows[0.2]["gain_margin_db"] == pytest.approx(direct["gain_margin_db"], rel=1e-9)
    assert rows[0.2]["phase_margin_deg"] == pytest.approx(direct["phase_margin_deg"], rel=1e-9)
    assert rows[0.2]["df_converged"] is True
    # the measured agreement of docs/linearisation.md §8 (DF vs nonlinear sweep at 0.2 V: GM 8.38 / 8.43 dB)
    assert rows[0.2]["gain_margin_db"] == pytest.approx(8.4, abs=0.1)
    # thesis §3.2.2: the bandwidth falls as the set amplitude rises
    assert rows[5.0]["bandwidth_hz"] < rows[0.2]["bandwidth_hz"] / 5
    tr = me.envelope_trends(rep)["set amplitude (describing)"]
    assert tr["status"] == "confirmed" and tr["values"] == [0.2, 5.0]
