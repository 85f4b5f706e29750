"""Sizing over the envelope (issue 11): requirements with [envelope]/[regimes], one NLP over every corner,
per-corner verification with a limit-cycle check, the CLI's outputs and failures."""
import copy
import json
import math

import numpy as np
import pytest

from design import SizingProblem, load_requirements, verify
from design.requirements import Corner
from design.problem import SLEW_CONTINUATION
from design.verify import limit_cycle
from ehsa.cli import main
from ehsa_sym.parameters import REGISTRY as REG

COLD = Corner(temperature=233.15, supply_pressure=17e6, return_pressure=0.7e6)
HOT = Corner(temperature=408.15, supply_pressure=20e6, return_pressure=0.3e6)
from design.requirements import DEFAULT_FILE

# the shipped requirements with a two-corner envelope (the cold and the hot end of the table)
SMALL_ENVELOPE = DEFAULT_FILE.read_text().split("\n[envelope]\n")[0] + """
[regimes]
bandwidth = ["sliding"]
margins = ["rest", "sliding"]

[envelope]
corners = [
  { fluid = "MIL-PRF-83282", temperature_c = -40.0, supply_pressure_mpa = 17.0, return_pressure_mpa = 0.7 },
  { fluid = "MIL-PRF-83282", temperature_c = 135.0, supply_pressure_mpa = 20.0, return_pressure_mpa = 0.3 },
]
"""


@pytest.fixture(scope="module")
def req2():
    r = load_requirements()
    r.corners = [COLD, HOT]
    return r


@pytest.fixture(scope="module")
def opt2(req2):
    prob = SizingProblem(req2)
    return prob, prob.solve()


# ---- requirements --------------------------------------------------------------------------------

def test_default_envelope_spans_the_requirements_table():
    r = load_requirements()
    ts = {round(c.temperature - 273.15) for c in r.corners}
    assert {-40, 20, 135} <= ts
    assert {c.supply_pressure for c in r.corners} == {17e6, 20e6}
    assert {c.return_pressure for c in r.corners} == {0.3e6, 0.7e6}
    assert {c.fluid for c in r.corners} == {"MIL-PRF-83282", "MIL-PRF-5606", "MIL-PRF-87257"}
    assert r.regimes() == ["rest", "sliding"]


def test_grid_form_expands_to_the_full_factorial(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text('[envelope]\nfluids = ["MIL-PRF-83282", "MIL-PRF-5606", "MIL-PRF-87257"]\n'
                 'temperatures_c = [-40.0, -10.0, 20.0, 80.0, 135.0]\nsupply_pressures_mpa = [17.0, 20.0]\n'
                 'return_pressures_mpa = [0.3, 0.7]\n')
    r = load_requirements(f)
    assert len(r.corners) == 60 and len(set(r.corners)) == 60
    assert min(c.temperature for c in r.corners) == pytest.approx(233.15)


@pytest.mark.parametrize("text,needle", [
    ("[envelope]\ncorners = [{ temperature_c = -80.0 }]\n", "corner 1"),
    ("[envelope]\ncorners = [{ colour = 'red' }]\n", "colour"),
    ("[envelope]\ncorners = []\n", "non-empty"),
    ("[envelope]\ncorners = [{ supply_pressure_mpa = 0.2 }]\n", "supply_pressure_mpa"),
    ("[regimes]\nbandwidth = ['describing']\n", "nonlinear verification"),
    ("[regimes]\nmargins = []\n", "regimes.margins"),
    ("[wishes]\nfast = true\n", "wishes"),
    ("[dynamics]\nintegral_time_max_s = -1.0\n", "integral_time_max_s"),
])
def test_malformed_envelope_or_regimes_exit_2_with_one_line(tmp_path, capsys, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=needle):
        load_requirements(f)
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0]


# ---- the envelope NLP --------------------------------------------------------------------------------

