"""The benchmark cases.  Each function measures one thing and returns a JSON-ready dict.

Conventions
-----------
* Wall times by ``time.perf_counter`` with the garbage collector off (``bench.timing``), one process,
  one thread (``python -m bench`` pins the BLAS thread pools to 1 before numpy is imported).
* Errors are the maximum absolute rod-position error [m] on a common output grid against a
  tight-tolerance IDAS reference (rtol = atol = 1e-10 on the O(1)-scaled states), whose own
  uncertainty is estimated against rtol = atol = 1e-12 and reported with it.
* Every timed run of ``simulate`` is *warm* (its integrator and signal map already built and cached):
  build costs are measured separately (:func:`build_times`).
"""
from __future__ import annotations

import contextlib
import math
import os
import time

import numpy as np

from analysis import simulation as S
from analysis.signals import Sine, Step, Trapezoid, _Signal
from ehsa_sym.model import SETPOINT_INPUTS, build_model
from ehsa_sym.parameters import ParameterSet

from . import fixed_step
from .numpy_model import NUMPY_OPTIONS, from_casadi_model, segments_tuple
from .timing import Series, interleave, summary, timed, traced_peak

REF_TOL = 1e-10          # reference: IDAS rtol = atol on the scaled states
REF_CHECK_TOL = 1e-12    # the reference's own error is estimated against this
OURS_RTOL, OURS_ATOL = S.DEFAULT_RTOL, S.DEFAULT_ATOL      # simulate() defaults
CMP_DT = 1e-4            # output grid of the method comparison [s]
FIX_DT = 2e-5            # output grid of the fixed-step comparison [s] (every 20th step of 1 µs)
SCIPY_LADDER = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
OURS_LADDER = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
FIRST_STEP = 1e-6        # solve_ivp first step [s]


def thesis_trapezoid():
    """The thesis's trapezoid as analysis.validation defines it (−2 mm, ramps at TRAPEZOID_RATE = 0.05 m/s,
    0.3 s hold, from 10 ms); without that module, the issue's Trapezoid(−2 mm, 40 ms, 0.2 s, t0 = 10 ms)."""
    try:
        from analysis import validation as V
    except ImportError:  # pragma: no cover - the validation module is part of the tree now
        return Trapezoid(-2e-3, 0.04, 0.2, t0=0.01)
    rate = float(getattr(V, "TRAPEZOID_RATE", 0.05))
    return Trapezoid(-2e-3, 2e-3 / rate, 0.3, t0=0.01)      # as in analysis.validation.trapezoid


def scenarios():
    """The three 1-s thesis scenarios of §3.1.4 (20 °C, 17 MPa, MIL-PRF-83282)."""
    return {"step": Step(1.5e-3), "trapezoid": thesis_trapezoid(), "sine": Sine(0.5e-3, 50.0)}


# ------------------------------------------------------------------------------------------------
# shared helpers
# ------------------------------------------------------------------------------------------------

class ExactTiming(_Signal):
    """A pass-through set point (kept for the comparison code's API).

    ``simulate()`` used to fill input column k with the segment active at t_k while CasADi applies
    column k on the interval (t_{k-1}, t_k]; this wrapper shifted the segments to compensate.  Since
    ``simulate()`` now shifts the columns itself (analysis/simulation.py), every method solves the same
    equations with the plain signal, and this wrapper returns the segments unchanged.
    """

    def __init__(self, signal, dt):
        self.signal, self.dt = signal, float(dt)
        self.kind = getattr(signal, "kind", "signal")

    def initial_value(self):
        return self.signal.initial_value()

    def segments(self, t_end):
        return self.signal.segments(t_end)

    def __repr__(self):
        return f"ExactTiming({self.signal!r}, dt={self.dt:g})"


class Setup:
    """Model, parameters and starting equilibrium of one scenario (the same for every method)."""

    def __init__(self, signal, model=None):
        self.signal = signal
        self.cond = S.Conditions()
        self.params = self.cond.apply(ParameterSet())
        self.model = S.get_model() if model is None else model
        self.pvec = self.model.parameter_vector(self.params)
        u0 = self.model.input_vector(x_set_c0=signal.initial_value())
        self.x0, self.z0 = S.equilibrium(self.model, self.params, u0)
        self.ix = self.model.state_names.index("x")
        self.xscale = float(self.model.state_scale[self.ix])

    def inputs(self, t_left, tol):
        """Input matrix (n_u × len(t_left)) for intervals starting at ``t_left``: the segment active there,
        a boundary within ``tol`` counting as reached (a grid rounding error must not miss a breakpoint)."""
        m = self.model
        t = np.asarray(t_left, float)
        U = np.zeros((len(m.input_names), t.size))
        for seg in self.signal.segments(float(t.max()) + 1.0):
            msk = (t >= seg.t_start - tol) & (t < seg.t_stop - tol)
            for key, val in zip(SETPOINT_INPUTS, (seg.c0, seg.c1, seg.amp, seg.freq, seg.phase)):
                U[m.input_names.index(key), msk] = val
        U[m.input_names.index("scas")] = 1.0
        return U

    def simulate(self, t_end, dt_out, rtol=OURS_RTOL, atol=OURS_ATOL, initial=None, exact=True):
        """simulate() from the equilibrium (or ``initial``), exact segment timing unless ``exact=False``."""
        sig = ExactTiming(self.signal, dt_out) if exact else self.signal
        init = (self.x0, self.z0) if initial is None else initial
        return S.simulate(sig, t_end=t_end, conditions=self.cond, dt_out=dt_out, rtol=rtol, atol=atol, initial=init,
                          model_options=self.model.options_structural())


def _grid(t_end, dt):
    n = int(round(t_end / dt))
    return np.arange(n + 1) * (t_end / n)


def _err(x, x_ref):
    return float(np.max(np.abs(np.asarray(x) - np.asarray(x_ref))))


_REF_CACHE: dict = {}


