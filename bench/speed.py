"""Issue-14 measurements: simulate() against scipy's stiff solvers given the *same* CasADi model.

What each comparison gives each solver
---------------------------------------
* **ours** — ``analysis.simulate()`` with its defaults unless a tolerance is stated: the compiled
  (CasADi ``jit``, cached on disk) IDAS integrator of the index-1 DAE, exact sparse Jacobian by
  automatic differentiation; timed end to end *in a warm process* (equilibrium, chunked integration,
  the rod position read from the result), i.e. the public API as a user calls it a second time.
* **scipy (CasADi RHS)** — ``scipy.integrate.solve_ivp`` (BDF, LSODA, Radau) on the same DAE reduced
  to an ODE, evaluated through CasADi's buffer interface (no per-call argument conversion): the
  algebraic inlet flows z are solved inside the right-hand side by a CasADi Newton rootfinder on
  the model's own algebraic equations, the ODE part and the rootfinder's residual compiled by the
  same code generator (``jit``) as ours; the exact Jacobian dẋ/dx of the reduced
  ODE (through the rootfinder, implicit-function theorem) by CasADi AD, passed as ``jac=``.  Its
  start-up (building and compiling the functions) is excluded; the equilibrium start is given.
* Each solver's tolerances are stated; atol = rtol/10 on the same O(1)-scaled states.  The error is
  the largest |x − x_ref| of the rod position on the 0.1-ms output grid against IDAS at
  rtol = atol = 1e-10 (its own error estimated against 1e-12).

The pure-Python twin (bench/numpy_model.py, finite-difference Jacobian) stays in the ``methods`` case
of bench/cases.py as the second comparison.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from analysis import simulation as S

from . import cases as C
from .timing import Series, interleave, timed

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
WP_TOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)          # work–precision ladder (rtol; atol = rtol/10)
SCIPY_LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
WINDOWS = {"step": 1.0, "trapezoid": 1.0, "sine": 0.2}    # comparison windows [s]
DT = 1e-4


class CasadiOde:
    """The EHSA DAE as an ODE for scipy: ẋ = f(x, z(x)) with z from a CasADi Newton solve, and ∂ẋ/∂x.

    Parameters
    ----------
    setup : bench.cases.Setup
        Model, parameters and equilibrium of the scenario.
    compiled : bool
        JIT-compile the SX parts (ODE right-hand side, algebraic residual) as ``simulate`` does.
    """

    def __init__(self, setup, compiled=True):
        from analysis import compiled as CC
        m = setup.model
        # the same parameter-hoisted DAE as simulate() gives IDAS: parameter-only terms computed once
        q, self.terms, ode_h, alg_h = S._hoisted_dae(m)
        nx, nz, npar, nu = m.x.numel(), m.z.numel(), q.numel(), m.u.numel()
        jit = {}
        cc = CC.compiler() if (compiled and CC.compile_enabled()) else None
        if cc:
            jit = {"jit": True, "compiler": "shell", "jit_options": {"compiler": cc, "flags": list(CC.COMPILE_FLAGS),
                                                                     "verbose": False}}
        self.compiled = bool(cc)
        x, z, t = ca.SX.sym("x", nx), ca.SX.sym("z", nz), ca.SX.sym("t")
        pu = ca.SX.sym("pu", npar + nu)
        sub = lambda e: ca.substitute([e], [m.x, m.z, q, m.u, m.t], [x, z, pu[:npar], pu[npar:], t])[0]
        ode, alg = sub(ode_h), sub(alg_h)
        with CC._scratch_dir():
            g = ca.Function("ehsa_alg", [z, ca.vertcat(x, pu, t)], [alg], jit)
            fode = ca.Function("ehsa_ode", [x, z, pu, t], [ode], jit)
            rf = ca.rootfinder("ehsa_z", "newton", g, {"abstol": 1e-14, "max_iter": 50, "error_on_fail": True})
            X, T, PU = ca.MX.sym("x", nx), ca.MX.sym("t"), ca.MX.sym("pu", npar + nu)
            Zg = ca.MX.sym("zg", nz)
            Z = rf(Zg, ca.vertcat(X, PU, T))
            Xd = fode(X, Z, PU, T)
            self.f = ca.Function("ehsa_ode_rhs", [T, X, PU, Zg], [Xd, Z])
            self.J = ca.Function("ehsa_ode_jac", [T, X, PU, Zg], [ca.jacobian(Xd, X)])
        self.setup = setup
        self.npar = npar
        self.n_rhs = 0
        self.n_jac = 0

    def problem(self, t_end):
        """(rhs, jac) callables of (t, y) for solve_ivp, with the scenario's set-point segments.

        Both evaluate through CasADi's buffer interface (inputs and outputs bound to numpy memory once):
        a plain Python call of a CasADi Function converts its ≈ 100 arguments each time (≈ 100 µs here),
        the buffered call costs ≈ 10 µs, so scipy gets the model at the cost of the compiled code.
        """
        st = self.setup
        segs = st.signal.segments(t_end)
        starts = np.array([s.t_start for s in segs])
        Useg = st.inputs(starts, 0.0)                  # inputs of each segment (at its start)
        qv = np.asarray(self.terms(st.pvec), dtype=float).ravel()     # the hoisted parameter terms
        PU = [np.concatenate([qv, Useg[:, k]]) for k in range(len(segs))]
        nx = len(st.x0)
        t_a, y_a = np.zeros(1), np.zeros(nx)
        pu_a = PU[0].copy()
        zg = np.asarray(st.z0, dtype=float).copy()   # warm start of the Newton solve: the last z
        xd, z_out = np.zeros(nx), np.zeros(zg.size)
        jm = np.zeros((nx, nx))                       # CasADi writes column-major: jm holds J transposed
        bf, ef = self.f.buffer()
        bj, ej = self.J.buffer()
        # the buffers own the evaluation memory: keep them (and the bound arrays) alive with the callables
        self._keep = (bf, bj, t_a, y_a, pu_a, zg, xd, z_out, jm)
        for buf in (bf, bj):
            for i, arr in enumerate((t_a, y_a, pu_a, zg)):
                buf.set_arg(i, memoryview(arr))
        bf.set_res(0, memoryview(xd))
        bf.set_res(1, memoryview(z_out))
        sp = self.J.sparsity_out(0)
        dense = sp.is_dense()
        jnz = np.zeros(sp.nnz())
        bj.set_res(0, memoryview(jm if dense else jnz))
        self._keep += (jnz,)
        rows, cols = (None, None) if dense else (np.array(sp.row()), np.array(sp.get_col()))
        one = len(segs) == 1

        def set_inputs(t, y):
            t_a[0] = t
            y_a[:] = y
            if not one:
                k = max(0, int(np.searchsorted(starts, t, side="right")) - 1)
                pu_a[:] = PU[k]

        def rhs(t, y):
            self.n_rhs += 1
            set_inputs(t, y)
            ef()
            zg[:] = z_out
            return xd.copy()

        def jac(t, y):
            self.n_jac += 1
            set_inputs(t, y)
            ej()
            if dense:
                return jm.T.copy()
            out = np.zeros((nx, nx))
            out[rows, cols] = jnz
            return out

        self.n_rhs = self.n_jac = 0
        return rhs, jac


def _scipy_run(ode: CasadiOde, method, t_end, rtol, atol):
    from scipy.integrate import solve_ivp
    t = C._grid(t_end, DT)

    def run():
        rhs, jac = ode.problem(t_end)
        kw = {"jac": jac} if method in ("BDF", "Radau", "LSODA") else {}
        sol = solve_ivp(rhs, (0.0, t_end), ode.setup.x0, method=method, t_eval=t, rtol=rtol, atol=atol,
                        first_step=C.FIRST_STEP, **kw)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {method} failed: {sol.message}")
        return sol, {"nfev": int(sol.nfev), "njev": int(sol.njev), "nlu": int(sol.nlu), "rhs_calls": ode.n_rhs,
                     "jac_calls": ode.n_jac}
    return run


def _ours_run(sig, t_end, rtol=None, atol=None):
    kw = {} if rtol is None else {"rtol": rtol, "atol": atol}

    def run():
        r = S.simulate(sig, t_end=t_end, **kw)
        return r["x"], r.stats
    return run


def casadi_rhs_comparison(name, t_end=None, rounds=3, methods=("BDF", "LSODA", "Radau"), log=None) -> dict:
    """Ours (simulate defaults) vs scipy with the same compiled CasADi model and exact Jacobian.

    scipy's rtol is tightened along ``SCIPY_LADDER`` until its error ≤ ours; that run and ours are then
    timed interleaved over ``rounds``.
    """
    log = log or (lambda *a: None)
    t_end = WINDOWS[name] if t_end is None else t_end
    sig = C.scenarios()[name]
    setup = C.Setup(sig)
    ref = C.reference(setup, t_end, DT)
    ode = CasadiOde(setup)
    ours = _ours_run(sig, t_end)
    ours()
    s = timed(ours)
    err_ours = C._err(s.value[0], ref["x"])
    series = {"ours": Series("ours")}
    series["ours"].add(s)
    out = {"scenario": name, "window_s": t_end, "dt_out_s": DT, "reference": C._public(ref),
           "ours": {"api": "analysis.simulate() defaults, warm process, equilibrium included, reads res['x']",
                    "rhs": "compiled CasADi DAE (jit), exact sparse AD Jacobian, IDAS",
                    "rtol": S.DEFAULT_RTOL, "atol": S.DEFAULT_ATOL, "error_m": err_ours,
                    "startup_included": "equilibrium yes; integrator build no (cached)"}}
    runners = {"ours": ours}
    for meth in methods:
        key = "scipy_" + meth.lower() + "_casadi"
        tried, chosen = [], None
        for rt in SCIPY_LADDER:
            run = _scipy_run(ode, meth, t_end, rt, rt / 10)
            try:
                sm = timed(run)
            except RuntimeError as exc:
                tried.append({"rtol": rt, "failed": str(exc)[:200]})
                continue
            e = C._err(sm.value[0].y[setup.ix] * setup.xscale, ref["x"])
            tried.append({"rtol": rt, "atol": rt / 10, "error_m": e, "wall_s": sm.wall})
            log(f"    {name} {meth} (CasADi RHS) rtol {rt:g}: error {e:.3g} m (ours {err_ours:.3g} m), "
                f"{sm.wall:.2f} s")
            chosen = (rt, run, sm, e)
            if e <= err_ours:
                break
        if chosen is None:
            out[key] = {"failed": tried}
            continue
        rt, run, sm, e = chosen
        out[key] = {"api": f"scipy.integrate.solve_ivp(method='{meth}')", "rtol": rt, "atol": rt / 10,
                    "error_m": e, "equal_or_better_accuracy": bool(e <= err_ours), "tuning": tried,
                    "rhs": ("CasADi: the model's ODE part and algebraic residual JIT-compiled (parameter terms "
                            "hoisted, as ours), z by a CasADi Newton rootfinder in every call" if ode.compiled
                            else "CasADi SX (no compiler)"),
                    "jacobian": "exact, CasADi AD through the rootfinder (jac=)" if meth != "RK45" else "none",
                    "startup_included": "no (functions built before timing; equilibrium given)"}
        runners[key] = run
        series[key] = Series(key)
        series[key].add(sm)
    series = interleave(runners, max(0, rounds - 1), series)
    for k, ser in series.items():
        st = ser.stats()
        out[k]["wall"] = st
        out[k]["rtf"] = st["median"] / t_end
        last = ser.last
        if k == "ours":
            out[k].update({"integrator_steps": last[1]["nsteps"], "residual_evals": last[1]["nfevals"]})
        else:
            out[k].update(last[1])
            out[k]["time_over_ours"] = st["median"] / out["ours"]["wall"]["median"]
            out[k]["cpu_over_ours"] = (st.get("cpu_median") or 0) / max(out["ours"]["wall"].get("cpu_median")
                                                                       or 1e-300, 1e-300)
    return out


def work_precision(name, t_end=None, tols=WP_TOLS, methods=("BDF", "LSODA"), rounds=2, log=None,
                   scipy_max_s=60.0) -> dict:
    """Wall time against rod error for each solver over ``tols`` (rtol; atol = rtol/10).

    A scipy tolerance whose single run exceeds ``scipy_max_s`` ends that method's ladder (recorded).
    """
    log = log or (lambda *a: None)
    t_end = WINDOWS[name] if t_end is None else t_end
    sig = C.scenarios()[name]
    setup = C.Setup(sig)
    ref = C.reference(setup, t_end, DT)
    ode = CasadiOde(setup)
    curves = {"ours (simulate, IDAS)": [], **{f"scipy {m} (CasADi RHS + exact Jacobian)": [] for m in methods}}
    # ours also between 1e-4 and 1e-3, where the 0.1 µm bound is crossed (cheap runs)
    ours_tols = sorted(set(tols) | ({2e-4, 3e-4, 5e-4} if min(tols) <= 1e-4 <= max(tols) else set()), reverse=True)
    for rt in ours_tols:
        run = _ours_run(sig, t_end, rt, rt / 10)
        run()
        ser = interleave({"o": run}, rounds)["o"]
        curves["ours (simulate, IDAS)"].append({"rtol": rt, "atol": rt / 10, "error_m": C._err(ser.last[0], ref["x"]),
                                               "wall": ser.stats(), "steps": ser.last[1]["nsteps"]})
    for m in methods:
        key = f"scipy {m} (CasADi RHS + exact Jacobian)"
        for rt in tols:
            run = _scipy_run(ode, m, t_end, rt, rt / 10)
            try:
                s = timed(run)
            except RuntimeError as exc:
                curves[key].append({"rtol": rt, "failed": str(exc)[:200]})
                continue
            e = C._err(s.value[0].y[setup.ix] * setup.xscale, ref["x"])
            curves[key].append({"rtol": rt, "atol": rt / 10, "error_m": e,
                                "wall": {"median": s.wall, "min": s.wall, "max": s.wall, "cpu_median": s.cpu,
                                         "n": 1}, "nfev": s.value[1]["nfev"]})
            log(f"    work–precision {name} {m} rtol {rt:g}: {e:.3g} m, {s.wall:.2f} s")
            if s.wall > scipy_max_s:
                curves[key].append({"rtol": None, "stopped": f"ladder stopped: {s.wall:.0f} s > {scipy_max_s:g} s"})
                break
    return {"scenario": name, "window_s": t_end, "reference": C._public(ref), "curves": curves,
            "note": "one warm process; ours timed over rounds (median), scipy once per tolerance"}


def plot_work_precision(wp: dict, path) -> str | None:
    """Wall time against rod error, one panel per scenario, one curve per solver (log–log)."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover
        return None
    from analysis.io import atomic_savefig
    names = [k for k, v in wp.items() if isinstance(v, dict) and "curves" in v]
    if not names:
        return None
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 4.4), squeeze=False)
    for ax, name in zip(axes[0], names):
        d = wp[name]
        for label, pts in d["curves"].items():
            pts = [p for p in pts if "error_m" in p]
            if not pts:
                continue
            e = [max(p["error_m"], 1e-14) for p in pts]
            w = [p["wall"]["median"] for p in pts]
            ax.loglog(e, w, "o-", label=label)
            for p, xe, yw in zip(pts, e, w):
                ax.annotate(f"{p['rtol']:g}", (xe, yw), fontsize=6, textcoords="offset points", xytext=(3, 3))
        ax.axvline(1e-7, color="grey", ls=":", lw=1)
        ax.set_title(f"{name}, {d['window_s']:g} s window")
        ax.set_xlabel("max rod-position error vs 1e-10 reference [m]")
        ax.set_ylabel("wall time [s]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Work–precision (labels: rtol; atol = rtol/10; dotted: the 0.1 µm accuracy bound)", fontsize=9)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return str(path)


