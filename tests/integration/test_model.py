"""Integration tests: the whole DAE, simulated with IDAS."""
import json
import math
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from analysis import Conditions, ScasSchedule, SimulationError, Step, Sine, Table, equilibrium, get_model, simulate
from analysis.simulation import _integrator
from ehsa_sym import ParameterSet, build_model
from ehsa_sym.actuator import piston_area

P = ParameterSet()


@pytest.fixture(scope="module")
def step_run():
    return simulate(Step(1.5e-3), t_end=1.0, dt_out=5e-5)


def test_model_structure_and_names():
    m = build_model()
    assert m.x.numel() == len(m.state_names) == len(m.state_scale)
    assert m.z.numel() == len(m.alg_names) == 2            # q_in per jet pipe (momentum receivers)
    assert build_model(receiver_model="bridge").alg_names == ["q_in1", "p_jp1", "q_in2", "p_jp2"]
    for name in ("x", "x_set", "v_set", "v_fb", "v_err", "v_com", "i_sv", "x_jp", "p1", "p2", "p_jp",
                 "q_supply", "q1", "q2", "f_friction"):
        assert name in m.signals
    assert m.p.numel() == len(m.param_names)
    m1 = build_model(n_jet_pipes=1, torque_law="simplified", include_load=False, cylinder_compliance=True)
    assert "x_cyl" in m1.state_names and "x_load" not in m1.state_names
    with pytest.raises(ValueError, match="drive"):
        build_model(drive="nope")


def test_parameters_are_symbolic_and_differentiable():
    m = get_model()
    x0, z0 = equilibrium(m)
    J = ca.Function("J", [m.x, m.z, m.u, m.p, m.t], [ca.jacobian(ca.vertcat(m.ode, m.alg), m.p)])
    val = np.array(J(x0, z0, m.input_vector(), m.parameter_vector(), 0.0))
    assert np.all(np.isfinite(val)) and np.count_nonzero(val) > 50


def test_steady_coil_current_is_kamp_v_over_r():
    for v in (2.0, 5.0, 10.0):
        r = simulate(t_end=0.01, drive="coil_voltage", drive_value=v, dt_out=1e-5)
        assert r["i_sv"][-1] == pytest.approx(P["k_amp"] * v / P["R_coil"], rel=1e-5)


def test_zero_command_keeps_rod_centred_with_equal_pressures():
    r = simulate(Step(0.0), t_end=0.05, dt_out=1e-4)
    assert np.max(np.abs(r["x"])) < 1e-12
    assert np.max(np.abs(r["p1"] - r["p2"])) < 1e-3
    assert np.all(r["p1"] > P["p_r"]) and np.all(r["p1"] < P["p_s"])


def test_chamber_mass_balance(step_run):
    """∫(Q₁ − Q_l − A·ẋ) dt = ∫ V₁/β₁ dP₁ along the whole step response."""
    r = step_run
    a = float(piston_area(P))
    net = r["q1"] - r["q_leak"] - a * r["v"]
    lhs = np.trapezoid(net, r.t)
    dp = np.diff(r["p1"])
    vb = r["V1"] / r["beta1"]
    rhs = np.sum(0.5 * (vb[1:] + vb[:-1]) * dp)
    scale = np.trapezoid(np.abs(r["q1"]), r.t)
    assert abs(lhs - rhs) < 1e-3 * scale


def test_step_settles_at_command(step_run):
    r = step_run
    x = r["x"]
    assert np.max(x) < 1.5e-3 * 1.10                      # slight overshoot only
    late = r.t > 0.1
    assert np.all(np.abs(x[late] - 1.5e-3) < 0.02 * 1.5e-3)   # inside the 2 % band after 0.1 s
    assert abs(x[-1] - 1.5e-3) < 0.01 * 1.5e-3


def test_integral_action_gives_zero_steady_state_error():
    m = get_model()
    x0, _ = equilibrium(m, P, m.input_vector(x_set_c0=1.5e-3))
    assert x0[m.state_names.index("x")] * 1e-3 == pytest.approx(1.5e-3, abs=1e-12)
    # with a stronger integral gain (integral time K_p/K_i ≈ 0.16 s instead of 26 s) the error vanishes
    # within the 1-s run
    r = simulate(Step(1.5e-3), t_end=1.0, params=P.with_values(K_i=200.0), dt_out=1e-4)
    assert abs(r["x"][-1] - 1.5e-3) < 1e-3 * 1.5e-3
    r0 = simulate(Step(1.5e-3), t_end=1.0, dt_out=1e-4)
    assert abs(r["x"][-1] - 1.5e-3) < 0.1 * abs(r0["x"][-1] - 1.5e-3)


def test_end_stop_holds_rod_under_command_beyond_stroke():
    r = simulate(Step(6e-3), t_end=0.15, dt_out=5e-5, allow_beyond_stops=True)
    lem = P["k_LeM"] * P["L_la"]
    f_stall = (P["p_s"] - P["p_r"]) * float(piston_area(P))
    assert np.max(r["x"]) > lem                            # it reaches the stop
    assert np.max(r["x"]) < lem + f_stall / P["K_es"]      # and never passes it by more than its compression
    assert np.all(np.isfinite(r["p1"])) and np.min(r["p2"]) > 0