def reference(setup: Setup, t_end, dt, check=True, exact=True):
    """Reference rod position on the grid, and its estimated error (vs rtol 1e-12); cached per run."""
    key = (repr(setup.signal), repr(sorted(setup.model.options.items())), float(t_end), float(dt), bool(check),
           bool(exact))
    if key in _REF_CACHE:
        return _REF_CACHE[key]
    t0 = time.perf_counter()
    r = setup.simulate(t_end, dt, rtol=REF_TOL, atol=REF_TOL, exact=exact)
    wall = time.perf_counter() - t0
    out = {"x": r["x"], "t": r.t, "rtol": REF_TOL, "atol": REF_TOL, "wall_s": wall, "nsteps": r.stats["nsteps"],
           "states": r.states, "alg": r.alg}
    if check:
        r2 = setup.simulate(t_end, dt, rtol=REF_CHECK_TOL, atol=REF_CHECK_TOL, exact=exact)
        out["self_error_m"] = _err(r["x"], r2["x"])
        out["check_rtol"] = REF_CHECK_TOL
    _REF_CACHE[key] = out
    return out


def _public(ref):
    return {k: v for k, v in ref.items() if k not in ("x", "t", "states", "alg")}


# ------------------------------------------------------------------------------------------------
# 1. build
# ------------------------------------------------------------------------------------------------

def build_times(rounds=3) -> dict:
    """Symbolic construction and CasADi Function / integrator creation, each timed from scratch."""
    model = S.get_model()

    def build():
        return build_model(**{k: v for k, v in model.options.items() if k != "fluid"}, fluid=model.fluid.name)

    def integ():          # the interpreted integrator, created from the expressions
        old = os.environ.get("EHSA_COMPILE")
        os.environ["EHSA_COMPILE"] = "0"
        try:
            return S._scaled_integrator.__wrapped__(model, "idas", 500, OURS_RTOL, OURS_ATOL, 500.0)
        finally:
            os.environ.pop("EHSA_COMPILE") if old is None else os.environ.__setitem__("EHSA_COMPILE", old)

    def integ_cached():   # the compiled integrator, reloaded from the on-disk cache
        return S._scaled_integrator.__wrapped__(model, "idas", 500, OURS_RTOL, OURS_ATOL, 500.0)

    def sigmap():
        return model.signal_function().map(50001)

    def rootf():
        return S._rootfinders.__wrapped__(model)

    def jacf():
        from analysis import linearise as L
        return L._jacobian_function.__wrapped__(model, ("v_fb",))

    def cold():
        for f in (S.get_model, S._integrator, S._scaled_integrator, S._signal_map, S._rootfinders,
                  S._dae_digest, S._direct_signals):
            f.cache_clear()
        S._LAST_EQUILIBRIUM.clear()
        return S.simulate(Step(1.5e-3), t_end=1.0)

    def warm():
        return S.simulate(Step(1.5e-3), t_end=1.0)

    integ_cached()                          # fills the cache if it is empty (compiles once)
    cases = {"build_model": build, "integrator_creation": integ, "integrator_load_compiled": integ_cached,
             "signal_map_creation": sigmap,
             "rootfinder_creation": rootf, "jacobian_function_creation": jacf,
             "simulate_step_1s_cold": cold, "simulate_step_1s_warm": warm}
    ser = interleave(cases, rounds)
    m = S.get_model()
    res = {k: s.stats() for k, s in ser.items()}
    out = {"times": res,
           "notes": {
               "build_model": "ehsa_sym.build_model(): SX expressions of the DAE and its 43 signals",
               "integrator_creation": "casadi.integrator('idas'), interpreted (EHSA_COMPILE=0), over simulate()'s "
                                      "default chunk (500 outputs) incl. the time scaling",
               "integrator_load_compiled": "the compiled integrator reloaded from the on-disk cache "
                                           "(analysis/compiled.py; the JIT compile itself happens once per machine)",
               "signal_map_creation": "signal Function + map over 50001 output points",
               "rootfinder_creation": "equilibrium solvers: Newton, KINSOL and the Ipopt fallback",
               "jacobian_function_creation": "the linearisation's AD Jacobian Function",
               "simulate_step_1s_cold": "first simulate(Step(1.5 mm), 1 s) with every in-process cache cleared "
                                        "(build + integrator load from disk + equilibrium + solve)",
               "simulate_step_1s_warm": "the same call again (caches warm): the solve alone"},
           "model_size": {"states": m.x.numel(), "algebraic": m.z.numel(), "inputs": m.u.numel(),
                          "parameters": m.p.numel(), "signals": len(m.signals),
                          "residual_instructions": int(m.residual_function().n_instructions()),
                          "signal_instructions": int(m.signal_function().n_instructions())}}
    med = {k: v["median"] for k, v in res.items()}
    out["build_total_s"] = med["build_model"] + med["integrator_creation"] + med["signal_map_creation"] \
        + med["rootfinder_creation"]
    return out


# ------------------------------------------------------------------------------------------------
# 2. the 1-s thesis scenarios through simulate() (real-time factor)
# ------------------------------------------------------------------------------------------------