_COLD_PROBE = r"""
import time; T0 = time.time(); C0 = time.process_time()
import json, sys
marks = []
def mark(label):
    marks.append((label, time.time() - T0, time.process_time() - C0))
import ehsa.cli.simulate as S
# the dashboard process reports when its imports are done, when its empty figure is ready and when the PNG is drawn
S._DASHBOARD_CODE = S._DASHBOARD_CODE.replace(
    "    status = plots.serve_dashboard",
    "    import time, matplotlib.figure, matplotlib.backends.backend_agg, matplotlib.ticker\n"
    "    sys.stderr.write('imports %.6f %.6f\\n' % (time.time(), time.process_time()))\n"
    "    _init, _png = plots._DashboardFigure.__init__, plots._DashboardFigure.png\n"
    "    def _i(self):\n"
    "        _init(self); sys.stderr.write('figure %.6f %.6f\\n' % (time.time(), time.process_time()))\n"
    "    def _p(self, *a):\n"
    "        r = _png(self, *a); sys.stderr.write('png %.6f %.6f\\n' % (time.time(), time.process_time())); return r\n"
    "    plots._DashboardFigure.__init__, plots._DashboardFigure.png = _i, _p\n"
    "    status = plots.serve_dashboard")
def wrap(mod, name, label):
    f = getattr(mod, name)
    def g(*a, **k):
        r = f(*a, **k); mark(label); return r
    setattr(mod, name, g)
_start = S.start_dashboard_process
def start():
    r = _start(); mark("dashboard process started"); return r
S.start_dashboard_process = start
child = []
_run = S.run
def run(args):
    mark("imports and parser")        # analysis is imported by now (the parser's modules); patch it here
    import analysis.io as IO, analysis.simulation as SIM, analysis.plots as PL
    wrap(SIM, "simulate", "simulate()")
    wrap(PL, "dashboard_traces", "43 output signals evaluated, traces handed over")
    wrap(IO, "csv_g9", "CSV text formatted")
    wrap(IO, "atomic_write_files", "files written")
    _png = S.DashboardProcess.png
    def png(self):
        r = _png(self); mark("dashboard PNG received")
        for line in self._answer[1].decode().splitlines():
            k, t, c = line.split()
            child.append((k, float(t) - T0, float(c)))
        return r
    S.DashboardProcess.png = png
    return _run(args)
S.run = run
from ehsa.cli import main
rc = main(["simulate", "--out", sys.argv[1]])
print(json.dumps({"rc": rc, "parent": marks, "child": child}))
"""


