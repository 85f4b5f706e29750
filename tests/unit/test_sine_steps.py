"""The cost of an IDAS step (issue 14, the 50 Hz sine): parameter-only terms are computed once per run.

The sine's ≈ 114 000 steps a second are set by the physics (bench text: the rod rings on the oil columns
after every clearance crossing and reversal); what the code can lower is the cost of each step.  About
27 % of the residual's operations depend on the parameters alone (fluid properties at the run's
temperature, areas, gains, critical pressures -- power laws and exponentials among them), and IDAS used
to evaluate them in every residual and Jacobian call.  ``hoist_parameter_terms`` computes them once per
run; these tests pin that (they fail if the integrator is built from the plain DAE again) and that the
results are unchanged.
"""
import casadi as ca
import numpy as np
import pytest

from analysis import simulation as S
from analysis.signals import Step
from ehsa_sym.parameters import ParameterSet

_COSTLY = (ca.OP_POW, ca.OP_CONSTPOW, ca.OP_EXP, ca.OP_LOG, ca.OP_SQRT, ca.OP_ACOS, ca.OP_TANH, ca.OP_SIN)


def _parameter_only_ops(f: ca.Function, p_input: int):
    """Operations of ``f`` whose operands depend on input ``p_input`` alone (the others are states etc.)."""
    dep, ops = {}, []
    for k in range(f.n_instructions()):
        op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            dep[o[0]] = i[0] != p_input
        elif op == ca.OP_CONST:
            dep[o[0]] = False
        elif op != ca.OP_OUTPUT:
            d = any(dep[j] for j in i)
            dep[o[0]] = d
            if not d:
                ops.append(op)
    return ops


def test_hoisting_a_hand_example_gives_the_parameter_terms_and_the_same_values():
    p, x = ca.SX.sym("p", 2), ca.SX.sym("x")
    out = ca.vertcat(ca.exp(p[0]) * x + p[1] ** 2 * ca.sin(x), 3 * x)
    q, g, (new,) = S.hoist_parameter_terms(p, [x], [out])
    # the two parameter-only operands of state-dependent operations: e^p0 and p1² (the constant 3 stays)
    qv = np.array(g([0.5, 3.0])).ravel()
    assert sorted(qv.tolist()) == pytest.approx(sorted([np.exp(0.5), 9.0]), rel=1e-15)
    assert q.numel() == 2
    f_old = ca.Function("a", [p, x], [out])
    f_new = ca.Function("b", [q, x], [new])
    for xv in (-1.3, 0.0, 2.7):
        a = np.array(f_old([0.5, 3.0], xv)).ravel()
        b = np.array(f_new(qv, xv)).ravel()
        assert np.array_equal(a, b)
        assert a[0] == pytest.approx(np.exp(0.5) * xv + 9.0 * np.sin(xv), rel=1e-14)   # hand value
    # nothing of p is left inside the new expression
    assert not ca.depends_on(new, p)


def test_the_integrators_residual_holds_no_parameter_only_work():
    """IDAS's DAE (the oracle of the time-scaled integrator) computes no parameter-only power law,
    exponential, logarithm, root or trigonometric term; the plain DAE has them (so the test would fail if
    the integrator were built from it again), and the hoisted residual is ≥ 20 % shorter."""
    m = S.get_model()
    d = m.dae()
    plain = ca.Function("plain", [ca.vertcat(d["x"], d["z"], m.u, m.t), d["p"]], [d["ode"], d["alg"]])
    plain_costly = [op for op in _parameter_only_ops(plain, 1) if op in _COSTLY]
    assert len(plain_costly) >= 20                     # measured: 29 (exp, sqrt, pow, log, …)
    F = S._integrator(m, "idas", 100, 0.01, S.DEFAULT_RTOL, S.DEFAULT_ATOL, S._max_step_points(100, 1e-4) * 1e-4)
    oracle = F.F.oracle()                               # (t, x, z, p, u) → (ode, alg, …)
    p_in = [oracle.name_in(i) for i in range(oracle.n_in())].index("p")
    hoisted_costly = [op for op in _parameter_only_ops(oracle, p_in) if op in _COSTLY]
    assert hoisted_costly == []
    # t_off and h enter the time scaling only (products and sums), everything else of p is a hoisted term
    assert oracle.n_instructions() < 0.8 * plain.n_instructions()