@contextlib.contextmanager
def instrument_simulate():
    """Patch analysis.simulation's helpers to time the phases of simulate() (equilibrium, integrator
    calls, signal evaluation); yields the dict that collects the times and the IDAS call statistics."""
    acc = {"equilibrium_s": 0.0, "integrator_s": 0.0, "integrator_calls": 0, "signals_s": 0.0,
           "t_wall_daeF": 0.0, "t_wall_jacF": 0.0, "n_call_daeF": 0, "n_call_jacF": 0}
    orig_eq, orig_int, orig_map = S.equilibrium, S._integrator, S._signal_map

    def eq(*a, **k):
        t0 = time.perf_counter()
        try:
            return orig_eq(*a, **k)
        finally:
            acc["equilibrium_s"] += time.perf_counter() - t0

    class _F:
        def __init__(self, F):
            self.F = F

        def __call__(self, **kw):
            t0 = time.perf_counter()
            try:
                return self.F(**kw)
            finally:
                acc["integrator_s"] += time.perf_counter() - t0
                acc["integrator_calls"] += 1
                try:
                    st = self.F.stats()
                    for k in ("t_wall_daeF", "t_wall_jacF", "n_call_daeF", "n_call_jacF"):
                        acc[k] += st.get(k, 0)
                except RuntimeError:
                    pass

        def run(self, *a):
            # the buffered call's statistics carry no per-call function timings: only the wall time here
            t0 = time.perf_counter()
            try:
                return self.F.run(*a)
            finally:
                acc["integrator_s"] += time.perf_counter() - t0
                acc["integrator_calls"] += 1
                acc["buffered_calls"] = acc.get("buffered_calls", 0) + 1

        def stats(self):
            return self.F.stats()

    class _M:
        def __init__(self, F):
            self.F = F

        def __call__(self, *a):
            t0 = time.perf_counter()
            try:
                return self.F(*a)
            finally:
                acc["signals_s"] += time.perf_counter() - t0

    S.equilibrium = eq
    S._integrator = lambda *a: _F(orig_int(*a))
    S._signal_map = lambda *a: _M(orig_map(*a))
    try:
        yield acc
    finally:
        S.equilibrium, S._integrator, S._signal_map = orig_eq, orig_int, orig_map


def _with_x(r):
    r["x"]
    return r


def _with_all(r):
    dict(r.signals.items())
    return r


def scenario_runs(rounds=3, with_reference=True, one_chunk=True, trace=True) -> dict:
    """Each 1-s scenario by ``simulate()`` with its defaults (dt_out 0.1 ms, rtol 1e-4): wall, RTF, stats.

    Also: the same with a sparse output grid (1 ms) to separate the output cost, a phase breakdown
    (instrumented run), and the error against the reference on the default grid.
    """
    out = {}
    sigs = scenarios()
    for name, sig in sigs.items():
        # warm-up: builds and caches the integrators (the 1-s runs: one 10 000-point chunk at 0.1 ms, one
        # 1000-point chunk at 1 ms, twenty 500-point chunks with chunk=0.05)
        S.simulate(sig, t_end=1.0)
        S.simulate(sig, t_end=1.0, dt_out=1e-3)
        if one_chunk:
            S.simulate(sig, t_end=0.05)
    cases = {}
    for name, sig in sigs.items():
        # each timed run reads the rod position (signals are computed on demand: reading x costs nothing more)
        cases[f"{name}/default"] = (lambda s=sig: _with_x(S.simulate(s, t_end=1.0)))
        cases[f"{name}/dt_out_1ms"] = (lambda s=sig: _with_x(S.simulate(s, t_end=1.0, dt_out=1e-3)))
        cases[f"{name}/all_signals"] = (lambda s=sig: _with_all(S.simulate(s, t_end=1.0)))
        if one_chunk:      # the former default: twenty 500-point chunks (chunk=0.05 at the 0.1-ms grid)
            cases[f"{name}/chunk_500"] = (lambda s=sig: _with_x(S.simulate(s, t_end=1.0, chunk=0.05)))
    ser = interleave(cases, rounds)
    for name, sig in sigs.items():
        d = ser[f"{name}/default"]
        d1 = ser[f"{name}/dt_out_1ms"]
        r = d.last
        st = d.stats()
        entry = {"signal": repr(sig), "t_end_s": 1.0, "dt_out_s": float(r.t[1] - r.t[0]), "rtol": OURS_RTOL, "atol": OURS_ATOL,
                 "wall": st, "rtf": st["median"] / 1.0,
                 "integrator_steps": r.stats["nsteps"], "residual_evals": r.stats["nfevals"],
                 "jacobian_evals": r.stats["njevals"], "retries": r.stats["retries"], "chunks": r.stats.get("chunks"),
                 "wall_dt_out_1ms": d1.stats(), "rtf_dt_out_1ms": d1.stats()["median"],
                 "wall_all_signals": ser[f"{name}/all_signals"].stats(),
                 "timed_run": "simulate(sig, t_end=1.0) then res['x'] (all_signals: every named signal evaluated)"}
        if one_chunk:
            entry["wall_chunk_500"] = ser[f"{name}/chunk_500"].stats()
            entry["integrator_steps_chunk_500"] = ser[f"{name}/chunk_500"].last.stats["nsteps"]
        if trace:
            _, entry["python_heap_peak_mib"] = traced_peak(lambda: S.simulate(sig, t_end=1.0))
        with instrument_simulate() as acc:
            t0 = time.perf_counter()
            S.simulate(sig, t_end=1.0)
            tot = time.perf_counter() - t0
        acc["total_s"] = tot
        if acc.get("buffered_calls"):
            for k in ("t_wall_daeF", "t_wall_jacF", "n_call_daeF", "n_call_jacF"):
                acc[k] = None
        acc["other_s"] = tot - acc["equilibrium_s"] - acc["integrator_s"] - acc["signals_s"]
        acc["other_note"] = "input grid, chunk bookkeeping, finiteness checks (signals: none requested here)"
        entry["breakdown"] = acc
        if with_reference:
            # reference on the run's own output grid, with the same input timing
            ref = reference(Setup(sig), 1.0, float(r.t[1] - r.t[0]), check=False, exact=False)
            entry["error_vs_reference_m"] = _err(r["x"], ref["x"])
            entry["reference_nsteps"] = ref["nsteps"]
        out[name] = entry
    return out


def tolerance_sweep(name="sine", rtols=(1e-4, 1e-5, 1e-6, 1e-8), rounds=2, t_end=1.0) -> dict:
    """Cost and accuracy of ours against rtol (atol = rtol/10) for one scenario (0.1 ms grid)."""
    sig = scenarios()[name]
    setup = Setup(sig)
    ref = reference(setup, t_end, CMP_DT, check=False, exact=False)
    cases = {}
    for rt in rtols:
        setup.simulate(min(t_end, 0.05), CMP_DT, rtol=rt, atol=rt / 10, exact=False)
        cases[rt] = (lambda rt=rt: setup.simulate(t_end, CMP_DT, rtol=rt, atol=rt / 10, exact=False))
    ser = interleave(cases, rounds)
    rows = []
    for rt in rtols:
        r = ser[rt].last
        rows.append({"rtol": rt, "atol": rt / 10, "wall": ser[rt].stats(), "nsteps": r.stats["nsteps"],
                     "error_m": _err(r["x"], ref["x"])})
    return {"scenario": name, "t_end_s": t_end, "dt_out_s": CMP_DT, "rows": rows}


