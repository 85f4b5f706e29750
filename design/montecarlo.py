"""Monte Carlo tolerance analysis: yield of built units against the requirements (issue 12).

A campaign draws N units from the tolerances (:mod:`analysis.tolerances`: scrambled Sobol or Latin
hypercube points from the seed, all drawn up front), cuts them into chunks of a fixed size, and sends each
chunk with the serialised CasADi kernel (:mod:`analysis.montecarlo`) to an executor
(:mod:`analysis.executor`: this process, a local Dask cluster or a remote scheduler).  Each chunk's
figures are written to ``DIR/chunks/`` atomically as they arrive, so ``resume=True`` skips the chunks
already on disk.  A unit's figures depend only on its parameters, so the same seed gives the same numbers
with any number of workers and on any executor.

The report gives

* the yield (every requirement met) with a 95 % Clopper–Pearson interval (exact for independent draws;
  scrambled Sobol points are usually tighter than that, so the interval is on the safe side);
* the pass fraction of each requirement, percentiles of each figure, histograms (PNG);
* which tolerances drive the failures: from the sample, the Spearman rank correlation of each drawn
  tolerance with passing each requirement (and with each figure); and from the exact AD sensitivities at
  the nominal unit (:mod:`design.sensitivity`, and the implicit-function theorem on the rest state for the
  null bias), the first-order propagation σ_y² = Σ (∂y/∂θ_j)² σ_j², side by side with the sample's spread.

Requirements: the sizing requirements (:mod:`design.requirements`: bandwidth, phase and gain margins,
inlet flow per jet pipe, stall force) and the tolerance file's ``[requirements]`` (the null-bias limit,
overrides of the others).
"""
from __future__ import annotations

import hashlib
import json
import math
import shutil
import time
from pathlib import Path

import numpy as np

from analysis import montecarlo as amc
from analysis.executor import Executor, InProcess
from analysis.io import atomic_savefig, atomic_write_json, atomic_write_text
from analysis.simulation import Conditions, equilibrium, get_model
from analysis.tolerances import ToleranceSet, load_tolerances
from ehsa_sym.parameters import PIPE_SUFFIX, ParameterSet

from .pi_tuning import default_model_options
from .requirements import load_requirements

__all__ = ["requirement_limits", "run_montecarlo", "summarise", "first_order", "figure_gradients",
           "yield_interval", "to_markdown"]

DEFAULT_CHUNK = 4
# |null bias| limit when the tolerance file sets none: 5 % of the 10 mA rated current (assumption: the thesis
# states no null-bias limit; the shipped tolerance file repeats it with its reason)
DEFAULT_NULL_BIAS_MA = 0.5
# (figure, direction, requirement key): ">=" a minimum, "<=" a maximum, "abs<=" a limit on |figure|
_REQUIREMENTS = (("bandwidth_hz", ">=", "bandwidth_hz_min"), ("phase_margin_deg", ">=", "phase_margin_deg_min"),
                 ("gain_margin_db", ">=", "gain_margin_db_min"), ("inlet_flow_lpm", "<=", "inlet_flow_lpm_max"),
                 ("null_bias_ma", "abs<=", "null_bias_ma_max"), ("stall_force_n", ">=", "stall_force_n_min"))


def requirement_limits(tolerances: ToleranceSet | None = None, requirements_file=None) -> dict:
    """Requirement key → limit: the sizing requirements, overridden by the tolerance file's ``[requirements]``."""
    req = load_requirements(requirements_file)
    lim = {"bandwidth_hz_min": req.bandwidth_hz, "phase_margin_deg_min": req.phase_margin_deg,
           "gain_margin_db_min": req.gain_margin_db, "inlet_flow_lpm_max": req.inlet_flow_lpm_max,
           "stall_force_n_min": req.stall_force_min, "null_bias_ma_max": DEFAULT_NULL_BIAS_MA}
    if tolerances is not None:
        lim.update(tolerances.requirements)
    return lim


