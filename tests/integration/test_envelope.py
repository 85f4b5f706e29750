"""Operating-envelope sweep (issue 6, item 1): `analysis.envelope` and `ehsa envelope`."""
import contextlib
import io
import json
import os
import time

import numpy as np
import pytest

from analysis import envelope as env
from ehsa.cli import main
from analysis.envelope import Case, check_result, envelope_cases, quick_cases, run_envelope
from analysis.simulation import simulate

# slow tests run only when asked for (-m slow, or EHSA_RUN_SLOW=1), also under `-o addopts=""`
SLOW_ONLY = pytest.mark.skipif(
    "os.environ.get('EHSA_RUN_SLOW') != '1' and ('slow' not in (config.getoption('markexpr') or '') "
    "or 'not slow' in (config.getoption('markexpr') or ''))", reason="slow: run with -m slow")


def test_grid_covers_the_requirements():
    cases = envelope_cases()
    assert len(cases) == 3 * 8 * 2 * 2 * 13
    assert {c.temperature_c for c in cases} == {-40, -20, 0, 20, 50, 80, 110, 135}
    assert {c.supply_mpa for c in cases} == {17, 20} and {c.return_mpa for c in cases} == {0.3, 0.7}
    steps = {c.fraction for c in cases if c.kind == "step"}
    assert steps == {0, 0.5, -0.5, 1, -1, 1.2, -1.2}
    sines = {(c.amplitude_mm, c.frequency_hz) for c in cases if c.kind == "sine"}
    assert min(a for a, _ in sines) == 0.1 and max(a for a, _ in sines) == 0.5
    assert min(f for _, f in sines) == 1 and max(f for _, f in sines) == 200
    assert any(c.kind == "scas" and c.scas_off_s < c.scas_on_s < c.t_end for c in cases)
    q = quick_cases()
    assert 6 <= len(q) <= 10
    assert {c.temperature_c for c in q} >= {-40, 135} and {c.fluid for c in q} == {c.fluid for c in cases}
    assert any(c.kind == "step" and abs(c.fraction) == 1.2 for c in q)
    assert any(c.kind == "sine" and c.frequency_hz == 200 for c in q) and any(c.kind == "scas" for c in q)


def test_quick_envelope_cli_passes_and_reports(tmp_path):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["envelope", "--quick", "--json", "--out", str(tmp_path)])
    rep = json.loads(out.getvalue())
    failed = [(c["label"], c["failures"]) for c in rep["cases"] if not c["passed"]]
    assert rc == 0 and not failed, failed
    assert len(rep["cases"]) == len(quick_cases())
    for c in rep["cases"]:
        for key in ("fluid", "temperature_c", "supply_mpa", "return_mpa", "input", "worst", "passed"):
            assert key in c
        w = c["worst"]
        assert w["overtravel_mm"] <= w["stop_compression_mm"]
        assert w["p_max_over_ps"] <= 1.05 and w["p_min_kpa"] > env.CAVITATION_FLOOR / 1e3
        assert w["mass_error_over_tol"] <= 1.0
    lines = [ln for ln in err.getvalue().splitlines() if ln.startswith("[")]
    assert lines == []                                      # stderr is not a terminal: no progress lines
    md = (tmp_path / "envelope.md").read_text()
    assert "| fluid | T [°C]" in md and f"{len(quick_cases())} of {len(quick_cases())} cases passed" in md
    assert json.loads((tmp_path / "envelope.json").read_text())["summary"]["all_passed"] is True


def test_checks_catch_violations():
    """The invariants are not vacuous: a tampered result fails each check."""
    case = Case("MIL-PRF-83282", 20.0, 17.0, 0.3, kind="step", fraction=1.2)
    res = simulate(case.setpoint(), t_end=0.03, conditions=case.conditions(), dt_out=env.DT_OUT,
                   allow_beyond_stops=True)          # 1.2·L_la: onto the end stop
    assert check_result(res, case)["failures"] == []
    lem = 1.05 * 3.35e-3

    def tampered(**changes):
        sig = dict(res.signals)
        sig.update(changes)
        return type(res)(t=res.t, signals=sig, states=res.states, alg=res.alg, model_options=res.model_options,
                         params=res.params, stats=res.stats)
    assert any("end stop" in f for f in check_result(tampered(x=res["x"] + lem), case)["failures"])
    assert any("above" in f for f in check_result(tampered(p1=res["p1"] * 0 + 18e6), case)["failures"])
    assert any("cavitation" in f for f in check_result(tampered(p2=res["p2"] * 0 - 1.0), case)["failures"])
    assert any("continuity" in f for f in check_result(tampered(beta1=res["beta1"] * 1.2), case)["failures"])
    nan_x = res["x"].copy()
    nan_x[5] = np.nan
    assert any("non-finite" in f for f in check_result(tampered(x=nan_x), case)["failures"])