def smoothing_sensitivity(name="sine", t_end=0.2, variants=None) -> dict:
    """IDAS steps of ours when one smoothing width / contact parameter is changed (diagnosis only)."""
    variants = variants or [("default", {}), ("w_stop_jp ×10", {"w_stop_jp": 1e-5}),
                            ("K_stop_jp ÷10", {"K_stop_jp": 7.073e4}),
                            ("b_a ×4 (armature damping)", {"b_a": 2.24}),
                            ("v_coulomb ×10", {"v_coulomb": 2e-2}), ("w_sat ×10", {"w_sat": 0.5}),
                            ("w_es ×20", {"w_es": 1e-4})]
    sig = scenarios()[name]
    P = ParameterSet()
    modes = {}
    for label, k in (("free", P["K_f"]), ("on_stop", P["K_f"] + P["K_stop_jp"])):
        wn = math.sqrt(k / P["J_a"])
        modes[label] = {"f_hz": wn / (2 * math.pi), "zeta": P["b_a"] / (2 * math.sqrt(k * P["J_a"]))}
    rows = []
    for label, kw in variants:
        params = ParameterSet().with_values(**kw) if kw else None
        S.simulate(sig, t_end=t_end, dt_out=1e-3, params=params)
        s = timed(S.simulate, sig, t_end=t_end, dt_out=1e-3, params=params)
        rows.append({"variant": label, "values": kw, "wall_s": s.wall, "nsteps": s.value.stats["nsteps"],
                     "residual_evals": s.value.stats["nfevals"]})
    return {"scenario": name, "t_end_s": t_end, "rows": rows, "armature_modes": modes}


def step_density(name="sine", t_end=0.2, window=5e-4) -> dict:
    """IDAS steps per ``window`` along a run, against the jet-pipe position (is it on its stop?)."""
    setup = Setup(scenarios()[name])
    m = setup.model
    F = S._integrator(m, "idas", 1, window, OURS_RTOL, OURS_ATOL, window)
    sf = m.signal_function(["x_jp", "v_com"])
    P = setup.params
    x_stop = P["k_jp_sat"] * P["x_jp_max"]
    xk, zk = setup.x0, setup.z0
    n = int(round(t_end / window))
    steps, on_stop = [], []
    for k in range(n):
        tk = k * window
        u = setup.inputs(np.array([tk]), 0.5 * window)
        o = F(x0=xk, z0=zk, p=np.concatenate([setup.pvec, [tk]]), u=np.hstack([u, u]))
        xk, zk = np.array(o["xf"])[:, -1], np.array(o["zf"])[:, -1]
        steps.append(int(F.stats()["nsteps"]))
        xjp, _ = (float(v) for v in sf(xk, zk, u[:, 0], setup.pvec, tk + window))
        on_stop.append(abs(xjp) > 0.99 * x_stop)
    steps, on_stop = np.array(steps), np.array(on_stop)
    half = n // 2                         # second half: past the start-up transient
    st, os_ = steps[half:], on_stop[half:]
    return {"scenario": name, "window_s": window, "t_end_s": t_end,
            "fraction_on_stop": float(np.mean(os_)),
            "steps_per_window_on_stop_median": float(np.median(st[os_])) if os_.any() else None,
            "steps_per_window_off_stop_median": float(np.median(st[~os_])) if (~os_).any() else None,
            "steps_per_window_max": int(st.max()),
            "mean_step_on_stop_us": float(window / np.median(st[os_]) * 1e6) if os_.any() else None,
            "note": "second half of the run; a window counts as on the stop when |x_jp| > 0.99·k_jp_sat·x_jp_max "
                    "at its end; each window is a fresh IDAS call (a restart), so counts are slightly high"}


def signal_eval_check(rounds=2, t_end=1.0) -> dict:
    """simulate()'s signal evaluation (one map over 50 001 points) against the same map per 2501-point chunk."""
    m = S.get_model()
    r = S.simulate(Step(1.5e-3), t_end=t_end, dt_out=2e-5)
    n = r.t.size
    X = r.states / m.state_scale[:, None]
    Z = r.alg / m.alg_scale[:, None]
    U = np.zeros((m.u.numel(), n))
    U[m.input_names.index("x_set_c0")] = 1.5e-3
    U[m.input_names.index("scas")] = 1.0
    pv = m.parameter_vector(r.params)
    t = r.t[None, :]
    sf = m.signal_function()
    whole = sf.map(n)
    part = sf.map(2501)

    def one_map():
        return [np.array(v).ravel() for v in whole(X, Z, U, pv, t)]

    def chunked():
        outs = []
        for k in range(0, n - 1, 2500):
            sl = slice(k, k + 2501)
            outs.append([np.array(v).ravel() for v in part(X[:, sl], Z[:, sl], U[:, sl], pv, t[:, sl])])
        return outs

    one_map(), chunked()
    ser = interleave({"one_map_50001": one_map, "chunked_2501": chunked}, rounds)
    create = timed(lambda: sf.map(n))
    return {"points": int(n), "signals": len(m.signals), "one_map_50001": ser["one_map_50001"].stats(),
            "chunked_2501": ser["chunked_2501"].stats(), "map_creation_50001": {"wall_s": create.wall,
                                                                                "rss_peak_mib": create.rss_peak_mib}}


