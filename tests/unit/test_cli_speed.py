"""``ehsa simulate`` made fast (issue 14): the same files, by a faster path.

* the vectorised ``%.9g`` CSV formatter (analysis.io.csv_rows_g9) gives Python's own text for every
  float64, including specials, ties, subnormals and the fixed/exponent switch;
* the CLI's CSV is byte-identical to ``SimulationResult.to_csv`` (the old formatting path) of the same run;
* the dashboard drawn by the second process is the PNG drawn in-process from the same traces;
* a failing dashboard process makes the command fail with one line, exit 2, and no new or temporary
  file; the parent process imports no matplotlib, scipy or python-control.
"""
from __future__ import annotations

import io
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import analysis.io as aio
from analysis.io import atomic_write_files, csv_g9, csv_rows_g9

ROOT = Path(__file__).resolve().parents[2]


def _python_g9(cols) -> bytes:
    """The reference: Python's "%.9g" of every value, row by row."""
    return "".join(",".join("%.9g" % x for x in row) + "\n" for row in np.asarray(cols, float).tolist()).encode()


# ------------------------------------------------------------------------------------------------
# the formatter
# ------------------------------------------------------------------------------------------------

def test_g9_hand_values():
    vals = [0.0, -0.0, 1.0, -1.5, 10.0, 100000000.0, 1e9, 123456789.0, 1234567890.0, 0.0001, 1e-5,
            9.999999995e-5, 999999999.5, 1e21, -2.5e-300, 5e-324, float("nan"), float("inf"), -float("inf")]
    got = csv_rows_g9(np.array(vals)[:, None]).decode().split("\n")[:-1]
    assert got == ["0", "-0", "1", "-1.5", "10", "100000000", "1e+09", "123456789", "1.23456789e+09", "0.0001",
                   "1e-05", "0.0001", "1e+09", "1e+21", "-2.5e-300", "4.94065646e-324", "nan", "inf", "-inf"]


def test_g9_random_bit_patterns_match_python():
    """Every exponent, sign, subnormals, nan and inf: random 64-bit patterns read as float64."""
    rng = np.random.default_rng(14)
    bits = rng.integers(0, 2 ** 63, size=(20_000, 7), dtype=np.int64)
    bits ^= rng.integers(0, 2, size=bits.shape, dtype=np.int64) << 63
    x = bits.view(np.float64)
    assert csv_rows_g9(x) == _python_g9(x)