def _passes(fig: dict, limits: dict) -> dict:
    out = {}
    for figure, op, key in _REQUIREMENTS:
        if key not in limits or figure not in fig:
            continue
        y = np.asarray(fig[figure], float)
        lim = limits[key]
        with np.errstate(invalid="ignore"):
            ok = y >= lim if op == ">=" else (y <= lim if op == "<=" else np.abs(y) <= lim)
        out[key] = np.isfinite(y) & ok          # a figure that does not exist fails
    return out


def yield_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Clopper–Pearson interval of a pass fraction k/n."""
    from scipy.stats import beta
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


# ------------------------------------------------------------------------------------------------
# first-order propagation through the exact sensitivities
# ------------------------------------------------------------------------------------------------

def _null_bias_gradient(conditions, ps, opts):
    """d(null bias [mA])/dp by the implicit-function theorem on the closed loop's rest state."""
    from .sensitivity import _functions as sens_functions
    mc = get_model(drive="closed", fluid=conditions.fluid, **opts)
    mo = get_model(drive="open", fluid=conditions.fluid, **opts)
    fR = sens_functions(mc, mo)[0]
    x0, z0 = equilibrium(mc, ps, mc.input_vector())
    w0 = np.concatenate([x0, z0])
    p0 = mc.parameter_vector(ps)
    Rw, Rp = (np.array(v) for v in fR(w0, p0))
    Wp = -np.linalg.solve(Rw, Rp)
    rows = [mc.state_names.index(n) for n in mc.state_names if n.startswith("i_sv")]
    g = sum(Wp[i, :] * mc.state_scale[i] for i in rows) / len(rows) * 1e3
    y0 = float(sum(x0[i] * mc.state_scale[i] for i in rows) / len(rows) * 1e3)
    return y0, dict(zip(mc.param_names, g))


def _gain_margin_gradient(conditions, ps, opts):
    """(GM [dB], d GM/dp) of the open loop by AD, the phase crossover moving with p.

    GM = −10·log₁₀(Re L² + Im L²) at the phase crossover ω₁₈₀, defined implicitly by Im L(jω₁₈₀; w, p) = 0
    (∠L = −180°, Re L < 0).  Implicit-function theorem twice: through the rest state R(w, p) = 0
    (dw/dp = −R_w⁻¹R_p) and through the crossover (dω/dp = −(F_p + F_w·dw/dp)/F_ω, F = Im L), so
    dGM/dp = G_p + G_w·dw/dp + G_ω·dω/dp.  None if the loop has no phase crossover.
    """
    import casadi as ca

    from analysis import margins
    from analysis.linearise import open_loop

    from .problem import SizingProblem, freq_response
    from .sensitivity import _functions as sens_functions
    from .sensitivity import _newton_frequency
    mc = get_model(drive="closed", fluid=conditions.fluid, **opts)
    mo = get_model(drive="open", fluid=conditions.fluid, **opts)
    fR = sens_functions(mc, mo)[0]
    x0, z0 = equilibrium(mc, ps, mc.input_vector())
    w0, p0 = np.concatenate([x0, z0]), mc.parameter_vector(ps)
    Rw, Rp = (np.array(v) for v in fR(w0, p0))
    Wp = -np.linalg.solve(Rw, Rp)
    ref = margins.analyse(open_loop(conditions, ps, model_options=opts), loop=True)
    if ref.phase_crossover_hz is None:
        return None
    w = ca.MX.sym("w", w0.size)
    p = ca.MX.sym("p", p0.size)
    om = ca.MX.sym("om")
    reL, imL = freq_response(*SizingProblem._lin_fn(mo, "v_err_in", "v_fb")(w, p), om)
    G = -10.0 * ca.log10(reL * reL + imL * imL)
    f = ca.Function("mc_gm", [w, p, om], [imL, ca.jacobian(imL, w), ca.jacobian(imL, p), ca.jacobian(imL, om),
                                          G, ca.jacobian(G, w), ca.jacobian(G, p), ca.jacobian(G, om)])
    omc, _ = _newton_frequency(f, w0, p0, 2 * math.pi * ref.phase_crossover_hz)
    _, Fw, Fp, Fo, Gv, Gw, Gp, Go = (np.array(ca.DM(v)) for v in f(w0, p0, omc))
    dom = -(Fp + Fw @ Wp).ravel() / float(Fo.ravel()[0])
    g = (Gp + Gw @ Wp).ravel() + float(Go.ravel()[0]) * dom
    return float(Gv.ravel()[0]), dict(zip(mc.param_names, g))