def _cold_phases(runs) -> dict:
    """Median phases of the probe runs: parent steps (wall since the previous step, CPU) and the dashboard process."""
    keys = [k for k, _, _ in runs[0]["parent"]]
    out = {}
    for i, k in enumerate(keys):
        dw = [r["parent"][i][1] - (r["parent"][i - 1][1] if i else 0.0) for r in runs]
        out[f"parent: {k}"] = float(np.median(dw))
    for j, (k, lab) in enumerate((("imports", "child: python -S, numpy, matplotlib imported (since parent start)"),
                                  ("figure", "child: empty figure built"), ("png", "child: traces drawn, PNG encoded"))):
        vals = []
        for r in runs:
            ch = dict((a, (t, c)) for a, t, c in r["child"])
            if k in ch:
                prev = {"imports": None, "figure": "imports", "png": "figure"}[k]
                vals.append(ch[k][0] - (ch[prev][0] if prev else 0.0))
        if vals:
            out[lab] = float(np.median(vals))
    cpu = [dict((a, c) for a, t, c in r["child"]).get("png") for r in runs]
    cpu = [c for c in cpu if c is not None]
    if cpu:
        out["child: CPU in all"] = float(np.median(cpu))
    out["parent: CPU in all"] = float(np.median([r["parent"][-1][2] for r in runs]))
    return out


