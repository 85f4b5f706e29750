"""Verification of a sizing optimum by the analysis code and the nonlinear model, at every envelope corner.

Nothing here reuses the NLP's expressions: the optimum's parameters are rebuilt into a fresh parameter
set at each corner (its fluid, temperature and pressures), the operating point is found again, the loops
are re-linearised in each regime (``rest``: the LuGre model; ``sliding``: ``friction_law="viscous"``) and
their margins, bandwidth (first −3 dB crossing), resonance peak and poles recomputed by
:mod:`analysis.margins`; the stall force comes from the static solver of :mod:`analysis.static`.  On the
nonlinear model every corner runs the 1.5 mm step, the −2 mm trapezoid and the 0.5 mm 50 Hz sine of the
validation (§3.1.4, Figs. 54–62, at that corner's condition), and a small (0.05 mm) and the large step are
checked for a limit cycle: after the transient, the spectrum of the settled response (linearly detrended,
Hann window) must have no component above ``req.limit_cycle_max_m``.  When the requirements put the margins
in the ``describing`` regime too (imposed in the NLP by :mod:`design.describing`), each corner gets the DF
phase and gain margin at every ``req.describing_amplitudes_v`` from
:func:`analysis.describing.describing_margins` (fundamental-only, as in the NLP; :data:`DF_F_MIN`–2 kHz),
rows ``phase_margin_deg:describing<A>V`` and ``gain_margin_db:describing<A>V``; the optimum is not verified
if any fails.

**Two sliding linearisations.**  The NLP imposes the sliding margins on the *centred* sliding linearisation
(rod centred, jet pipe at null, ``friction_law="viscous"``); the rows ``phase_margin_deg:sliding`` and
``gain_margin_db:sliding`` recompute exactly that with the analysis code (they check the NLP against it).  The
margin report (``ehsa report margins``) and ``ehsa bode --regime sliding`` instead use the validated
*moving-point* sliding linearisation, :func:`analysis.sliding_check.sliding_loops`: the viscous-law model at
the state of a rod on a 50 mm/s set-point ramp (off centre on its spring, jet pipe deflected to carry the
flow, the PI holding the ramp's error), or the centred point, with the reason, where the rod cannot follow
that ramp (e.g. a cold corner).  So that a design verified here shows the same sliding margins in the
report, every corner with the sliding regime among the margin regimes also gets the rows
``phase_margin_deg:sliding_moving`` and ``gain_margin_db:sliding_moving`` from that same call, judged against
the same targets and tolerances as the centred rows; each carries ``point`` (``"moving"`` or ``"centred"``)
and ``note`` (why the centred point was used), also in ``regimes["sliding_moving"]``.  A moving-point row
that fails while the centred one passes is what :mod:`design.refine` can add to the NLP (the sliding
margin target raised by the measured gap).
"""
from __future__ import annotations

import math

import numpy as np

from analysis import margins
from analysis.linearise import closed_loop, open_loop
from analysis.simulation import equilibrium, get_model
from analysis.sliding_check import sliding_loops
from analysis.static import blocked_load_pressure
from ehsa_sym import actuator

TOL = dict(bandwidth_rel=0.01, margin_deg=0.5, margin_db=0.1, flow_rel=0.005, force_rel=0.01)
SMALL_STEP = 0.05e-3          # m: ≈ 0.05 V of set-point amplitude — the pre-sliding/sliding boundary cases
LARGE_STEP = 1.5e-3           # m: the thesis's step (§3.1.4)
STEP_T_END = 0.6              # s
SETTLED_FROM = 0.5            # fraction of the run after which the response is taken as settled (at the earliest)
LC_WINDOW_MIN = 0.15          # s: the shortest settled window analysed
LC_F_MIN = 10.0               # Hz: spectral components below this are drift (integrator creep), not a cycle
DF_F_MIN = 0.1                # Hz: lowest frequency of the DF margin check (at 0.05 V the DF gain crossover of a
                              #     low-gain design can fall below 1 Hz, where the pre-sliding bristle holds the rod)
DF_POINTS = 160               # log-spaced frequencies of the DF margin check over DF_F_MIN … 2 kHz
SLIDING_MOVING = "sliding_moving"   # regime key of the moving-point sliding rows (analysis.sliding_check)


