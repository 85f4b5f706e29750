"""Property-based tests (hypothesis) of the robustness contract (issue 6, item 3).

What is asserted
----------------
* Random parameter values inside the registry bounds: ``simulate`` either
  returns a whole, finite result, or raises a ``ValueError`` whose message
  names one of the changed parameters (a cross-check such as p_s > p_r), or
  raises a ``SimulationError`` with a one-line, explicit message (no
  equilibrium, or IDAS failed: an honest outcome for a physically absurd
  design such as an unstable loop).  Anything else -- another exception type,
  NaN in a returned result, a partial result -- fails.
* Random CLI argument strings for ``ehsa simulate`` (wrong types, units,
  NaN, inf, empty, huge, random text): exit code 2 and exactly one line on
  stderr with no traceback, unless the value is valid -- then nothing
  non-finite may reach the solver (checked at the equilibrium call, which is
  stubbed out so no simulation runs).
* Random set-point sequences (Table signals within ±1.2·L_la): every invariant
  of the envelope sweep (``analysis.envelope.check_result``) holds.

Example counts are modest so the default run stays fast; the ``slow`` variants
draw more (run with ``-m slow``).
"""
import contextlib
import io
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import analysis.simulation as sim
from analysis import Conditions, SimulationError, Step, Table, simulate
from ehsa.cli import main
from analysis.envelope import Case, check_result
from ehsa_sym.fluid import FLUID_NAMES
from ehsa_sym.parameters import REGISTRY, ParameterSet

L_LA = REGISTRY["L_la"].value
OPERATING = ("T", "p_s", "p_r")
# slow tests run only when asked for (-m slow, or EHSA_RUN_SLOW=1), also under `-o addopts=""`
SLOW_ONLY = pytest.mark.skipif(
    "os.environ.get('EHSA_RUN_SLOW') != '1' and ('slow' not in (config.getoption('markexpr') or '') "
    "or 'not slow' in (config.getoption('markexpr') or ''))", reason="slow: run with -m slow")


# ------------------------------------------------------------------------------------------------
# random parameter sets
# ------------------------------------------------------------------------------------------------

def _value(name):
    lo, hi = REGISTRY[name].bounds
    if lo > 0 and hi / lo > 100:        # decades apart: log-uniform
        inner = st.floats(math.log10(lo), math.log10(hi)).map(lambda e: min(max(10 ** e, lo), hi))
    else:
        inner = st.floats(lo, hi)
    return st.one_of(st.sampled_from([lo, hi]), inner)


param_sets = st.lists(st.sampled_from(sorted(REGISTRY)), min_size=1, max_size=4, unique=True).flatmap(
    lambda names: st.fixed_dictionaries({n: _value(n) for n in names}))


def _check_parameter_outcome(values):
    cond = Conditions(temperature=values.get("T", 293.15), supply_pressure=values.get("p_s", 17e6),
                      return_pressure=values.get("p_r", 0.3e6))
    others = {k: v for k, v in values.items() if k not in OPERATING}
    try:
        params = ParameterSet(others)
        res = simulate(Step(1e-3), t_end=5e-3, dt_out=5e-4, conditions=cond, params=params,
                       scenario="hypothesis params")
    except ValueError as exc:
        msg = str(exc)
        assert any(n in msg for n in values) or ("T" in values and "temperature" in msg), (values, msg)
        return "value error"
    except SimulationError as exc:
        msg = str(exc)
        assert msg and len(msg.splitlines()) == 1, msg
        assert "IDAS failed" in msg or "no equilibrium" in msg, msg
        return "simulation error"
    assert res.t[-1] == pytest.approx(5e-3)
    for name, arr in res.signals.items():
        assert np.all(np.isfinite(arr)), (values, name)
    return "ok"


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(param_sets)
def test_random_parameters_simulate_or_fail_clearly(values):
    _check_parameter_outcome(values)


@pytest.mark.slow
@SLOW_ONLY
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=param_sets)
def test_random_parameters_simulate_or_fail_clearly_many(values):
    _check_parameter_outcome(values)


# ------------------------------------------------------------------------------------------------
# random CLI arguments
# ------------------------------------------------------------------------------------------------

NUMERIC_OPTIONS = ["--amplitude", "--frequency", "--rate", "--t-end", "--temperature", "--supply-pressure",
                   "--return-pressure"]
ALL_OPTIONS = NUMERIC_OPTIONS + ["--fluid", "--input", "--scas", "--params"]
BAD = ["nan", "NaN", "inf", "-inf", "+inf", "Infinity", "", " ", "1e999", "-1e999", "1e308", "-1e308", "abc",
       "1.5.5", "1,5", "0x10", "--", "-", "17psi", "17 MPa x", "١٧", "1_000", "nanMPa", "infmm", "1e-400",
       "9" * 400, "None", "[]", "{}", "'1'", "\x00", "1e3000bar", "-0", "0", "-17", "1e20", "-1e20"]


class _ReachedSolver(BaseException):
    """Raised by the stubbed equilibrium: the input passed every validation."""


def _run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except _ReachedSolver:
            rc = None
    return rc, err.getvalue()


@pytest.fixture
def stub_solver(monkeypatch):
    seen = []

    def fake_equilibrium(model, params, inputs):
        pv = np.array(model.parameter_vector(params), dtype=float)
        seen.append((pv, np.asarray(inputs, dtype=float)))
        raise _ReachedSolver()
    monkeypatch.setattr(sim, "equilibrium", fake_equilibrium)
    return seen