def test_envelope_optimum_holds_at_every_corner_by_the_analysis_code(opt2):
    prob, res = opt2
    assert res.success, res.status
    ver = verify(prob, res, run_nonlinear=False)
    failed = [c for c in ver["checks"] if not c["passed"]]
    assert not failed, failed
    # both regimes re-linearised at both corners (the sliding one also at the margin report's moving point),
    # margins and bandwidth measured there
    for c in ver["corners"]:
        assert set(c["regimes"]) == {"rest", "sliding", "sliding_moving"}
        assert c["regimes"]["sliding"]["bandwidth_hz"] >= prob.req.bandwidth_hz * 0.99
        for rg in ("rest", "sliding"):
            assert c["regimes"][rg]["gain_margin_db"] >= prob.req.gain_margin_db - 0.1
            assert c["regimes"][rg]["max_pole_real"] < -prob.req.pole_margin


def test_flow_binds_hot_and_stall_binds_cold(opt2):
    """The inlet flow rises with temperature (viscosity falls, Fig. 53); the stall force falls with it and with
    the supply-to-return difference: the NLP's worst corners must be the hot and the cold one."""
    prob, res = opt2
    q = [c["inlet_flow_lpm"] for c in res.aux["corners"]]
    f = [c["stall_force_n"] for c in res.aux["corners"]]
    assert q[1] > q[0] and res.aux["worst_flow_corner"] == 1
    assert f[0] < f[1] and res.aux["worst_stall_corner"] == 0
    assert res.aux["stall_force_n"] == pytest.approx(min(f))


def test_adding_corners_never_lightens_the_design(req2, opt2):
    _, res2 = opt2
    r1 = copy.deepcopy(req2)
    r1.corners = [COLD]
    res1 = SizingProblem(r1).solve()
    assert res1.success
    assert res2.objective_value >= res1.objective_value * (1 - 1e-6)


def test_one_corner_envelope_is_the_single_point_problem():
    r = load_requirements()
    r.corners = []
    a = SizingProblem(r).solve()
    r.corners = [Corner(r.fluid, r.temperature, r.supply_pressure, r.return_pressure)]
    b = SizingProblem(r).solve()
    assert a.success and b.success
    assert b.objective_value == pytest.approx(a.objective_value, rel=1e-6)


def test_integral_action_is_kept_honest(opt2):
    prob, res = opt2
    assert "K_i" in res.design
    assert res.design["K_p"] / res.design["K_i"] <= prob.req.integral_time_max_s * (1 + 1e-6)
    poles = [v for c in res.aux["corners"] for k, v in c.items() if k.startswith("integrator_pole")]
    assert len(poles) == 4 and max(poles) <= -prob.req.pole_margin * (1 - 1e-6)


@pytest.mark.slow
def test_integrator_pole_constraint_moves_the_pole(req2):
    """A pole margin above the optimum's integrator pole must be met (the constraint is in the NLP)."""
    r = copy.deepcopy(req2)
    r.pole_margin = 20.0
    r.integral_time_max_s = 10.0
    res = SizingProblem(r).solve()
    assert res.success, res.status
    poles = [v for c in res.aux["corners"] for k, v in c.items() if k.startswith("integrator_pole")]
    assert max(poles) <= -20.0 * (1 - 1e-6)


# ---- limit-cycle detection ----------------------------------------------------------------------------

def test_limit_cycle_amplitude_from_the_spectrum():
    t = np.linspace(0.0, 0.5, 25001)
    settle = 1.5e-3 * (1 - np.exp(-t / 0.01))
    x = settle + 3e-6 * np.sin(2 * np.pi * 230.0 * t) + 1e-5 * t      # oscillation on a slow creep
    a, f = limit_cycle(t, x)
    assert a == pytest.approx(3e-6, rel=0.03) and f == pytest.approx(230.0, abs=5.0)
    a0, _ = limit_cycle(t, settle + 1e-5 * t)
    assert a0 < 1e-9


# ---- CLI ----------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_size_writes_design_params_that_bode_takes(tmp_path, capsys):
    f = tmp_path / "req.toml"
    f.write_text(SMALL_ENVELOPE)
    out = tmp_path / "o"
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 1          # without the nonlinear re-check the optimum is not called verified
    assert "per corner" in text and "-40 °C" in text and "+135 °C" in text
    summary = json.loads((out / "size.json").read_text())
    assert len(summary["corner_table"]) == 2 and summary["n_corners"] == 2
    params = json.loads((out / "design_params.json").read_text())
    assert set(params) == set(summary["design"])
    rc = main(["bode", "--params", str(out / "design_params.json"), "--temperature", "-20", "--json",
               "--out", str(tmp_path / "b")])
    assert rc == 0