def input_timing_check() -> dict:
    """Evidence for the input-column offset of simulate(): CasADi's convention, and its effect on the trapezoid."""
    import casadi as ca
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    F = ca.integrator("conv", "cvodes", {"x": x, "u": u, "ode": u}, 0.0, np.array([0.0, 1.0, 2.0]))
    xf = np.array(F(x0=0, u=np.array([[10.0, 20.0, 30.0]]))["xf"]).ravel().tolist()
    setup = Setup(thesis_trapezoid())
    rows = []
    for dt in (2e-5, 1e-4):
        a = setup.simulate(0.1, dt, rtol=1e-9, atol=1e-9, exact=False)
        b = setup.simulate(0.1, dt, rtol=1e-9, atol=1e-9, exact=True)
        rows.append({"dt_out_s": dt, "max_dx_m": _err(a["x"], b["x"]),
                     "set_point_jump_m": float(setup.signal.rate) * dt})
    return {"casadi_cvodes_xdot_u_grid_0_1_2_u_10_20_30": xf,
            "meaning": "x(1) = 20: input column k acts on the interval (t_{k-1}, t_k] that ends at output k",
            "simulate_convention": "simulate() fills column k with the set point of [t_k, t_{k+1})",
            "trapezoid_plain_vs_exact": rows}


def jit_sensitivity(name="sine", t_end=0.2, rounds=3) -> dict:
    """Diagnosis: the IDAS integrator of simulate() with its DAE functions JIT-compiled (gcc) vs the SX VM."""
    import casadi as ca
    setup = Setup(scenarios()[name])
    m = setup.model
    n = int(round(t_end / CMP_DT))
    grid = np.linspace(0.0, t_end, n + 1)
    U = setup.inputs(np.concatenate([[0.0], grid[:-1]]), 0.5 * CMP_DT)
    base = {"reltol": OURS_RTOL, "abstol": OURS_ATOL, "max_num_steps": 100000, "calc_ic": True}
    variants = {"sx_vm": dict(base),
                "jit_O1": dict(base, jit=True, compiler="shell", jit_options={"flags": ["-O1"], "verbose": False})}
    runners, builds = {}, {}
    for k, o in variants.items():
        t0 = time.perf_counter()
        try:
            from analysis.compiled import _scratch_dir
            with _scratch_dir():                                     # the compiler's files out of the cwd
                F = ca.integrator(f"bench_{k}", "idas", m.dae(), 0.0, grid, o)
                F(x0=setup.x0, z0=setup.z0, p=setup.pvec, u=U)      # first call compiles (JIT)
        except Exception as exc:  # noqa: BLE001 - no compiler: record
            return {"status": f"JIT not available: {type(exc).__name__}: {str(exc)[:200]}"}
        builds[k] = time.perf_counter() - t0
        runners[k] = (lambda F=F: (F(x0=setup.x0, z0=setup.z0, p=setup.pvec, u=U), F.stats())[1])
    ser = interleave(runners, rounds)
    out = {"scenario": name, "t_end_s": t_end, "variants": {}}
    for k in variants:
        st = ser[k].last
        out["variants"][k] = {"wall": ser[k].stats(), "first_call_incl_build_s": builds[k], "nsteps": st["nsteps"],
                              "t_wall_daeF": st.get("t_wall_daeF"), "t_wall_jacF": st.get("t_wall_jacF")}
    out["speedup_jit"] = out["variants"]["sx_vm"]["wall"]["median"] / out["variants"]["jit_O1"]["wall"]["median"]
    return out


# ------------------------------------------------------------------------------------------------
# 3. the same model by IDAS, scipy (BDF, LSODA) and the fixed-step method
# ------------------------------------------------------------------------------------------------

def _core_runner(setup: Setup, t_end, dt, rtol=OURS_RTOL, atol=OURS_ATOL):
    """IDAS alone, one call over the window (states only): the integrator inside simulate()."""
    n = int(round(t_end / dt))
    F = S._integrator(setup.model, "idas", n, t_end, rtol, atol, t_end)
    t = _grid(t_end, dt)
    # CasADi applies input column k on (t_{k-1}, t_k]: give it the segment of that interval
    U = setup.inputs(np.concatenate([[0.0], t[:-1]]), 0.5 * dt)
    p = np.concatenate([setup.pvec, [0.0]])

    def run():
        o = F(x0=setup.x0, z0=setup.z0, p=p, u=U)
        X = np.array(o["xf"])
        return X, F.stats()

    return run


def _scipy_runner(setup: Setup, nm, method, t_end, dt, rtol, atol):
    from scipy.integrate import solve_ivp
    t = _grid(t_end, dt)
    segs = segments_tuple(setup.signal, t_end)
    z0 = setup.z0 * setup.model.alg_scale

    def run():
        nm.reset_counters()
        nm._q_last = list(z0[0::2])
        nm._pjp_last = list(z0[1::2])
        rhs = nm.make_rhs(segs)
        # first_step: from a rest state the forcing enters only through t, and solve_ivp's initial-step
        # guess (from f(t0, y0) = 0) would step over the start of the sine entirely
        sol = solve_ivp(rhs, (0.0, t_end), setup.x0, method=method, t_eval=t, rtol=rtol, atol=atol,
                        first_step=FIRST_STEP)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
        return sol, {"nfev": int(sol.nfev), "njev": int(sol.njev), "nlu": int(sol.nlu), "n_rhs": nm.n_rhs,
                     "newton_iterations": nm.n_newton, "brentq_fallbacks": nm.n_brentq}

    return run