def describing_figures(params, conditions, amplitudes, model_options=None):
    """DF margins of ``params`` at ``conditions`` for each set amplitude [V] (fundamental-only balance):
    {amplitude: describing_margins dict}."""
    from analysis.describing import describing_margins

    from .describing import HARMONICS
    return {float(a): describing_margins(a, conditions, params, model_options=model_options, f_min=DF_F_MIN,
                                         f_max=2000.0, points=DF_POINTS, harmonics=HARMONICS, bandwidth=False)
            for a in amplitudes}


def moving_point_figures(params, conditions, model_options=None) -> dict:
    """Sliding-regime margins of ``params`` at ``conditions`` at the moving point, as the margin report takes them.

    The loops come from :func:`analysis.sliding_check.sliding_loops` (the same call as
    ``analysis.margin_envelope``: the viscous-law linearisation at the state of the 50 mm/s set-point ramp, or
    the centred sliding point where the rod does not follow the ramp); the margins from
    :func:`analysis.margins.analyse` of the open loop err → V_F/B (worst crossing, §3.2).

    Parameters
    ----------
    params : ParameterSet
        The design at this corner (its temperature and pressures applied).
    conditions : Conditions
        The corner.
    model_options : dict, optional
        Structural options of the simulated (LuGre) model; the sliding linearisation sets ``friction_law``.

    Returns
    -------
    dict
        ``phase_margin_deg``, ``gain_margin_db`` (None: no crossing), ``gain_crossover_hz``,
        ``phase_crossover_hz``, ``point`` (``"moving"`` or ``"centred"``), ``note`` (why centred, else None),
        ``speed_m_per_s`` (the ramp speed at a moving point, else None) and ``moving_point`` (x, v, x_jp,
        v_err, p1, p2, t of the point; None if centred).
    """
    s = sliding_loops(conditions, params, model_options)
    mo = margins.analyse(s["open"], loop=True)
    mp = s["moving_point"]
    return {"phase_margin_deg": mo.phase_margin_deg, "gain_margin_db": mo.gain_margin_db,
            "gain_crossover_hz": mo.gain_crossover_hz, "phase_crossover_hz": mo.phase_crossover_hz,
            "point": s["point"], "note": s["note"], "speed_m_per_s": s["rate"] if s["point"] == "moving" else None,
            "moving_point": None if mp is None else {k: float(v) for k, v in mp.items()}}


def _point_text(fig) -> str:
    """The requirement suffix naming the linearisation point of a moving-point row."""
    if fig["point"] == "moving":
        return f"moving point, {fig['speed_m_per_s'] * 1e3:g} mm/s ramp"
    return f"centred point: {fig['note']}" if fig.get("note") else "centred point"


def linear_figures(params, conditions, model_options):
    ol = open_loop(conditions, params, model_options=model_options)
    cl = closed_loop(conditions, params, model_options=model_options)
    mo = margins.analyse(ol, loop=True)
    mc = margins.analyse(cl, loop=False)
    # the solenoid-valve opening s_va is driven only by the SCAS command: its row of A is its own pole
    # −1/τ_va, outside the position loop, so it is left out of the loop's pole check
    A = np.asarray(cl.A)
    labels = list(getattr(cl, "state_labels", []))
    if "s_va" in labels:
        k = labels.index("s_va")
        assert np.count_nonzero(A[k, :]) <= 1, "s_va is expected to be decoupled from the loop"
        keep = [i for i in range(A.shape[0]) if i != k]
        A = A[np.ix_(keep, keep)]
    poles = np.linalg.eigvals(A)
    return mo, mc, poles