@pytest.mark.slow
def test_flow_limit_below_the_nozzle_minimum_is_infeasible_with_its_corner(tmp_path, capsys):
    f = tmp_path / "req.toml"
    f.write_text(SMALL_ENVELOPE.replace("inlet_flow_lpm_max = 0.45", "inlet_flow_lpm_max = 0.01"))
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "no feasible design" in err and "inlet_flow" in err and "+135 °C" in err


@pytest.mark.slow
def test_default_envelope_sizing_and_nonlinear_verification():
    """The shipped 16-corner envelope: solved, and every linear requirement holds at every corner; the nonlinear
    re-check runs at every corner (its outcome — the cold corners' large-step settling — is reported, see
    docs/design.md)."""
    req = load_requirements()
    prob = SizingProblem(req)
    res = prob.solve()
    assert res.success, res.status
    st = res.stats["stages"]
    # nominal point, key corners without the slew constraint, its continuation, the whole envelope
    assert len(st[0]["corners"]) == 1 and len(st[1]["corners"]) == 3 and st[1]["slew_fraction"] is None
    assert len(st[-1]["corners"]) == 16 and st[-1]["slew_fraction"] == res.aux["slew_fraction"]
    assert [s["slew_fraction"] for s in st[2:-1]] == list(SLEW_CONTINUATION[:len(st) - 3])
    # with the supply pipe bore a variable the continuation reaches the full slew requirement (it stopped at
    # λ = 0.75 with the bore fixed at 1.2 mm) and the optimum verifies at every corner, the cold large step too
    assert res.aux["slew_fraction"] == 1.0 and "slew_limit" not in res.aux
    ver = verify(prob, res, run_nonlinear=True)
    assert all(c["passed"] for c in ver["checks"]), [c for c in ver["checks"] if not c["passed"]]
    assert ver["nonlinear_completed"]
    assert len(ver["corners"]) == 16
    assert all(not c["limit_cycle"] for c in ver["corners"] if c["corner"]["temperature_c"] > 0)
    assert ver["verified"], [f["name"] for f in ver["failing"]]


# ---- the large-step slew constraint (issue 11, gap 1) ------------------------------------------------

# the optimum of the envelope sizing before the slew constraint (fixed example; its 1.5 mm step at
# −40 °C 17/0.7 MPa measured 381 ms by the nonlinear verification); D_pipe (a variable since) at the thesis's 1.2 mm
PREVIOUS_OPTIMUM = {"D_piston": 0.0129003, "d_rod": 0.00371536, "L_la": 0.0446448, "K_spring": 299.791,
                    "F_spring0": 45.9864, "d_jet": 0.00018189, "K_p": 541.585, "K_i": 6071.08}


def _one_corner_problem(corner, slew_margin=None):
    r = load_requirements()
    r.corners = [corner]
    if slew_margin is not None:
        r.slew_margin = slew_margin
    return SizingProblem(r)


def test_slew_force_margin_vanishes_at_the_solved_slew_speed():
    """Two formulations of the full-deflection slew: the NLP's force margin at a required speed (rest model,
    forces summed explicitly) and the slew speed solved by Newton (sliding model + running friction as an
    external force). Required speed = solved speed ⇒ force margin 0; a 2× error in the friction, spring or
    area terms of either breaks it."""
    prob = _one_corner_problem(COLD)
    x0 = prob.initial_guess(np.array([PREVIOUS_OPTIMUM.get(n, REG[n].value) / REG[n].value for n in prob.names]))
    v = float(prob.slew_speeds(x0)[0])
    assert 3e-3 < v < 5e-3            # ≈ 3.8 mm/s: the cold corner's rate limit
    req = prob.req
    m = v * req.step_settling_max_s / req.large_step_m - 1
    prob2 = _one_corner_problem(COLD, slew_margin=m)
    x2 = prob2.initial_guess(np.array([PREVIOUS_OPTIMUM.get(n, REG[n].value) / REG[n].value for n in prob2.names]))
    f_slew = float(prob2.corner_fn(x2)[2])
    assert abs(f_slew) < 0.05         # N, against ≈ 150 N of pressure force
    # and at 10 % more speed the margin is negative (the available force falls with the speed)
    prob3 = _one_corner_problem(COLD, slew_margin=(1 + m) * 1.1 - 1)
    x3 = prob3.initial_guess(np.array([PREVIOUS_OPTIMUM.get(n, REG[n].value) / REG[n].value for n in prob3.names]))
    assert float(prob3.corner_fn(x3)[2]) < -1.0