def method_comparison(name, t_end, rounds=3, dt=CMP_DT, scipy_methods=("BDF", "LSODA"), ladder=SCIPY_LADDER,
                      trace=True, trace_scipy=True, log=None) -> dict:
    """Ours (simulate), IDAS core, scipy BDF/LSODA on one scenario window, side by side.

    scipy's rtol is tightened along ``ladder`` (atol = rtol/10, on the same scaled states) until its
    error is no larger than ours; the accepted run is the first timing sample, the rest interleaved.
    """
    log = log or (lambda *a: None)
    sig = scenarios()[name]
    # the plain-Python twin implements the bridge receivers and the tanh friction only: every method of this
    # comparison runs that model (NUMPY_OPTIONS), so the ratios compare integrators on one model
    setup = Setup(sig, model=S.get_model(**NUMPY_OPTIONS))
    ref = reference(setup, t_end, dt)
    nm = from_casadi_model(setup.model, setup.params)
    ours = lambda: setup.simulate(t_end, dt)
    core = _core_runner(setup, t_end, dt)
    ours()
    core()                                            # warm
    series = {k: Series(k) for k in ("ours", "ours_core")}
    s_ours = timed(ours)
    series["ours"].add(s_ours)
    err_ours = _err(s_ours.value["x"], ref["x"])
    s_core = timed(core)
    series["ours_core"].add(s_core)
    X, st_core = s_core.value
    err_core = _err(X[setup.ix] * setup.xscale, ref["x"])
    out = {"scenario": name, "window_s": t_end, "dt_out_s": dt,
           "reference": _public(ref),
           "ours": {"api": "simulate(initial=equilibrium)", "rtol": OURS_RTOL, "atol": OURS_ATOL,
                    "error_m": err_ours},
           "ours_core": {"api": "the IDAS integrator alone, one call over the window, states only",
                         "rtol": OURS_RTOL, "atol": OURS_ATOL, "error_m": err_core}}
    runners = {"ours": ours, "ours_core": core}
    for meth in scipy_methods:
        key = "scipy_" + meth.lower()
        tried = []
        chosen = None
        for rt in ladder:
            run = _scipy_runner(setup, nm, meth, t_end, dt, rt, rt / 10)
            try:
                s = timed(run)
            except RuntimeError as exc:
                tried.append({"rtol": rt, "failed": str(exc)[:200]})
                continue
            e = _err(s.value[0].y[setup.ix] * setup.xscale, ref["x"])
            tried.append({"rtol": rt, "atol": rt / 10, "error_m": e, "wall_s": s.wall})
            log(f"    {name} {meth} rtol {rt:g}: error {e:.3g} m (ours {err_ours:.3g} m), {s.wall:.2f} s")
            chosen = (rt, run, s, e)
            if e <= err_ours:
                break
        if chosen is None:
            out[key] = {"failed": tried}
            continue
        rt, run, s, e = chosen
        out[key] = {"api": f"scipy.integrate.solve_ivp(method='{meth}') on bench.numpy_model",
                    "rtol": rt, "atol": rt / 10, "error_m": e, "equal_or_better_accuracy": bool(e <= err_ours),
                    "tuning": tried, "jacobian": "finite differences (solve_ivp default, no sparsity given)"}
        runners[key] = run
        series[key] = Series(key)
        series[key].add(s)
    series = interleave(runners, max(0, rounds - 1), series)
    for k, ser in series.items():
        out[k]["wall"] = ser.stats()
        out[k]["rtf"] = ser.stats()["median"] / t_end
        last = ser.last
        if k == "ours":
            out[k].update({"integrator_steps": last.stats["nsteps"], "residual_evals": last.stats["nfevals"],
                           "jacobian_evals": last.stats["njevals"]})
        elif k == "ours_core":
            st = last[1]
            out[k].update({"integrator_steps": int(st["nsteps"]), "residual_evals": int(st["nfevals"]),
                           "jacobian_evals": int(st["nlinsetups"])})
        else:
            out[k].update(last[1])     # solve_ivp reports evaluations, not the number of accepted steps
        if trace and (trace_scipy or not k.startswith("scipy")):
            _, peak = traced_peak(runners[k])
            out[k]["python_heap_peak_mib"] = peak
    return out


FIX_START = {"step": 0.0, "trapezoid": 0.0095, "sine": 0.0}   # window starts: where the scenario acts


