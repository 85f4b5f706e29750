"""Fixes from the second new-user review (session 6), the parts that need no simulation: Markdown cells with a
pipe, a reason line for every FAIL, --strict said in the headline, steady-state checks over a settled window
(a limit cycle fails them), a sine check that needs a periodic response, notes worded from the springs in use,
strict JSON and the CLI's edge units."""
from __future__ import annotations

import contextlib
import io
import json
import math
import re

import numpy as np
import pytest

from analysis import validation as V
from analysis.report import headline, reason, write_validation_report
from ehsa.cli import main
from ehsa_sym import ParameterSet


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _one_line_error(rc, err, *needles):
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ehsa: error:"), err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def _cells(row):
    """The cells of a GFM table row: split on pipes that are not escaped."""
    return [c.strip() for c in re.split(r"(?<!\\)\|", row.strip())[1:-1]]


def _pipe_checks():
    return [V.Check("pipe_ok", "a figure with |x| in its text", 0.0, 1.0, "µm", "|e| ≤ 7.5 µm", True),
            V.Check("pipe_fail", "monotone, |x(1 s)| small", 0.0, 9.0, "µm", "monotone, |x(1 s)| < 15 %", False)]


# ------------------------------------------------------------------------------------------------ finding 2
def test_report_md_table_rows_keep_seven_cells_when_a_cell_holds_a_pipe(tmp_path):
    write_validation_report([V.ScenarioResult("fake", "Fake", _pipe_checks())], tmp_path)
    md = (tmp_path / "report.md").read_text()
    rows = [ln for ln in md.splitlines() if ln.startswith("| `pipe_")]
    assert len(rows) == 2
    for row in rows:
        cells = _cells(row)
        assert len(cells) == 7, cells
    assert _cells(rows[1])[6] == "**FAIL**" and _cells(rows[0])[6] == "pass"
    assert _cells(rows[1])[5] == r"monotone, \|x(1 s)\| < 15 %"


# ----------------------------------------------------------------------------------------------- finding 20
def test_every_fail_has_a_reason_line_in_the_report_and_on_stdout(tmp_path, monkeypatch):
    checks = _pipe_checks()            # the failing one has no note
    assert reason(checks[1]).startswith("model 9 µm against the thesis's 0: outside monotone")
    assert reason(checks[0]) == ""     # a pass without a note needs none
    monkeypatch.setitem(V.SCENARIOS, "fake", lambda out=None, params=None: V.ScenarioResult("fake", "Fake", checks))
    rc, out, err = _run(["validate", "--only", "fake", "--out", str(tmp_path)])
    assert rc == 1
    lines = out.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("FAIL   pipe_fail"))
    assert lines[k + 1].strip().startswith("reason: model 9 µm")
    md = (tmp_path / "report.md").read_text()
    assert "- `pipe_fail` (FAIL): model 9 µm against the thesis's 0" in md
    assert "(FAIL): model 9 µm" in (tmp_path / "report.html").read_text().replace("</code>", "")


# ----------------------------------------------------------------------------------------------- finding 14
def test_strict_headline_says_the_contradiction_counts_as_a_failure(tmp_path, monkeypatch):
    contra = V.Contradiction("8 mA ↔ 0.12 mm", "Fig. 63 caption", "10 mA ↔ 0.104 mm", "§3.1.2")
    checks = [V.Check("ok", "fine", 1.0, 1.0, "mm", "±1 %", True),
              V.Check("contra", "contradicted", 0.12, 0.083, "mm", "±5 %", False, "n", contradiction=contra)]
    assert headline(checks) == "1 of 1 consistent checks pass; 1 contradiction in the thesis"
    assert headline(checks, strict=True) == ("1 of 1 consistent checks pass; 1 contradiction in the thesis "
                                             "(it counts as a failure: --strict)")
    monkeypatch.setitem(V.SCENARIOS, "fake", lambda out=None, params=None: V.ScenarioResult("fake", "Fake", checks))
    rc, _, err = _run(["validate", "--only", "fake", "--out", str(tmp_path), "--strict"])
    assert rc == 1 and "it counts as a failure: --strict" in err
    assert "it counts as a failure: --strict" in (tmp_path / "report.md").read_text()
    rc, _, err = _run(["validate", "--only", "fake", "--out", str(tmp_path)])
    assert rc == 0 and "--strict" not in err