def cli_cold(rounds=3) -> dict:
    """``ehsa simulate`` (1-s step, defaults) from process start to files written, and its phases.

    The compiled integrator is in the on-disk cache (a first run fills it); each round is a new process.
    Wall and CPU (both processes: the dashboard process is a waited-for child of the command) of the
    command itself, then the same command in a probe that timestamps its steps (its own run, not timed
    in the totals).
    """
    import json as _json
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    walls, cpus, runs, loads = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "ehsa", "simulate", "--out", tmp], env=env, capture_output=True,
                       check=True)
        for _ in range(rounds):
            loads.append(os.getloadavg()[0])
            r0 = os.times()
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "ehsa", "simulate", "--out", tmp], env=env,
                               capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            r1 = os.times()
            cpus.append((r1.children_user - r0.children_user) + (r1.children_system - r0.children_system))
            if p.returncode != 0:
                return {"failed": p.stderr[-500:]}
            q = subprocess.run([sys.executable, "-c", _COLD_PROBE, tmp], env=env, capture_output=True, text=True)
            if q.returncode == 0:
                try:
                    runs.append(_json.loads(q.stdout.strip().splitlines()[-1]))
                except (ValueError, IndexError):
                    pass
    ph = _cold_phases(runs) if runs else {}
    return {"command": "python -m ehsa simulate --out DIR (1-s 1.5 mm step, defaults)",
            "wall": {"median": float(np.median(walls)), "min": float(min(walls)), "max": float(max(walls)),
                     "n": len(walls)},
            "cpu_median_s": float(np.median(cpus)), "threshold_s": 1.5,
            "load_average_1min": [float(x) for x in loads],
            "phases_s": ph,
            "note": ("each round a fresh process, the compiled integrator reloaded from the on-disk cache; the "
                     "CPU counts both processes, the command (parent) and the dashboard process (child) it starts "
                     "at once; their phases overlap, each parent phase is the wall time since the previous one, "
                     "the child's first is counted from the parent's start")}


def campaign(workers=2, points=40, log=None) -> dict:
    """``ehsa sweep`` with the thesis design (11 cases × ``points`` frequencies), cache off, timed whole."""
    log = log or (lambda *a: None)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "ehsa", "sweep", "--points", str(points), "--workers", str(workers),
               "--no-cache", "--out", tmp, "--json"]
        load0 = os.getloadavg()
        r0 = os.times()
        t0 = time.perf_counter()
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        r1 = os.times()
        load1 = os.getloadavg()
        busy = None
        try:
            import json
            res = json.loads((Path(tmp) / "sweep.json").read_text())["results"]
            busy = sum(pt.get("wall_s") or 0.0 for r in res for pt in r["points"])
            periods = sum((pt.get("settle") or {}).get("periods_simulated", 0) for r in res for pt in r["points"])
            settled = sum(1 for r in res for pt in r["points"] if (pt.get("settle") or {}).get("criterion") == "settled")
            steps = sum((pt.get("settle") or {}).get("idas_steps", 0) for r in res for pt in r["points"])
            npts = sum(len(r["points"]) for r in res)
        except (OSError, ValueError, KeyError):
            pass
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    log(f"    ehsa sweep: {wall:.1f} s wall, {cpu:.1f} s CPU (rc {p.returncode}), load {load0[0]:.1f} → {load1[0]:.1f}")
    out = {"command": " ".join(["ehsa"] + cmd[3:5] + cmd[5:9] + ["--out", "DIR", "--json"]), "wall_s": wall,
           "cpu_children_s": cpu, "returncode": p.returncode, "threshold_s": 60.0,
           "loadavg_1min_before_after": [load0[0], load1[0]]}
    if busy is not None:
        # the sum of the tests' own wall times over the workers: with perfect balance the run would take
        # this / workers (plus start-up); the gap to the measured wall is imbalance, start-up and load
        out.update({"sum_test_wall_s": busy, "ideal_wall_s": busy / workers, "points": npts,
                    "periods_simulated": periods, "points_settled": settled, "idas_steps": steps})
    if p.returncode != 0:
        out["stderr"] = p.stderr[-800:]
    try:
        from analysis import frequency as FR
        fit = FR.FitSettings()
        out["steady_state_criterion"] = steady_state_criterion()
        out["cases"] = len(FR.thesis_cases())
    except ImportError:  # pragma: no cover
        pass
    return out


