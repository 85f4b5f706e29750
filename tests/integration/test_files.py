"""Output files and caches survive interruption (issue 6, item 4).

Every writer goes through ``analysis/io.py`` (temporary name + rename).  We
check: a source audit that no module writes a file any other way; each
writer interrupted mid-write (KeyboardInterrupt after a partial write, and
after the full write but before the rename) leaves the old file intact and no
temporary file; a real ``ehsa simulate`` run interrupted with SIGINT while it
writes leaves either the old or a complete new file; and a corrupt entry of
the frequency-response cache is detected and recomputed.
"""
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import analysis
import analysis.io as aio
from analysis.io import atomic_write_bytes, atomic_write_json, atomic_write_text

ROOT = Path(analysis.__file__).resolve().parent.parent


def _temps(d):
    return sorted(p.name for p in Path(d).iterdir() if p.name.startswith(".") and p.name.endswith(".tmp"))


# ------------------------------------------------------------------------------------------------
# audit
# ------------------------------------------------------------------------------------------------

WRITE_PATTERNS = [r"open\([^)]*['\"][wax]b?\+?['\"]", r"\.write_text\(", r"\.write_bytes\(", r"(?<!atomic_)savefig\(",
                  r"np\.save\w*\(\s*['\"]", r"json\.dump\(", r"\.to_csv\(\s*['\"]", r"shutil\.copy"]
ALLOWED = {("analysis/io.py", "savefig("), ("analysis/io.py", "os.fdopen"),   # the helpers themselves
           ("bench/timing.py", "/proc/self/clear_refs")}     # a kernel control file, not an output


def test_every_writer_goes_through_the_atomic_helpers():
    offenders = []
    for pkg in ("ehsa", "analysis", "design", "bench", "ehsa_sym"):
        for f in sorted((ROOT / pkg).rglob("*.py")):
            rel = f.relative_to(ROOT).as_posix()
            for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
                code = line.split("#")[0]
                for pat in WRITE_PATTERNS:
                    if re.search(pat, code):
                        prev = "\n".join(f.read_text(encoding="utf-8").splitlines()[max(0, n - 3):n])
                        if not any(rel == a and (b in code or b in prev) for a, b in ALLOWED):
                            offenders.append(f"{rel}:{n}: {line.strip()}")
    assert not offenders, "non-atomic writes:\n" + "\n".join(offenders)


# ------------------------------------------------------------------------------------------------
# interrupted writes, in-process
# ------------------------------------------------------------------------------------------------