def _stall_force_gradient(conditions, ps, opts):
    """(stall force [N], dF/dp) by AD through the blocked-rod equilibrium (the kernel's residual).

    The blocked rod at full-scale current (rod centred, everything else steady: R_b(w_b; i, p) = 0, the
    smaller of the ±i_max directions): dw_b/dp = −R_w⁻¹(R_p + R_i·di/dp), i = ±i_max, and
    F = |P₁ − P₂|·A(D_piston, d_rod) (§2.4) gives dF/dp = s·A·(dΔP/dp) + |ΔP|·dA/dp, s = sign ΔP.
    None if the blocked state is not found.
    """
    import casadi as ca
    kernel = amc.build_kernel(conditions, opts, regimes=("rest",))
    fns = amc._functions(kernel)
    meta = kernel.meta
    pvec = np.array(meta["p_nom"])
    params = dict(zip(meta["param_names"], pvec))
    w_rest = amc._rest(fns, meta, pvec)
    sols = amc.blocked_solutions(fns, meta, pvec, w_rest, params) if w_rest is not None else []
    if not sols:
        return None
    force, wf, par, sign = min(sols, key=lambda r: r[0])
    res, dp = fns["blk_res"], fns["blk_dp"]
    W = ca.MX.sym("W", wf.size)
    P = ca.MX.sym("P", par.size)
    jf = ca.Function("mc_blk_jac", [W, P], [ca.jacobian(res(W, P), W), ca.jacobian(res(W, P), P),
                                            ca.jacobian(dp(W, P), W), ca.jacobian(dp(W, P), P), dp(W, P)])
    Rw, Rpar, Dw, Dpar, dpv = (np.array(ca.DM(v)) for v in jf(wf, par))
    dW = -np.linalg.solve(Rw, Rpar)                           # dw_b / d par
    dDP = (Dpar + Dw @ dW).ravel()                            # dΔP / d par
    nfix, nu = len(meta["blk_fixed"]), len(meta["u_current"])
    names = meta["param_names"]
    d_dp = dDP[nfix + nu:].copy()                             # through the parameter vector
    d_dp[names.index("i_max")] += dDP[nfix + meta["current_inputs"].index("i_in")] * sign   # i = ±i_max
    dpn = float(dpv.ravel()[0])
    area = math.pi / 4 * (params["D_piston"] ** 2 - params["d_rod"] ** 2)
    g = np.sign(dpn) * area * d_dp
    g[names.index("D_piston")] += abs(dpn) * math.pi / 2 * params["D_piston"]
    g[names.index("d_rod")] -= abs(dpn) * math.pi / 2 * params["d_rod"]
    return float(force), dict(zip(names, g))


