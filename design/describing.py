"""The describing-function regime inside the sizing NLP (issue 11, item 3): DF margins at every corner.

The describing-function (DF) open loop of :mod:`analysis.describing` at set amplitude A is the rest-regime
linear loop of the centred operating point with three parameters replaced by *quasi-linear gains* that
depend on the amplitudes the balanced loop has at the test frequency (thesis §3.2; fundamental-only
balance, ``harmonics=1``):

* σ₀ → σ₀'(ω) = Re N_f, the equivalent stiffness of the LuGre seal friction DF, plus the cage/collar spring
  DF less its rest slope (the friction law of §2.4 and the spring law, both described on the rod amplitude X);
* σ₁ → σ₁'(ω) = Im N_f/ω − γ (the DF damping less the viscous term already in the model);
* K_p, K_i → k_s(ω)·K_p, k_s(ω)·K_i (k_s the DF of the PI clip ±v_max and the jet-pipe stop chain,
  described on the PI output amplitude U).

With those substitutions the NLP's rest open-loop model (input ``v_err_in``, output ``v_fb``) at the
rest equilibrium gives the DF open loop of :func:`analysis.describing.describing_response` to round-off
(checked in tests/unit/test_design_describing.py).

**Scheme: a fixed-point iteration over NLPs** (option (b) of the issue; the gains as NLP unknowns with
the LuGre steady orbit in CasADi was not attempted in the time).  Round 0 solves the envelope NLP without
the DF constraints.  Then, repeatedly: at the current design and at every corner and amplitude, the gains
σ₀', σ₁', k_s are computed by :mod:`analysis.describing` on a small log-spaced grid about the DF gain and
phase crossovers (:data:`GRID_POINTS` points over ×/÷ :data:`GRID_SPAN` about each) and frozen as
parameters of a quasi-linear model, interpolated linearly in log f (clamped at the grid ends); the whole
multi-corner NLP is solved again with, per corner and amplitude, the DF gain crossover ω_c and phase
crossover ω_180 as variables and the same margin constraints as the rest and sliding regimes
(|L(jω_c)| = 1, Im L(jω_c) ≤ 0, Re L(jω_c) ≥ −cos PM, Im L(jω_180) = 0, −10^(−GM/20) ≤ Re L(jω_180) < 0,
ω_180 ≥ 1.05·ω_c), every corner and regime in that one NLP.  The iteration stops when the gains
recomputed at the new design, at the NLP's DF crossovers, differ from the frozen ones by less than
:data:`GAIN_RTOL` (relative; k_s and σ₀' by their own size, σ₁' by the larger of its size and the rest σ₁),
or after :data:`MAX_ROUNDS` rounds (reported as not converged).  The optimum is then re-checked by
:func:`analysis.describing.describing_margins` (fundamental-only, 120 log-spaced frequencies 1 Hz–2 kHz)
in :mod:`design.verify`.

The fundamental-only DF is the one used: at the small amplitudes where the DF gain margin binds
(0.05–0.2 V, docs/linearisation.md) the PI output stays below half its limits near the crossovers and the
odd-harmonic balance of :mod:`analysis.describing` is not engaged; at 0.5 V and above the PI output clips
near the phase crossover and the fundamental-only DF is an approximation (the verification uses the same).
"""
from __future__ import annotations

import copy
import math
import time

import casadi as ca
import numpy as np

from .problem import _F_UNIT_HZ, _W_UNIT, freq_response, margin_constraints

DF_REGIME = "describing"
#: highest odd harmonic of the balance used for the NLP's gains and for the verification (fundamental only)
HARMONICS = 1
#: relative change of the quasi-linear gains between rounds below which the fixed point is reached
GAIN_RTOL = 1e-2
#: most NLP rounds with the DF constraints (after round 0 without them)
MAX_ROUNDS = 6
#: the gain grid: GRID_POINTS log-spaced frequencies over [f/GRID_SPAN, f·GRID_SPAN] about each crossover
GRID_SPAN = 1.6
GRID_POINTS = 7
#: the coarse grid [Hz] on which the DF crossovers of a design are first located
COARSE_GRID = tuple(float(f) for f in np.geomspace(5.0, 2000.0, 40))
_GAINS = ("sigma0", "sigma1", "k_s")


def regime_label(amplitude_v: float) -> str:
    """Name of the DF regime at one amplitude in constraint names and layouts, e.g. ``describing0.05V``."""
    return f"{DF_REGIME}{float(amplitude_v):g}V"