def _stick_band(x_end, springs):
    """(spring force at x_end, running and break-away friction of the unpressurised seals) [N]."""
    from ehsa_sym.actuator import seal_friction_level, spring_force
    pr = P["p_r"]
    f_run = float(seal_friction_level(P, pr, pr))
    return float(spring_force(P, x_end, springs)), f_run, (1 + P["a_stribeck"]) * f_run


def test_scas_off_recentres_rod():
    """SCAS OFF: valves shut, chambers fall to return pressure, the caged springs push the rod back to centre.

    The preload (100 N) beats the seal stiction all the way in, so the rod comes home until its collar
    enters the cage clearance, where no spring acts: it stops within ±c_cage of centre (plus the
    bristles' elastic give F/σ0), and stiction then holds it.
    """
    r = simulate(Table((0.0,), (1.5e-3,)), t_end=1.0, scas=ScasSchedule(((0.0, False),)), dt_out=1e-3)
    assert r["x"][0] == pytest.approx(1.5e-3, rel=1e-6)     # starts at the SCAS-on equilibrium
    assert r["s_va"][-1] < 1e-4                             # valves shut
    late = r.t > 0.5
    assert np.max(r["q_supply"][late]) < 1e-3 * r["q_supply"][0]
    assert np.max(np.abs(r["p1"][late] - P["p_r"])) < 0.1e6
    _, f_run, f_brk = _stick_band(0.0, "caged")
    give = f_brk / P["sigma0"]                              # the bristles' elastic range
    # monotone return, no overshoot: the only rebound is the bristles' elastic one when the seat lands
    assert np.max(np.diff(r["x"][r.t > 0.05])) < give
    assert np.min(r["x"]) >= 0
    assert P["c_cage"] - give < r["x"][-1] < P["c_cage"] + give
    # held there (inside the clearance nothing pushes; the load on its lever rings down through the bristles)
    assert np.ptp(r["x"][late]) < 0.01 * give


def test_opposed_springs_stop_at_the_friction_band():
    """Opposed springs (no preload at centre) cannot beat stiction near centre: the rod stops where 2K·x
    equals the friction the unpressurised seals hold, ≈ F_brk/(2K), and stays there (no creep)."""
    from ehsa_sym.actuator import seal_friction_level
    r = simulate(Table((0.0,), (1.5e-3,)), t_end=1.0, scas=ScasSchedule(((0.0, False),)), dt_out=1e-3,
                 model_options={"springs": "opposed"})
    pr = P["p_r"]
    f_run = float(seal_friction_level(P, pr, pr))
    band_lo, band_hi = f_run / (2 * P["K_spring"]), (1 + P["a_stribeck"]) * f_run / (2 * P["K_spring"])
    x_end = r["x"][-1]
    assert 0.8 * band_lo < x_end < 1.2 * band_hi, (x_end, band_lo, band_hi)
    # stuck: the LuGre law drifts slowly under a steady sub-break-away force (a known property of the
    # single-state model), here by well under 1 µm over 0.4 s, against the ≈ 1 mm the rod travelled
    assert np.ptp(r["x"][r.t > 0.6]) < 1e-6


def test_sine_tracks_with_bounded_signals():
    r = simulate(Sine(0.1e-3, 20.0), t_end=0.1, dt_out=2e-5)
    assert np.max(np.abs(r["x"])) < 0.15e-3
    # 20 Hz is below the ≈ 31 Hz bandwidth: the rod follows with little attenuation and a phase lag
    from analysis.metrics import fundamental
    m = r.t >= 0.05
    a, ph, _ = fundamental(r.t[m], r["x"][m], 20.0)
    a0, ph0, _ = fundamental(r.t[m], r["x_set"][m], 20.0)
    assert 0.85 < a / a0 < 1.05
    assert 0 < np.degrees(ph0 - ph) < 45
    for name in r.names:
        assert np.all(np.isfinite(r[name])), name


@pytest.mark.parametrize("kwargs,match", [
    (dict(t_end=0.0), "t_end"), (dict(t_end=-1.0), "t_end"), (dict(t_end=float("nan")), "t_end"),
    (dict(conditions=Conditions(supply_pressure=-1e6)), "p_s"),
    (dict(conditions=Conditions(supply_pressure=0.2e6, return_pressure=0.3e6)), "p_s"),
    (dict(conditions=Conditions(supply_pressure=3e6, return_pressure=4e6)), "p_s"),
    (dict(conditions=Conditions(temperature=500.0)), "temperature"),
    (dict(conditions=Conditions(fluid="water")), "fluid"),
])
def test_bad_input_is_a_named_value_error_before_integration(kwargs, match, monkeypatch):
    called = []
    monkeypatch.setattr("analysis.simulation.equilibrium", lambda *a, **k: called.append(1))
    with pytest.raises(ValueError, match=match):
        simulate(Step(1e-3), **{"t_end": 0.01, **kwargs})
    assert not called