def test_slew_time_predicts_the_cold_large_step():
    """The step/slew-speed estimate the NLP constrains is the measured 1.5 mm step time at the cold corner
    (the step is the slew: the jet pipe sits on its stop almost the whole way)."""
    from analysis import Step, simulate
    from analysis.metrics import step_metrics
    prob = _one_corner_problem(COLD)
    x0 = prob.initial_guess(np.array([PREVIOUS_OPTIMUM.get(n, REG[n].value) / REG[n].value for n in prob.names]))
    t_pred = prob.req.large_step_m / float(prob.slew_speeds(x0)[0])
    ps = prob.corner_params(x0[prob.blocks["d"]], 0)
    r = simulate(Step(1.5e-3), t_end=0.6, conditions=prob.corner_conditions[0], params=ps, dt_out=1e-4,
                 model_options=prob.model_options("rest"))
    ts = step_metrics(r.t, r["x"], 1.5e-3)["settling_time"]
    assert ts == pytest.approx(t_pred, rel=0.1), (ts, t_pred)


def test_refine_tightens_the_slew_at_a_slow_corner_or_says_why_not():
    from types import SimpleNamespace
    from design.refine import _actions
    req = load_requirements()
    prob = SimpleNamespace(objective="mass", names=["D_piston"], slew_margin=lambda k: 0.1)
    ver = {"corners": [{"index": 0, "corner": {"label": "cold"}, "checks": [],
                        "nonlinear": [dict(id="large_step_settling", passed=False, value=0.3, requirement="")]}],
           "checks": []}
    res = SimpleNamespace(aux={"corners": [{"slew_time_s": 0.18, "slew_speed_m_s": 8.3e-3}], "slew_fraction": 1.0,
                               "bandwidth_target_hz": 30.0})
    _, _, actions, unfixable, slew = _actions(prob, res, ver, {}, req)
    assert slew[0] == pytest.approx(1.1 * 1.05 * 0.3 / 0.2 - 1) and actions and not unfixable
    res.aux["slew_fraction"] = 0.75
    _, _, actions, unfixable, slew = _actions(prob, res, ver, {}, req)
    assert not slew and not actions
    assert "0.75" in unfixable[0] and "300 ms" in unfixable[0] and "200 ms" in unfixable[0]


def test_refine_tightens_the_integral_time_when_the_step_is_not_slew_limited():
    """The rod arrives in 26 ms (slew time) but the step settles only at 250 ms: the integrator's tail, not the
    slew, is what is slow -- the integral-time limit is set to 0.8·0.2/0.25 of the design's T_i, the slew margin
    left alone; with the gains fixed there is nothing to tighten and the slew margin is raised as before."""
    from types import SimpleNamespace
    from design.refine import _actions
    req = load_requirements()
    prob = SimpleNamespace(objective="mass", names=["D_piston", "K_p", "K_i"], slew_margin=lambda k: 0.1)
    ver = {"corners": [{"index": 0, "corner": {"label": "cold"}, "checks": [],
                        "nonlinear": [dict(id="large_step_settling", passed=False, value=0.25, requirement="")]}],
           "checks": []}
    res = SimpleNamespace(aux={"corners": [{"slew_time_s": 0.026, "slew_speed_m_s": 58e-3}], "slew_fraction": 1.0,
                               "bandwidth_target_hz": 30.0})
    req.integral_time_max_s = 0.2
    _, req2, actions, unfixable, slew = _actions(prob, res, ver, {}, req)
    assert not slew and not unfixable and len(actions) == 1 and "integrator" in actions[0]
    assert req2.integral_time_max_s == pytest.approx(req.integral_time_max_s * 0.8 * 0.2 / 0.25)
    res.params = {"K_p": 30.0, "K_i": 200.0}       # the design's own T_i = 0.15 s (below the 0.2 s limit)
    _, req2, actions, _, _ = _actions(prob, res, ver, {}, req)
    assert req2.integral_time_max_s == pytest.approx(0.15 * 0.8 * 0.2 / 0.25)
    del res.params
    assert req.integral_time_max_s == 0.2          # the caller's requirements are not modified
    prob.names = ["D_piston"]
    _, req3, actions, unfixable, slew = _actions(prob, res, ver, {}, req)
    assert slew[0] == pytest.approx(1.1 * 1.05 * 0.25 / 0.2 - 1) and req3.integral_time_max_s == 0.2


