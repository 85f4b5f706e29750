"""The anatomy of the 50 Hz sine's IDAS steps: order, step size and which state's error sets each step.

CasADi reports only IDAS's totals, so this diagnostic integrates the same DAE with the system's SUNDIALS
IDAS in one-step mode (``bench/idas_monitor.c``, linked against ``libsundials-dev``: dense LU, the
CasADi-generated residual and exact Jacobian in C, the same tolerances, per-state atol, largest step
and maximum order as ``simulate()``) and records every step: its size and order, the rod's position and
velocity, and the state with the largest weighted local error (the one that limits the step).  Its step
count agrees with ``simulate()``'s to a few per cent (another Newton solver, another linear solver,
another SUNDIALS version), so the distribution of the steps is what it measures, not their cost.

Needs a C compiler and the SUNDIALS headers and libraries (Debian: ``apt-get install libsundials-dev``);
without them ``sine_step_anatomy`` returns ``{"status": "skipped: ..."}``.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from analysis import simulation as S
from analysis.io import atomic_write_text

from . import cases as C

HERE = Path(__file__).resolve().parent
_LIBS = ["-lsundials_idas", "-lsundials_nvecserial", "-lsundials_sunmatrixdense", "-lsundials_sunlinsoldense", "-lm"]
_KLU_LIBS = ["-lsundials_sunmatrixsparse", "-lsundials_sunlinsolklu", "-lklu"]
_HEADER = Path("/usr/include/idas/idas.h")
_KLU_HEADERS = (Path("/usr/include/sunlinsol/sunlinsol_klu.h"), Path("/usr/include/suitesparse/klu.h"))


def available() -> str | None:
    """None when the monitor can be built, else the reason it cannot."""
    from analysis.compiled import compiler
    if compiler() is None:
        return "no C compiler"
    inc = os.environ.get("SUNDIALS_INCLUDE")
    if not (_HEADER.exists() or (inc and (Path(inc) / "idas" / "idas.h").exists())):
        return "SUNDIALS headers not found (apt-get install libsundials-dev, or set SUNDIALS_INCLUDE)"
    return None


def _setup_data(name: str, t_end: float, params=None):
    """(C source of the DAE, data-file text, state names, index of x, index of v) for a one-segment signal."""
    setup = C.Setup(C.scenarios()[name])
    m = setup.model
    segs = list(C.scenarios()[name].segments(t_end))
    if len(segs) != 1:
        raise ValueError(f"scenario '{name}' has {len(segs)} input segments; the monitor takes one")
    u = setup.inputs(np.array([0.0]), 0.5 * 1e-4)[:, 0]
    d = m.dae()
    x, z = d["x"], d["z"]
    f = ca.Function("ehsa_dae_f", [x, z, d["p"], m.u, m.t], [d["ode"], d["alg"]])
    J = ca.densify(ca.jacobian(ca.vertcat(-d["ode"], d["alg"]), ca.vertcat(x, z)))
    fj = ca.Function("ehsa_dae_j", [x, z, d["p"], m.u, m.t], [J])
    pvec = setup.pvec if params is None else m.parameter_vector(params)
    xd0 = np.array(f(setup.x0, setup.z0, pvec, u, 0.0)[0]).ravel()
    names = list(m.state_names) + list(m.alg_names)
    fac = [S.STATE_ATOL_FACTOR.get(k, 1.0) for k in names]
    lines = [f"{m.x.numel()} {m.z.numel()} {pvec.size} {u.size}"]
    for arr in (setup.x0, setup.z0, xd0, pvec, u, fac):
        lines.append(" ".join(repr(float(v)) for v in arr))
    return (f, fj), "\n".join(lines) + "\n", names, names.index("x"), names.index("v"), m


def _build(funcs, workdir: Path, program: str = "idas_monitor", gen: str = "ehsa_dae", include=(),
           libs=tuple(_LIBS)) -> Path:
    """Generate the functions' C as ``gen``.c and compile ``bench/<program>.c`` with it (kept in ``workdir``
    by a hash of the code), with the ``jit`` path's flags."""
    from analysis.compiled import COMPILE_FLAGS, compiler
    cg = ca.CodeGenerator(f"{gen}.c", {"with_header": True})
    for fn in funcs:
        cg.add(fn)
    cg.generate(str(workdir) + os.sep)
    src = (HERE / f"{program}.c").read_text() + (HERE / "idas_data.h").read_text() + (workdir / f"{gen}.c").read_text()
    exe = workdir / f"{program}_{hashlib.sha256(src.encode()).hexdigest()[:12]}"
    if not exe.exists():
        cmd = [compiler(), *COMPILE_FLAGS, "-o", str(exe), str(HERE / f"{program}.c"), str(workdir / f"{gen}.c"),
               f"-I{workdir}", f"-I{HERE}", *include]
        if os.environ.get("SUNDIALS_INCLUDE"):
            cmd.append(f"-I{os.environ['SUNDIALS_INCLUDE']}")
        p = subprocess.run(cmd + list(libs), capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"{program} did not build: {p.stderr[-800:]}")
    return exe