def figure_gradients(conditions: Conditions | None = None, model_options: dict | None = None,
                     regimes=("rest",)) -> dict:
    """Nominal value and exact AD derivative of each propagated figure, figure → (y₀, {parameter: dy/dp}).

    Bandwidth, phase margin and gain margin per regime (``<figure>_<regime>``; the sensitivities of the
    regime's model, :func:`analysis.linearise.regime_options`), jet pipe 1's inlet flow, the null bias and
    the stall force in the campaign's model.  A figure that does not exist at the nominal unit (no phase
    crossover, no blocked state) is absent.
    """
    from analysis.linearise import regime_options

    from .sensitivity import sensitivities
    conditions = Conditions() if conditions is None else conditions
    opts = default_model_options() if model_options is None else dict(model_options)
    ps = conditions.apply(ParameterSet())
    grads = {}
    sens = sensitivities(conditions, ps, opts, outputs=("inlet_flow",))
    grads["inlet_flow_pipe1_lpm"] = (sens.values["inlet_flow"],
                                     {r["name"]: r["derivative"] for r in sens.tables["inlet_flow"]})
    for reg in amc.check_regimes(regimes):
        ro = regime_options(reg, opts)
        sens = sensitivities(conditions, ps, ro, outputs=("bandwidth", "phase_margin"))
        for out, fig in (("bandwidth", "bandwidth_hz"), ("phase_margin", "phase_margin_deg")):
            grads[f"{fig}_{reg}"] = (sens.values[out], {r["name"]: r["derivative"] for r in sens.tables[out]})
        gm = _gain_margin_gradient(conditions, ps, ro)
        if gm is not None:
            grads[f"gain_margin_db_{reg}"] = gm
    grads["null_bias_ma"] = _null_bias_gradient(conditions, ps, opts)
    st = _stall_force_gradient(conditions, ps, opts)
    if st is not None:
        grads["stall_force_n"] = st
    return grads


def first_order(tolerances: ToleranceSet, conditions: Conditions | None = None, model_options: dict | None = None,
                regimes=("rest",)) -> dict:
    """Mean and σ of each figure to first order in the tolerances, from the exact AD sensitivities.

    y ≈ y₀ + Σ_j g_j·(θ_j − θ_j⁰): shared draws have g = ∂y/∂X; a per-pipe pair (θ₁, θ₂) sets X = θ₁ and
    X_dev2 = θ₂ − θ₁, so g₁ = ∂y/∂X − ∂y/∂X_dev2 and g₂ = ∂y/∂X_dev2.  σ_y² = Σ g_j² σ_j² (independent
    draws), mean y₀ + Σ g_j·(E θ_j − θ_j⁰).

    The gradients are :func:`figure_gradients`: bandwidth, phase and gain margin in each of ``regimes``
    (``<figure>_<regime>``), inlet flow, null bias and stall force in the campaign's model.

    Returns figure → {"nominal", "mean", "sigma", "contributions": [(column, share of σ_y²), …]}.
    """
    conditions = Conditions() if conditions is None else conditions
    opts = default_model_options() if model_options is None else dict(model_options)
    ps = conditions.apply(ParameterSet())
    grads = figure_gradients(conditions, opts, regimes)
    cols, labels = tolerances.columns(), tolerances.column_labels()
    tol_of = {t.name: t for t in tolerances.tolerances}
    res = {}
    for fig, (y0, g) in grads.items():
        var, mean, contrib = 0.0, float(y0), []
        for (name, pipe), label in zip(cols, labels):
            t = tol_of[name]
            m, s = t.moments()
            gx, gd = g.get(name, 0.0), g.get(name + PIPE_SUFFIX, 0.0)
            gj = gx if pipe == 0 else (gx - gd if pipe == 1 else gd)
            mean += gj * (m - ps[name])
            var += (gj * s) ** 2
            contrib.append([label, (gj * s) ** 2])
        contrib = [[lab, v / var if var > 0 else 0.0] for lab, v in contrib]
        contrib.sort(key=lambda r: -r[1])
        res[fig] = {"nominal": float(y0), "mean": float(mean), "sigma": math.sqrt(var), "contributions": contrib}
    return res


# ------------------------------------------------------------------------------------------------
# statistics
# ------------------------------------------------------------------------------------------------

def _spearman(a, b):
    from scipy.stats import spearmanr
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return None
    return float(spearmanr(a[ok], b[ok]).statistic)