# ------------------------------------------------------------------------------------------------ finding 5
def test_settled_error_is_the_worst_over_the_window_not_the_last_sample():
    t = np.linspace(0.0, 1.0, 100001)
    x_set = np.full_like(t, 1.5e-3)
    # a 50 µm limit cycle about the set point whose last sample happens to be on the set point
    x = x_set + 50e-6 * np.sin(2 * math.pi * 1000 * t)
    assert abs(x[-1] - x_set[-1]) < 1e-9
    e, pp = V.settled_error(t, x, x_set, 0.8)
    assert abs(e) == pytest.approx(50e-6, rel=1e-3)
    assert pp == pytest.approx(100e-6, rel=1e-3)
    # a creep: the worst error is at the start of the window, with its sign
    x2 = x_set - 10e-6 * np.exp(-t)
    e2, pp2 = V.settled_error(t, x2, x_set, 0.8)
    assert e2 == pytest.approx(-10e-6 * math.exp(-0.8), rel=1e-3)
    assert pp2 == pytest.approx(10e-6 * (math.exp(-0.8) - math.exp(-1.0)), rel=1e-3)


def test_period_mismatch_tells_a_forced_response_from_a_limit_cycle():
    t = np.arange(0.0, 1.0, 1e-5)
    forced = 0.45e-3 * np.sin(2 * math.pi * 50 * t - 0.5) + 20e-6 * np.sin(2 * math.pi * 150 * t)   # harmonics
    assert V.period_mismatch(t, forced, 50.0, 0.5) < 1e-9
    own = forced + 10e-6 * np.sin(2 * math.pi * 37 * t)      # an oscillation at a frequency of its own
    mism = V.period_mismatch(t, own, 50.0, 0.5)
    assert mism > 2 * V.PERIODIC_TOL * 0.5e-3        # 10 µm at 37 Hz: |2 sin(π·37/50)|·10 µm ≈ 14 µm
    assert mism == pytest.approx(2 * abs(math.sin(math.pi * 37 / 50)) * 10e-6, rel=0.02)


# ------------------------------------------------------------------------------------------------ finding 6
@pytest.mark.parametrize("springs", ["caged", "opposed"])
def test_notes_are_worded_from_the_springs_in_use(springs, monkeypatch):
    pc = V.THESIS.apply(ParameterSet())
    area = 7.9e-5
    note = V.spring_hold_note(pc, 1.5e-3, springs, area)
    f = 100.0 + 1e4 * 1.5e-3 if springs == "caged" else 2 * 1e4 * 1.5e-3     # F0 + K·x, or 2K·x (§2.4)
    assert note.startswith(f"the {springs} springs need")
    m = re.search(r"≈ (\d+) N at 1.5 mm: a ([\d.]+) MPa hold", note)
    assert m, note
    assert float(m.group(1)) == pytest.approx(f, abs=1.0)              # the caged contact is smoothed: 114.8 N
    assert float(m.group(2)) == pytest.approx(f / area / 1e6, rel=0.01)
    monkeypatch.setitem(V.MODEL_OPTIONS, "springs", springs)
    scas = V._scas_off_note(pc, 16.7, 0.18e-3, True)
    assert scas.startswith("x(1 s) = 0.18 mm")
    assert ("cage clearance" in scas) == (springs == "caged")
    assert ("opposed springs" in scas) == (springs == "opposed")


# ------------------------------------------------------------------------------------------------ finding 3
def test_cli_json_is_strict_undefined_numbers_are_null():
    from ehsa.cli.jsonout import dumps
    text = dumps({"a": float("nan"), "b": [np.float64("inf"), -math.inf, 1.5], "c": np.array([1.0, np.nan]),
                  "d": (np.int64(3), np.bool_(True)), 4: None})
    assert json.loads(text) == {"a": None, "b": [None, None, 1.5], "c": [1.0, None], "d": [3, True], "4": None}
    assert "NaN" not in text and "Infinity" not in text


def test_validate_console_shows_an_undefined_figure_as_a_dash():
    from ehsa.cli.validate import _model_text
    assert _model_text(V.Check("s", "settling", None, None, "ms", "reported", False)) == "—"
    assert _model_text(V.Check("s", "settling", None, 17.32, "ms", "reported", True)) == "17.32 ms"