def step_history(name="sine", t_end=1.0, rtol=C.OURS_RTOL, atol=C.OURS_ATOL, max_order=5, workdir=None) -> dict:
    """Run the monitor; returns the totals and the per-step arrays (t, h, q, x, v, limiting state, share)."""
    funcs, data, names, ix, iv, m = _setup_data(name, t_end)
    tmp = Path(workdir or tempfile.mkdtemp(prefix="ehsa-idasmon-"))
    tmp.mkdir(parents=True, exist_ok=True)
    exe = _build(funcs, tmp)
    atomic_write_text(tmp / "data.txt", data)
    out = tmp / "steps.bin"
    p = subprocess.run([str(exe), str(tmp / "data.txt"), repr(t_end), repr(rtol), repr(atol), repr(S.MAX_STEP),
                        str(max_order), str(out), str(ix), str(iv)], capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"idas_monitor failed: {p.stderr[-500:]}")
    totals = json.loads(p.stdout.strip().splitlines()[-1])
    rec = np.fromfile(out).reshape(-1, 7)
    t, h, q, xs, vs, lim, share = rec.T
    return {"totals": totals, "t": t, "h": h, "q": q.astype(int), "x": xs * m.state_scale[ix],
            "v": vs * m.state_scale[iv], "limiting": lim.astype(int), "share": share, "names": names,
            "params": C.Setup(C.scenarios()[name]).params}