def summarise(figures: dict, draws: np.ndarray, tolerances: ToleranceSet, limits: dict) -> dict:
    """Yield, its interval, pass fractions, percentiles and the sample's ranking of the tolerances."""
    n = len(draws)
    passes = _passes(figures, limits)
    all_pass = np.ones(n, dtype=bool) & np.asarray(figures["converged"], bool)
    for v in passes.values():
        all_pass &= v
    k = int(all_pass.sum())
    pct = {}
    for name, v in figures.items():
        if name == "converged":
            continue
        y = np.asarray(v, float)
        f = y[np.isfinite(y)]
        pct[name] = ({"p1": None, "p5": None, "p50": None, "p95": None, "p99": None, "mean": None, "std": None,
                      "n": 0} if f.size == 0 else
                     {**{f"p{q}": float(np.percentile(f, q)) for q in (1, 5, 50, 95, 99)},
                      "mean": float(f.mean()), "std": float(f.std(ddof=1)) if f.size > 1 else 0.0, "n": int(f.size)})
    labels = tolerances.column_labels()
    drivers = {}
    for key, ok in passes.items():
        rows = []
        for j, lab in enumerate(labels):
            rho = _spearman(draws[:, j], ok.astype(float))
            if rho is not None:
                rows.append([lab, rho])
        rows.sort(key=lambda r: -abs(r[1]))
        drivers[key] = rows
    rows = []
    for j, lab in enumerate(labels):
        rho = _spearman(draws[:, j], all_pass.astype(float))
        if rho is not None:
            rows.append([lab, rho])
    rows.sort(key=lambda r: -abs(r[1]))
    drivers["all"] = rows
    spread = {}
    for name, v in figures.items():
        if name == "converged":
            continue
        r = []
        for j, lab in enumerate(labels):
            rho = _spearman(draws[:, j], np.asarray(v, float))
            if rho is not None:
                r.append([lab, rho])
        r.sort(key=lambda x: -abs(x[1]))
        spread[name] = r
    return {"samples": n, "converged": int(np.sum(figures["converged"])), "passed": k, "yield": k / n,
            "yield_ci": list(yield_interval(k, n)),
            "pass_fraction": {key: float(v.mean()) for key, v in passes.items()},
            "limits": dict(limits), "percentiles": pct, "drivers": drivers, "figure_correlations": spread}


# ------------------------------------------------------------------------------------------------
# campaign
# ------------------------------------------------------------------------------------------------

class _Bar:
    """Progress bar with an ETA on a stream (redrawn in place on a terminal, every 10 % otherwise)."""

    def __init__(self, total, done, stream, width=30):
        self.total, self.done, self.stream, self.width = total, done, stream, width
        self.start_done, self.t0 = done, time.perf_counter()
        self.tty = bool(getattr(stream, "isatty", lambda: False)()) if stream else False
        self.last = -1
        self.update(0)

    def update(self, n):
        self.done += n
        if not self.stream:
            return
        frac = self.done / self.total if self.total else 1.0
        dec = int(frac * 10)
        if not self.tty and dec == self.last and self.done != self.total:
            return
        self.last = dec
        el = time.perf_counter() - self.t0
        new = self.done - self.start_done
        eta = el / new * (self.total - self.done) if new > 0 else float("nan")
        bar = "#" * int(round(frac * self.width))
        eta_s = "  --" if not math.isfinite(eta) else f"{eta:4.0f}"
        text = f"[{bar:<{self.width}}] {self.done}/{self.total} units  {el:5.0f} s elapsed, eta {eta_s} s"
        self.stream.write(("\r" + text + " ") if self.tty else text + "\n")
        if self.tty and self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def _identity(n, seed, tolerances, chunk, conditions, opts, nonlinear, pvecs, regimes, describing=()) -> dict:
    h = hashlib.sha256(np.ascontiguousarray(pvecs).tobytes()).hexdigest()[:16]
    return {"samples": int(n), "seed": int(seed), "method": tolerances.method, "tolerances": tolerances.digest(),
            "chunk_size": int(chunk), "fluid": conditions.fluid, "model_options": opts, "nonlinear": bool(nonlinear),
            "units_digest": h, "regimes": list(regimes), "describing_v": [float(a) for a in describing]}