def steady_state_criterion() -> str:
    """The campaign's steady-state criterion in words, from the constants of analysis.frequency."""
    from analysis import frequency as FR
    fit = FR.FitSettings()
    return (f"each case's frequencies in 2 continuation chains, each from its highest frequency down (the first "
            f"point from the equilibrium, every next one from the final state of the one before, phase-aligned: "
            f"whole periods end at the sine's phase 0); each point simulated in pieces until a window of "
            f"max({FR.SETTLE_FIT_PERIODS} periods, {FR.SETTLE_MIN_FIT:g} s) has an estimated transient ≤ "
            f"{FR.SETTLE_TOL:g} of the x_volt/V_set ratio (single-period ratios: a geometric decay measured from "
            f"the last three ΔR_j/ΔR_(j−1), else {FR.SETTLE_Q_DEFAULT:g} a period assumed; estimate = largest "
            f"per-period change / (1 − decay)), at most to the fixed criterion (skip max({fit.skip_periods:g} "
            f"periods, {fit.min_skip:g} s), window max({fit.fit_periods} periods, {fit.min_fit:g} s)); "
            f"fundamentals by a DFT over the window's whole periods, {fit.points_per_period} output points per "
            f"period, the straight line through the window's end samples removed (exact for a periodic response "
            f"plus a drift); IDAS rtol {fit.rtol:g}, atol {fit.atol:g}")


def campaign_accuracy(cases=((5.0, 20.0), (5.0, -40.0), (5.0, 130.0)), every=1, log=None) -> dict:
    """The campaign's closed-loop ratios against a tight reference, for its criterion variants.

    Reference: IDAS rtol 1e-8 / atol 1e-9, every point from the equilibrium, skip max(10 periods, 0.15 s)
    (twice the fixed criterion's transient), the fixed criterion's window (max(3 periods, 20 ms)) and
    the campaign's fit, the DFT with the end-point line removed (exact for a periodic response plus a
    drift); the same run's least-squares fit a·cos + b·sin + c + d·t (the fit before issue 14 round 3)
    is kept as the trend-fit reference.  Variants, all at the campaign's rtol 1e-6: the fixed criterion
    from the equilibrium, the steady-state criterion from the equilibrium (no continuation), the
    campaign's default (continuation chains, each test from the previous one's final state, through
    ``run_campaign`` in this process), the same with the secant predictor (``CHAIN_PREDICTOR``), and
    the previous default (trend fit, the fixed criterion's window, each chain test from
    the previous final state), the latter against both references.  Every ``every``-th of the 40 thesis
    frequencies; errors are |CL/CL_ref − 1| (complex, so gain and phase together), with the CPU time of
    each variant.  A frequency whose reference run fails (IDAS too much work at rtol 1e-8) is left out
    of the statistics and named.
    """
    from analysis import frequency as FR
    log = log or (lambda *a: None)
    fs = FR.default_frequencies()[::every]
    ref_fit = FR.FitSettings(skip_periods=10, min_skip=0.15, rtol=1e-8, atol=1e-9)
    previous = {"CLOSED_FIT": "trend", "SETTLE_FIT_PERIODS": None, "CHAIN_PREDICTOR": "previous"}

    def with_settings(settings, fn):
        old = {k: getattr(FR, k) for k in settings}
        try:
            for k, v in settings.items():
                setattr(FR, k, v)
            return fn()
        finally:
            for k, v in old.items():
                setattr(FR, k, v)

    def points(case, fit, settle, key="cl"):
        def go():
            out = []
            for f in fs:
                try:
                    out.append(complex(*FR.response_point(f, case.amplitude, case.conditions(), fit=fit)[key]))
                except Exception:  # noqa: BLE001 -- recorded as a missing point
                    out.append(complex(np.nan, np.nan))
            return np.array(out)
        return with_settings({} if settle else {"SETTLE_TOL": -1.0}, go)

    def reference(case):
        out = {"cl": [], "cl_trend_fit": []}

        def go():                     # the fixed criterion: skip max(10 periods, 0.15 s), then its window
            for f in fs:
                try:
                    pt = FR.response_point(f, case.amplitude, case.conditions(), fit=ref_fit)
                    for k in out:
                        out[k].append(complex(*pt[k]))
                except Exception:  # noqa: BLE001 -- recorded as a missing point
                    for k in out:
                        out[k].append(complex(np.nan, np.nan))
        with_settings({"SETTLE_TOL": -1.0}, go)
        return {k: np.array(v) for k, v in out.items()}

    def campaign_points(case):
        r = FR.run_campaign([case], fs, workers=1, cache_dir=None, progress=False)[0]["points"]
        return np.array([complex(*p["cl"]) if p.get("ok") else complex(np.nan, np.nan) for p in r])

    out = {"frequencies_hz": [float(f) for f in fs], "cases": [],
           "reference": ("IDAS rtol 1e-8 / atol 1e-9, from the equilibrium, skip max(10 periods, 0.15 s), "
                         "window max(3 periods, 20 ms), the campaign's DFT fit (end-point line removed)"),
           "criterion": steady_state_criterion()}

    def row(label, cl, ref, bad, cpu):
        ok = np.isfinite(cl) & ~bad
        e = np.abs(cl[ok] / ref[ok] - 1)
        fo = fs[ok]
        return {"variant": label, "cpu_s": cpu, "cl_error_max": float(e.max()),
                "cl_error_median": float(np.median(e)),
                "phase_error_max_deg": float(np.degrees(np.max(np.abs(np.angle(cl[ok] / ref[ok]))))),
                "worst_f_hz": float(fo[int(np.argmax(e))]), "n_points": int(ok.sum()),
                "errors": [float(x) for x in e]}

    for amp, temp in cases:
        case = FR.Case(amp, temp)
        c0 = time.process_time()
        refs = reference(case)
        ref, ref_trend = refs["cl"], refs["cl_trend_fit"]
        bad = ~np.isfinite(ref)
        rows = [{"variant": "reference (rtol 1e-8, skip max(10 periods, 0.15 s), DFT fit)",
                 "cpu_s": time.process_time() - c0},
                row("the reference's own trend fit (a·cos + b·sin + c + d·t, same run and window)", ref_trend, ref,
                    bad, 0.0)]
        log(f"    {case.label}: reference CPU {rows[0]['cpu_s']:.1f} s; trend fit vs DFT: max "
            f"{rows[1]['cl_error_max']:.2e}, median {rows[1]['cl_error_median']:.2e}")
        variants = [("fixed criterion from the equilibrium", lambda: points(case, FR.FitSettings(), False), ref),
                    ("criterion from the equilibrium (no continuation)",
                     lambda: points(case, FR.FitSettings(), True), ref),
                    ("criterion + continuation chains (default)", lambda: campaign_points(case), ref),
                    ("criterion + continuation chains, secant predictor where the last two settled",
                     lambda: with_settings({"CHAIN_PREDICTOR": "secant"}, lambda: campaign_points(case)), ref)]
        for label, fn, r_ in variants:
            c0 = time.process_time()
            cl = fn()
            rows.append(row(label, cl, r_, bad, time.process_time() - c0))
            log(f"    {case.label}: {label}: CPU {rows[-1]['cpu_s']:.1f} s, max {rows[-1]['cl_error_max']:.2e}, "
                f"median {rows[-1]['cl_error_median']:.2e}")
        c0 = time.process_time()
        cl_prev = with_settings(previous, lambda: campaign_points(case))
        cpu = time.process_time() - c0
        rows.append(row("previous default (trend fit, fixed-length window, previous-state start) vs the DFT "
                        "reference", cl_prev, ref, bad, cpu))
        rows.append(row("previous default vs the trend-fit reference (as published before)", cl_prev, ref_trend,
                        bad, cpu))
        for r_ in rows[-2:]:
            log(f"    {case.label}: {r_['variant']}: max {r_['cl_error_max']:.2e}, median {r_['cl_error_median']:.2e}")
        out["cases"].append({"case": case.label, "rows": rows,
                             "reference_failed_hz": [float(f) for f in fs[bad]]})
    return out