def test_signal_constructors_validate():
    with pytest.raises(ValueError, match="amplitude"):
        Step(float("inf"))
    with pytest.raises(ValueError, match="frequency"):
        Sine(1e-3, -5.0)


def test_integrator_failure_raises_with_time_and_state(monkeypatch):
    real = _integrator.__wrapped__

    def starving(model, solver, n_out, t_chunk, rtol, atol, max_step):
        F = real(model, solver, n_out, t_chunk, rtol, atol, max_step)
        d = model.dae()
        return ca.integrator("starve", "idas", {**{k: d[k] for k in ("x", "z", "ode", "alg")},
                                                "p": ca.vertcat(model.p, ca.SX.sym("o")), "u": model.u, "t": model.t},
                             0.0, np.linspace(0, t_chunk, n_out + 1), {"max_num_steps": 2})

    monkeypatch.setattr("analysis.simulation._integrator", starving)
    with pytest.raises(SimulationError) as info:
        simulate(Step(1.5e-3), t_end=0.02, dt_out=1e-4, chunk=0.01)
    assert info.value.t_reached is not None and "x" in info.value.last_state
    assert "IDAS failed" in str(info.value)


def test_cli_simulate_json_and_bad_input(tmp_path):
    out = subprocess.run([sys.executable, "-m", "ehsa", "simulate", "--t-end", "0.05", "--out", str(tmp_path),
                          "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    for key in ("final_position_m", "overshoot_pct", "rise_time_s", "settling_time_s", "steady_state_error_m",
                "peak_current_a", "peak_inlet_flow_lpm"):
        assert key in s
    assert (tmp_path / "timeseries.csv").stat().st_size > 1000
    assert (tmp_path / "dashboard.png").read_bytes()[:4] == b"\x89PNG"
    for bad in (["--supply-pressure", "-3"], ["--fluid", "oil"], ["--temperature", "nan"], ["--t-end", "0"],
                ["--amplitude", "abc"], ["--supply-pressure", "0.2", "--return-pressure", "0.3"]):
        r = subprocess.run([sys.executable, "-m", "ehsa", "simulate", "--out", str(tmp_path), *bad],
                           capture_output=True, text=True)
        assert r.returncode == 2, (bad, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_caged_springs_recentre_far_closer_than_opposed_ones():
    """The cage's preload beats stiction down to the cage compliance; opposed springs stop ≈ 1 mm out."""
    runs = {s: simulate(Table((0.0,), (1.5e-3,)), t_end=0.5, scas=ScasSchedule(((0.0, False),)), dt_out=1e-3,
                        model_options={"springs": s})["x"][-1] for s in ("caged", "opposed")}
    assert abs(runs["caged"]) < P["c_cage"] + P["sigma0"] ** -1 * 30.0
    assert runs["opposed"] > 20 * abs(runs["caged"])       # ≈ 1 mm against ≈ 20 µm


def test_external_force_input_constant_function_and_cli(tmp_path, capsys):
    """f_ext: a constant and the same constant as a function of t give the same run; a load applied later
    pushes the rod the way it acts and the loop's stiffness holds it to tens of µm; bad values are refused."""
    import json
    from ehsa.cli import main
    a = simulate(Step(0.0), t_end=0.02, f_ext=100.0, dt_out=1e-4)
    b = simulate(Step(0.0), t_end=0.02, f_ext=lambda t: 100.0 + 0.0 * np.asarray(t), dt_out=1e-4)
    assert np.max(np.abs(a["x"] - b["x"])) == 0.0 and np.all(a["f_ext"] == 100.0)
    assert abs(a["x"][-1]) < 1e-9                  # started at the equilibrium under the load: the PI holds x_set
    rc = main(["simulate", "--amplitude", "0", "--load-force", "-300", "--load-start", "0.01", "--t-end", "0.05",
               "--json", "--out", str(tmp_path)])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["load_force_n"] == -300.0 and d["load_start_s"] == 0.01
    assert -1e-4 < d["final_position_m"] < -1e-6      # pushed toward −x, held close by the servo stiffness
    with pytest.raises(ValueError, match="f_ext"):
        simulate(Step(0.0), t_end=0.01, f_ext=float("inf"))
    assert main(["simulate", "--load-force", "2e7"]) == 2
    assert "load-force" in capsys.readouterr().err


def test_conditional_integration_stops_windup_so_a_fast_integral_does_not_overshoot():
    """A 3 mm step saturates the PI for ≈ 35 ms; with K_i = 1000 1/s a clamp-only integral winds up and the
    rod overshoots by ≈ 3.4 %; conditional integration (no charging while saturated toward the error) keeps
    it below 1 %, and the integral still removes the steady error."""
    from analysis.metrics import step_metrics
    r = simulate(Step(3e-3), t_end=0.3, params=P.with_values(K_i=1000.0), dt_out=1e-4)
    assert np.max(np.abs(r["v_com"])) > 9.9                       # the output did saturate
    assert step_metrics(r.t, r["x"], 3e-3)["overshoot_pct"] < 1.0
    assert abs(r["x"][-1] - 3e-3) < 2e-6
