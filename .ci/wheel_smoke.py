#!/usr/bin/env python3
"""CI: build the wheel, install it into a fresh virtual environment outside the checkout, smoke-test the CLI.

Usage::

    python3 .ci/wheel_smoke.py [--keep] [--wheel FILE]

The wheel is built from a clean copy of the checkout (no stale ``build/`` or
``*.egg-info`` can leak into it) with ``pip wheel --no-deps``; the virtual
environment, the wheel and every command's working directory live in a
temporary directory outside the checkout, so nothing can be imported from the
source tree by accident.  Checks: the wheel holds exactly the top-level
packages ``ehsa``, ``ehsa_sym``, ``analysis``, ``design`` and the data files;
``--help`` of every subcommand; short runs of ``simulate``, ``params``,
``bode``, ``validate --only step`` and ``size``; ``python -m ehsa --version``;
the ``ehsa`` façade imports from site-packages.  Exit 0 when all pass.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TMP: Path | None = None          # the temporary directory, shown as $TMP in the log
TOP_LEVEL = {"ehsa", "ehsa_sym", "analysis", "design"}
DATA_FILES = {"ehsa_sym/data/fluids.json", "design/requirements_default.toml"}
IGNORE = shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", "out",
                                ".ehsa_cache", ".hypothesis", ".venv", "*.pyc")


def log(msg):
    print(f"wheel-smoke: {msg}", flush=True)


def run(cmd, cwd, env=None, ok=(0,), timeout=600):
    """Run ``cmd``; fail loudly (with its output) unless the exit code is in ``ok``. Returns the CompletedProcess."""
    t0 = time.perf_counter()
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    shown = " ".join(str(c) for c in cmd)
    if TMP is not None:
        shown = shown.replace(str(TMP), "$TMP")
    log(f"rc={r.returncode} {time.perf_counter() - t0:5.1f} s  {shown}")
    if r.returncode not in ok:
        sys.stdout.write(r.stdout[-4000:])
        sys.stderr.write(r.stderr[-4000:])
        raise SystemExit(f"wheel-smoke: FAILED: {shown} exited {r.returncode}")
    return r


def build_wheel(tmp: Path) -> Path:
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE)
    dist = tmp / "dist"
    run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", dist, src], cwd=tmp)
    wheels = list(dist.glob("ehsa-*.whl"))
    if len(wheels) != 1:
        raise SystemExit(f"wheel-smoke: expected one wheel in {dist}, found {wheels}")
    return wheels[0]


def check_wheel(wheel: Path):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    if top != TOP_LEVEL:
        raise SystemExit(f"wheel-smoke: top-level names {sorted(top)} != {sorted(TOP_LEVEL)}")
    missing = DATA_FILES - set(names)
    if missing:
        raise SystemExit(f"wheel-smoke: data files missing from the wheel: {sorted(missing)}")
    log(f"{wheel.name}: top-level {sorted(top)}, {len(names)} files, data files present")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory")
    ap.add_argument("--wheel", default=None, help="test this wheel instead of building one")
    args = ap.parse_args(argv)
    global TMP
    tmp = TMP = Path(tempfile.mkdtemp(prefix="ehsa-wheel-smoke-"))
    if tmp.resolve().is_relative_to(ROOT):
        raise SystemExit("wheel-smoke: the temporary directory must be outside the checkout")
    try:
        wheel = Path(args.wheel).resolve() if args.wheel else build_wheel(tmp)
        check_wheel(wheel)
        venv = tmp / "venv"
        run([sys.executable, "-m", "venv", venv], cwd=tmp)
        py = venv / "bin" / "python"
        ehsa = venv / "bin" / "ehsa"
        run([py, "-m", "pip", "install", "-q", wheel], cwd=tmp, timeout=1800)
        work = tmp / "run"
        work.mkdir()
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        env["MPLBACKEND"] = "Agg"

        # the façade imports from site-packages, not from the checkout; bench is not installed
        r = run([py, "-c", "import ehsa, analysis, design, ehsa_sym, json; "
                 "print(json.dumps([ehsa.__version__, ehsa.__file__, callable(ehsa.simulate), "
                 "callable(ehsa.size)]))"], cwd=work, env=env)
        version, path, *callables = json.loads(r.stdout)
        if not Path(path).resolve().is_relative_to(venv.resolve()) or not all(callables):
            raise SystemExit(f"wheel-smoke: ehsa imported from {path}, not from the fresh venv")
        run([py, "-c", "import importlib.util, sys; sys.exit(importlib.util.find_spec('bench') is not None)"],
            cwd=work, env=env)
        r = run([ehsa, "--version"], cwd=work, env=env)
        if r.stdout.strip() != f"ehsa {version}":
            raise SystemExit(f"wheel-smoke: ehsa --version printed {r.stdout!r}")
        run([py, "-m", "ehsa", "--version"], cwd=work, env=env)

        # --help of the tool and of every subcommand (the list comes from the installed parser)
        run([ehsa, "--help"], cwd=work, env=env)
        r = run([py, "-c", "from ehsa.cli import build_parser; p = build_parser(); "
                 "print(' '.join([a.choices for a in p._actions if a.dest == 'command'][0]))"], cwd=work, env=env)
        commands = r.stdout.split()
        if len(commands) < 10:
            raise SystemExit(f"wheel-smoke: only {commands} subcommands are installed")
        for cmd in commands:
            h = run([ehsa, cmd, "--help"], cwd=work, env=env)
            if "example" not in h.stdout.lower():
                raise SystemExit(f"wheel-smoke: `ehsa {cmd} --help` shows no example")

        # short real runs: each exercises one layer and its installed data files
        r = run([ehsa, "simulate", "--t-end", "0.02", "--json", "--out", "sim"], cwd=work, env=env)
        assert abs(json.loads(r.stdout)["final_position_m"]) < 0.01 and (work / "sim" / "timeseries.csv").exists()
        r = run([ehsa, "params", "--format", "json"], cwd=work, env=env)
        assert len(json.loads(r.stdout)) > 20
        r = run([ehsa, "bode", "--loop", "closed", "--method", "linear", "--json", "--out", "bode"], cwd=work, env=env)
        json.loads(r.stdout)
        # the step scenario has a known failing check (docs/validation.md): exit 1 is an honest result
        r = run([ehsa, "validate", "--only", "step", "--json", "--out", "val"], cwd=work, env=env, ok=(0, 1))
        assert {c["id"] for c in json.loads(r.stdout)} >= {"step_overshoot", "step_ss_error"}
        assert (work / "val" / "report.md").exists() and (work / "val" / "report.html").exists()
        r = run([ehsa, "size", "--no-nonlinear", "--json", "--out", "size"], cwd=work, env=env, ok=(0, 1))
        assert json.loads(r.stdout)["success"] is True            # reads design/requirements_default.toml
        # the commands of this round, from the installed wheel: regimes, the envelope margin report, the FMU
        # (its C templates are package data) and a tiny Monte Carlo campaign
        r = run([ehsa, "bode", "--loop", "open", "--regime", "describing", "--amplitude", "0.2", "--json", "--out",
                 "bode_df"], cwd=work, env=env)
        d = json.loads(r.stdout)
        assert d["regime"] == "describing" and d["amplitude"] == 0.2 and d["gain_margin_db"] > 0
        r = run([ehsa, "report", "margins", "--quick", "--regimes", "rest,sliding", "--workers", "1", "--json",
                 "--out", "rep"], cwd=work, env=env, ok=(0, 1))     # exit 1: a §3.2 target fails (docs/margins_envelope.md)
        d = json.loads(r.stdout)
        assert d["n_evaluations"] == 18 and d["targets"]["phase_margin_deg"]["worst"] is not None
        assert (work / "rep" / "margins_envelope.html").exists()
        run([ehsa, "export", "fmu", "--out", "ehsa.fmu"], cwd=work, env=env, timeout=900)
        import zipfile
        with zipfile.ZipFile(work / "ehsa.fmu") as z:
            names = z.namelist()
        assert "modelDescription.xml" in names and any(n.startswith("binaries/linux64/") for n in names), names
        r = run([ehsa, "montecarlo", "--samples", "4", "--seed", "3", "--json", "--out", "mc"], cwd=work, env=env)
        d = json.loads(r.stdout)
        assert d["samples"] == 4 and {"yield", "yield_ci", "pass_fraction", "percentiles"} <= set(d)
        r = run([ehsa, "simulate", "--t-end", "-1"], cwd=work, env=env, ok=(2,))
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
        if any(work.rglob("*.py")) or (work / "bench").exists():
            raise SystemExit("wheel-smoke: a command wrote source files into the working directory")
        log("all checks passed")
        return 0
    finally:
        if args.keep:
            log(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