def ringing(name="sine", t_end=0.106, dt=1e-6, window=3e-3, diagnostics=True, log=None) -> dict:
    """Diagnosis of the sine's step count: the rod's ringing after each collar–seat contact.

    One tight run (rtol = atol = 1e-8) with a 1 µs output grid; after the last crossing of the cage
    clearance (x = +c_cage, rising) the rod velocity and position over ``window`` are detrended (cubic
    fit) and the oscillation left measured: frequency from the zero crossings of the detrended velocity,
    amplitudes in the first and last third of the window.
    """
    sig = C.scenarios()[name]
    r = S.simulate(sig, t_end=t_end, dt_out=dt, rtol=1e-8, atol=1e-8)
    P = r.params
    x, v, t = r["x"], r["v"], r.t
    c = P["c_cage"]
    up = np.where((x[:-1] < c) & (x[1:] >= c))[0]
    if up.size == 0:
        return {"status": "no clearance crossing in the run"}
    k0 = int(up[-1])
    k1 = min(len(t), k0 + int(round(window / dt)))
    tw = t[k0:k1] - t[k0]
    out = {"scenario": name, "crossing_t_s": float(t[k0]), "window_s": float(tw[-1])}
    for key, y in (("v", v[k0:k1]), ("x", x[k0:k1])):
        res = y - np.polyval(np.polyfit(tw, y, 3), tw)
        n3 = len(res) // 3
        out[f"{key}_amplitude_first_third"] = float(0.5 * np.ptp(res[:n3]))
        out[f"{key}_amplitude_last_third"] = float(0.5 * np.ptp(res[-n3:]))
        if key == "v":
            zc = np.where(np.diff(np.sign(res)) != 0)[0]
            out["frequency_hz"] = float((len(zc) - 1) / 2 / (tw[zc[-1]] - tw[zc[0]])) if len(zc) > 2 else None
    out["note"] = ("an oscillation of the rod on the oil columns excited by the seat contact (a 100 N preload "
                   "taken up over ≈ 1 µm) and by each reversal; IDAS must resolve it (≈ 20 steps a period at "
                   "rtol 1e-4) wherever its position amplitude exceeds the 0.1 µm accuracy bound")
    if diagnostics:           # why the sine takes its steps, and what each costs (issue 14)
        from . import idas_monitor
        log = log or (lambda *a: None)
        for key, fn in (("step_anatomy", lambda: idas_monitor.sine_step_anatomy(ring_hz=out.get("frequency_hz"))),
                        ("per_step_cost", lambda: per_step_cost(name)),
                        ("c_driver", lambda: idas_monitor.driver_cost(name)),
                        ("state_tolerances", lambda: state_tolerance_study(log=log)),
                        ("smoothing_widths", lambda: smoothing_width_check(name))):
            try:
                out[key] = fn()
            except Exception as exc:  # noqa: BLE001 - one diagnostic failing must not lose the others
                out[key] = {"status": f"failed: {type(exc).__name__}: {exc}"[:400]}
    return out