def run_montecarlo(samples: int, tolerances: ToleranceSet | str | None = None, seed: int = 0,
                   executor: Executor | None = None, nonlinear: bool = False, out=None, resume: bool = False,
                   chunk_size: int = DEFAULT_CHUNK, progress=None, requirements_file=None,
                   limits: dict | None = None, propagate: bool = True, regimes=amc.DEFAULT_REGIMES,
                   describing_amplitudes=()) -> dict:
    """Run a Monte Carlo campaign and return its report (a JSON-ready dict).

    Parameters
    ----------
    samples : int
        Number of units N.
    tolerances : ToleranceSet or path, optional
        Default: the shipped thesis tolerances (``analysis/data/tolerances_default.toml``).
    seed : int
        Seed of the Sobol scrambling / Latin hypercube.
    executor : Executor, optional
        Default: in this process.
    nonlinear : bool
        Also the step / trapezoid / sine figures of each unit (IDAS; far slower).
    out : path, optional
        Campaign directory: ``campaign.json`` and ``chunks/chunk_NNNNNN.json`` (each written atomically).
        Needed for ``resume``.
    resume : bool
        Keep the chunks already in ``out`` (the campaign must be the same: seed, N, tolerances, chunk size).
    chunk_size : int
        Units per task (fixed: the chunking does not depend on the executor).
    progress : file or None
        Stream for the progress bar (None: none).
    requirements_file : path, optional
        Sizing requirements TOML (default: the shipped one); ``limits`` overrides both.
    propagate : bool
        Also the first-order propagation through the AD sensitivities (``first_order``; a few seconds).
    regimes : sequence of {"rest", "sliding"}
        Small-signal regimes of the bandwidth and margins (default both); each unit's requirement is checked
        at its worst regime, and each regime's figures are reported as ``<figure>_<regime>``.
    describing_amplitudes : sequence of float
        Set amplitudes [V] at which the describing-function regime is evaluated as well
        (:func:`analysis.describing.describing_margins`, ≈ 2 s per unit and amplitude; figures
        ``<figure>_describing<A>``, included in the worst regime).  Default none.
    """
    tol = tolerances if isinstance(tolerances, ToleranceSet) else load_tolerances(tolerances)
    regimes = amc.check_regimes(regimes)
    describing_amplitudes = [float(a) for a in describing_amplitudes]
    for a in describing_amplitudes:
        if not (math.isfinite(a) and 0 < a <= 10):
            raise ValueError(f"describing amplitude {a:g} V is outside the valid range (0, 10] V")
    if not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size!r} must be a positive integer")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be a non-negative integer")
    lim = requirement_limits(tol, requirements_file) if limits is None else dict(limits)
    req = load_requirements(requirements_file)
    conditions = Conditions(fluid=req.fluid, temperature=req.temperature, supply_pressure=req.supply_pressure,
                            return_pressure=req.return_pressure)
    opts = default_model_options() if requirements_file is None else {"include_load": req.include_load}
    base = conditions.apply(ParameterSet())
    units, draws, _ = tol.sample(samples, seed, base)
    if resume and out is None:
        raise ValueError("resume needs the campaign directory (--out)")
    t0, cpu0 = time.perf_counter(), time.process_time()
    kernel = amc.build_kernel(conditions, opts, regimes)
    pvecs = amc.parameter_vectors(kernel, units)
    ident = _identity(samples, seed, tol, chunk_size, conditions, opts, nonlinear, pvecs, regimes,
                      describing_amplitudes)
    chunks = [{"index": k, "start": s, "pvecs": pvecs[s:s + chunk_size], "describing": describing_amplitudes}
              for k, s in enumerate(range(0, samples, chunk_size))]
    done = {}
    chunk_dir = None
    if out is not None:
        out = Path(out)
        chunk_dir = out / "chunks"
        meta_path = out / "campaign.json"
        if resume:
            try:
                old = json.loads(meta_path.read_text())
            except (OSError, json.JSONDecodeError):
                raise ValueError(f"cannot resume: '{meta_path}' is missing or unreadable") from None
            diff = [k for k in ident if old.get(k) != ident[k]]
            if diff:
                raise ValueError(f"cannot resume: the campaign in '{out}' differs in {', '.join(diff)}")
            for c in chunks:
                p = chunk_dir / f"chunk_{c['index']:06d}.json"
                try:
                    rec = json.loads(p.read_text())
                except (OSError, json.JSONDecodeError):
                    continue
                if rec.get("start") == c["start"] and rec.get("n") == len(c["pvecs"]):
                    done[c["index"]] = rec
        else:
            if chunk_dir.exists():
                shutil.rmtree(chunk_dir)
        atomic_write_json(meta_path, ident)
    executor = InProcess() if executor is None else executor
    todo = [c for c in chunks if c["index"] not in done]
    bar = _Bar(samples, sum(done[k]["n"] for k in done), progress)

    def on_result(i, rec):
        done[rec["index"]] = rec
        if chunk_dir is not None:
            atomic_write_json(chunk_dir / f"chunk_{rec['index']:06d}.json", rec)
        bar.update(rec["n"])

    fn = amc.evaluate_chunk_nonlinear if nonlinear else amc.evaluate_chunk
    executor.map(fn, kernel, todo, on_result)
    keys = (list(kernel.meta["figures"]) + list(amc.describing_names(describing_amplitudes))
            + (list(amc.NONLINEAR_FIGURES) if nonlinear else []) + ["converged"])
    figures = {k: np.concatenate([np.asarray(done[c["index"]][k], dtype=bool if k == "converged" else float)
                                  for c in chunks]) for k in keys}
    report = summarise(figures, draws, tol, lim)
    prop = first_order(tol, conditions, opts, regimes) if propagate else {}
    for fig, r in prop.items():
        y = figures[fig][np.isfinite(figures[fig])]
        r["sample_mean"] = float(y.mean()) if y.size else None
        r["sample_sigma"] = float(y.std(ddof=1)) if y.size > 1 else None
    report.update(seed=int(seed), method=tol.method, tolerance_file=tol.path,
                  tolerances=[{"name": t.name, "distribution": t.label(), "source": t.source} for t in tol.tolerances],
                  first_order=prop, regimes=list(regimes), executor=executor.describe(), chunk_size=chunk_size, nonlinear=bool(nonlinear),
                  operating_point={"fluid": conditions.fluid, "temperature_k": conditions.temperature,
                                   "supply_pressure_pa": conditions.supply_pressure,
                                   "return_pressure_pa": conditions.return_pressure, "model_options": opts},
                  wall_s=time.perf_counter() - t0, client_cpu_s=time.process_time() - cpu0,
                  units=[{"index": i, **{k: _js(figures[k][i]) for k in keys}} for i in range(samples)])
    return report