def sine_step_anatomy(t_end=1.0, skip=0.1, ring_hz=None) -> dict:
    """Where the sine's steps are: per order, per limiting state, per time since a clearance crossing.

    ``skip``: the start-up transient left out of the statistics [s].  ``ring_hz``: the rod's ringing
    frequency for "steps a ringing period" (default: the ``ringing`` case's measured 7.7 kHz).
    """
    why = available()
    if why:
        return {"status": f"skipped: {why}"}
    ringing_hz = ring_hz or 7.7e3
    hist = step_history("sine", t_end)
    t, h, q, x, v = hist["t"], hist["h"], hist["q"], hist["x"], hist["v"]
    names = hist["names"]
    keep = t > skip
    span = float(t_end - skip)
    c = hist["params"]["c_cage"]
    cross = np.where(np.diff(np.sign(np.abs(x) - c)) != 0)[0] + 1
    tc = t[cross]
    k = np.searchsorted(tc, t, side="right") - 1
    since = np.where(k >= 0, t - tc[np.clip(k, 0, None)], np.inf)
    bins = [(0.0, 0.5e-3), (0.5e-3, 1e-3), (1e-3, 2e-3), (2e-3, 3e-3), (3e-3, 5e-3), (5e-3, np.inf)]
    by_since = []
    for a, b in bins:
        sel = keep & (since >= a) & (since < b)
        by_since.append({"from_ms": a * 1e3, "to_ms": (b * 1e3 if np.isfinite(b) else None),
                         "steps": int(sel.sum()),
                         "median_step_us": float(np.median(h[sel]) * 1e6) if sel.any() else None,
                         "order_counts": {int(o): int(np.sum(q[sel] == o)) for o in range(1, 6)}})
    lim, cnt = np.unique(hist["limiting"][keep], return_counts=True)
    order = np.argsort(-cnt)
    limiting = [{"state": names[int(lim[i])], "steps": int(cnt[i]),
                 "median_share_of_error_norm": float(np.median(hist["share"][keep][hist["limiting"][keep] == lim[i]]))}
                for i in order[:6]]
    rev = np.where(np.diff(np.sign(v)) != 0)[0] + 1
    # the rod's reversals: velocity sign changes near the stroke ends (|x| > 0.6 of the largest excursion),
    # those within 1 ms of each other (the ringing about v = 0) counted as one
    tr = t[rev][np.abs(x[rev]) > 0.6 * np.max(np.abs(x))]
    tr = tr[np.concatenate([[True], np.diff(tr) > 1e-3])] if tr.size else tr
    kr = np.searchsorted(tr, t, side="right") - 1
    since_rev = np.where(kr >= 0, t - tr[np.clip(kr, 0, None)], np.inf)
    far = keep & (since > 5e-3)
    n_keep = int(keep.sum())
    return {"status": "ok", "t_end_s": t_end, "statistics_from_s": skip, "totals": hist["totals"],
            "steps_counted": n_keep, "steps_per_s": n_keep / span,
            "order_counts": {int(o): int(np.sum(q[keep] == o)) for o in range(1, 6)},
            "median_step_us": float(np.median(h[keep]) * 1e6),
            "step_percentiles_us": {str(pc): float(np.percentile(h[keep], pc) * 1e6) for pc in (5, 25, 75, 95)},
            "steps_per_ringing_period_at_median_step": float(1.0 / ringing_hz / np.median(h[keep])),
            "ringing_hz_assumed": ringing_hz,
            "clearance_crossings_per_s": float(np.sum(tc > skip) / span),
            "velocity_sign_changes_per_s": float(np.sum(t[rev] > skip) / span),
            "reversals_per_s": float(np.sum(tr > skip) / span),
            "steps_over_5ms_after_a_crossing": int(far.sum()),
            "of_those_within_2ms_after_a_reversal": int(np.sum(far & (since_rev < 2e-3))),
            "by_time_since_crossing": by_since, "limiting_state": limiting,
            "method": "system SUNDIALS IDAS (dense LU) in one-step mode on the CasADi-generated DAE and exact "
                      "Jacobian, simulate()'s tolerances, per-state atol, 2-ms largest step and maximum order 5; "
                      "limiting state = largest |local error estimate × error weight| of each accepted step"}


def _driver_setup(name: str, t_end: float):
    """(functions, data-file text) of the parameter-hoisted DAE for ``idas_driver.c``: one input segment."""
    setup = C.Setup(C.scenarios()[name])
    m = setup.model
    if len(list(C.scenarios()[name].segments(t_end))) != 1:
        raise ValueError(f"scenario '{name}' has more than one input segment; the driver takes one")
    u = setup.inputs(np.array([0.0]), 0.5 * 1e-4)[:, 0]
    d = m.dae()
    x, z = d["x"], d["z"]
    q, g, ode, alg = S._hoisted_dae(m)
    cj = ca.SX.sym("cj")
    nx = x.numel()
    jac = ca.jacobian(ca.vertcat(-ode, alg), ca.vertcat(x, z))
    shift = ca.SX(jac.shape[0], jac.shape[1])
    for i in range(nx):                      # the Newton matrix dF/dy + cj·dF/dy' of F = [x' − f; g]
        shift[i, i] = cj
    newton = jac + shift
    ins = [x, z, q, m.u, m.t, cj]
    funcs = (ca.Function("ehsa_drv_f", ins[:5], [ode, alg]), ca.Function("ehsa_drv_j", ins, [newton]),
             ca.Function("ehsa_drv_jd", ins, [ca.densify(newton)]))
    qv = np.asarray(g(setup.pvec)).ravel()
    xd0 = np.asarray(funcs[0](setup.x0, setup.z0, qv, u, 0.0)[0]).ravel()
    names = list(m.state_names) + list(m.alg_names)
    fac = [S.STATE_ATOL_FACTOR.get(k, 1.0) for k in names]
    lines = [f"{nx} {z.numel()} {qv.size} {u.size}"]
    for arr in (setup.x0, setup.z0, xd0, qv, u, fac):
        lines.append(" ".join(repr(float(v)) for v in arr))
    return funcs, "\n".join(lines) + "\n", int(newton.nnz()), names.index("x"), float(m.state_scale[names.index("x")])