@pytest.mark.parametrize("fluid,temp_c", [("MIL-PRF-83282", -40.0), ("MIL-PRF-87257", 135.0)])
def test_cavitating_chamber_approaches_vacuum_but_never_crosses_it(fluid, temp_c):
    """A rod kicked at 2 m/s (a mechanical shock) empties one chamber faster than the return can refill
    it: the entrained air expands, β_e collapses and the pressure falls toward 0 Pa abs -- not below."""
    from analysis import Conditions, Step, equilibrium, get_model
    from ehsa_sym.parameters import ParameterSet
    cond = Conditions(fluid, temp_c + 273.15, 17e6, 0.02e6)
    params = ParameterSet().with_values(m_attached=5.0)        # a 5 kg load carried rigidly by the rod
    m = get_model(fluid=fluid, include_load=False)
    x0, z0 = equilibrium(m, cond.apply(params), m.input_vector())
    x0 = x0.copy()
    x0[m.state_names.index("v")] = 2.0 / m.state_scale[m.state_names.index("v")]
    res = simulate(Step(0.0), t_end=0.01, conditions=cond, params=params, initial=(x0, z0), dt_out=1e-5,
                   model_options={"include_load": False})
    p_min = min(res["p1"].min(), res["p2"].min())
    assert 0.0 < p_min < 2e3                                  # cavitates: within 2 kPa of vacuum, never below
    assert min(res["beta1"].min(), res["beta2"].min()) < 1e-5 * max(res["beta1"].max(), res["beta2"].max())
    assert all(np.all(np.isfinite(v)) for v in res.signals.values())
    mb = env.mass_balance(res)
    assert all(m_["error_m3"] <= m_["tol_m3"] for m_ in mb), mb       # continuity holds through it


def test_failing_dead_and_hung_cases_are_recorded_and_the_sweep_goes_on(monkeypatch):
    cases = [Case(fl, 20.0, 17.0, 0.3, kind="step", fraction=f)
             for fl in ("MIL-PRF-83282", "MIL-PRF-5606", "MIL-PRF-87257") for f in (0.0, 0.5)]
    def fake_run_case(case):
        if case.fluid == "MIL-PRF-87257" and case.fraction == 0.5:
            os._exit(3)                                        # the worker dies
        if case.fluid == "MIL-PRF-87257":
            time.sleep(60)                                     # the worker hangs
        return {**env.asdict(case), "label": case.label, "input": case.input_label, "worst": {},
                "failures": [] if case.fluid == "MIL-PRF-83282" else ["stub failure"],
                "passed": case.fluid == "MIL-PRF-83282", "error": None, "runtime_s": 0.0}

    monkeypatch.setattr(env, "run_case", fake_run_case)       # inherited by the forked workers
    rep = run_envelope(cases, processes=2, progress=False, timeout=3.0)
    by = {(c["fluid"], c["fraction"]): c for c in rep["cases"]}
    assert len(rep["cases"]) == 6 and rep["summary"]["passed"] == 2 and not rep["summary"]["all_passed"]
    assert by[("MIL-PRF-83282", 0.0)]["passed"] and by[("MIL-PRF-83282", 0.5)]["passed"]
    assert by[("MIL-PRF-5606", 0.5)]["failures"] == ["stub failure"]
    assert "died" in by[("MIL-PRF-87257", 0.5)]["failures"][0]
    assert "timed out" in by[("MIL-PRF-87257", 0.0)]["failures"][0]


def test_simulation_error_inside_a_case_is_recorded(monkeypatch):
    from analysis.simulation import SimulationError

    def boom(*a, **k):
        raise SimulationError("envelope: IDAS failed at t = 0.01 s: convergence", t_reached=0.01)
    monkeypatch.setattr(env, "simulate", boom)
    rec = env.run_case(quick_cases()[0])
    assert rec["passed"] is False and "SimulationError" in rec["failures"][0] and rec["error"]


def test_envelope_cli_bad_input_is_one_line_exit_2():
    for argv in (["envelope", "--processes", "0"], ["envelope", "--processes", "two"], ["envelope", "--bogus"]):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            rc = main(argv)
        assert rc == 2 and len(err.getvalue().strip().splitlines()) == 1, (argv, err.getvalue())


@pytest.mark.slow
@SLOW_ONLY
def test_full_envelope_sweep(tmp_path):
    """Every fluid × 8 temperatures × 2 Ps × 2 Pr × 13 inputs (1248 cases, ≈ 2 min on 2 processes)."""
    rep = run_envelope(envelope_cases(), processes=2)
    env.write_report(rep, tmp_path)
    failed = [(c["label"], c["failures"]) for c in rep["cases"] if not c["passed"]]
    assert not failed, failed[:10]
    assert rep["summary"]["n_cases"] == 1248