def _js(v):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    v = float(v)
    return v if math.isfinite(v) else None


# ------------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------------

_LIMIT_OF = {fig: key for fig, _, key in _REQUIREMENTS}


def to_markdown(rep: dict, top: int = 5) -> str:
    lo, hi = rep["yield_ci"]
    L = [f"# Monte Carlo tolerance analysis: {rep['samples']} units, seed {rep['seed']} ({rep['method']})", "",
         f"**Yield {rep['yield'] * 100:.1f} %** ({rep['passed']}/{rep['samples']}; 95 % Clopper–Pearson interval "
         f"{lo * 100:.1f}–{hi * 100:.1f} %); {rep['converged']} units solved.", "",
         "| requirement | limit | pass fraction |", "|---|---:|---:|"]
    for k, v in rep["pass_fraction"].items():
        L.append(f"| {k} | {rep['limits'][k]:g} | {v * 100:.1f} % |")
    L += ["", "## Figures", "", "| figure | unit | p1 | p5 | p50 | p95 | p99 | mean | σ |", "|---|---|" + "---:|" * 7]
    for k, p in rep["percentiles"].items():
        if p["n"] == 0:
            L.append(f"| {k} | {amc.FIGURE_UNITS.get(k, '')} | – | – | – | – | – | – | – |")
            continue
        L.append(f"| {k} | {amc.FIGURE_UNITS.get(k, '')} | " + " | ".join(f"{p[q]:.4g}" for q in
                                                                   ("p1", "p5", "p50", "p95", "p99", "mean", "std")) + " |")
    L += ["", "## First-order propagation (exact AD sensitivities at the nominal unit) vs the sample", "",
          "| figure | nominal | mean (1st order) | mean (sample) | σ (1st order) | σ (sample) | largest shares of σ² |",
          "|---|---:|---:|---:|---:|---:|---|"]
    for k, r in rep["first_order"].items():
        sh = ", ".join(f"{a} {b * 100:.0f} %" for a, b in r["contributions"][:3])
        sm = "–" if r["sample_mean"] is None else f"{r['sample_mean']:.4g}"
        ss = "–" if r["sample_sigma"] is None else f"{r['sample_sigma']:.4g}"
        L.append(f"| {k} | {r['nominal']:.4g} | {r['mean']:.4g} | {sm} | {r['sigma']:.4g} | {ss} | {sh} |")
    L += ["", "## Which tolerances drive the failures (sample: Spearman ρ of the draw with passing)", ""]
    for k, rows in rep["drivers"].items():
        if rows:
            L.append(f"* **{k}**: " + ", ".join(f"{a} ({b:+.2f})" for a, b in rows[:top]))
        else:
            L.append(f"* **{k}**: no ranking (every unit passes, or every unit fails)")
    L += ["", "## Tolerances", "", "| parameter | distribution | source |", "|---|---|---|"]
    for t in rep["tolerances"]:
        L.append(f"| `{t['name']}` | {t['distribution']} | {t['source']} |")
    ex = rep["executor"]
    L += ["", f"Executor: {ex.get('executor')} ({ex.get('workers')} workers); wall {rep['wall_s']:.1f} s, "
              f"client CPU {rep['client_cpu_s']:.1f} s.", ""]
    return "\n".join(L)