def driver_cost(name: str = "sine", t_end: float = 1.0, reps: int = 5, rtol=C.OURS_RTOL, atol=C.OURS_ATOL,
                workdir=None) -> dict:
    """CPU of the same integration without CasADi's integrator wrapper: a plain C driver of the system's IDAS.

    ``bench/idas_driver.c`` runs the DAE that ``simulate()`` gives IDAS (parameter terms hoisted) as
    CasADi-generated C — residual, sparse Newton matrix — through the system's SUNDIALS IDAS with KLU
    (sparse LU) and with its dense LU, at simulate()'s tolerances, per-state atol and largest step, in
    normal mode; the best CPU time of ``reps`` runs each.  Compiled with the ``jit`` path's flags.  What
    it answers: is CasADi's wrapper (argument set-up, per-call timing statistics) what makes a step cost
    what it does, or IDAS's own work?  (Another SUNDIALS build than CasADi's: the step counts agree to a
    few per cent, as for the monitor.)
    """
    why = available()
    if why is None and not all(h.exists() for h in _KLU_HEADERS):
        why = "SUNDIALS' KLU interface or SuiteSparse's KLU headers not found (apt-get install libsundials-dev)"
    if why:
        return {"status": f"skipped: {why}"}
    from analysis.compiled import COMPILE_FLAGS
    funcs, data, nnz, ix, x_scale = _driver_setup(name, t_end)
    tmp = Path(workdir or tempfile.mkdtemp(prefix="ehsa-idasdrv-"))
    tmp.mkdir(parents=True, exist_ok=True)
    exe = _build(funcs, tmp, "idas_driver", "ehsa_drv", ["-I/usr/include/suitesparse"], _KLU_LIBS + _LIBS)
    atomic_write_text(tmp / "data.txt", data)
    out = {"status": "ok", "scenario": name, "t_end_s": t_end, "reps": reps, "rtol": rtol, "atol": atol,
           "newton_matrix_nnz": nnz, "flags": list(COMPILE_FLAGS)}
    for key, linsol in (("klu", 1), ("dense", 0)):
        p = subprocess.run([str(exe), str(tmp / "data.txt"), repr(t_end), repr(rtol), repr(atol), repr(S.MAX_STEP),
                            str(linsol), str(reps), str(ix)], capture_output=True, text=True, timeout=900)
        if p.returncode != 0:
            out[key] = {"status": f"failed: {p.stderr.strip()[-300:]}"}
            continue
        tot = json.loads(p.stdout.strip().splitlines()[-1])
        tot["us_per_step"] = 1e6 * tot["cpu_s"] / max(tot["nsteps"], 1)
        tot["x_end_m"] = tot.pop("state_end") * x_scale
        out[key] = tot
    out["method"] = ("plain C driver (bench/idas_driver.c): system SUNDIALS IDAS, normal mode, the parameter-hoisted "
                     "CasADi-generated residual and sparse Newton matrix, KLU or dense LU; best CPU of the reps")
    return out