STATE_TOL_VARIANTS = (
    ("simulate() default: v, v_load ×0.1", {"v": 0.1, "v_load": 0.1}),
    ("v, v_load ×1", {"v": 1.0, "v_load": 1.0}),
    ("v, v_load ×10", {"v": 10.0, "v_load": 10.0}),
    ("v, v_load ×100", {"v": 100.0, "v_load": 100.0}),
    ("v, v_load ×1000", {"v": 1000.0, "v_load": 1000.0}),
    ("v, v_load, v_jp, p1, p2 ×100", {"v": 100.0, "v_load": 100.0, "v_jp1": 100.0, "v_jp2": 100.0, "p1": 100.0,
                                     "p2": 100.0}),
)


def state_tolerance_study(variants=STATE_TOL_VARIANTS, log=print) -> dict:
    """Per-state absolute tolerances against the accuracy bounds (issue 14, item 2).

    For each set of ``STATE_ATOL_FACTOR`` values (atol of a state = atol × factor, on the O(1)-scaled
    states): IDAS steps and rod error against the 1e-10 reference on the three 1-s thesis scenarios, and
    the SCAS-off stiction hold of tests/unit/test_chunks.py (opposed springs, 1-ms grid: the rod's position
    over t > 0.6 s against its own 1e-10 reference).  Run on the interpreted integrator (steps and errors
    are the same as compiled; no compile per variant), so no times are given.
    """
    from analysis.signals import Table
    sc = C.scenarios()
    hold_kw = dict(t_end=1.0, scas=S.ScasSchedule(((0.0, False),)), dt_out=1e-3, model_options={"springs": "opposed"})
    hold_sig = Table((0.0,), (1.5e-3,))
    old_env = os.environ.get("EHSA_COMPILE")
    old_fac = dict(S.STATE_ATOL_FACTOR)
    refs = {n: C.reference(C.Setup(sc[n]), 1.0, 1e-4, check=False) for n in sc}      # compiled, cached
    hold_ref = S.simulate(hold_sig, rtol=C.REF_TOL, atol=C.REF_TOL, **hold_kw)["x"]
    os.environ["EHSA_COMPILE"] = "0"

    def fresh():
        S._scaled_integrator.cache_clear()
        S._integrator.cache_clear()

    rows = []
    try:
        for label, fac in variants:
            S.STATE_ATOL_FACTOR.clear()
            S.STATE_ATOL_FACTOR.update(fac)
            fresh()
            row = {"variant": label, "factors": dict(fac)}
            for n in sc:
                r = C.Setup(sc[n]).simulate(1.0, 1e-4)
                row[n] = {"nsteps": r.stats["nsteps"], "error_m": C._err(r["x"], refs[n]["x"])}
            r = S.simulate(hold_sig, **hold_kw)
            hold = r.t > 0.6
            row["stiction_hold"] = {"nsteps": r.stats["nsteps"],
                                    "error_m": float(np.max(np.abs(r["x"][hold] - hold_ref[hold])))}
            log(f"    state tolerances {label}: sine {row['sine']['nsteps']} steps, "
                f"{row['sine']['error_m']:.2e} m; hold {row['stiction_hold']['error_m']:.2e} m")
            rows.append(row)
    finally:
        S.STATE_ATOL_FACTOR.clear()
        S.STATE_ATOL_FACTOR.update(old_fac)
        fresh()
        if old_env is None:
            os.environ.pop("EHSA_COMPILE", None)
        else:
            os.environ["EHSA_COMPILE"] = old_env
    return {"rows": rows, "bound_m": 1e-7,
            "note": "atol of a state = atol × factor (scaled states, atol 1e-5, rtol 1e-4); the rod error on the "
                    "three scenarios against IDAS at 1e-10; the stiction hold: max |x − x_ref| over t > 0.6 s"}


_LOOP_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ehsa_cost.h"
static double *vec(FILE *f) { int n; if (fscanf(f, "%d", &n) != 1) exit(2); double *a = malloc((n + 1) * sizeof(double));
  for (int i = 0; i < n; i++) if (fscanf(f, "%lf", &a[i]) != 1) exit(2); return a; }
