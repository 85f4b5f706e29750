"""The compiled path of simulate() (analysis/compiled.py) against the interpreted one.

Each run is a fresh Python process, so the environment (EHSA_COMPILE, EHSA_CACHE_DIR, PATH) decides
which path it takes; a short 30-ms step keeps the compile (≈ 1–2 s) and the runs cheap.
"""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

PROBE = r"""
import json, sys
import numpy as np
from analysis import simulation as S, compiled as C
from analysis.signals import Step
r = S.simulate(Step(1.5e-3), t_end=0.03, dt_out=1e-4, chunk=0.01)
m = S.get_model(drive="closed", fluid=S.Conditions().fluid)      # the model and integrator simulate() used
F = S._integrator(m, "idas", 100, 0.01, S.DEFAULT_RTOL, S.DEFAULT_ATOL, S._max_step_points(100, 1e-4) * 1e-4)
np.save(sys.argv[1], np.vstack([r.t, r["x"], r["p1"], r["v_err"]]))
print(json.dumps({"how": F.how, "stats": C.stats(), "nsteps": r.stats["nsteps"]}))
"""


def _run(tmp_path, tag, env_extra, path_override=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **env_extra)
    if path_override is not None:
        env["PATH"] = path_override
        env.pop("CC", None)
    out = tmp_path / f"{tag}.npy"
    p = subprocess.run([sys.executable, "-c", PROBE, str(out)], env=env, capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1]), np.load(out)


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
def test_compiled_cached_and_interpreted_paths_give_the_same_run(tmp_path):
    cache = tmp_path / "cache"
    info_c, a_c = _run(tmp_path, "compiled", {"EHSA_CACHE_DIR": str(cache), "EHSA_COMPILE": "1"})
    assert info_c["how"] == "compiled" and info_c["stats"]["compiled"] >= 1
    files = list(cache.glob("*.casadi"))
    assert files, "the compiled integrator was not stored"
    # a second process reloads it, without a compiler on PATH
    info_l, a_l = _run(tmp_path, "loaded", {"EHSA_CACHE_DIR": str(cache), "EHSA_COMPILE": "1"},
                       path_override=str(tmp_path / "nobin"))
    assert info_l["how"] == "loaded" and info_l["stats"]["compiled"] == 0
    info_i, a_i = _run(tmp_path, "interp", {"EHSA_CACHE_DIR": str(cache), "EHSA_COMPILE": "0"})
    assert info_i["how"] == "interpreted"
    # the same IDAS run: the same steps, and the same numbers to rounding of the compiled arithmetic
    assert info_c["nsteps"] == info_l["nsteps"] == info_i["nsteps"]
    assert np.array_equal(a_c, a_l)
    scale = np.max(np.abs(a_i), axis=1, keepdims=True) + 1e-30
    assert np.max(np.abs(a_c - a_i) / scale) < 1e-9
    # the rod moved toward the 1.5 mm set point (the run is a real one, not an empty array)
    assert 1e-4 < a_c[1, -1] < 1.6e-3
    # no compiler scratch files were left in the working directory
    assert not list(tmp_path.glob("tmp_casadi_compiler_shell*")) and not list(tmp_path.glob("jit_tmp*"))


def test_without_a_compiler_the_interpreted_path_runs(tmp_path):
    """An empty cache and no compiler on PATH: simulate() falls back to the interpreted integrator."""
    info, a = _run(tmp_path, "nocc", {"EHSA_CACHE_DIR": str(tmp_path / "empty"), "EHSA_COMPILE": "1"},
                   path_override=str(tmp_path / "nobin"))
    assert info["how"] == "interpreted" and info["stats"]["compiled"] == 0
    assert not list((tmp_path / "empty").glob("*.casadi")) if (tmp_path / "empty").exists() else True
    assert 1e-4 < a[1, -1] < 1.6e-3


def test_cache_key_changes_with_what_changes_the_code():
    from analysis import compiled as C
    k = C.cache_key({"dae": "abc", "opts": {"reltol": 1e-4}})
    assert k == C.cache_key({"opts": {"reltol": 1e-4}, "dae": "abc"})          # order-free
    assert k != C.cache_key({"dae": "abd", "opts": {"reltol": 1e-4}})
    assert k != C.cache_key({"dae": "abc", "opts": {"reltol": 1e-5}})


def test_disabled_compile_never_touches_the_cache(tmp_path, monkeypatch):
    from analysis import compiled as C
    monkeypatch.setenv("EHSA_COMPILE", "0")
    monkeypatch.setenv("EHSA_CACHE_DIR", str(tmp_path / "c"))
    calls = []
    f, how = C.cached_function({"x": 1}, lambda extra: calls.append(extra) or "built")
    assert (f, how) == ("built", "interpreted") and calls == [{}]
    assert not (tmp_path / "c").exists()
