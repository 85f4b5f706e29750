"""Packaging: the ``ehsa`` façade, the layer direction of the imports, the installed names, the CLI's help.

The wheel built here goes into a temporary directory (never the checkout); the full
install-into-a-fresh-venv smoke test is ``.ci/wheel_smoke.py`` (run by ``.ci/run``).
"""
from __future__ import annotations

import ast
import contextlib
import importlib
import importlib.metadata
import importlib.util
import io
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import ehsa
from ehsa.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
INSTALLED = {"ehsa", "ehsa_sym", "analysis", "design"}
# layer -> the top-level packages it must not import (ehsa → design → analysis → ehsa_sym)
FORBIDDEN = {"ehsa_sym": {"analysis", "design", "ehsa", "bench"}, "analysis": {"design", "ehsa", "bench"},
             "design": {"ehsa", "bench"}, "ehsa": {"bench"}}


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


# ------------------------------------------------------------------------------------------------
# layers
# ------------------------------------------------------------------------------------------------

def _imported_top_levels(source: str, package: str) -> set:
    """Top-level package names imported anywhere in ``source`` (module level or inside functions), a module of
    the top-level package ``package`` (a relative import stays inside it)."""
    tree = ast.parse(source)
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                names.add(node.module.split(".")[0])
            else:                                   # relative: inside the module's own top-level package
                names.add(package)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            arg = node.args[0] if node.args else None
            text = arg.value if isinstance(arg, ast.Constant) else (
                arg.values[0].value if isinstance(arg, ast.JoinedStr) and isinstance(arg.values[0], ast.Constant) else "")
            if isinstance(text, str) and text:
                names.add(text.split(".")[0])
    return names


def test_imports_point_one_way():
    offenders, seen = [], 0
    for layer, forbidden in FORBIDDEN.items():
        for f in sorted((ROOT / layer).rglob("*.py")):
            seen += 1
            bad = _imported_top_levels(f.read_text(encoding="utf-8"), layer) & forbidden
            if bad:
                offenders.append(f"{f.relative_to(ROOT)} imports {', '.join(sorted(bad))}")
    assert seen > 40
    assert not offenders, "imports against the layer direction ehsa → design → analysis → ehsa_sym:\n" + \
        "\n".join(offenders)


def test_layer_check_is_not_vacuous():
    """The parser sees absolute, relative, function-level and import_module imports."""
    probe = ("def g():\n    from design import size\n    import importlib\n"
             "    importlib.import_module(f'ehsa.cli.{1}')\nfrom .simulation import simulate\nimport numpy.linalg\n")
    assert _imported_top_levels(probe, "analysis") == {"design", "ehsa", "analysis", "importlib", "numpy"}
    size_cmd = (ROOT / "ehsa" / "cli" / "size.py").read_text(encoding="utf-8")
    assert {"ehsa", "design", "analysis"} <= _imported_top_levels(size_cmd, "ehsa")


# ------------------------------------------------------------------------------------------------
# façade
# ------------------------------------------------------------------------------------------------