def test_hoisted_residual_equals_the_plain_one_at_random_states():
    m = S.get_model()
    d = m.dae()
    q, g, ode, alg = S._hoisted_dae(m)
    params = S.Conditions(temperature=253.15).apply(ParameterSet())     # not the default temperature
    p = m.parameter_vector(params)
    f0 = ca.Function("a", [d["x"], d["z"], d["p"], m.u, m.t], [d["ode"], d["alg"]])
    f1 = ca.Function("b", [d["x"], d["z"], q, m.u, m.t], [ode, alg])
    qv = g(p)
    rng = np.random.default_rng(7)
    for _ in range(10):
        x = rng.uniform(-1.5, 1.5, m.x.numel())
        z = rng.uniform(-1.5, 1.5, m.z.numel())
        u = rng.uniform(-1.0, 1.0, m.u.numel())
        t = rng.uniform(0.0, 1.0)
        a = np.concatenate([np.array(v).ravel() for v in f0(x, z, p, u, t)])
        b = np.concatenate([np.array(v).ravel() for v in f1(x, z, qv, u, t)])
        ok = np.isfinite(a)
        assert ok.sum() > 0.8 * a.size
        assert np.array_equal(a[ok], b[ok])


def test_a_run_with_other_parameters_uses_its_own_terms():
    """The terms are computed from each run's parameters (not kept from the first run): a stiffer
    spring preload and a hotter fluid give a different trajectory from the defaults, and a second
    default run gives the first one again exactly."""
    sig = Step(1.5e-3)
    a = S.simulate(sig, t_end=0.02)
    b = S.simulate(sig, t_end=0.02, conditions=S.Conditions(temperature=353.15),
                   params=ParameterSet().with_values(F_spring0=150.0))
    c = S.simulate(sig, t_end=0.02)
    assert np.array_equal(a["x"], c["x"])
    assert np.max(np.abs(a["x"] - b["x"])) > 1e-6


def test_the_cheapest_run_within_the_bound_is_read_from_the_work_precision_data():
    from bench.report import _cheapest_at_bound
    wp = {"curves": {"ours": [{"rtol": 1e-3, "error_m": 5e-7, "wall": {"median": 0.3, "cpu_median": 0.10}},
                              {"rtol": 2e-4, "error_m": 4e-8, "wall": {"median": 0.4, "cpu_median": 0.12}},
                              {"rtol": 1e-4, "error_m": 1e-8, "wall": {"median": 0.5, "cpu_median": 0.13}}],
                     "scipy": [{"rtol": 1e-3, "failed": "x"}, {"rtol": 1e-4, "error_m": 2e-7, "wall": {"median": 2.0}}]}}
    best = _cheapest_at_bound(wp)
    assert best["ours"]["rtol"] == 2e-4            # the 1e-3 run is cheaper but misses the 0.1 µm bound
    assert "scipy" not in best                     # no run of it within the bound


@pytest.mark.skipif(__import__("bench.idas_monitor", fromlist=["available"]).available() is not None,
                    reason="the IDAS step monitor needs libsundials-dev and a C compiler")
def test_the_step_monitor_integrates_the_same_dae_as_simulate(tmp_path):
    """The monitor (system SUNDIALS IDAS, one-step mode) and simulate() (CasADi's IDAS) on the first 50 ms
    of the sine: two IDAS runs of the same DAE with the same tolerances agree on the rod (within the 0.1 µm
    bound) and on the number of steps (within 10 %); every step has an order 1–5 and a positive size."""
    from bench import idas_monitor as M
    from bench.cases import scenarios
    h = M.step_history("sine", t_end=0.05, workdir=tmp_path)
    r = S.simulate(scenarios()["sine"], t_end=0.05)
    assert abs(h["totals"]["nsteps"] / r.stats["nsteps"] - 1) < 0.10
    assert set(np.unique(h["q"])) <= {1, 2, 3, 4, 5} and np.all(h["h"] > 0)
    assert np.all(np.diff(h["t"]) > 0) and h["t"][-1] == pytest.approx(0.05, rel=1e-12)
    x_at = np.interp(r.t[1:], h["t"], h["x"])
    assert np.max(np.abs(x_at - r["x"][1:])) < 1e-7
    assert np.ptp(r["x"]) > 1e-4                  # the rod really moves in the window


@pytest.mark.skipif(__import__("bench.idas_monitor", fromlist=["available"]).available() is not None,
                    reason="the C driver needs libsundials-dev and a C compiler")
def test_the_c_driver_integrates_the_same_dae_as_simulate(tmp_path):
    """The plain C driver (system IDAS, KLU and dense LU) on the first 50 ms of the sine: the same DAE as
    simulate() gives IDAS (hoisted parameter terms) — the rod at 50 ms within the 0.1 µm bound of
    simulate()'s, the step counts within 10 %, and a CPU time per step for each linear solver."""
    from bench import idas_monitor as M
    from bench.cases import scenarios
    d = M.driver_cost("sine", t_end=0.05, reps=1, workdir=tmp_path)
    if d["status"].startswith("skipped"):
        pytest.skip(d["status"])
    r = S.simulate(scenarios()["sine"], t_end=0.05)
    for key in ("klu", "dense"):
        assert abs(d[key]["nsteps"] / r.stats["nsteps"] - 1) < 0.10
        assert abs(d[key]["x_end_m"] - r["x"][-1]) < 1e-7
        assert d[key]["us_per_step"] > 0
    assert np.ptp(r["x"]) > 1e-4