int main(int argc, char **argv) {
  FILE *f = fopen(argv[1], "r"); int n = atoi(argv[2]);
  double *x = vec(f), *z = vec(f), *q = vec(f), *u = vec(f), *t = vec(f);
  casadi_int a, r, i1, w1, i2, w2; ehsa_cost_res_work(&a, &r, &i1, &w1); ehsa_cost_jac_work(&a, &r, &i2, &w2);
  double *w = malloc(((w1 > w2 ? w1 : w2) + 1) * sizeof(double)); casadi_int *iw = malloc((i1 + i2 + 1) * sizeof(casadi_int));
  double o[1024]; const double *arg[5] = {x, z, q, u, t}; double *res[2] = {o, o + 512};
  double best_r = 1e9, best_j = 1e9;
  for (int rep = 0; rep < 7; rep++) {
    clock_t c0 = clock(); for (int k = 0; k < n; k++) ehsa_cost_res(arg, res, iw, w, 0);
    double tr = (double)(clock() - c0) / CLOCKS_PER_SEC / n; if (tr < best_r) best_r = tr;
    c0 = clock(); for (int k = 0; k < n / 2; k++) ehsa_cost_jac(arg, res, iw, w, 0);
    double tj = (double)(clock() - c0) / CLOCKS_PER_SEC / (n / 2); if (tj < best_j) best_j = tj;
  }
  printf("%.6e %.6e\n", best_r, best_j);
  return 0;
}
"""


def per_step_cost(name="sine", calls=100000) -> dict:
    """The compiled residual and Jacobian of IDAS's DAE, timed alone, against IDAS's CPU a step.

    The parameter-hoisted DAE that ``simulate()`` gives IDAS (residual: ODE and algebraic parts; Jacobian:
    the sparse ∂/∂[x; z]) as CasADi-generated C, compiled with the same flags as the ``jit`` path and
    called ``calls`` times in a plain C loop at a state half-way through a 0.2-s run (best of 7 rounds, CPU
    time).  The calls a step come from the run's own IDAS statistics.  The rest of IDAS's CPU a step is
    IDAS's BDF bookkeeping, the sparse QR solves, and CasADi's wrapper around every residual and Jacobian
    call (argument set-up, a NaN check, and four clock readings for its timing statistics).  IDAS's CPU:
    the median of 5 warm 1-s runs.
    """
    from analysis import compiled as CP
    cc = CP.compiler()
    if cc is None:
        return {"status": "skipped: no C compiler"}
    setup = C.Setup(C.scenarios()[name])
    m = setup.model
    q, g, ode, alg = S._hoisted_dae(m)
    d = m.dae()
    ins = [d["x"], d["z"], q, m.u, m.t]
    res = ca.Function("ehsa_cost_res", ins, [ode, alg])
    jac = ca.Function("ehsa_cost_jac", ins, [ca.jacobian(ca.vertcat(ode, alg), ca.vertcat(d["x"], d["z"]))])
    qv = np.asarray(g(setup.pvec)).ravel()
    u = setup.inputs(np.array([0.0]), 1e-9)[:, 0]
    r = setup.simulate(0.2, 1e-4)
    k = len(r.t) // 2
    xk, zk = r.states[:, k] / m.state_scale, r.alg[:, k] / m.alg_scale
    with tempfile.TemporaryDirectory(prefix="ehsa-cost-") as tmp:
        tmp = Path(tmp)
        cg = ca.CodeGenerator("ehsa_cost.c", {"with_header": True})
        cg.add(res)
        cg.add(jac)
        cg.generate(str(tmp) + os.sep)
        from analysis.io import atomic_write_text
        atomic_write_text(tmp / "loop.c", _LOOP_C)
        atomic_write_text(tmp / "in.txt", "\n".join(f"{len(a)} " + " ".join(repr(float(v)) for v in a)
                                              for a in (xk, zk, qv, u, [float(r.t[k])])) + "\n")
        from analysis.compiled import COMPILE_FLAGS
        b = subprocess.run([cc, *COMPILE_FLAGS, "-o", str(tmp / "loop"), str(tmp / "loop.c"), str(tmp / "ehsa_cost.c"),
                            f"-I{tmp}", "-lm"], capture_output=True, text=True)
        if b.returncode != 0:
            return {"status": f"skipped: the timing loop did not build ({b.stderr[-300:]})"}
        p = subprocess.run([str(tmp / "loop"), str(tmp / "in.txt"), str(int(calls))], capture_output=True, text=True,
                           timeout=300)
        t_res, t_jac = (float(v) for v in p.stdout.split())
    S.simulate(setup.signal, t_end=1.0)
    cpus = []
    for _ in range(5):
        c0 = time.process_time()
        run = S.simulate(setup.signal, t_end=1.0)
        cpus.append(time.process_time() - c0)
    cpu = float(np.median(cpus))
    st = run.stats
    n = max(st["nsteps"], 1)
    out = {"status": "ok", "state_at_s": float(r.t[k]), "residual_us": t_res * 1e6, "jacobian_us": t_jac * 1e6,
           "residual_operations": res.n_instructions(), "nsteps": st["nsteps"], "cpu_s": cpu,
           "us_per_step": cpu / n * 1e6, "residuals_per_step": st["nfevals"] / n,
           "jacobians_per_step": st["njevals"] / n}
    out["functions_us_per_step"] = (out["residual_us"] * out["residuals_per_step"]
                                    + out["jacobian_us"] * out["jacobians_per_step"])
    out["rest_us_per_step"] = out["us_per_step"] - out["functions_us_per_step"]
    return out


SMOOTHING_WIDTHS = ("w_cage", "w_stop_jp", "w_lugre", "w_seal_dp", "w_es")


def smoothing_width_check(name="sine", widths=SMOOTHING_WIDTHS, factors=(0.5, 2.0), tight=1e-8) -> dict:
    """Does a smoothing width set the sine's step count or its answer?  Each width halved and doubled:
    IDAS steps at simulate()'s defaults, and the change of the rod trajectory at rtol = atol = ``tight``
    (max |Δx| on the 0.1 ms grid, 1-s run) against the registry value at the same tolerance."""
    from ehsa_sym.parameters import ParameterSet, REGISTRY
    sig = C.scenarios()[name]
    base = S.simulate(sig, t_end=1.0)
    base_t = S.simulate(sig, t_end=1.0, rtol=tight, atol=tight)
    rows = []
    for w in widths:
        for f in factors:
            P = ParameterSet().with_values(**{w: REGISTRY[w].value * f})
            r = S.simulate(sig, t_end=1.0, params=P)
            rt = S.simulate(sig, t_end=1.0, params=P, rtol=tight, atol=tight)
            rows.append({"width": w, "factor": f, "value": REGISTRY[w].value * f, "unit": REGISTRY[w].unit,
                         "nsteps": r.stats["nsteps"], "rod_change_m": float(np.max(np.abs(rt["x"] - base_t["x"])))})
    return {"scenario": name, "nsteps_default": base.stats["nsteps"], "tight_tol": tight, "rows": rows}