def fixed_step_comparison(name, window, rounds=2, h=1e-6, schemes=(("ie", 2), ("ode14x", 1)),
                          ladder=OURS_LADDER, trace=True, log=None) -> dict:
    """The thesis's 1 µs fixed-step method over a window (scaled to 1 s) against ours at equal accuracy.

    The window starts where the scenario acts (``FIX_START``: the trapezoid's ramp begins at 10 ms),
    from the reference state there.  Ours is tightened along ``ladder`` until its error over the window
    is no larger than the fixed-step scheme's; then ours is timed on the whole 1-s scenario at that
    tolerance (20 µs output grid).
    """
    log = log or (lambda *a: None)
    sig = scenarios()[name]
    setup = Setup(sig)
    every = int(round(FIX_DT / h))
    ta = FIX_START.get(name, 0.0)
    t_end = ta + window
    ref = reference(setup, t_end, FIX_DT)
    ka = int(round(ta / FIX_DT))
    x_ref = ref["x"][ka:]
    # reference state at the window start (scaled)
    xa = ref["states"][:, ka] / setup.model.state_scale
    za = ref["alg"][:, ka] / setup.model.alg_scale
    out = {"scenario": name, "window_s": window, "window_start_s": ta, "h_s": h, "dt_out_s": FIX_DT,
           "reference": _public(ref)}
    runners, series = {}, {}
    keys = []
    u_of_t = lambda tl: setup.inputs(tl, 0.5 * h)
    for scheme, newton in schemes:
        key = f"{scheme}_1us"
        keys.append(key)
        t0 = time.perf_counter()
        fixed_step.block_function(setup.model, scheme, 1000, newton)
        build = time.perf_counter() - t0

        def run(scheme=scheme, newton=newton):
            return fixed_step.simulate_fixed(setup.model, xa, za, u_of_t, setup.pvec, window, h, scheme, newton,
                                             sample_every=every, t0=ta)
        s = timed(run)
        ts, X, Z, n = s.value
        e = _err(X[setup.ix] * setup.xscale, x_ref)
        log(f"    {name} {scheme} 1 µs over [{ta * 1e3:g}, {t_end * 1e3:g}] ms: error {e:.3g} m, {s.wall:.2f} s")
        out[key] = {"scheme": scheme, "newton_iterations": newton, "steps": n, "error_m": e,
                    "function_build_s": build,
                    "instructions_per_step": int(fixed_step.step_function(setup.model, scheme, newton).n_instructions())}
        runners[key] = run
        series[key] = Series(key)
        series[key].add(s)
    # ours at equal accuracy: tighten until err(window) <= err(fixed), to within the reference's own
    # error (differences below it cannot be resolved by this reference)
    resolution = float(ref.get("self_error_m") or 0.0)
    out["accuracy_resolution_m"] = resolution
    for key in keys:
        target = out[key]["error_m"] + resolution
        chosen = None
        tried = []
        for rt in ladder:
            r = setup.simulate(t_end, FIX_DT, rtol=rt, atol=rt / 10)
            e_win = _err(r["x"][ka:], x_ref)
            tried.append({"rtol": rt, "atol": rt / 10, "error_window_m": e_win})
            chosen = rt
            if e_win <= target:
                break
        e_ok = tried[-1]["error_window_m"] <= target
        run1 = (lambda rt=chosen: setup.simulate(1.0, CMP_DT, rtol=rt, atol=rt / 10))
        setup.simulate(0.05, CMP_DT, rtol=chosen, atol=chosen / 10)          # warm (integrator build)
        s1 = timed(run1)
        okey = f"ours_for_{key}"
        series[okey] = Series(okey)
        series[okey].add(s1)
        out[key]["ours_matched"] = {
            "rtol": chosen, "atol": chosen / 10, "error_window_m": tried[-1]["error_window_m"],
            "error_window_of_1s_run_m": _err(s1.value["x"][ka // 5:(ka + x_ref.size - 1) // 5 + 1], x_ref[::5]),
            "equal_or_better_accuracy": bool(e_ok), "tuning": tried,
            "timed_run": "simulate(), whole 1-s scenario, 0.1 ms output grid, warm"}
        runners[okey] = run1
    series = interleave(runners, max(0, rounds - 1), series)
    for key in keys:
        st = series[key].stats()
        out[key]["wall_window"] = st
        out[key]["wall_per_simulated_s"] = st["median"] / window
        out[key]["per_step_us"] = st["median"] / out[key]["steps"] * 1e6
        out[key]["per_step_cpu_us"] = (st["cpu_median"] or 0.0) / out[key]["steps"] * 1e6
        so = series[f"ours_for_{key}"]
        out[key]["ours_matched"]["wall_1s"] = so.stats()
        out[key]["ours_matched"]["integrator_steps"] = so.last.stats["nsteps"]
        out[key]["speedup_ours"] = out[key]["wall_per_simulated_s"] / so.stats()["median"]
        if trace:
            _, peak = traced_peak(runners[key])
            out[key]["python_heap_peak_mib"] = peak
    return out


# ------------------------------------------------------------------------------------------------
# 4. linearisation + Bode
# ------------------------------------------------------------------------------------------------

def linearisation_bode(rounds=5, n_points=1000) -> dict:
    """Operating point + exact linearisation + 1000-point Bode (analysis.linearise / analysis.margins)."""
    import subprocess
    import sys
    try:   # in a fresh interpreter: python-control is imported by analysis.linearise on first use
        code = "import time; t = time.perf_counter(); import control; print(time.perf_counter() - t)"
        t_import_control = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                                timeout=120).stdout.strip())
    except (OSError, ValueError, subprocess.SubprocessError):
        t_import_control = None
    from analysis import linearise as L
    from analysis import margins as M
    f = np.logspace(0, 4, n_points)

    def cold():
        L._jacobian_function.cache_clear()
        S._rootfinders.cache_clear()
        S._LAST_EQUILIBRIUM.clear()
        return warm()

    phases = {}

    def warm():
        t0 = time.perf_counter()
        op = L.operating_point(drive="open")
        t1 = time.perf_counter()
        sys_ol = L.open_loop(op=op)
        t2 = time.perf_counter()
        mag, ph = M.bode_data(sys_ol, f)
        t3 = time.perf_counter()
        phases.setdefault("operating_point", []).append(t1 - t0)
        phases.setdefault("linearise", []).append(t2 - t1)
        phases.setdefault("bode_1000", []).append(t3 - t2)
        return sys_ol, mag, ph

    def margins_only():
        return M.analyse(sys_ol)

    sys_ol, _, _ = warm()
    phases.clear()
    ser = interleave({"warm": warm}, rounds)
    warm_phases = {k: summary(v) for k, v in phases.items()}
    s_cold = [timed(cold).wall for _ in range(2)]
    ser_m = interleave({"analyse": margins_only}, rounds)
    return {"api": "analysis.linearise.operating_point(drive='open') + open_loop(op) + "
                   "analysis.margins.bode_data(sys, 1000 frequencies 1 Hz–10 kHz)",
            "states": int(np.asarray(sys_ol.A).shape[0]), "n_points": n_points,
            "warm": ser["warm"].stats(), "warm_phases": warm_phases,
            "cold": summary(s_cold),
            "cold_note": "caches cleared: Jacobian Function and equilibrium solvers (incl. Ipopt) rebuilt",
            "import_control_s": t_import_control,
            "margins_analyse": ser_m["analyse"].stats(),
            "margins_note": "analysis.margins.analyse: dense 200-points/decade grid, Brent-refined crossings"}


# ------------------------------------------------------------------------------------------------
# 5. nonlinear frequency-response campaign
# ------------------------------------------------------------------------------------------------

