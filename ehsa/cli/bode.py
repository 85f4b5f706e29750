"""``ehsa bode``: Bode diagram, margins, bandwidth and poles of the open loop, closed loop or jet pipe.

``--method linear`` linearises the DAE exactly at the centred equilibrium;
``--method nonlinear`` sine-tests the nonlinear model like the thesis's
``rf_ana`` (§4.2.1); ``both`` overlays the two.  The margins (gain/phase
margin and crossovers) always come from the open loop err → V_F/B, the
bandwidth from the closed loop V_set → x_volt, and the poles are those of the
loop that is plotted (``--loop``).  For the jet pipe (i_sv → x_jp) there is no
loop: the margins are null and the bandwidth is that of x_jp/i_sv.

``--regime`` chooses what the linear method describes: ``rest`` (default, the
exact linearisation at rest, pre-sliding seal), ``sliding`` (the seal acting only
through its slope, linearised at the state of a rod sliding on a 50 mm/s set-point
ramp, as ``ehsa report margins``; centred where the rod cannot follow it) or ``describing`` (the describing-function
response at the set amplitude ``--amplitude``: friction, spring cage, PI
saturation and jet-pipe stop replaced by their describing functions frequency by
frequency, ``analysis.describing``).  The JSON adds ``regime`` and ``amplitude``.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from .common import add_condition_args, conditions_from, finite, int_range, params_from
from .progress import show_progress

LOOP_TITLES = {"open": "open loop err → V_F/B", "closed": "closed loop V_set → x_volt",
               "jet-pipe": "jet pipe i_sv → x_jp"}


positive_int = int_range(2, 2000)
workers_int = int_range(1, 64)


THESIS_POINTS = 40       # npunti of the thesis's frequency-response script (appendix, rf_ana)


def add_frequency_args(p, points_default=THESIS_POINTS):
    g = p.add_argument_group("frequency grid (nonlinear sine tests)")
    g.add_argument("--points", type=positive_int, default=points_default, metavar="N",
                   help=f"number of log-spaced test frequencies (default {points_default}"
                        + (", as the thesis's npunti" if points_default == THESIS_POINTS else
                           f"; the thesis's npunti is {THESIS_POINTS}") + ")")
    g.add_argument("--f-min", type=finite, default=1.0, metavar="HZ", help="lowest frequency [Hz] (default 1)")
    g.add_argument("--f-max", type=finite, default=1000.0, metavar="HZ", help="highest frequency [Hz] (default 1000)")
    g.add_argument("--workers", type=workers_int, default=2, metavar="N", help="parallel processes (default 2)")
    g.add_argument("--cache-dir", default=".ehsa_cache", metavar="DIR",
                   help="on-disk cache of sine-test points (default .ehsa_cache in the current directory)")
    g.add_argument("--no-cache", action="store_true", help="do not read or write the cache")


def frequencies_from(args):
    from analysis.frequency import default_frequencies
    return default_frequencies(args.points, args.f_min, args.f_max)


EXAMPLES = ['ehsa bode --loop closed --method linear', 'ehsa bode --loop closed --method both --points 20 --json',
            'ehsa bode --loop open --regime sliding',
            'ehsa bode --loop closed --regime describing --amplitude 0.2 --method both --points 8']   # shown by --help


def add_parser(sub):
    p = sub.add_parser("bode", help="Bode diagram, stability margins, bandwidth and poles (linear and/or nonlinear)")
    p.add_argument("--loop", choices=["open", "closed", "jet-pipe"], default="closed",
                   help="open loop (err → V_F/B), closed loop (V_set → x_volt) or jet pipe (i_sv → x_jp)")
    p.add_argument("--method", choices=["linear", "nonlinear", "both"], default="linear",
                   help="exact linearisation, nonlinear sine tests, or both overlaid (default linear)")
    p.add_argument("--regime", choices=["rest", "sliding", "describing"], default="rest",
                   help="small-signal regime of the linear method: rest (pre-sliding seal, default), sliding "
                        "(seal friction through its slope only) or describing (describing-function response "
                        "at the set amplitude --amplitude)")
    p.add_argument("--amplitude", type=finite, default=None, metavar="V",
                   help="set-point amplitude [V] of the describing-function response (default: "
                        "--amplitude-volts, 5 V); also used for the nonlinear overlay of --method both")
    p.add_argument("--amplitude-volts", type=finite, default=5.0, metavar="A",
                   help="sine amplitude of V_set [V] for the nonlinear tests (default 5, the thesis's base case)")
    p.add_argument("--amplitude-ma", type=finite, default=8.0, metavar="I",
                   help="jet-pipe current amplitude [mA] for the nonlinear test (default 8, the rated current)")
    p.add_argument("--open-method", choices=["in-loop", "opened"], default="in-loop",
                   help="nonlinear open loop: measured inside the running closed loop as the thesis does "
                        "(in-loop, default) or with the loop opened at the error (opened; then "
                        "--amplitude-volts is the error amplitude and must be small)")
    p.add_argument("--x-set", type=finite, default=0.0, metavar="MM",
                   help="rod set point of the operating point [mm] (default 0, centred)")
    add_condition_args(p)
    add_frequency_args(p)
    p.add_argument("--out", default="out/bode", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    return p


def _check_args(args):
    if not 0 < args.f_min < args.f_max <= 1e5:
        raise ValueError(f"frequency range [{args.f_min:g}, {args.f_max:g}] Hz is invalid; "
                         f"valid: 0 < --f-min < --f-max <= 1e5")
    if not 0 < args.amplitude_volts <= 10:
        raise ValueError(f"--amplitude-volts {args.amplitude_volts:g} is outside the valid range (0, 10] V")
    if abs(args.x_set) > 3.35 and not args.params:      # with --params the half stroke may differ: checked later
        raise ValueError(f"--x-set {args.x_set:g} mm is outside the valid range [-3.35, 3.35] mm (the half stroke)")
    if not 0 < args.amplitude_ma <= 20:
        raise ValueError(f"--amplitude-ma {args.amplitude_ma:g} is outside the valid range (0, 20] mA")
    if args.amplitude is not None:
        if args.regime != "describing":
            raise ValueError(f"--amplitude {args.amplitude:g} is only meaningful with --regime describing "
                             f"(got --regime {args.regime}); the nonlinear sine amplitude is --amplitude-volts")
        if not 0 < args.amplitude <= 10:
            raise ValueError(f"--amplitude {args.amplitude:g} is outside the valid range (0, 10] V")
    if args.regime == "sliding" and args.method != "linear":
        raise ValueError(f"--regime sliding --method {args.method}: a sine sweep reverses the rod, so it does not "
                         f"measure the sliding regime; valid: --method linear (the nonlinear check of the sliding "
                         f"regime is analysis.sliding_check, a sine on a set-point ramp)")
    if args.regime == "describing":
        if args.loop == "jet-pipe":
            raise ValueError("--regime describing is for the position loop: valid --loop open or closed, "
                             "not jet-pipe")
        if args.x_set != 0:
            raise ValueError(f"--x-set {args.x_set:g} mm: --regime describing is about the centred point; "
                             f"valid --x-set 0")


# ------------------------------------------------------------------------------------------------
# computation
# ------------------------------------------------------------------------------------------------

def linear_analysis(loop, cond, params, x_set=0.0, regime="rest"):
    """(plotted StateSpace, margins dict) for ``loop`` at the operating point, in ``regime`` (rest/sliding).

    ``sliding`` with the position loop at ``x_set = 0``: the sliding linearisation at a sliding rod's state
    (the 50 mm/s ramp's moving point, or centred where the rod cannot follow it; ``sliding_point`` says
    which); with ``--x-set`` or the jet pipe, the sliding model at that equilibrium."""
    from analysis.linearise import closed_loop, jet_pipe, open_loop, operating_point, regime_options
    from analysis.margins import analyse
    opts = regime_options(regime)
    if regime == "sliding" and loop != "jet-pipe" and x_set == 0:
        # a sliding rod's operating point, as in `ehsa report margins` (analysis.sliding_check.sliding_loops)
        from analysis.sliding_check import sliding_loops
        s = sliding_loops(cond, params)
        T, L = s["closed"], s["open"]
        d = _loop_figures(analyse(T, loop=False), analyse(L, loop=True), loop)
        d["sliding_point"] = {"point": s["point"], "note": s["note"],
                              "ramp_speed_m_per_s": s["rate"] if s["point"] == "moving" else None,
                              "state": s["moving_point"]}
        return (T if loop == "closed" else L), d, s["op_closed"]
    op_cl = operating_point(cond, params, x_set=x_set, drive="closed", model_options=opts)
    T = closed_loop(op=op_cl, regime=regime)
    mT = analyse(T, loop=False)
    if loop == "jet-pipe":
        J = jet_pipe(op=operating_point(cond, params, x_set=x_set, drive="current", model_options=opts),
                     regime=regime)
        mJ = analyse(J, loop=False)
        d = mJ.to_dict()
        d.update(_jet_pipe_requirement(J))
        return J, d, None
    L = open_loop(op=operating_point(cond, params, x_set=x_set, drive="open", model_options=opts), regime=regime)
    d = _loop_figures(mT, analyse(L, loop=True), loop)
    return (T if loop == "closed" else L), d, op_cl


def _loop_figures(mT, mL, loop):
    """Margins of the open loop; bandwidth and resonance always from the closed loop; poles of the plotted loop."""
    d = mL.to_dict()
    dT = mT.to_dict()
    for k in ("bandwidth_hz", "bandwidth_first_hz", "bandwidth_crossings_hz", "resonance_peak_db",
              "resonance_hz", "peaks", "dc_gain"):
        d[k] = dT[k]
    d["poles"] = (mT if loop == "closed" else mL).poles
    d["closed_loop_stable"] = mT.stable_poles
    rhp = [q for q in mT.poles if q["re"] > 0]
    d["closed_loop_unstable_poles"] = len(rhp)
    if not mT.stable_poles:
        # an unstable loop has no steady sine response: its "bandwidth" and "peak" would be read as if valid
        d.update({"bandwidth_hz": None, "bandwidth_first_hz": None, "bandwidth_crossings_hz": [],
                  "resonance_peak_db": None, "resonance_hz": None, "peaks": []})
    return d


#: the rest-regime bandwidth is flagged when it lies this far below the main gain crossover
REST_PLATEAU_RATIO = 0.1


def rest_plateau_note(r):
    """One line when a rest-regime bandwidth is set by the seal's pre-sliding stiffness and the PI integrator
    (far below the gain crossover) rather than by the moving rod; ``None`` otherwise."""
    bw, fc = r.get("bandwidth_hz"), r.get("main_gain_crossover_hz") or r.get("gain_crossover_hz")
    if (r.get("regime") or "rest") != "rest" or bw is None or fc is None or not bw < REST_PLATEAU_RATIO * fc:
        return None
    return (f"note: this rest-regime bandwidth ({bw:.3g} Hz) lies far below the gain crossover ({fc:.3g} Hz): it "
            "is set by the seal's pre-sliding stiffness and the PI integrator (a slow creep at rest), not by the "
            "moving rod; `ehsa bode --regime sliding` gives the moving-rod bandwidth")


def describing_analysis(loop, cond, params, amplitude, f_min, f_max):
    """(f [Hz], complex DF response of ``loop``, margins dict) at set amplitude ``amplitude`` [V].

    :func:`analysis.describing.describing_margins` over [min(f_min, 1 Hz), max(f_max, 2 kHz)] (its default
    number of frequencies, so that ``ehsa report margins`` gives the same figures), so that the
    crossovers are found whatever the plotted range; the curve is its response inside [f_min, f_max].
    """
    from analysis.describing import describing_margins
    lo, hi = min(f_min, 1.0), max(f_max, 2000.0)
    d = {k: None for k in ("gain_margin_db", "phase_margin_deg", "gain_crossover_hz", "phase_crossover_hz")}
    d.update(describing_margins(amplitude, cond, params, f_min=lo, f_max=hi, return_response=True))
    r = d.pop("response")
    d.pop("response_below", None)
    f = np.asarray(r["f_hz"])
    nc = d.pop("not_converged_hz")                  # every grid, also the frequencies added below f_min
    d["describing"] = {"n_points": int(f.size), "f_min_hz": lo, "f_max_hz": hi,
                       "n_frequencies": d.pop("n_frequencies"), "margin_f_min_hz": d.pop("margin_f_min_hz"),
                       "search_stopped_hz": d.pop("search_stopped_hz"), "pi_corner_hz": d.pop("pi_corner_hz"),
                       "crossover_below_pi_corner": d.pop("crossover_below_pi_corner"),
                       "n_not_converged": len(nc), "not_converged_hz": nc,
                       "saturated_from_hz": next((float(fk) for fk, a in zip(f, r["amplitudes"])
                                                  if a["u_v"] > 10.0), None),
                       "bandwidth_upper_bound": d.pop("bandwidth_upper_bound"),
                       "bandwidth_f_min_hz": d.pop("bandwidth_f_min_hz"),
                       "bandwidth_rel_f_min_hz": d.pop("bandwidth_rel_f_min_hz")}
    d.pop("amplitude_v", None)
    d.pop("all_converged", None)
    G = r["cl"] if loop == "closed" else r["ol"]
    keep = (f >= f_min) & (f <= f_max)
    return f[keep], G[keep], d


def _jet_pipe_requirement(J):
    """§3.2.1: amplitude ratio > −3 dB and phase lag < 90° for f < 400 Hz (relative to the DC gain)."""
    from analysis.margins import frequency_response
    f = np.logspace(0, math.log10(400.0), 200)
    G = frequency_response(J, 2 * math.pi * f)
    G0 = frequency_response(J, [1e-3])[0]
    db = 20 * np.log10(np.abs(G / G0))
    ph = np.degrees(np.unwrap(np.angle(G / G0)))
    return {"requirement_400hz": {"min_ratio_db": float(db.min()), "max_phase_lag_deg": float(-ph.min()),
                                  "pass": bool(db.min() > -3.0 and -ph.min() < 90.0)}}


def nonlinear_analysis(loop, args, cond, params):
    """Sine tests through the campaign runner (parallel, cached).  Returns (f, complex response, info)."""
    from analysis.frequency import Case, run_campaign, sampled_bandwidth, sampled_margins, assemble
    freqs = frequencies_from(args)
    if loop == "jet-pipe":
        mode, amp = "jet-pipe", args.amplitude_ma * 1e-3
    elif loop == "open" and args.open_method == "opened":
        mode, amp = "open", args.amplitude_volts
    else:
        mode, amp = "closed", args.amplitude_volts
    case = Case(amplitude=amp, temperature_c=cond.temperature - 273.15, supply_pressure_mpa=cond.supply_pressure / 1e6,
                return_pressure_mpa=cond.return_pressure / 1e6, fluid=cond.fluid, mode=mode)
    res = run_campaign([case], freqs, params=params, workers=args.workers,
                       cache_dir=None if args.no_cache else args.cache_dir, progress=show_progress(args))[0]
    data = assemble(res["points"])
    key = {"closed": "cl", "open": "ol", "jet-pipe": "jp"}[loop]
    G = data[key]
    info = {"mode": mode, "amplitude": amp, "n_points": len(freqs), "n_failed": res["n_failed"],
            "n_cached": res["n_cached"],
            "failures": [{"f_hz": p["f_hz"], "error": p.get("error")} for p in res["points"] if not p.get("ok")]}
    if mode == "closed":
        info["bandwidth_hz"] = sampled_bandwidth(data["f_hz"], data["cl"])
        info.update({k: v for k, v in sampled_margins(data["f_hz"], data["ol"]).items()})
    elif mode == "open":
        info.update(sampled_margins(data["f_hz"], data["ol"]))
    else:
        info["bandwidth_hz"] = sampled_bandwidth(data["f_hz"], data["jp"])
    info["saturated_from_hz"] = next((p["f_hz"] for p in res["points"] if p.get("ok") and p.get("saturated")), None)
    return data["f_hz"], G, info


# ------------------------------------------------------------------------------------------------
# plotting
# ------------------------------------------------------------------------------------------------

def _align_phase(ph_deg, ref_deg):
    """Shift an unwrapped phase by multiples of 360° to be closest to a reference at its first point."""
    if ph_deg.size == 0 or not np.isfinite(ph_deg[0]) or not np.isfinite(ref_deg):
        return ph_deg
    return ph_deg - 360.0 * round((ph_deg[0] - ref_deg) / 360.0)


def unwrap_deg(G):
    G = np.asarray(G, complex)
    ph = np.full(G.shape, np.nan)
    ok = np.isfinite(G)
    if ok.any():
        ph[ok] = np.degrees(np.unwrap(np.angle(G[ok])))
    return ph


def bode_figure(path, curves, title="", markers=(), hlines=(), phase_lines=(), ylabel="magnitude [dB]"):
    """Two-panel Bode figure.  ``curves``: list of dicts f, G (complex), label, style ("line"/"marker")."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from analysis.io import atomic_savefig
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    ref_phase = None
    for c in curves:
        f = np.asarray(c["f"], float)
        G = np.asarray(c["G"], complex)
        with np.errstate(divide="ignore", invalid="ignore"):
            db = 20 * np.log10(np.abs(G))
        ph = unwrap_deg(G)
        if ref_phase is None:
            ref_phase = (f, ph)
        else:
            ok = np.isfinite(ph)
            if ok.any():
                r = np.interp(np.log10(f[ok][0]), np.log10(ref_phase[0]), ref_phase[1])
                ph = _align_phase(ph, r)
        kw = dict(label=c.get("label"))
        if c.get("style") == "marker":
            kw.update(marker="o", ms=4, ls="--", lw=0.8)
        if c.get("color"):
            kw["color"] = c["color"]
        a1.semilogx(f, db, **kw)
        a2.semilogx(f, ph, **kw)
    for y, lab in hlines:
        a1.axhline(y, color="grey", lw=0.8, ls=":")
    for y in phase_lines:
        a2.axhline(y, color="grey", lw=0.8, ls=":")
    f_lo = min(float(np.min(c["f"])) for c in curves) if curves else 0.0
    f_hi = max(float(np.max(c["f"])) for c in curves) if curves else np.inf
    for (x, lab), col in zip(markers, ("tab:red", "tab:green", "tab:purple")):
        if x and f_lo <= x <= f_hi:
            a1.axvline(x, color=col, lw=0.9, ls=":", label=f"{lab} = {x:.3g} Hz")
            a2.axvline(x, color=col, lw=0.9, ls=":")
    a1.set_ylabel(ylabel)
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [Hz]")
    for a in (a1, a2):
        a.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------------