def write_outputs(rep: dict, out) -> list:
    """``montecarlo.json``, ``montecarlo.md`` and one histogram PNG per figure in ``out`` (atomic)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = Path(out)
    files = [out / "montecarlo.json", out / "montecarlo.md"]
    atomic_write_json(files[0], rep)
    atomic_write_text(files[1], to_markdown(rep))
    for k in rep["percentiles"]:
        y = np.array([u[k] for u in rep["units"] if u.get(k) is not None], float)
        if y.size == 0:
            continue
        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.hist(y, bins=max(5, min(40, int(np.sqrt(y.size)) * 2)), color="#4a7ab5")
        key = _LIMIT_OF.get(k) or _LIMIT_OF.get(k.rsplit("_", 1)[0])     # <figure>_<regime>: its limit
        if key and key in rep["limits"]:
            lim = rep["limits"][key]
            for v in ((lim, -lim) if k == "null_bias_ma" else (lim,)):
                ax.axvline(v, color="r", ls="--", lw=1)
        ax.set_xlabel(f"{k} [{amc.FIGURE_UNITS.get(k, '')}]")
        ax.set_ylabel("units")
        ax.set_title(f"{k}: {y.size} units", fontsize=9)
        fig.tight_layout()
        p = out / f"hist_{k}.png"
        atomic_savefig(fig, p, dpi=90)
        plt.close(fig)
        files.append(p)
    return files


def json_summary(rep: dict) -> dict:
    """The report without the per-unit rows (what ``--json`` prints)."""
    return {k: v for k, v in rep.items() if k != "units"}