def _assert_clean_rejection_or_valid(argv, seen):
    n_before = len(seen)
    rc, err = _run_cli(argv)
    if rc is None:                                   # accepted: nothing non-finite may reach the solver
        pv, u = seen[n_before]
        assert np.all(np.isfinite(pv)) and np.all(np.isfinite(u)), argv
        return "accepted"
    assert "Traceback" not in err, (argv, err)
    assert rc == 2, (argv, rc, err)
    assert len(err.strip().splitlines()) == 1 and err.startswith("ehsa: error:"), (argv, err)
    return "rejected"


def test_known_bad_cli_values_are_one_line_exit_2(stub_solver, tmp_path):
    rejected_must = {"nan", "NaN", "inf", "-inf", "+inf", "Infinity", "", " ", "1e999", "-1e999", "abc", "1.5.5",
                     "1,5", "--", "17psi", "nanMPa", "infmm", "None", "[]", "1e3000bar"}
    for opt in NUMERIC_OPTIONS:
        for bad in BAD:
            argv = ["simulate", "--out", str(tmp_path), f"{opt}={bad}"]
            outcome = _assert_clean_rejection_or_valid(argv, stub_solver)
            if bad in rejected_must:
                assert outcome == "rejected", argv
    for argv in (["simulate", "--fluid", "water"], ["simulate", "--input", "square"], ["simulate", "--scas", "maybe"],
                 ["simulate", "--params", str(tmp_path / "missing.json")], ["simulate", "--t-end"],
                 ["simulate", "--nope", "1"], ["simulate", "extra"], ["simulate", "--input", "sine", "--frequency", "0"],
                 ["simulate", "--input", "ramp", "--rate", "0"], ["simulate", "--input", "trapezoid", "--rate", "-1"]):
        assert _assert_clean_rejection_or_valid(argv, stub_solver) == "rejected", argv


def test_bad_params_file_is_one_line_exit_2(stub_solver, tmp_path):
    cases = {"not json {": "not valid JSON", "[1, 2]": "one JSON object", '{"K_es": "stiff"}': "K_es",
             '{"K_es": -1}': "K_es", '{"nope": 1}': "nope", '{"K_es": NaN}': "K_es", '{"K_es": 1e999}': "K_es",
             '{"D_piston": 0.004}': "D_piston", "": "not valid JSON", "\x00\xff": "decode"}
    for i, (text, needle) in enumerate(cases.items()):
        f = tmp_path / f"p{i}.json"
        f.write_text(text, encoding="latin-1")
        rc, err = _run_cli(["simulate", "--out", str(tmp_path), "--params", str(f)])
        assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err, (text, rc, err)
    d = tmp_path / "adir"
    d.mkdir()
    rc, err = _run_cli(["simulate", "--out", str(tmp_path), "--params", str(d)])
    # an unreadable path (a directory) is bad input too: one line, exit 2
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "cannot be read" in err, err


cli_values = st.one_of(st.sampled_from(BAD), st.text(max_size=30),
                       st.floats(allow_nan=True, allow_infinity=True).map(repr),
                       st.tuples(st.floats(-1e6, 1e6), st.sampled_from(["", "mm", "m", "um", "MPa", "bar", "kPa", "Pa",
                                                                        "psi", "in", "K", "°C"]))
                       .map(lambda t: f"{t[0]:g}{t[1]}"))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(opt=st.sampled_from(ALL_OPTIONS), value=cli_values, style=st.sampled_from(["=", " "]))
def test_random_cli_arguments_never_traceback(stub_solver, tmp_path, opt, value, style):
    argv = ["simulate", "--out", str(tmp_path)] + ([f"{opt}={value}"] if style == "=" else [opt, value])
    _assert_clean_rejection_or_valid(argv, stub_solver)


@pytest.mark.parametrize("bad", [["--t-end", "inf"], ["--supply-pressure", ""], ["--temperature", "1e999"],
                                 ["--amplitude", "5psi"]])
def test_bad_cli_values_in_a_subprocess(bad, tmp_path):
    r = subprocess.run([sys.executable, "-m", "ehsa", "simulate", "--out", str(tmp_path), *bad],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (bad, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr


# ------------------------------------------------------------------------------------------------
# random set-point sequences
# ------------------------------------------------------------------------------------------------

@st.composite
def setpoint_tables(draw):
    n = draw(st.integers(1, 6))
    gaps = draw(st.lists(st.floats(1e-3, 0.03), min_size=n, max_size=n))
    t = np.cumsum(gaps) - gaps[0]
    vals = draw(st.lists(st.floats(-1.2 * L_LA, 1.2 * L_LA), min_size=n, max_size=n))
    fluid = draw(st.sampled_from(FLUID_NAMES))
    temp = draw(st.sampled_from([-40.0, 20.0, 135.0]))
    ps = draw(st.sampled_from([17.0, 20.0]))
    pr = draw(st.sampled_from([0.3, 0.7]))
    return tuple(float(x) for x in t), tuple(float(v) for v in vals), fluid, temp, ps, pr


def _check_table(sample):
    t, v, fluid, temp, ps, pr = sample
    case = Case(fluid, temp, ps, pr, kind="table", t_end=0.08)
    # 10 µs output: the continuity check integrates the outputs, and a rod crossing the cage clearance
    # rings on the spring seat (K_cage on the 12.5 g rod, ≈ 14 kHz): ≥ 7 samples per period
    res = simulate(Table(t, v), t_end=case.t_end, conditions=case.conditions(), dt_out=1e-5,
                   scenario="hypothesis table", allow_beyond_stops=True)     # up to 1.2·L_la: onto the end stops
    chk = check_result(res, case)
    assert chk["failures"] == [], (sample, chk["failures"], chk["worst"])


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(setpoint_tables())
def test_random_setpoint_sequences_keep_the_invariants(sample):
    _check_table(sample)


@pytest.mark.slow
@SLOW_ONLY
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sample=setpoint_tables())
def test_random_setpoint_sequences_keep_the_invariants_many(sample):
    _check_table(sample)