def quasi_linear_gains(f_hz, amplitude_v, conditions, params) -> dict:
    """Quasi-linear gains of the fundamental-only DF loop at set amplitude ``amplitude_v`` [V].

    Parameters
    ----------
    f_hz : array_like
        Frequencies [Hz].
    amplitude_v : float
        Set-point amplitude [V].
    conditions : analysis.simulation.Conditions
    params : ParameterSet
        The design (at the nominal point; ``conditions`` are applied).

    Returns
    -------
    dict
        ``f_hz``; ``sigma0`` [N/m] (friction + cage DF stiffness, substituted for σ₀), ``sigma1`` [N·s/m]
        (DF damping less γ, substituted for σ₁), ``k_s`` (chain gain, K_p and K_i scaled by it), ``ol``
        (the DF open loop, complex), ``converged`` (per frequency).
    """
    from analysis.describing import describing_response
    f = np.atleast_1d(np.asarray(f_hz, float))
    r = describing_response(f, amplitude_v, conditions, params, loop="open", harmonics=HARMONICS)
    gamma = float(conditions.apply(params)["b_visc"])
    dfs = r["df"]
    return {"f_hz": f,
            "sigma0": np.array([d["friction_stiffness_n_per_m"] + d["spring_stiffness_n_per_m"] for d in dfs]),
            "sigma1": np.array([float(d["friction_damping_ns_per_m"]) - gamma for d in dfs]),
            "k_s": np.array([float(d["chain_gain"]) for d in dfs]),
            "ol": np.asarray(r["ol"]), "converged": list(r["converged"])}


def df_crossovers(f_hz, ol):
    """(gain crossover, phase crossover) [Hz] of a sampled DF open loop (first |L| = 1 from above, then the
    first Im L = 0 with Re L < 0 after it; log-f interpolation), None where not crossed."""
    f = np.asarray(f_hz, float)
    L = np.asarray(ol, complex)
    mag = np.abs(L)
    fc = f180 = None
    k0 = None
    for k in range(f.size - 1):
        if mag[k] >= 1.0 > mag[k + 1]:
            a = math.log(mag[k]) / (math.log(mag[k]) - math.log(mag[k + 1]))
            fc, k0 = f[k] * (f[k + 1] / f[k]) ** a, k
            break
    if k0 is not None:
        for k in range(k0, f.size - 1):
            if L[k].imag * L[k + 1].imag <= 0 and L[k].real < 0 and L[k].imag != L[k + 1].imag:
                a = L[k].imag / (L[k].imag - L[k + 1].imag)
                f180 = f[k] * (f[k + 1] / f[k]) ** a
                break
    return fc, f180


def gain_table(f_c, f_180, amplitude_v, conditions, params) -> dict:
    """The frozen gains of one corner and amplitude: :func:`quasi_linear_gains` on the union of the two
    log grids about ``f_c`` and ``f_180`` [Hz] (a coarse grid first locates them where they are None);
    ``fc_hz``/``f180_hz`` are the DF crossovers seen on the table's samples (the NLP's starting values)."""
    if f_c is None or f_180 is None:
        g0 = quasi_linear_gains(COARSE_GRID, amplitude_v, conditions, params)
        c0, p0 = df_crossovers(g0["f_hz"], g0["ol"])
        f_c = f_c or c0 or 100.0
        f_180 = f_180 or p0 or 3 * f_c
    grid = np.unique(np.round(np.concatenate([np.geomspace(f / GRID_SPAN, f * GRID_SPAN, GRID_POINTS)
                                              for f in (f_c, f_180)]), 9))
    t = quasi_linear_gains(grid, amplitude_v, conditions, params)
    fc, f180 = df_crossovers(t["f_hz"], t["ol"])
    t.update(amplitude_v=float(amplitude_v), fc_hz=fc or f_c, f180_hz=f180 or f_180)
    return t


def table_at(table, f_hz):
    """The gains of ``table`` at ``f_hz`` (linear in log f, clamped at the grid ends): dict of floats."""
    lf = np.log10(table["f_hz"])
    x = min(max(math.log10(f_hz), lf[0]), lf[-1])
    return {g: float(np.interp(x, lf, table[g])) for g in _GAINS}