def frequency_campaign(freq_idx, cases_measured, log=None, pool_check=False) -> dict:
    """Time sine-test points of analysis.frequency (serial, cache off) and extrapolate the campaign.

    ``freq_idx``: indices into the thesis's 40-point grid; ``cases_measured``: (amplitude V, °C) pairs.
    Extrapolation: wall(f) of the base case (first pair) interpolated in log f over the 40 frequencies,
    times the mean ratio of the other cases to the base case at the frequencies they were measured at.
    """
    log = log or (lambda *a: None)
    try:
        from analysis import frequency as FR
    except ImportError:
        return {"status": "analysis.frequency not available"}
    freqs = FR.default_frequencies()
    fs = freqs[list(freq_idx)]
    rows = []
    base = cases_measured[0]
    for (amp, temp) in cases_measured:
        case = FR.Case(amp, temp)
        for f in (fs if (amp, temp) == base else fs[[0, len(fs) // 2, -1]]):
            FR.response_point(f, amp, case.conditions()) if not rows else None   # warm the first model
            s = timed(FR.response_point, f, amp, case.conditions())
            p = s.value
            rows.append({"f_hz": float(f), "amplitude_v": amp, "temperature_c": temp, "wall_s": s.wall,
                         "t_sim_s": p["t_sim"], "ok": bool(p.get("ok")),
                         "rtf": s.wall / p["t_sim"]})
            log(f"    sine test {f:7.2f} Hz {amp:g} V {temp:g} °C: {s.wall:.2f} s (t_sim {p['t_sim']:.3f} s)")
    b = [r for r in rows if (r["amplitude_v"], r["temperature_c"]) == base]
    lf = np.log10([r["f_hz"] for r in b])
    lw = np.log10([r["wall_s"] for r in b])
    w_all = 10 ** np.interp(np.log10(freqs), lf, lw)
    per_case_base = float(np.sum(w_all))
    ratios = {}
    for (amp, temp) in cases_measured[1:]:
        rr = []
        for r in rows:
            if (r["amplitude_v"], r["temperature_c"]) == (amp, temp):
                wb = 10 ** np.interp(math.log10(r["f_hz"]), lf, lw)
                rr.append(r["wall_s"] / wb)
        ratios[f"{amp:g} V, {temp:g} °C"] = float(np.mean(rr))
    k = float(np.mean([1.0] + list(ratios.values())))
    pool = None
    if pool_check:
        # the campaign driver itself on a few points: serial (workers=1) vs its 2-process pool, cache off
        sub = freqs[[0, 13, 26, 30, 35, 39]]
        case = FR.Case(*base)
        w1 = timed(FR.run_campaign, [case], sub, workers=1, cache_dir=None, progress=False).wall
        w2 = timed(FR.run_campaign, [case], sub, workers=2, cache_dir=None, progress=False).wall
        pool = {"points": int(sub.size), "workers_1_s": w1, "workers_2_s": w2, "speedup": w1 / w2,
                "startup_overhead_s": max(0.0, w2 - w1 / 2)}
        log(f"    run_campaign on {sub.size} points: 1 worker {w1:.2f} s, 2 workers {w2:.2f} s")
    amps = (2.0, 5.0, 6.0, 8.0)
    temps = (-40.0, -10.0, 5.0, 20.0, 50.0, 80.0, 130.0)
    n_cases = len(amps) * len(temps)
    serial = per_case_base * k * n_cases
    # one-factor-at-a-time design of the thesis (Figs. 66–72): thesis_cases() of analysis.frequency
    n_thesis = len(FR.thesis_cases())
    return {"api": "analysis.frequency.response_point (closed loop, FitSettings defaults, no cache), serial",
            "measured": rows, "base_case": {"amplitude_v": base[0], "temperature_c": base[1]},
            "per_case_40_freqs_s": per_case_base, "case_ratios": ratios, "mean_case_factor": k,
            "campaign": {"frequencies": int(freqs.size), "amplitudes_v": list(amps), "temperatures_c": list(temps),
                         "points": int(freqs.size * n_cases)},
            "extrapolated_serial_s": serial,
            "extrapolated_2_workers_s": serial / 2 + (pool["startup_overhead_s"] if pool else 0.0),
            "pool_check": pool,
            "extrapolated_thesis_design_serial_s": per_case_base * k * n_thesis,
            "thesis_design_cases": n_thesis,
            "simulated_time_per_case_s": float(sum((sum(FR.FitSettings().windows(f)) / f) for f in freqs)),
            "note": ("2 workers: half the serial time plus the pool start-up measured by the pool check "
                     "(time with 2 workers − half the time with 1)" if pool else
                     "2 workers: ideal split on this 2-core machine (run_campaign's process pool)")
                    + "; cache disabled (every point computed)"}


# ------------------------------------------------------------------------------------------------
# 6. Ipopt sizing
# ------------------------------------------------------------------------------------------------

def ipopt_sizing(run=True, rounds=2, log=None) -> dict:
    """One Ipopt sizing solve of design.SizingProblem (default requirements, mass objective), if it exists."""
    log = log or (lambda *a: None)
    try:
        from design import SizingProblem, load_requirements
    except Exception as exc:  # noqa: BLE001 - any import problem means "not available"
        return {"status": "not available yet", "detail": f"design.SizingProblem not importable ({exc})"}
    if not run:
        return {"status": "available, not run in --quick", "api": "design.SizingProblem(load_requirements(), "
                "objective='mass').solve()"}
    out = {"status": "measured", "api": "design.SizingProblem(load_requirements(), objective='mass').solve()"}
    try:
        req = load_requirements()
        builds, solves = Series("build"), Series("solve")
        for _ in range(int(rounds)):
            b = timed(SizingProblem, req, objective="mass")
            builds.add(b)
            s = timed(b.value.solve)
            solves.add(s)
            log(f"    Ipopt sizing: build {b.wall:.2f} s, solve {s.wall:.2f} s, {s.value.iterations} iterations, "
                f"{s.value.status}")
        r = solves.last
        st = b.value.solver.stats()
        out.update({"build": builds.stats(), "solve": solves.stats(), "ipopt_s": r.solve_time,
                    "iterations": r.iterations, "return_status": r.status, "success": r.success,
                    "n_call_nlp_f": st.get("n_call_nlp_f"), "n_call_nlp_jac_g": st.get("n_call_nlp_jac_g"),
                    "note": "solve = SizingProblem.solve() (initial guess, Ipopt, constraint report); ipopt_s is "
                            "the Ipopt call alone"})
    except Exception as exc:  # noqa: BLE001 - a failing sizing run is recorded, not hidden
        out.update({"status": "failed", "detail": f"{type(exc).__name__}: {exc}"})
    return out