def test_interrupted_partial_write_keeps_old_file(tmp_path):
    target = tmp_path / "data.csv"
    atomic_write_text(target, "old,content\n1,2\n")
    payload = b"new" * 100000

    def half_then_ctrl_c(fh):
        fh.write(payload[: len(payload) // 2])
        fh.flush()
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        aio._atomic(target, half_then_ctrl_c)
    assert target.read_text() == "old,content\n1,2\n"
    assert _temps(tmp_path) == []

    def disk_full(fh):
        fh.write(payload[:1000])
        raise OSError(28, "No space left on device")
    with pytest.raises(OSError):
        aio._atomic(target, disk_full)
    assert target.read_text() == "old,content\n1,2\n" and _temps(tmp_path) == []


def _writers(tmp_path):
    """(name, path, function writing a NEW version) for every kind of output the tool writes."""
    from analysis import simulate
    from analysis.envelope import quick_cases, write_report
    from analysis.plots import dashboard

    res = simulate(t_end=2e-3, dt_out=1e-4)
    rep = {"cases": [{**{k: v for k, v in vars(quick_cases()[0]).items()}, "label": "x", "input": "x",
                      "worst": {}, "failures": [], "passed": True, "runtime_s": 0.0}],
           "summary": {"n_cases": 1, "passed": 1, "failed": 0, "all_passed": True, "runtime_s": 0.0,
                       "processes": 1, "case_runtime_s_total": 0.0, "slowest_case": None, "worst": {}},
           "criteria": {"pressure_margin": 0.05, "cavitation_floor_pa": 0.0, "mass_K": 10, "rtol": 1e-6,
                        "atol": 1e-7, "dt_out_s": 2e-5}}
    return [
        ("csv", tmp_path / "timeseries.csv", lambda p: res.to_csv(p)),
        ("png", tmp_path / "dashboard.png", lambda p: dashboard(res, p)),
        ("json", tmp_path / "summary.json", lambda p: atomic_write_json(p, {"new": list(range(1000))})),
        ("md", tmp_path / "envelope.md", lambda p: write_report(rep, p.parent)),
        ("bytes", tmp_path / "blob.bin", lambda p: atomic_write_bytes(p, os.urandom(50000))),
    ]


@pytest.mark.parametrize("where", ["fsync", "replace"])
def test_every_writer_interrupted_before_the_rename_keeps_old_file(tmp_path, monkeypatch, where):
    """Ctrl-C once the new content is in the temporary file (at fsync) or at the rename itself."""
    writers = _writers(tmp_path)
    for name, path, write in writers:
        atomic_write_text(path, f"OLD {name}\n")
    real_fsync, real_replace = os.fsync, os.replace

    def ctrl_c(*a, **k):
        raise KeyboardInterrupt

    for name, path, write in writers:
        monkeypatch.setattr(aio.os, where, ctrl_c)
        try:
            with pytest.raises(KeyboardInterrupt):
                write(path)
        finally:
            monkeypatch.setattr(aio.os, "fsync", real_fsync)
            monkeypatch.setattr(aio.os, "replace", real_replace)
        assert path.read_text() == f"OLD {name}\n", name
        assert _temps(tmp_path) == [], (name, _temps(tmp_path))
    for name, path, write in writers:           # and uninterrupted they replace the old file
        write(path)
        assert path.read_bytes() != f"OLD {name}\n".encode(), name
    assert (tmp_path / "dashboard.png").read_bytes()[:4] == b"\x89PNG"
    assert _temps(tmp_path) == []


def test_new_file_keeps_permissions(tmp_path):
    p = atomic_write_text(tmp_path / "a.txt", "1")
    assert (p.stat().st_mode & 0o777) == (0o666 & ~aio._UMASK)
    os.chmod(p, 0o640)
    atomic_write_text(p, "2")
    assert (p.stat().st_mode & 0o777) == 0o640 and p.read_text() == "2"


# ------------------------------------------------------------------------------------------------
# a real run interrupted while it writes (subprocess, SIGINT)
# ------------------------------------------------------------------------------------------------

def _whole_csv(path):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header[0] == "t" and rows.shape[1] == len(header) and rows.shape[0] == len(lines) - 1


def _whole_png(path):
    data = path.read_bytes()
    return data[:8] == b"\x89PNG\r\n\x1a\n" and data[-8:-4] == b"IEND"


def test_simulate_interrupted_while_writing(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "timeseries.csv").write_text("OLD")          # old outputs of an earlier run
    (out / "dashboard.png").write_text("OLD")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "ehsa", "simulate", "--t-end", "0.1", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None and not _temps(out):
            time.sleep(0.0005)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)              # Ctrl-C as the first temporary file appears
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode in (0, 130), stderr
    assert "Traceback" not in stderr
    if proc.returncode == 130:
        assert stderr.strip().splitlines()[-1] == "ehsa: interrupted"
    for name, whole in (("timeseries.csv", _whole_csv), ("dashboard.png", _whole_png)):
        p = out / name
        assert p.read_text(errors="replace") == "OLD" or whole(p), name
    assert _temps(out) == []


# ------------------------------------------------------------------------------------------------
# frequency-response cache: a corrupt entry is detected and recomputed
# ------------------------------------------------------------------------------------------------

def test_corrupt_cache_entry_is_recomputed(tmp_path, monkeypatch):
    freq = pytest.importorskip("analysis.frequency")
    if not hasattr(freq, "run_campaign") or not hasattr(freq, "cache_load"):
        pytest.skip("no frequency-response cache")
    calls = []

    def fake_point(f, *a, **k):
        calls.append(float(f))
        return {"f_hz": float(f), "ok": True, "gain": 1.0 / (1.0 + f), "phase_deg": -float(f)}
    monkeypatch.setattr(freq, "response_point", fake_point)
    cases = [freq.Case()]
    freqs = [1.0, 10.0, 100.0, 300.0, 1000.0]
    # one task per point (continuation chains are taken from the cache only whole: tests/unit/test_sweep_fast.py)
    run = lambda: freq.run_campaign(cases, freqs, workers=1, cache_dir=tmp_path, progress=False, continuation=False)
    first = run()
    assert sorted(calls) == freqs
    files = sorted((tmp_path / "freq").glob("*.json"))
    assert len(files) == len(freqs)
    calls.clear()
    assert run()[0]["points"] == first[0]["points"] and calls == []        # all from the cache

    by_f = {json.loads(p.read_text())["point"]["f_hz"]: p for p in files}
    raw = by_f[1.0].read_bytes()
    by_f[1.0].write_bytes(raw[: len(raw) // 2])                              # truncated (a crash mid-write)
    d = json.loads(by_f[10.0].read_text())
    d["point"]["gain"] = 123.0                                               # silently altered payload
    by_f[10.0].write_text(json.dumps(d))
    d = json.loads(by_f[300.0].read_text())
    d["key"] = "0" * 64                                                      # entry of another key
    by_f[300.0].write_text(json.dumps(d))
    by_f[1000.0].write_bytes(b"")                                            # empty
    calls.clear()
    again = run()
    assert sorted(calls) == [1.0, 10.0, 300.0, 1000.0]                       # recomputed, not trusted
    assert again[0]["points"] == first[0]["points"]
    calls.clear()
    run()
    assert calls == []                                                       # and rewritten whole
    assert _temps(tmp_path / "freq") == []