# run
# ------------------------------------------------------------------------------------------------

def _fmt(v, spec=".2f", unit=""):
    return "—" if v is None else f"{v:{spec}}{(' ' + unit) if unit else ''}"


def run(args) -> int:
    _check_args(args)
    cond = conditions_from(args)
    params = params_from(args)
    loop = args.loop
    out = Path(args.out)
    amplitude = (args.amplitude if args.amplitude is not None else args.amplitude_volts) \
        if args.regime == "describing" else None
    if amplitude is not None:
        args.amplitude_volts = amplitude          # the nonlinear overlay at the same set amplitude
    result = {"loop": loop, "method": args.method, "regime": args.regime, "amplitude": amplitude, "conditions": {
        "fluid": cond.fluid, "temperature_c": args.temperature, "supply_pressure_pa": cond.supply_pressure,
        "return_pressure_pa": cond.return_pressure}, "x_set_m": args.x_set * 1e-3}
    curves = []
    f_lin = np.logspace(math.log10(args.f_min), math.log10(args.f_max), 600)
    # the linear analysis is cheap; it also supplies the poles for the nonlinear method
    lin_regime = "rest" if args.regime == "describing" else args.regime
    sys_lin, lin, op = linear_analysis(loop, cond, params, x_set=args.x_set * 1e-3, regime=lin_regime)
    if args.regime == "describing" and args.method in ("linear", "both"):
        f_df, G_df, dfm = describing_analysis(loop, cond, params, amplitude, args.f_min, args.f_max)
        curves.append({"f": f_df, "G": G_df, "label": f"describing function, {amplitude:g} V", "color": "tab:blue"})
        result.update({k: None for k in ("main_gain_crossover_hz", "main_phase_margin_deg", "gain_crossovers_hz",
                                         "phase_margins_deg", "phase_crossovers_hz", "gain_margins_db",
                                         "stability_margin", "stability_margin_hz", "bandwidth_first_hz",
                                         "bandwidth_crossings_hz", "peaks", "dc_gain", "pole_states",
                                         "all_poles")})
        result.update(dfm)
        result["poles"] = lin["poles"]
        result["closed_loop_stable"] = lin.get("closed_loop_stable")
        result["closed_loop_unstable_poles"] = lin.get("closed_loop_unstable_poles")
        result["poles_note"] = "poles of the small-signal (rest) linearisation; a describing function has none"
    elif args.method in ("linear", "both"):
        from analysis.margins import default_grid, frequency_response
        # add the refinement points around lightly damped poles and zeros so that narrow features are drawn
        fg = default_grid(sys_lin) / (2 * math.pi)
        f_lin = np.union1d(f_lin, fg[(fg >= args.f_min) & (fg <= args.f_max)])
        curves.append({"f": f_lin, "G": frequency_response(sys_lin, 2 * math.pi * f_lin),
                       "label": "linearised" if args.regime == "rest" else f"linearised, {args.regime}",
                       "color": "tab:blue"})
        result.update(lin)
    nl = None
    if args.method in ("nonlinear", "both"):
        f_nl, G_nl, nl = nonlinear_analysis(loop, args, cond, params)
        amp_label = (f"{args.amplitude_ma:g} mA" if loop == "jet-pipe" else f"{args.amplitude_volts:g} V")
        curves.append({"f": f_nl, "G": G_nl, "label": f"nonlinear, {amp_label}", "style": "marker",
                       "color": "tab:orange"})
        result["nonlinear"] = nl
        result["nonlinear_points"] = [{"f_hz": float(f), "re": _nan_none(g.real), "im": _nan_none(g.imag)}
                                      for f, g in zip(f_nl, G_nl)]
        if args.method == "nonlinear":
            result.update({k: None for k in ("gain_margin_db", "phase_margin_deg", "gain_crossover_hz",
                                             "phase_crossover_hz", "bandwidth_hz", "resonance_peak_db",
                                             "resonance_hz")})
            for k in ("gain_margin_db", "phase_margin_deg", "gain_crossover_hz", "phase_crossover_hz",
                      "bandwidth_hz"):
                if k in nl:
                    result[k] = nl[k]
            result["poles"] = lin["poles"]
            result["poles_note"] = "poles of the linearised model at the operating point"
    title = (f"{LOOP_TITLES[loop]} — {cond.fluid}, {args.temperature:g} °C, Ps {cond.supply_pressure / 1e6:g} MPa"
             + (f", x_set {args.x_set:g} mm" if args.x_set else "")
             + ("" if args.regime == "rest" else f", regime {args.regime}")
             + (f" at {amplitude:g} V" if amplitude is not None else ""))
    hl = [(0.0, "0 dB")] if loop == "open" else [(-3.0, "−3 dB")]
    ph_lines = [-180.0] if loop == "open" else [-90.0]
    marks = []
    if loop == "open" and args.method != "nonlinear":
        marks = [(result.get("main_gain_crossover_hz") or result.get("gain_crossover_hz"), "gain crossover"),
                 (result.get("phase_crossover_hz"), "phase crossover")]
    elif loop != "open":
        bw = result.get("bandwidth_hz")
        marks = [(bw, "−3 dB bandwidth")]
    ylabel = "magnitude [dB]"
    if loop == "jet-pipe":
        # the amplitude ratio of §3.2.1: x_jp/i_sv relative to its static value (the linear DC gain)
        from analysis.margins import frequency_response
        g0 = abs(frequency_response(sys_lin, [1e-3])[0])
        curves = [dict(c, G=np.asarray(c["G"]) / g0) for c in curves]
        ylabel = f"x_jp/i_sv relative to {g0:.4g} mm/mA [dB]"   # m/A = mm/mA
        result["static_gain_m_per_a"] = g0
    stem = output_stem(loop, args.regime, amplitude)
    png = out / f"{stem}.png"
    bode_figure(png, curves, title=title, markers=marks, hlines=hl, phase_lines=ph_lines, ylabel=ylabel)
    csv = out / f"{stem}.csv"
    _write_csv(csv, curves)
    result["files"] = [str(png), str(csv)]
    if args.json:
        from .jsonout import dumps
        print(dumps(_json_clean(result)))
        return 0
    _print_summary(result, loop, args)
    print(f"wrote {', '.join(result['files'])}", file=sys.stderr)
    return 0