def test_g9_rounding_edges_match_python():
    """Powers of ten and their neighbours, values a hair either side of a 9th-digit tie, exact ties
    (round half to even), decimal-rounded and integer values: where a 1-ulp error would show."""
    rng = np.random.default_rng(5)
    v = []
    for k in range(-300, 300):
        p = float(f"1e{k}")
        v += [p, np.nextafter(p, 0), np.nextafter(p, np.inf), p * (1 - 5e-10), p * (1 - 4.9999e-10), p * (1 - 5.0001e-10)]
    v += [1234567885.0, 1234567895.0, 0.5, 2.5, 1.00000000500000000, 123456788.5, 123456789.5]
    v += list(np.round(rng.uniform(-1e3, 1e3, 6000), 4)) + list(rng.integers(-10 ** 12, 10 ** 12, 6000).astype(float))
    x = np.array(v[: len(v) // 6 * 6]).reshape(-1, 6)
    assert csv_rows_g9(x) == _python_g9(x)
    assert csv_rows_g9(x, block_rows=7) == _python_g9(x)        # block boundaries inside the array


def test_g9_shapes_and_errors():
    assert csv_rows_g9(np.zeros((0, 3))) == b""
    assert csv_rows_g9([[1.0, 2.0], [3.0, 4.0]]) == b"1,2\n3,4\n"
    with pytest.raises(ValueError, match="cols has 1 dimensions"):
        csv_rows_g9(np.zeros(3))
    with pytest.raises(ValueError, match="names has 2 entries and columns 1"):
        csv_g9(["t", "x"], [np.zeros(3)])


# ------------------------------------------------------------------------------------------------
# the CLI's files against the old path
# ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_run():
    from analysis import Step, simulate
    return simulate(Step(1.5e-3), t_end=0.02, dt_out=1e-4)


def test_csv_identical_to_to_csv(small_run, tmp_path):
    """csv_g9 of a fixed small run = SimulationResult.to_csv (the str.format path) of it, byte for byte."""
    res = small_run
    res.to_csv(tmp_path / "old.csv")
    new = csv_g9(["t"] + res.names, [res.t] + [res[n] for n in res.names])
    old = (tmp_path / "old.csv").read_bytes()
    assert new == old
    assert old.count(b"\n") == 1 + res.t.size and old.splitlines()[0].split(b",")[:2] == [b"t", res.names[0].encode()]


def test_cli_files_match_the_in_process_path(small_run, tmp_path, capsys):
    """`ehsa simulate --t-end 0.02`: its CSV is to_csv of the same run; its PNG is the in-process dashboard."""
    from analysis.plots import dashboard_png, dashboard_traces
    from ehsa.cli import main
    out = tmp_path / "run"
    assert main(["simulate", "--t-end", "0.02", "--out", str(out)]) == 0
    small_run.to_csv(tmp_path / "old.csv")
    from ehsa.cli.simulate import csv_column_name
    head, _, body = (out / "timeseries.csv").read_bytes().partition(b"\n")
    old_head, _, old_body = (tmp_path / "old.csv").read_bytes().partition(b"\n")
    assert body == old_body                     # the same numbers; the CLI's header names carry the SI units
    assert head.decode().split(",") == [csv_column_name(n) for n in old_head.decode().split(",")]
    title = "step, MIL-PRF-83282, 20 °C, Ps 17 MPa"
    assert (out / "dashboard.png").read_bytes() == dashboard_png(dashboard_traces(small_run), title)
    assert sorted(p.name for p in out.iterdir()) == ["dashboard.png", "timeseries.csv"]
    assert "wrote" in capsys.readouterr().err


def test_serve_dashboard_protocol(small_run):
    from analysis.plots import dashboard_png, dashboard_traces, serve_dashboard
    tr = dashboard_traces(small_run)
    assert len(tr) == 8 and all(len(t) == len(y) for panel in tr for t, y in panel)
    out = io.BytesIO()
    assert serve_dashboard(io.BytesIO(pickle.dumps({"traces": tr, "title": "T"})), out) == 0
    kind, png = pickle.loads(out.getvalue())
    assert kind == "ok" and png == dashboard_png(tr, "T") and png[:8] == b"\x89PNG\r\n\x1a\n"
    out = io.BytesIO()
    assert serve_dashboard(io.BytesIO(b""), out) == 0 and out.getvalue() == b""     # nothing asked
    out = io.BytesIO()
    assert serve_dashboard(io.BytesIO(pickle.dumps({"traces": tr[:3]})), out) == 1
    kind, msg = pickle.loads(out.getvalue())
    assert kind == "error" and "traces has 3 panels" in msg


# ------------------------------------------------------------------------------------------------
# failures: one line, exit 2, no files
# ------------------------------------------------------------------------------------------------

def _leftovers(d):
    return sorted(p.name for p in Path(d).iterdir())


@pytest.mark.parametrize("how", ["process dies", "drawing fails"])
def test_dashboard_failure_exits_2_and_writes_nothing(tmp_path, monkeypatch, capsys, how):
    import ehsa.cli.simulate as S
    from ehsa.cli import main
    if how == "process dies":
        monkeypatch.setattr(S, "_DASHBOARD_CODE", "import sys\nsys.stderr.write('Traceback\\nOSError: no display\\n')\n"
                                                  "sys.exit(3)\n")
    else:                 # the real process, handed traces it cannot draw
        real = S.DashboardProcess.request
        monkeypatch.setattr(S.DashboardProcess, "request", lambda self, traces, title: real(self, traces[:2], title))
    out = tmp_path / "run"
    out.mkdir()
    (out / "timeseries.csv").write_text("OLD")            # an earlier run's files stay as they were
    assert main(["simulate", "--t-end", "0.01", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ehsa: error: the dashboard could not be drawn: ")
    assert err[0].endswith("OSError: no display" if how == "process dies" else "traces has 2 panels; the dashboard has 8")
    assert _leftovers(out) == ["timeseries.csv"] and (out / "timeseries.csv").read_text() == "OLD"
    assert S._STARTED is None


def test_bad_arguments_end_the_started_process(tmp_path, capsys):
    import ehsa.cli.simulate as S
    from ehsa.cli import main
    started = []
    real = S.start_dashboard_process

    def spy():
        started.append(real())
        return started[-1]
    S.start_dashboard_process = spy
    try:
        assert main(["simulate", "--fluid", "oil", "--out", str(tmp_path / "x")]) == 2
    finally:
        S.start_dashboard_process = real
    assert len(started) == 1 and started[0].proc is None          # closed: killed and reaped
    assert S._STARTED is None and not (tmp_path / "x").exists()
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_atomic_write_files_all_or_nothing(tmp_path, monkeypatch):
    a, b = tmp_path / "a.csv", tmp_path / "b.png"
    a.write_bytes(b"old a")
    calls = []
    real_fsync = os.fsync

    def fsync_fails_second(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_fsync(fd)
    monkeypatch.setattr(aio.os, "fsync", fsync_fails_second)
    with pytest.raises(OSError):
        atomic_write_files({a: b"new a", b: b"new b"})
    monkeypatch.undo()
    assert _leftovers(tmp_path) == ["a.csv"] and a.read_bytes() == b"old a"
    os.chmod(a, 0o640)
    assert atomic_write_files({a: b"new a", b: b"new b"}) == [a, b]
    assert a.read_bytes() == b"new a" and b.read_bytes() == b"new b" and _leftovers(tmp_path) == ["a.csv", "b.png"]
    assert (a.stat().st_mode & 0o777) == 0o640                  # the replaced file's permissions kept


def test_cli_process_imports_no_plotting_or_scipy(tmp_path):
    """The parent of `ehsa simulate` imports neither matplotlib (the dashboard process does) nor scipy/control."""
    code = ("import sys\nfrom ehsa.cli import main\n"
            f"rc = main(['simulate', '--t-end', '0.01', '--out', {str(tmp_path)!r}])\n"
            "print(rc, sorted({m.split('.')[0] for m in sys.modules} & {'matplotlib', 'scipy', 'control', 'pandas'}))\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[-2] == "0 []", r.stdout
    assert (tmp_path / "dashboard.png").read_bytes()[:4] == b"\x89PNG"


def test_dashboard_shows_every_panel_line_and_peak(small_run):
    """The eight panels of the thesis dashboard: labels, legends, one line per signal reaching its peaks,
    one time axis (equal limits; the upper panels' time grid at the bottom panels' tick times)."""
    from analysis.plots import DASHBOARD_PANELS, _DashboardFigure, dashboard_traces
    f = _DashboardFigure()
    f.png(dashboard_traces(small_run), "T")
    assert [a.get_ylabel() for a in f.axes] == [p[0] for p in DASHBOARD_PANELS]
    assert [a.get_xlabel() for a in f.axes[6:]] == ["time [ms]"] * 2
    for axx, (_, lines) in zip(f.axes, DASHBOARD_PANELS):
        assert len(axx.get_lines()) == len(lines)
        for ln, (name, scale, _, label) in zip(axx.get_lines(), lines):
            y = small_run[name] * scale
            assert ln.get_ydata().max() == y.max() and ln.get_ydata().min() == y.min(), name
        leg = axx.get_legend()
        want = [lab for *_, lab in lines if lab]
        assert (leg is None and not want) or [t.get_text() for t in leg.get_texts()] == want
    lims = {a.get_xlim() for a in f.axes}
    assert len(lims) == 1 and lims.pop()[1] >= 20.0          # 0.02 s run, in ms
    ticks = [x for x in f.axes[7].get_xticks() if f.axes[7].get_xlim()[0] <= x <= f.axes[7].get_xlim()[1]]
    assert len(ticks) >= 3
    for axx in f.axes[:6]:
        (coll,) = axx.collections
        assert [seg[0][0] for seg in coll.get_segments()] == ticks
    assert f.fig.texts[0].get_text() == "T"