def _interpolants(table, tag):
    lf = [float(v) for v in np.log10(table["f_hz"])]
    tag = "".join(ch if ch.isalnum() else "x" for ch in tag)
    return {g: ca.interpolant(f"df_{g}_{tag}", "linear", [lf], [float(v) for v in table[g]]) for g in _GAINS}


def substituted(p, names, s0, s1, ks):
    """The parameter vector ``p`` (CasADi or numpy) with σ₀ → s0, σ₁ → s1, K_p → ks·K_p, K_i → ks·K_i."""
    i0, i1, ip, ii = (names.index(n) for n in ("sigma0", "sigma1", "K_p", "K_i"))
    if isinstance(p, (ca.MX, ca.SX, ca.DM)):
        items = [p[i] for i in range(p.shape[0])]
        items[i0], items[i1], items[ip], items[ii] = s0, s1, ks * p[ip], ks * p[ii]
        return ca.vertcat(*items)
    q = np.array(p, float).ravel().copy()
    q[i0], q[i1], q[ip], q[ii] = s0, s1, ks * q[ip], ks * q[ii]
    return q


def add_margin_constraints(problem, k, corner, add, var, lay, w_rest, p_rest):
    """The DF margin constraints of corner ``k`` (called from ``SizingProblem._build``): for every amplitude
    of ``req.describing_amplitudes_v`` whose frozen gain table is in ``req.describing_gains[corner]``, the DF
    gain and phase crossovers as variables (``wc_describing<A>V_k``, ``w180_...``, in units of 100 Hz) and
    the PM/GM constraints on the quasi-linear rest open loop with the gains interpolated at each crossover.
    Corners without a table (round 0, or a continuation stage at a corner set without one) get none."""
    req = problem.req
    if DF_REGIME not in req.regimes_margins:
        return
    tables = getattr(req, "describing_gains", {}).get(corner, {})
    _, mo = problem.models(corner.fluid, "rest")
    names = list(mo.param_names)
    lin = problem._lin_fn(mo, "v_err_in", "v_fb")
    for a in req.describing_amplitudes_v:
        tab = tables.get(float(a))
        if tab is None:
            continue
        rg = regime_label(a)
        ip = _interpolants(tab, f"c{k}a{a:g}")
        lo, hi = float(np.log10(tab["f_hz"][0])), float(np.log10(tab["f_hz"][-1]))
        wc = var(f"wc_{rg}_{k}", 1)
        w180 = var(f"w180_{rg}_{k}", 1)

        def loop_at(wv):
            lf = ca.fmin(ca.fmax(ca.log10(wv * _F_UNIT_HZ), lo), hi)
            pdf = substituted(p_rest, names, ip["sigma0"](lf), ip["sigma1"](lf), ip["k_s"](lf))
            A, B, C, D = lin(w_rest, pdf)
            return freq_response(A, B, C, D, wv * _W_UNIT)
        margin_constraints(add, loop_at, wc, w180, req, rg, k)
        lay[f"wc_{rg}"] = f"wc_{rg}_{k}"
        lay[f"w180_{rg}"] = f"w180_{rg}_{k}"


def initial_crossovers(problem, x0):
    """Starting values of the DF crossover variables in ``x0`` (in place): the tables' sampled crossovers."""
    req = problem.req
    for k, corner in enumerate(problem.corners):
        lay = problem.layout["corners"][k]
        for a, tab in getattr(req, "describing_gains", {}).get(corner, {}).items():
            rg = regime_label(a)
            if f"wc_{rg}" in lay:
                x0[problem.blocks[lay[f"wc_{rg}"]]] = tab["fc_hz"] / _F_UNIT_HZ
                x0[problem.blocks[lay[f"w180_{rg}"]]] = tab["f180_hz"] / _F_UNIT_HZ
    return x0