def _nan_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _json_clean(obj):
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return _nan_none(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def output_stem(loop, regime="rest", amplitude=None):
    """File stem of one diagram: ``bode_<loop>`` at rest, ``bode_<loop>_sliding`` and
    ``bode_<loop>_describing_<A>V`` in the other regimes (so runs in different regimes do not overwrite
    each other's files)."""
    stem = f"bode_{loop.replace('-', '_')}"
    if regime == "sliding":
        stem += "_sliding"
    elif regime == "describing":
        stem += f"_describing_{amplitude:g}V".replace(".", "p")
    return stem


def _write_csv(path, curves):
    """One row per frequency of every curve; the curve label is quoted by the csv module when it holds a comma
    ("describing function, 5 V"), so every row has the header's six fields."""
    import csv
    import io
    from analysis.io import atomic_write_text
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["curve", "f_hz", "magnitude_db", "phase_deg", "re", "im"])
    for c in curves:
        ph = unwrap_deg(c["G"])
        for f, g, p in zip(c["f"], c["G"], ph):
            db = 20 * math.log10(abs(g)) if np.isfinite(g) and abs(g) > 0 else float("nan")
            w.writerow([c["label"], f"{f:.9g}", f"{db:.9g}", f"{p:.9g}", f"{g.real:.9g}", f"{g.imag:.9g}"])
    atomic_write_text(path, buf.getvalue())