def limit_cycle(t, x, settled_from=SETTLED_FROM, f_min=LC_F_MIN, t_settle=None):
    """Amplitude [m] and frequency [Hz] of the largest sustained oscillation of a settled response.

    The settled part of the run — after ``settled_from`` × its length and after ``t_settle`` (the step's
    settling time, when given), but at least the last ``LC_WINDOW_MIN`` — is resampled uniformly, detrended
    (a straight line: the slow integrator creep is not an oscillation), Hann-windowed and transformed; the
    amplitude of a sinusoid is 2·|X_k|/Σw (the window's coherent gain; the transform zero-padded 8× so that a
    frequency between bins loses < 1 %).  Components below ``f_min`` are
    ignored (a stick-slip hunting slower than that needs a longer run than this check makes).
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    t_from = t[0] + settled_from * (t[-1] - t[0])
    if t_settle is not None and math.isfinite(t_settle):
        t_from = max(t_from, t[0] + t_settle)
    t_from = min(t_from, t[-1] - LC_WINDOW_MIN)     # not settled in time: the window holds part of the transient
    m = t >= t_from
    tt, xx = t[m], x[m]
    n = max(64, len(tt))
    tu = np.linspace(tt[0], tt[-1], n)
    xu = np.interp(tu, tt, xx)
    xu = xu - np.polyval(np.polyfit(tu, xu, 1), tu)
    w = np.hanning(n)
    X = np.fft.rfft(xu * w, 8 * n)          # zero-padded 8×: the Hann scalloping loss falls below 1 %
    f = np.fft.rfftfreq(8 * n, tu[1] - tu[0])
    amp = 2 * np.abs(X) / np.sum(w)
    sel = f >= f_min
    if not np.any(sel):
        return 0.0, None
    k = int(np.argmax(np.where(sel, amp, -1.0)))
    return float(amp[k]), float(f[k])


def nonlinear_corner(params, conditions, model_options, limit_cycle_max_m, settling_max_s=0.2, large_step=LARGE_STEP):
    """Step (large and small), trapezoid and sine on the nonlinear model at one corner: a list of checks."""
    from analysis import Sine, Step, simulate
    from analysis.metrics import peak_amplitude, ramp_lag, step_metrics
    from analysis.signals import Trapezoid
    out = []

    def run(sig, t_end, dt, name):
        try:
            return simulate(sig, t_end=t_end, conditions=conditions, params=params, dt_out=dt,
                            model_options=model_options, scenario=name), None
        except Exception as exc:        # reported, not hidden
            return None, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"

    for name, amp in (("large_step", large_step), ("small_step", SMALL_STEP)):
        r, err = run(Step(amp), STEP_T_END, 2e-5, f"{name} {amp * 1e3:g} mm")
        if r is None:
            out.append(dict(id=f"{name}_ran", passed=False, value=None, unit="-", requirement="runs", note=err))
            continue
        sm = step_metrics(r.t, r["x"], amp)
        ts = sm["settling_time"]
        a_lc, f_lc = limit_cycle(r.t, r["x"], t_settle=ts)
        big = name == "large_step"
        out += [
            dict(id=f"{name}_overshoot", passed=True, value=float(sm["overshoot_pct"]), unit="%", requirement="reported"),
            dict(id=f"{name}_settling", passed=bool(not big or (math.isfinite(ts) and ts <= settling_max_s)),
                 value=(float(ts) if math.isfinite(ts) else None), unit="s",
                 requirement=(f"settles (2 % band) within {settling_max_s:g} s" if big else
                              "reported (the pre-sliding regime: the integrator carries it through stiction)")),
            dict(id=f"{name}_final_error", passed=True, value=float(r["x"][-1] - amp), unit="m", requirement="reported"),
            dict(id=f"{name}_limit_cycle", passed=bool(a_lc <= limit_cycle_max_m), value=a_lc, unit="m",
                 requirement=f"≤ {limit_cycle_max_m:g} m above {LC_F_MIN:g} Hz", frequency_hz=f_lc,
                 note=("" if math.isfinite(ts) and ts <= STEP_T_END - LC_WINDOW_MIN else
                       f"not settled by {STEP_T_END - LC_WINDOW_MIN:g} s: the last {LC_WINDOW_MIN:g} s analysed "
                       f"hold part of the transient")),
        ]
    t_ramp = 0.04
    r, err = run(Trapezoid(-2e-3, t_ramp, 0.1, t0=0.01), 0.25, 1e-5, "trapezoid -2 mm")
    if r is None:
        out.append(dict(id="trapezoid_ran", passed=False, value=None, unit="-", requirement="runs", note=err))
    else:
        lag = ramp_lag(r.t, r["x"], r["x_set"], 0.01 + 0.3 * t_ramp, 0.01 + 0.95 * t_ramp)
        hold = float(np.interp(0.01 + t_ramp + 0.1 - 1e-4, r.t, r["x"]) + 2e-3)
        out += [dict(id="trapezoid_lag", passed=True, value=float(lag), unit="s", requirement="reported (thesis 0.8 ms)"),
                dict(id="trapezoid_hold_error", passed=True, value=hold, unit="m", requirement="reported")]
    r, err = run(Sine(0.5e-3, 50.0), 0.2, 1e-5, "sine 50 Hz")
    if r is None:
        out.append(dict(id="sine_ran", passed=False, value=None, unit="-", requirement="runs", note=err))
    else:
        m = r.t >= 0.1
        att = (1 - peak_amplitude(r["x"][m]) / 0.5e-3) * 100
        out.append(dict(id="sine_attenuation", passed=True, value=float(att), unit="%", requirement="reported (thesis 10 %)"))
    return out


def verify_corner(problem, params, k, run_nonlinear=True, bandwidth_target=None) -> dict:
    """Every requirement of ``problem`` at corner ``k`` for the design ``params`` (nominal-point parameters)."""
    req = problem.req
    corner = problem.corners[k]
    cond = problem.corner_conditions[k]
    ps = cond.apply(params)
    bw_target = req.bandwidth_hz if bandwidth_target is None else bandwidth_target
    checks, regimes = [], {}
    for rg in problem.eq_regimes:
        opts = problem.model_options(rg)
        mo, mc, poles = linear_figures(ps, cond, opts)
        fig = {"phase_margin_deg": mo.phase_margin_deg, "gain_margin_db": mo.gain_margin_db,
               "gain_crossover_hz": mo.gain_crossover_hz, "bandwidth_hz": mc.bandwidth_first_hz,
               "resonance_peak_db": mc.resonance_peak_db, "max_pole_real": float(np.max(poles.real))}
        regimes[rg] = fig
        if rg in req.regimes_bandwidth:
            bw = fig["bandwidth_hz"]
            checks.append((f"bandwidth_hz:{rg}", bw, f"≥ {bw_target:.4g}",
                           bw is not None and bw >= bw_target * (1 - TOL["bandwidth_rel"])))
        if rg in req.regimes_margins:
            pm, gm = fig["phase_margin_deg"], fig["gain_margin_db"]
            checks.append((f"phase_margin_deg:{rg}", pm, f"≥ {req.phase_margin_deg:g}",
                           pm is not None and pm >= req.phase_margin_deg - TOL["margin_deg"]))
            checks.append((f"gain_margin_db:{rg}", gm, f"≥ {req.gain_margin_db:g}",
                           gm is not None and gm >= req.gain_margin_db - TOL["margin_db"]))
            checks.append((f"max_pole_real_part:{rg}", fig["max_pole_real"], f"< −{req.pole_margin:g} 1/s",
                           fig["max_pole_real"] < -req.pole_margin))
    if "sliding" in req.regimes_margins:
        # the moving-point rows: the sliding margins as `ehsa report margins` and `ehsa bode --regime sliding`
        # compute them (the centred rows above are the NLP's own linearisation)
        try:
            mv = moving_point_figures(ps, cond, problem.model_options("rest"))
        except Exception as exc:        # reported as a failed row, not hidden
            msg = str(exc).splitlines()[0] if str(exc) else ""
            mv = {"phase_margin_deg": None, "gain_margin_db": None, "gain_crossover_hz": None,
                  "phase_crossover_hz": None, "point": None, "note": None, "speed_m_per_s": None,
                  "moving_point": None, "error": f"{type(exc).__name__}: {msg}"}
        regimes[SLIDING_MOVING] = mv
        extra = {"point": mv["point"], "note": mv.get("error") or mv["note"]}
        if mv.get("error"):
            for name in ("phase_margin_deg", "gain_margin_db"):
                checks.append((f"{name}:{SLIDING_MOVING}", None, "the moving-point linearisation runs", False, extra))
        else:
            pm, gm = mv["phase_margin_deg"], mv["gain_margin_db"]
            where = _point_text(mv)
            # the same targets, tolerances and no-crossing rule (None fails) as the centred rows
            checks.append((f"phase_margin_deg:{SLIDING_MOVING}", pm, f"≥ {req.phase_margin_deg:g} ({where})",
                           pm is not None and pm >= req.phase_margin_deg - TOL["margin_deg"], extra))
            checks.append((f"gain_margin_db:{SLIDING_MOVING}", gm, f"≥ {req.gain_margin_db:g} ({where})",
                           gm is not None and gm >= req.gain_margin_db - TOL["margin_db"], extra))
    if "describing" in req.regimes_margins:
        from .describing import regime_label
        dfm = describing_figures(ps, cond, req.describing_amplitudes_v, problem.model_options("rest"))
        per = {}
        for a, r in dfm.items():
            lab = regime_label(a)
            pm, gm = r["phase_margin_deg"], r["gain_margin_db"]
            per[lab] = {"amplitude_v": a, "phase_margin_deg": pm, "gain_margin_db": gm,
                        "gain_crossover_hz": r["gain_crossover_hz"], "phase_crossover_hz": r["phase_crossover_hz"],
                        "all_converged": r["all_converged"]}
            checks.append((f"phase_margin_deg:{lab}", pm, f"≥ {req.phase_margin_deg:g}",
                           pm is not None and pm >= req.phase_margin_deg - TOL["margin_deg"] and r["all_converged"]))
            checks.append((f"gain_margin_db:{lab}", gm, f"≥ {req.gain_margin_db:g}",
                           gm is not None and gm >= req.gain_margin_db - TOL["margin_db"] and r["all_converged"]))
        pms = [v["phase_margin_deg"] for v in per.values()]
        gms = [v["gain_margin_db"] for v in per.values()]
        # the worst over the amplitudes, in the per-corner table's "describing" regime column
        regimes["describing"] = {"phase_margin_deg": None if None in pms else min(pms),
                                 "gain_margin_db": None if None in gms else min(gms), "amplitudes": per}
    m = get_model(drive="closed", fluid=cond.fluid, **problem.model_options("rest"))
    x0, z0 = equilibrium(m, ps, m.input_vector())
    q = float(m.signal_function(["q_in1"])(x0, z0, m.input_vector(), m.parameter_vector(ps), 0)) * 6e4
    area = float(actuator.piston_area(ps))
    stall = blocked_load_pressure(ps["x_jp_max"], cond, ps, p_max=0.6 * ps["p_s"],
                                  model_options=problem.model_options("rest")) * area
    f_fric = float(actuator.seal_friction_level(ps, ps["p_r"], ps["p_r"]))
    f_end = (2 * ps["K_spring"] * ps["L_la"] if problem.springs == "opposed"
             else ps["F_spring0"] + ps["K_spring"] * ps["L_la"])
    f_buckle = math.pi ** 2 * req.rod_modulus * (math.pi * ps["d_rod"] ** 4 / 64) / ps["L_rod"] ** 2
    need = (1 + req.authority_margin) * (f_end + f_fric)
    checks += [
        ("inlet_flow_lpm", q, f"≤ {req.inlet_flow_lpm_max:g}", q <= req.inlet_flow_lpm_max * (1 + TOL["flow_rel"])),
        ("stall_force_n", stall, f"≥ {req.stall_force_min:g}",
         bool(np.isfinite(stall)) and stall >= req.stall_force_min * (1 - TOL["force_rel"])),
        ("authority_n", stall, f"≥ {need:.4g}", bool(np.isfinite(stall)) and stall >= need * (1 - TOL["force_rel"])),
        ("buckling_load_n", f_buckle, f"≥ {req.buckling_safety:g}×stall",
         f_buckle >= req.buckling_safety * stall * (1 - TOL["force_rel"])),
    ]
    out = {"corner": corner.to_dict(), "index": k, "regimes": regimes, "inlet_flow_lpm": q, "stall_force_n": stall,
           "checks": [dict(name=c[0], value=(None if c[1] is None else float(c[1])), requirement=c[2],
                           passed=bool(c[3]), **(c[4] if len(c) > 4 else {})) for c in checks]}
    out["linear_ok"] = all(c["passed"] for c in out["checks"])
    if run_nonlinear:
        nl = nonlinear_corner(ps, cond, problem.model_options("rest"), req.limit_cycle_max_m, req.step_settling_max_s,
                              large_step=req.large_step_m)
        out["nonlinear"] = nl
        out["nonlinear_ok"] = all(c["passed"] for c in nl)
        out["limit_cycle"] = any(c["id"].endswith("_limit_cycle") and not c["passed"] for c in nl)
    else:
        out["nonlinear"], out["nonlinear_ok"], out["limit_cycle"] = [], None, None
    out["verified"] = bool(out["linear_ok"] and (out["nonlinear_ok"] is not False) and run_nonlinear)
    return out


def corner_independent_checks(problem, ps):
    req = problem.req
    f_fric = float(actuator.seal_friction_level(ps, ps["p_r"], ps["p_r"]))
    lem = float(actuator.end_stop_position(ps))
    f_rec = 2 * ps["K_spring"] * ps["L_la"] if problem.springs == "opposed" else ps["F_spring0"]
    checks = [
        ("recentring_force_n", f_rec, f"≥ {(1 + req.recentring_margin) * f_fric:.4g}",
         f_rec >= (1 + req.recentring_margin) * f_fric * (1 - 1e-6)),
        ("stroke_m", ps["L_la"], f"≥ {req.stroke_min:g}", ps["L_la"] >= req.stroke_min * (1 - 1e-6)),
        ("piston_land_m", (ps["D_piston"] - ps["d_rod"]) / 2, f"≥ {req.land_min:g}",
         (ps["D_piston"] - ps["d_rod"]) / 2 >= req.land_min * (1 - 1e-6)),
    ]
    if problem.springs == "opposed":
        checks.append(("preload_kept_n", ps["F_spring0"] - ps["K_spring"] * lem, "≥ 0",
                       ps["F_spring0"] - ps["K_spring"] * lem >= -1e-6))
    if "K_p" in problem.names or "K_i" in problem.names:
        ti = ps["K_p"] / ps["K_i"] if ps["K_i"] > 0 else math.inf
        checks.append(("integral_time_s", ti, f"≤ {req.integral_time_max_s:g}", ti <= req.integral_time_max_s * (1 + 1e-6)))
    return [dict(name=n, value=float(v), requirement=r, passed=bool(ok)) for n, v, r, ok in checks]


WORST = {"bandwidth_hz": min, "phase_margin_deg": min, "gain_margin_db": min, "inlet_flow_lpm": max,
         "stall_force_n": min, "max_pole_real_part": max}


def verify(problem, result, run_nonlinear=True, progress=None) -> dict:
    """Re-check every constraint of ``problem`` at ``result`` with the analysis code, at every corner.

    Returns a dict: ``corners`` (one :func:`verify_corner` record each), ``checks`` (the corner-independent
    ones and every corner's, named ``name@k``), ``worst`` (each requirement's worst value and corner),
    ``failing`` (the failed checks with their corners) and ``verified`` (every check passed and every
    nonlinear run completed without a limit cycle).  ``bandwidth_hz``, ``phase_margin_deg``,
    ``gain_margin_db``, ``inlet_flow_lpm`` and ``stall_force_n`` are the worst-corner values.
    """
    ps = result.params
    bw_target = result.aux.get("bandwidth_target_hz", problem.req.bandwidth_hz)
    corners = []
    for k in range(len(problem.corners)):
        if progress:
            progress(k, len(problem.corners), problem.corners[k].label)
        corners.append(verify_corner(problem, ps, k, run_nonlinear=run_nonlinear, bandwidth_target=bw_target))
    common = corner_independent_checks(problem, ps)
    checks = list(common)
    for c in corners:
        checks += [dict(cc, name=f"{cc['name']}@{c['index'] + 1}", corner=c["index"]) for cc in c["checks"]]
    worst = {}
    for c in corners:
        for cc in c["checks"]:
            base = cc["name"].split(":")[0]
            if base not in WORST or cc["value"] is None:
                continue
            key = cc["name"]
            cur = worst.get(key)
            better = WORST[base](cur["value"], cc["value"]) if cur else cc["value"]
            if cur is None or better != cur["value"]:
                worst[key] = {"value": cc["value"], "corner": c["index"], "label": c["corner"]["label"],
                              "passed": cc["passed"]}
    for c in corners:     # the nonlinear step figures: worst overshoot / settling / limit cycle
        for nl in c["nonlinear"]:
            if nl["id"] in ("large_step_overshoot", "large_step_settling", "large_step_limit_cycle",
                            "small_step_limit_cycle") and nl["value"] is not None:
                cur = worst.get(nl["id"])
                if cur is None or nl["value"] > cur["value"]:
                    worst[nl["id"]] = {"value": nl["value"], "corner": c["index"], "label": c["corner"]["label"],
                                       "passed": nl["passed"], "unit": nl.get("unit")}
    failing = [dict(name=cc["name"], corner=cc.get("corner")) for cc in checks if not cc["passed"]]
    for c in corners:
        failing += [dict(name=f"{nl['id']}@{c['index'] + 1}", corner=c["index"]) for nl in c["nonlinear"]
                    if not nl["passed"]]

    def w(name):
        keys = [k for k in worst if k.split(":")[0] == name]
        if not keys:
            return None
        vals = [worst[k]["value"] for k in keys]
        return WORST[name](vals)

    out = {"corners": corners, "checks": checks, "worst": worst, "failing": failing,
           "bandwidth_hz": w("bandwidth_hz"), "phase_margin_deg": w("phase_margin_deg"),
           "gain_margin_db": w("gain_margin_db"), "inlet_flow_lpm": w("inlet_flow_lpm"),
           "stall_force_n": w("stall_force_n"),
           "nonlinear": [dict(nl, id=f"{nl['id']}@{c['index'] + 1}") for c in corners for nl in c["nonlinear"]],
           "nonlinear_completed": bool(run_nonlinear and all(not nl["id"].endswith("_ran") for c in corners
                                                              for nl in c["nonlinear"]))}
    out["verified"] = bool(run_nonlinear and not failing)
    return out