def nlp_margins(problem, x) -> list:
    """The DF margins the NLP holds at ``x``, per corner and amplitude (numeric, from the frozen tables):
    dicts corner, amplitude_v, gain_crossover_hz, phase_crossover_hz, phase_margin_deg, gain_margin_db and the
    gains used at each crossover."""
    x = np.asarray(x, float)
    req = problem.req
    d = x[problem.blocks["d"]]
    out = []
    for k, corner in enumerate(problem.corners):
        lay = problem.layout["corners"][k]
        tables = getattr(req, "describing_gains", {}).get(corner, {})
        _, mo = problem.models(corner.fluid, "rest")
        names = list(mo.param_names)
        pv = np.array(mo.parameter_vector(problem.corner_params(d, k)), float).ravel()
        w = x[problem.blocks[f"w_rest_{k}"]]
        for a in req.describing_amplitudes_v:
            rg = regime_label(a)
            if f"wc_{rg}" not in lay or float(a) not in tables:
                continue
            tab = tables[float(a)]
            row = {"corner": k, "label": corner.label, "amplitude_v": float(a)}
            for key, role in ((f"wc_{rg}", "gain"), (f"w180_{rg}", "phase")):
                f = float(x[problem.blocks[lay[key]]][0] * _F_UNIT_HZ)
                g = table_at(tab, f)
                A, B, C, D = (np.array(ca.DM(M)) for M in problem._lin_fn(mo, "v_err_in", "v_fb")(
                    w, substituted(pv, names, g["sigma0"], g["sigma1"], g["k_s"])))
                L = complex((C @ np.linalg.solve(2j * math.pi * f * np.eye(A.shape[0]) - A, B) + D)[0, 0])
                row[f"{role}_crossover_hz"] = f
                row[f"gains_at_{role}_crossover"] = g
                if role == "gain":
                    row["phase_margin_deg"] = float(180.0 + math.degrees(math.atan2(L.imag, L.real)))
                else:
                    row["gain_margin_db"] = float(-20 * math.log10(abs(L.real))) if L.real < 0 else None
            out.append(row)
    return out


def _tables(problem, d, centres, progress=None):
    """Gain tables at design ``d`` for every corner and amplitude; ``centres[(k, a)] = (f_c, f_180)``."""
    req = problem.req
    out = {}
    for k, corner in enumerate(problem.corners):
        ps = problem.params_of(d)            # nominal-point design; the corner's conditions applied below
        for a in req.describing_amplitudes_v:
            fc, f180 = centres.get((k, float(a)), (None, None))
            if progress:
                progress(f"  DF gains: corner {k + 1}/{len(problem.corners)} {corner.label}, {a:g} V")
            out.setdefault(corner, {})[float(a)] = gain_table(fc, f180, a, problem.corner_conditions[k], ps)
    return out


def _rel_change(old, new, problem):
    """Largest relative change of the gains between two tables at the frequencies in ``new``'s use."""
    s1_ref = float(problem.params_of(np.ones(len(problem.names)))["sigma1"])
    worst = 0.0
    for g in _GAINS:
        ref = max(abs(old[g]), s1_ref if g == "sigma1" else 1e-12)
        worst = max(worst, abs(new[g] - old[g]) / ref)
    return worst