def _print_summary(r, loop, args):
    reg = f", regime {r.get('regime') or 'rest'}"
    amp = "" if r.get("amplitude") is None else f" at {r['amplitude']:g} V"
    print(f"{LOOP_TITLES[loop]}  ({r['method']}{reg}{amp})")
    if loop != "jet-pipe":
        print(f"gain margin            {_fmt(r.get('gain_margin_db'), '.2f', 'dB')}"
              f"  at {_fmt(r.get('phase_crossover_hz'), '.2f', 'Hz')}")
        if r.get("phase_margin_deg") is None and r.get("gain_crossover_hz") is None:
            print("phase margin           none: no gain crossover in the frequency range")
        else:
            print(f"phase margin           {_fmt(r.get('phase_margin_deg'), '.2f', 'deg')}"
                  f"  at {_fmt(r.get('gain_crossover_hz'), '.3f', 'Hz')}  (worst crossing)")
        if r.get("main_gain_crossover_hz") is not None:
            print(f"main crossover         {_fmt(r.get('main_phase_margin_deg'), '.2f', 'deg')}"
                  f"  at {_fmt(r.get('main_gain_crossover_hz'), '.2f', 'Hz')}  (highest gain crossover)")
        if r.get("gain_crossovers_hz"):
            print("all gain crossovers    " + ", ".join(
                f"{f:.3f} Hz ({pm:.1f}°)" for f, pm in zip(r["gain_crossovers_hz"], r["phase_margins_deg"])))
    cl_note = "  (closed loop)" if loop == "open" else ""
    unstable = r.get("closed_loop_stable") is False
    if unstable:
        n = r.get("closed_loop_unstable_poles")
        poles = f"{n if n is not None else 'some'} pole{'' if n == 1 else 's'} in the right half-plane"
        if r.get("describing"):       # the DF's figures stand on their own; the poles are the rest linearisation's
            print(f"closed loop UNSTABLE   at rest (small-signal linearisation): {poles}")
        else:
            print(f"closed loop UNSTABLE   {poles}: no bandwidth or resonance peak (an unstable loop has no "
                  "steady sine response)")
    if unstable and not r.get("describing"):
        pass                                                # the linear regimes' figures were nulled
    elif (r.get("describing") or {}).get("bandwidth_upper_bound"):
        print(f"bandwidth (−3 dB)      below {r['bandwidth_hz']:g} Hz: the closed loop is under −3 dB down to "
              f"that frequency{cl_note}")
    else:
        bw = r.get("bandwidth_hz")
        print(f"bandwidth (−3 dB)      {_fmt(bw, '.2f' if bw is None or bw >= 1 else '.3g', 'Hz')}{cl_note}")
    if r.get("bandwidth_first_hz") is not None and r.get("bandwidth_first_hz") != r.get("bandwidth_hz"):
        print(f"  first −3 dB crossing {_fmt(r.get('bandwidth_first_hz'), '.3f', 'Hz')} (a narrow notch: "
              f"all crossings " + ", ".join(f"{v:.3f}" for v in r.get("bandwidth_crossings_hz", [])) + " Hz)")
    if r.get("resonance_peak_db") is not None:
        print(f"resonance peak         {_fmt(r.get('resonance_peak_db'), '.2f', 'dB')}"
              f"  at {_fmt(r.get('resonance_hz'), '.3f', 'Hz')}{cl_note}")
    if loop != "jet-pipe" and rest_plateau_note(r):
        print(rest_plateau_note(r))
    if "requirement_400hz" in r:
        q = r["requirement_400hz"]
        print(f"§3.2.1 requirement     ratio ≥ {q['min_ratio_db']:.2f} dB, lag ≤ {q['max_phase_lag_deg']:.1f}° "
              f"below 400 Hz: {'PASS' if q['pass'] else 'FAIL'}")
    nl = r.get("nonlinear")
    if nl:
        print(f"nonlinear ({nl['mode']}, amplitude {nl['amplitude']:g}): {nl['n_points']} points, "
              f"{nl['n_failed']} failed, {nl['n_cached']} from cache")
        for k, lab, unit in (("bandwidth_hz", "bandwidth", "Hz"), ("phase_margin_deg", "phase margin", "deg"),
                             ("gain_crossover_hz", "gain crossover", "Hz"), ("gain_margin_db", "gain margin", "dB")):
            if k in nl:
                print(f"  {lab:<21}{_fmt(nl[k], '.2f', unit)}")
        if nl.get("saturated_from_hz"):
            print(f"  PI output saturates from {nl['saturated_from_hz']:.3g} Hz")
        for fl in nl.get("failures", []):
            print(f"  failed at {fl['f_hz']:.4g} Hz: {fl['error']}")
    dsc = r.get("describing")
    if dsc:
        sat = dsc.get("saturated_from_hz")
        below = dsc.get("margin_f_min_hz")
        print(f"describing function: {dsc['n_points']} frequencies {dsc['f_min_hz']:g}–{dsc['f_max_hz']:g} Hz"
              + (f" (searched down to {below:.3g} Hz: {dsc['n_frequencies']} in all)"
                 if below is not None and below < dsc['f_min_hz'] else "")
              + f", {dsc['n_not_converged']} not converged (left out)"
              + (f"; PI output saturates from {sat:.3g} Hz" if sat else ""))
        if dsc.get("crossover_below_pi_corner"):
            print(f"  the gain crossover is below the PI corner ({dsc['pi_corner_hz']:.3g} Hz), where the anti-windup "
                  f"(not described) acts: the margins are outside the describing function's validity")
    sp = r.get("sliding_point")
    if sp:
        if sp["point"] == "moving":
            st = sp["state"]
            print(f"sliding point          rod at {st['x'] * 1e3:.2f} mm moving at {st['v'] * 1e3:.1f} mm/s, jet pipe "
                  f"{st['x_jp'] * 1e6:.0f} µm (state of a {sp['ramp_speed_m_per_s'] * 1e3:g} mm/s set-point ramp)")
        else:
            print(f"sliding point          centred: {sp['note']}")
    poles = r.get("poles") or []
    if r.get("poles_note"):
        print(f"({r['poles_note']})")
    print(f"poles ({len(poles)}):")
    scale = max([math.hypot(p["re"], p["im"]) for p in poles] + [1.0])
    for p in poles:
        if p["im"] < 0:
            continue
        if math.hypot(p["re"], p["im"]) <= 1e-12 * scale:     # an integrator, zero to round-off
            print(f"  {0.0:13.5g}   {0.0:11.5g}j   integrator (computed {p['re']:.2g})")
            continue
        z = "—" if p["zeta"] is None else f"{p['zeta']:.4g}"
        pair = " ± " if p["im"] > 0 else "   "
        print(f"  {p['re']:13.5g}{pair}{abs(p['im']):11.5g}j   f_n {p['wn_hz']:10.4g} Hz   ζ {z}")