@pytest.mark.slow
def test_bandwidth_objective_over_the_default_envelope_converges_and_verifies():
    """Gap 2 of issue 11: `--objective bandwidth` over the 16 default corners ran out of iterations; it now
    converges, and the analysis code confirms the claimed worst-corner bandwidth at every corner."""
    req = load_requirements()
    prob = SizingProblem(req, objective="bandwidth")
    res = prob.solve()
    assert res.success, res.status
    f_bw = res.aux["bandwidth_target_hz"]
    assert f_bw > req.bandwidth_hz          # more than the mass optimum's fixed 30 Hz target
    ver = verify(prob, res, run_nonlinear=False)
    bws = [c["regimes"]["sliding"]["bandwidth_hz"] for c in ver["corners"]]
    assert min(bws) >= f_bw * 0.99, (min(bws), f_bw)


# ---- the max-slew-speed NLP (issue 11 items 4–5: what limits the cold large step) --------------------------

# the envelope optimum with the slew continuation stopped at λ = 0.75 (fixed start; D_pipe at the thesis's 1.2 mm)
SLEW_START = {"D_piston": 0.0122662, "d_rod": 0.00395612, "L_la": 0.00337924, "K_spring": 100.0,
              "F_spring0": 25.6512, "d_jet": 0.000205831, "K_p": 34.5609, "K_i": 280.698}


def _cold_req(d_pipe_free):
    r = load_requirements()
    r.corners = [COLD]
    if not d_pipe_free:
        r.variables = [v for v in r.variables if v != "D_pipe"]
    return r


@pytest.fixture(scope="module")
def max_slew_fixed_pipe():
    from design.problem import max_slew_speed
    return max_slew_speed(_cold_req(False), 0, corners=[0], start=SLEW_START)


def test_max_slew_speed_with_the_thesis_supply_pipe_misses_the_cold_step(max_slew_fixed_pipe):
    """Every other variable free (incl. d_jet, K_p, K_i), the 1.2 mm supply pipe fixed: at −40 °C 17/0.7 MPa
    no design reaches the 8.25 mm/s the 0.2 s step is sized for. The maximum (6.86 mm/s) is held by the stall
    force (a smaller bore would be faster), the seal/recentring preload and the buckling of the rod; the pipe's
    laminar loss leaves 7.98 of the 17 MPa at the nozzle. The second formulation (Newton slew solver, sliding
    model) agrees on the max-slew design, and its simulated 1.5 mm step settles in ≈ 199 ms (the speed at the
    end position is the slowest of the step: less than step/speed)."""
    from design.problem import SizingProblem, large_step_settling
    out = max_slew_fixed_pipe
    assert out["success"], out["status"]
    assert out["speed_m_s"] == pytest.approx(6.86e-3, rel=0.01)
    assert not out["reaches"] and out["required_m_s"] == pytest.approx(1.1 * 1.5e-3 / 0.2)
    act = {a["name"] for a in out["active"]}
    assert {"stall_force", "large_step_slew", "recentring"} <= act and "bound:D_pipe" not in act
    assert out["nozzle_pressure_pa"] == pytest.approx(7.98e6, rel=0.02)
    assert out["nozzle_fraction"] < 0.5
    prob = SizingProblem(_cold_req(False))
    x = prob.initial_guess(np.array([out["design"][n] / REG[n].value for n in prob.names]))
    assert float(prob.slew_speeds(x)[0]) == pytest.approx(out["speed_m_s"], rel=1e-3)
    ts = large_step_settling(prob.corner_params(x[prob.blocks["d"]], 0), prob.corner_conditions[0],
                             prob.model_options("rest"), 1.5e-3)
    assert ts is not None and ts == pytest.approx(0.199, rel=0.05) and ts < out["step_time_s"]