def solve_describing(req, params=None, objective="mass", springs="caged", extra_bandwidth=None, slew_margins=None,
                     max_rounds=MAX_ROUNDS, tol=GAIN_RTOL, progress=None):
    """Size with the DF margins imposed at every corner: the fixed-point iteration over NLPs of the module
    docstring.

    Parameters
    ----------
    req : Requirements
        With ``"describing"`` in ``regimes_margins`` (otherwise this is one ordinary staged solve).
    params, objective, springs, extra_bandwidth, slew_margins
        As :class:`design.problem.SizingProblem`.
    max_rounds : int
        Most rounds with the DF constraints after round 0.
    tol : float
        Relative change of the quasi-linear gains that ends the iteration.
    progress : callable, optional
        Called with one line of text per step.

    Returns
    -------
    (SizingProblem, SizingResult)
        The last round's problem and result; ``result.aux["describing"]`` holds ``rounds`` (per round:
        iterations, status, the largest gain change, wall/CPU seconds), ``converged``, ``gain_change``,
        ``tolerance`` and ``nlp_margins`` (:func:`nlp_margins` at the optimum).  ``result.stats`` adds up
        the Ipopt iterations and times of every round.
    """
    from .problem import SizingProblem
    say = progress or (lambda s: None)
    use_df = DF_REGIME in req.regimes_margins
    req0 = copy.copy(req)
    req0.describing_gains = {}
    t0, c0 = time.perf_counter(), time.process_time()
    pb = SizingProblem(req0, params=params, objective=objective, springs=springs, extra_bandwidth=extra_bandwidth,
                       slew_margins=slew_margins)
    res = pb.solve()
    rounds = [dict(round=0, describing=False, status=res.status, iterations=res.iterations,
                   wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)]
    say(f"  round 0 (without the DF margins): {res.status}, {res.iterations} iterations")
    if not use_df or not res.success:
        res.aux["describing"] = dict(rounds=rounds, converged=not use_df, gain_change=None, tolerance=tol,
                                     nlp_margins=[])
        return pb, res
    nd = len(pb.names)
    lam = res.aux.get("slew_fraction", 1.0)
    base_slew = {k: pb.slew_margin(k) for k in range(len(pb.corners))}
    slew = (base_slew if lam in (None, 1.0) else {k: lam * (1 + m) - 1 for k, m in base_slew.items()})
    d = res.aux["x"][:nd]
    t1, c1 = time.perf_counter(), time.process_time()
    gains = _tables(pb, d, {}, say)
    tab_wall, tab_cpu = time.perf_counter() - t1, time.process_time() - c1
    totals = dict(iterations=res.stats.get("iterations", res.iterations), solve_wall_s=res.stats.get("solve_wall_s", 0.0),
                  solve_cpu_s=res.stats.get("solve_cpu_s", 0.0))
    converged, change = False, None
    last_ok = (pb, res)
    for rnd in range(1, int(max_rounds) + 1):
        t1, c1 = time.perf_counter(), time.process_time()
        rq = copy.copy(req)
        rq.describing_gains = gains
        pj = SizingProblem(rq, params=params, objective=objective, springs=springs, extra_bandwidth=extra_bandwidth,
                           slew_margins=slew, slew_constraint=lam is not None)
        x0 = initial_crossovers(pj, pj.initial_guess(d))
        x0[pj.blocks["fbw"]] = res.aux["x"][pb.blocks["fbw"]]     # the previous round's (bandwidth objective)
        rj = pj.solve(x0=x0, staged=False, warm=True)
        if not rj.success:
            rj = pj.solve(x0=x0, staged=False, warm=False)
        rj.aux["slew_fraction"] = lam            # the slew requirement as round 0's continuation reached it
        for key in totals:
            totals[key] += rj.stats.get(key, 0)
        rec = dict(round=rnd, describing=True, status=rj.status, iterations=rj.iterations,
                   gain_tables_wall_s=tab_wall, gain_tables_cpu_s=tab_cpu)
        if not rj.success:
            rec.update(wall_s=time.perf_counter() - t1, cpu_s=time.process_time() - c1)
            rounds.append(rec)
            say(f"  round {rnd}: {rj.status} after {rj.iterations} iterations: the DF-constrained NLP failed")
            pb, res = pj, rj
            break
        pb, res = pj, rj
        d = rj.aux["x"][:nd]
        nm = nlp_margins(pj, rj.aux["x"])
        centres = {(r["corner"], r["amplitude_v"]): (r["gain_crossover_hz"], r["phase_crossover_hz"]) for r in nm}
        t2, c2 = time.perf_counter(), time.process_time()
        new = _tables(pj, d, centres, say)
        tab_wall, tab_cpu = time.perf_counter() - t2, time.process_time() - c2
        change = 0.0
        for r in nm:
            corner = pj.corners[r["corner"]]
            for role in ("gain", "phase"):
                f = r[f"{role}_crossover_hz"]
                change = max(change, _rel_change(table_at(gains[corner][r["amplitude_v"]], f),
                                                 table_at(new[corner][r["amplitude_v"]], f), pj))
        rec.update(gain_change=change, wall_s=time.perf_counter() - t1, cpu_s=time.process_time() - c1,
                   worst_nlp_gm_db=min((r["gain_margin_db"] for r in nm if r["gain_margin_db"] is not None),
                                       default=None),
                   worst_nlp_pm_deg=min((r["phase_margin_deg"] for r in nm), default=None))
        rounds.append(rec)
        say(f"  round {rnd}: {rj.status}, {rj.iterations} iterations, largest gain change {change:.2e}")
        gains = new
        last_ok = (pj, rj)
        if change < tol:
            converged = True
            break
    pb, res = last_ok if res.success else (pb, res)
    res.aux["describing"] = dict(rounds=rounds, converged=converged, gain_change=change, tolerance=tol,
                                 nlp_margins=nlp_margins(pb, res.aux["x"]) if res.success else [],
                                 harmonics=HARMONICS)
    res.stats = dict(res.stats, describing_rounds=len(rounds) - 1, total_iterations=totals["iterations"],
                     total_solve_wall_s=totals["solve_wall_s"], total_solve_cpu_s=totals["solve_cpu_s"],
                     total_wall_s=time.perf_counter() - t0, total_cpu_s=time.process_time() - c0)
    return pb, res