def test_import_ehsa_is_cheap():
    code = "import sys, ehsa; print(json.dumps(sorted(m for m in ('casadi', 'numpy', 'analysis', 'design') if m in sys.modules)))"
    r = subprocess.run([sys.executable, "-c", "import json; " + code], capture_output=True, text=True, env=_env(),
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == []


def test_every_entry_point_is_the_object_of_its_layer():
    for name, (module, attr) in ehsa._EXPORTS.items():
        if name == "characteristics":
            continue
        assert getattr(ehsa, name) is getattr(importlib.import_module(module), attr), name
        assert getattr(ehsa, name).__doc__, f"ehsa.{name} has no docstring"
    for name in ("simulate", "Conditions", "Step", "Ramp", "Sine", "Trapezoid", "Table", "FunctionSignal",
                 "ScasSchedule", "SimulationResult", "build_model", "ParameterSet", "linearise", "bode", "margins",
                 "validate", "size", "characteristics"):
        assert name in ehsa.__all__ and name in dir(ehsa)
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        ehsa.nonsense


def test_characteristics_is_optional():
    """``ehsa.characteristics`` comes from ``analysis.characteristics`` once that module exists."""
    try:
        import analysis.characteristics as ch
    except ModuleNotFoundError:
        ehsa.__dict__.pop("characteristics", None)
        with pytest.raises(AttributeError, match="analysis.characteristics"):
            ehsa.characteristics
        assert not hasattr(ehsa, "characteristics")
    else:
        assert ehsa.characteristics is ch.characteristics


def test_version_is_single_sourced():
    assert ehsa.__version__ == importlib.metadata.version("ehsa")
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and out.getvalue().strip() == f"ehsa {ehsa.__version__}"
    r = subprocess.run([sys.executable, "-m", "ehsa", "--version"], capture_output=True, text=True, env=_env(),
                       cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == f"ehsa {ehsa.__version__}"


def _readme_api_blocks():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_readme_python_api_runs(tmp_path, monkeypatch):
    blocks = _readme_api_blocks()
    assert blocks and "ehsa.simulate" in blocks[0] and "ehsa.linearise" in blocks[0] and "ehsa.size" in blocks[0]
    assert len(blocks[0].strip().splitlines()) <= 14
    monkeypatch.chdir(tmp_path)
    ns, out = {}, io.StringIO()
    with contextlib.redirect_stdout(out):
        for b in blocks:
            exec(compile(b, "README.md", "exec"), ns)
    assert abs(ns["res"]["x"][-1] - 1.5e-3) < 0.1e-3              # the step has (nearly) arrived at 0.2 s
    assert ns["cl"].ninputs == 1 and ns["cl"].noutputs == 1
    assert ns["mag_db"].shape == (3,) and ns["mag_db"][0] > ns["mag_db"][2]
    assert ns["best"].success and set(ns["best"].design) >= {"D_piston", "d_rod"}
    assert len(ns["model"].state_names) > 5
    assert "closed-loop bandwidth" in out.getvalue()


def test_readme_keeps_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "python3 -m pip install -e . && ehsa validate --out out/validation" in text
    assert "python3 -m pip install -e '.[test]' && python3 -m pytest" in text
    assert "from analysis import" not in text


# ------------------------------------------------------------------------------------------------
# installed names
# ------------------------------------------------------------------------------------------------

def test_installed_distribution_top_level_names():
    """Works for the editable and the normal install: setuptools records the discovered packages."""
    top = importlib.metadata.distribution("ehsa").read_text("top_level.txt")
    assert top is not None and set(top.split()) == INSTALLED
    eps = {e.name: e.value for e in importlib.metadata.entry_points(group="console_scripts") if e.name == "ehsa"}
    assert eps == {"ehsa": "ehsa.cli:main"}


def test_built_wheel_holds_exactly_the_four_packages_and_the_data(tmp_path):
    setuptools = pytest.importorskip("setuptools")
    # build offline with the installed setuptools when it can make wheels (≥ 70.1, or with `wheel`)
    major_minor = tuple(int(x) for x in re.findall(r"\d+", setuptools.__version__)[:2])
    offline = major_minor >= (70, 1) or importlib.util.find_spec("wheel") is not None
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__",
                                                             ".pytest_cache", "out", ".ehsa_cache", ".hypothesis"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                        *(["--no-build-isolation"] if offline else []), "-w", str(tmp_path / "dist"), str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("ehsa-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == INSTALLED
    assert {"ehsa_sym/data/fluids.json", "design/requirements_default.toml", "ehsa/cli/__init__.py",
            "ehsa/cli/validate.py", "ehsa/__main__.py"} <= set(names)
    # every package directory of the checkout (with or without __init__.py) is in the wheel
    for layer in INSTALLED:
        for f in (ROOT / layer).rglob("*"):
            if f.is_file() and f.suffix in (".py", ".json", ".toml") and "__pycache__" not in f.parts:
                assert f.relative_to(ROOT).as_posix() in names, f"{f.relative_to(ROOT)} is missing from the wheel"
    assert not any(n.startswith(("bench/", "tests/")) for n in names)


# ------------------------------------------------------------------------------------------------
# CLI: help with examples, no progress when piped
# ------------------------------------------------------------------------------------------------

def _subcommands():
    parser = build_parser()
    return list(next(a for a in parser._actions if a.dest == "command").choices)


def test_every_subcommand_help_has_an_example():
    cmds = _subcommands()
    assert {"simulate", "params", "validate", "bode", "sweep", "report", "envelope", "size", "tune-pi",
            "sensitivity"} <= set(cmds)
    for cmd in cmds:
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        text = out.getvalue()
        assert exc.value.code == 0
        ex = text.split("example", 1)[1] if "example" in text else ""
        assert f"ehsa {cmd}" in ex, f"`ehsa {cmd} --help` has no example line"


def test_progress_only_on_a_terminal():
    from ehsa.cli.progress import Progress, show_progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    class Args:
        json = False

    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        p = Progress(2, stream=stream)
        p.step("first")
        p.note("first: done")
        p.step("second")
        p.done()
    assert "[1/2] first" in tty.getvalue() and "[2/2] second" in tty.getvalue()
    assert pipe.getvalue() == ""
    Args.json = True
    assert show_progress(Args, tty) is False
    assert Progress(2, Args, stream=tty).enabled is False


@pytest.mark.parametrize("argv, summary", [(["validate", "--only", "receiver_areas"], "consistent checks pass"),
                                           (["size", "--single-point", "--no-nonlinear"], "verified")])
def test_piped_long_commands_print_no_progress(tmp_path, argv, summary):
    r = subprocess.run([sys.executable, "-m", "ehsa", *argv, "--out", str(tmp_path)], capture_output=True,
                       text=True, env=_env(), cwd=tmp_path, timeout=300)
    assert r.returncode in (0, 1), r.stderr
    text = r.stdout + r.stderr
    assert not re.search(r"\[\d+/\d+\]", text) and "solving" not in text and "\r" not in text
    assert summary in text, "the result summary is still printed"