def test_max_slew_speed_with_the_pipe_bore_free_is_an_order_higher():
    """With D_pipe a design variable (bounds [0.6, 2.4] mm of the default requirements) the same NLP reaches
    ≈ 114 mm/s: the bore goes to its upper bound and the nozzle keeps ≈ 91 % of the supply -- the pipe is what
    limited the slew; the inlet-flow limit now binds at the corner instead."""
    from design.problem import max_slew_speed
    out = max_slew_speed(_cold_req(True), 0, corners=[0], start=SLEW_START)
    assert out["success"] and out["reaches"]
    assert out["speed_m_s"] == pytest.approx(0.114, rel=0.02)
    act = {a["name"] for a in out["active"]}
    assert {"bound:D_pipe", "inlet_flow", "large_step_slew"} <= act
    assert out["design"]["D_pipe"] == pytest.approx(2.4e-3, rel=1e-6)
    assert out["nozzle_fraction"] == pytest.approx(0.906, abs=0.01)


def test_unreachable_slew_is_reported_infeasible_with_its_corner_and_limits(max_slew_fixed_pipe):
    from ehsa.cli.size import slew_infeasible_text
    lim = dict(max_slew_fixed_pipe, settling_s=0.199)
    txt = slew_infeasible_text(lim, _cold_req(False))
    assert txt.startswith("infeasible: the 1.5 mm step in 0.2 s needs a slew speed of 8.25 mm/s at corner 1 ")
    assert "is 6.86 mm/s" in txt and "199 ms" in txt
    assert "stall_force at 1: 83282 -40 °C 17/0.7 MPa" in txt and "recentring" in txt
    assert "nozzle 7.98 MPa (47 % of the supply)" in txt


@pytest.mark.slow
def test_size_with_the_thesis_pipe_reports_the_cold_slew_infeasible(tmp_path, capsys):
    """The two-corner envelope with D_pipe fixed at 1.2 mm: the slew continuation stops short, the max-slew NLP
    confirms no design reaches the required speed, and ``ehsa size`` says so (exit 1, corner, limits)."""
    f = tmp_path / "req.toml"
    f.write_text(SMALL_ENVELOPE.replace('optional = ["d_jet", "K_p", "K_i", "D_pipe"]',
                                        'optional = ["d_jet", "K_p", "K_i"]'))
    assert "D_pipe" not in load_requirements(f).variables
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(tmp_path / "o")])
    cap = capsys.readouterr()
    assert rc == 1
    line = [ln for ln in cap.err.splitlines() if "infeasible" in ln]
    assert len(line) == 1 and "at corner 1 (83282 -40 °C 17/0.7 MPa)" in line[0] and "8.25 mm/s" in line[0]
    assert "stall_force at 1: 83282 -40 °C 17/0.7 MPa" in line[0] and "left at the nozzle" in line[0]
    summary = json.loads((tmp_path / "o" / "size.json").read_text())
    lim = summary["slew_limit"]
    assert not lim["reaches"] and lim["speed_m_s"] < 8.25e-3 and lim["settling_s"] > 0.2


def test_stall_force_by_the_static_solver_past_a_failed_continuation_step():
    """The refined default optimum (7 mm bore, 2.4 mm supply pipe) at 135 °C 17/0.7 MPa: the static solver's
    load-pressure continuation failed on the step just past the zero of the load flow and verify got NaN; with
    that step subdivided it finds the blocked-load force the NLP imposes (242 N; an independent solve)."""
    from analysis.static import blocked_load_pressure
    from ehsa_sym import actuator
    from ehsa_sym.parameters import ParameterSet
    d = {"D_piston": 0.00704674, "d_rod": 0.00304674, "L_la": 0.00935364, "K_spring": 1896.36,
         "F_spring0": 44.9035, "d_jet": 0.000223071, "K_p": 23.0822, "K_i": 281.185, "D_pipe": 0.0024}
    cond = Corner(temperature=408.15, supply_pressure=17e6, return_pressure=0.7e6).conditions()
    ps = cond.apply(ParameterSet().with_values(**d))
    dp = blocked_load_pressure(ps["x_jp_max"], cond, ps, p_max=0.6 * ps["p_s"],
                               model_options={"include_load": True, "springs": "caged"})
    assert dp * float(actuator.piston_area(ps)) == pytest.approx(241.8, rel=0.01)
