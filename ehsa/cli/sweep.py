"""``ehsa sweep``: the nonlinear frequency-response campaign of thesis §3.2.2 and the families of Figs. 64–72.

Each case is one closed-loop sine campaign (``rf_ana``): V_set = A·sin(2πft)
at 1–1000 Hz; the closed loop (V_set → x_volt) and the open loop measured
inside it (err → V_F/B) come from the same runs.  The default design varies
one factor at a time around the base case 5 V, 20 °C, 17 MPa, as the thesis
does: set amplitude 2/5/6/8 V, temperature −40/−10/5/20/50/80/130 °C, supply
pressure 17/20 MPa (11 cases); ``--design full`` runs the full factorial.
Points are cached on disk, so a rerun of an unchanged case costs nothing.

Steady state (analysis.frequency, module docstring): each case's frequencies
run as continuation chains (``--chains``, 2 by default, each from its highest
frequency down; the first point of a chain starts from the equilibrium, every
next one from the final state of the one before — whole periods end at the
sine's phase 0, where the next sine starts).  A
point is simulated in pieces until a window of max(2 periods, 5 ms) has an
estimated transient ≤ SETTLE_TOL = 1e-5 of the x_volt/V_set ratio
(per-period ratios, geometric decay measured, or 0.5 a period assumed), at
most to the fixed criterion (skip max(5 periods, 50 ms), window max(3
periods, 20 ms)); fundamentals by a DFT over the window's whole periods with
the straight line through its end samples removed (exact for a periodic
response plus a drift); IDAS rtol 1e-6 / atol 1e-7.  ``--no-continuation``
starts every point from the equilibrium (same criterion).
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

from .bode import _json_clean, add_frequency_args, bode_figure, frequencies_from
from .common import fluid_name, load_params, quantity
from .progress import show_progress


def float_list(kind):
    def conv(text):
        items = [s.strip() for s in str(text).split(",")]
        if len(items) > 1 and "" in items:       # "2,,5" or "2,": an empty item is a typo, not a value to drop
            raise argparse.ArgumentTypeError(f"{text!r} has an empty item: give a comma-separated list of numbers "
                                             f"({kind}), e.g. 2,5")
        try:
            vals = [float(s) for s in items if s != ""]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers ({kind})")
        if not vals or not all(math.isfinite(v) for v in vals):
            raise argparse.ArgumentTypeError(f"{text!r} must hold at least one finite number ({kind})")
        return vals
    conv.__name__ = "list"
    return conv


CAMPAIGN_CONDITIONS = {"T": "--temperatures (°C)", "p_s": "--pressures (MPa)", "p_r": "--return-pressure (MPa)"}


def add_campaign_args(p, points_default=40):
    # let "--temperatures -40,20" through: a comma list of numbers is a value, not an option
    p._negative_number_matcher = re.compile(r"^-\d+$|^-\d*\.\d+$|^-\.?\d[^\s]*,")   # "-40,20" or "-40,abc": a value
    g = p.add_argument_group("campaign")
    g.add_argument("--amplitudes", type=float_list("V"), default=[2.0, 5.0, 6.0, 8.0], metavar="V,V,…",
                   help="set amplitudes [V] (default 2,5,6,8)")
    g.add_argument("--temperatures", type=float_list("°C"), default=[-40.0, -10.0, 5.0, 20.0, 50.0, 80.0, 130.0],
                   metavar="C,C,…", help="temperatures [°C] (default -40,-10,5,20,50,80,130)")
    g.add_argument("--pressures", type=float_list("MPa"), default=[17.0, 20.0], metavar="MPa,…",
                   help="supply pressures [MPa, absolute] (default 17,20)")
    g.add_argument("--design", choices=["thesis", "full"], default="thesis",
                   help="thesis: one factor at a time around 5 V, 20 °C, 17 MPa (default); full: every combination")
    g.add_argument("--return-pressure", type=quantity("pressure"), default=0.3e6, metavar="P",
                   help="return pressure, absolute; bare number in MPa (default 0.3)")
    g.add_argument("--fluid", type=fluid_name, default="MIL-PRF-83282", metavar="NAME", help="hydraulic fluid")
    g.add_argument("--params", default=None, metavar="FILE", help="JSON file of parameter overrides {name: value} (SI)")
    add_frequency_args(p, points_default)


EXAMPLES = ['ehsa sweep --amplitudes 2,5 --temperatures 20 --points 10']   # shown by --help

STEADY_STATE_HELP = (
    "Nonlinear closed-loop sine tests (V_set -> x_volt, and err -> V_F/B inside the loop). Steady state: each "
    "case's frequencies run as --chains continuation chains, each from its highest frequency down (the first "
    "point from the equilibrium, every next one from the final state of the one before); a point is simulated until a window of "
    "max(2 periods, 5 ms) has an estimated transient <= 1e-5 of the x_volt/V_set ratio (from the per-period "
    "ratios: geometric decay measured, or 0.5 a period assumed), at most to the fixed criterion (skip max(5 "
    "periods, 50 ms), window max(3 periods, 20 ms)); fundamentals by a DFT over whole periods with the line "
    "through the window's end samples removed (exact for a periodic response plus a drift); IDAS rtol 1e-6 / "
    "atol 1e-7. Against a tight reference (rtol 1e-8, skip max(10 periods, 0.15 s), same fit) the median error of the closed-loop ratio is 3.5-5.1e-6, the worst 1.9e-4 (-40 degC, 7 Hz).")


def positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (valid: 1..40)") from None
    if not 1 <= v <= 40:
        raise argparse.ArgumentTypeError(f"{v} is outside the valid range 1..40")
    return v


def add_parser(sub):
    p = sub.add_parser("sweep", help="nonlinear frequency-response campaign (thesis Figs. 64–72), parallel and cached",
                       description=STEADY_STATE_HELP)
    add_campaign_args(p)
    g = p.add_argument_group("steady state")
    g.add_argument("--chains", type=positive_int, default=2, metavar="N",
                   help="continuation chains per case, each one task for the workers (default 2)")
    g.add_argument("--no-continuation", action="store_true",
                   help="start every sine test from the equilibrium instead of the previous frequency's orbit")
    p.add_argument("--out", default="out/sweep", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the points on an existing Dask cluster (needs the 'cluster' extra) instead of --workers")
    return p


def check_campaign_args(args):
    for a in args.amplitudes:
        if not 0 < a <= 10:
            raise ValueError(f"amplitude {a:g} V is outside the valid range (0, 10] V")
    for pmpa in args.pressures:
        if not 0.5 < pmpa <= 40:
            raise ValueError(f"supply pressure {pmpa:g} MPa is outside the valid range (0.5, 40] MPa")
        if pmpa * 1e6 <= args.return_pressure:
            raise ValueError(f"supply pressure {pmpa:g} MPa must exceed the return pressure "
                             f"{args.return_pressure / 1e6:g} MPa")
    from ehsa_sym.fluid import check_temperature, get_fluid
    for t in args.temperatures:
        check_temperature(get_fluid(args.fluid), t + 273.15)
    if not 0 < args.f_min < args.f_max <= 1e5:
        raise ValueError(f"frequency range [{args.f_min:g}, {args.f_max:g}] Hz is invalid; "
                         f"valid: 0 < --f-min < --f-max <= 1e5")


def run_cases(args):
    """Build the case list, run the campaign; returns (cases, results, base)."""
    from analysis.frequency import run_campaign, thesis_cases
    params = load_params(args.params, CAMPAIGN_CONDITIONS) if args.params else None
    cases = thesis_cases(args.amplitudes, args.temperatures, args.pressures, design=args.design, fluid=args.fluid,
                         return_pressure_mpa=args.return_pressure / 1e6)
    a0 = 5.0 if 5.0 in args.amplitudes else args.amplitudes[0]
    t0 = 20.0 if 20.0 in args.temperatures else args.temperatures[0]
    p0 = 17.0 if 17.0 in args.pressures else args.pressures[0]
    from analysis.executor import make_executor
    scheduler = getattr(args, "scheduler", None)
    ex = make_executor(scheduler=scheduler) if scheduler else None      # unreachable: ValueError, exit 2
    try:
        results = run_campaign(cases, frequencies_from(args), params=params, workers=args.workers,
                               cache_dir=None if args.no_cache else args.cache_dir, progress=show_progress(args),
                               executor=ex, continuation=not getattr(args, "no_continuation", False),
                               chains_per_case=getattr(args, "chains", 2))
    finally:
        if ex is not None:
            ex.close()
    return cases, results, (a0, t0, p0)


def summarise(result) -> dict:
    """Nonlinear bandwidth (closed loop) and sampled margins (in-loop open loop) of one case result."""
    from analysis.frequency import assemble, sampled_bandwidth, sampled_margins
    d = assemble(result["points"])
    s = {"bandwidth_hz": sampled_bandwidth(d["f_hz"], d["cl"])}
    s.update(sampled_margins(d["f_hz"], d["ol"]))
    s["saturated_from_hz"] = next((p["f_hz"] for p in result["points"] if p.get("ok") and p.get("saturated")), None)
    s["n_failed"] = result["n_failed"]
    s["n_cached"] = result["n_cached"]
    return s


def families(results, base):
    """{"amplitude": [...], "temperature": [...], "pressure": [...]} of (value, result), sorted by value."""
    a0, t0, p0 = base
    fam = {"amplitude": [], "temperature": [], "pressure": []}
    for r in results:
        c = r["case"]
        a, t, p = c["amplitude"], c["temperature_c"], c["supply_pressure_mpa"]
        if t == t0 and p == p0:
            fam["amplitude"].append((a, r))
        if a == a0 and p == p0:
            fam["temperature"].append((t, r))
        if a == a0 and t == t0:
            fam["pressure"].append((p, r))
    return {k: sorted(v, key=lambda x: x[0]) for k, v in fam.items()}


FIGS = {("base", "cl"): "fig64_closed_base.png", ("base", "both"): "fig65_closed_open_base.png",
        ("amplitude", "cl"): "fig66_closed_amplitude.png", ("amplitude", "ol"): "fig67_open_amplitude.png",
        ("temperature", "cl"): "fig68_closed_temperature.png", ("temperature", "ol"): "fig69_open_temperature.png",
        ("temperature", "split"): "fig70_temperature_split.png",
        ("pressure", "cl"): "fig71_closed_pressure.png", ("pressure", "ol"): "fig72_open_pressure.png"}
UNITS = {"amplitude": "V", "temperature": "°C", "pressure": "MPa"}
NAMES = {"cl": "closed loop V_set → x_volt", "ol": "open loop err → V_F/B"}


def plot_families(out: Path, results, base, fluid):
    from analysis.frequency import assemble
    a0, t0, p0 = base
    files = []
    fam = families(results, base)
    base_r = next((r for v, r in fam["amplitude"] if v == a0), None)
    if base_r is not None:
        d = assemble(base_r["points"])
        files.append(bode_figure(out / FIGS[("base", "cl")], [{"f": d["f_hz"], "G": d["cl"], "label": "closed loop",
                                                             "style": "marker"}],
                                 title=f"Fig. 64 — closed loop, Ps {p0:g} MPa, {t0:g} °C, V_set {a0:g} V",
                                 hlines=[(-3.0, "")]))
        files.append(bode_figure(out / FIGS[("base", "both")],
                                 [{"f": d["f_hz"], "G": d["cl"], "label": "closed loop", "style": "marker"},
                                  {"f": d["f_hz"], "G": d["ol"], "label": "open loop (in loop)", "style": "marker"}],
                                 title=f"Fig. 65 — closed and open loop, Ps {p0:g} MPa, {t0:g} °C, V_set {a0:g} V",
                                 hlines=[(0.0, ""), (-3.0, "")], phase_lines=[-180.0]))
    fixed = {"amplitude": f"Ps {p0:g} MPa, {t0:g} °C", "temperature": f"Ps {p0:g} MPa, V_set {a0:g} V",
             "pressure": f"{t0:g} °C, V_set {a0:g} V"}
    fig_no = {("amplitude", "cl"): 66, ("amplitude", "ol"): 67, ("temperature", "cl"): 68, ("temperature", "ol"): 69,
              ("pressure", "cl"): 71, ("pressure", "ol"): 72}
    for name, members in fam.items():
        if len(members) < 2:
            continue
        for key in ("cl", "ol"):
            curves = []
            for v, r in members:
                d = assemble(r["points"])
                curves.append({"f": d["f_hz"], "G": d[key], "label": f"{v:g} {UNITS[name]}", "style": "marker"})
            files.append(bode_figure(out / FIGS[(name, key)], curves,
                                     title=f"Fig. {fig_no[(name, key)]} — {NAMES[key]}, {fixed[name]}, {fluid}",
                                     hlines=[(0.0 if key == "ol" else -3.0, "")],
                                     phase_lines=[-180.0] if key == "ol" else [-90.0]))
    return [str(f) for f in files]


def run(args) -> int:
    check_campaign_args(args)
    cases, results, base = run_cases(args)
    out = Path(args.out)
    plots = plot_families(out, results, base, args.fluid)
    summary = []
    for r in results:
        s = summarise(r)
        summary.append({"case": r["case"], "label": r["label"], **s})
    from analysis.io import atomic_write_json
    data = {"base": {"amplitude_v": base[0], "temperature_c": base[1], "supply_pressure_mpa": base[2]},
            "frequencies_hz": list(map(float, frequencies_from(args))), "summary": summary,
            "results": results}
    from .jsonout import strict
    atomic_write_json(out / "sweep.json", strict(_json_clean(data)))
    files = plots + [str(out / "sweep.json")]
    n_failed = sum(s["n_failed"] for s in summary)
    if args.json:
        from .jsonout import dumps
        print(dumps(_json_clean({"summary": summary, "files": files, "n_failed_points": n_failed})))
        return 0
    print(f"{'case':<44}{'bandwidth':>11}{'PM':>9}{'@':>9}{'GM':>9}{'@':>9}{'sat.≥':>9}{'failed':>8}")

    def fm(v, spec):
        return "—" if v is None else format(v, spec)
    for s in summary:
        print(f"{s['label']:<44}{fm(s['bandwidth_hz'], '9.2f') + ' Hz':>11}{fm(s['phase_margin_deg'], '7.1f') + '°':>9}"
              f"{fm(s['gain_crossover_hz'], '7.1f') + 'Hz':>9}{fm(s['gain_margin_db'], '6.1f') + 'dB':>9}"
              f"{fm(s['phase_crossover_hz'], '7.0f') + 'Hz':>9}{fm(s['saturated_from_hz'], '6.1f') + 'Hz':>9}"
              f"{s['n_failed']:>8d}")
    for r in results:
        for p in r["points"]:
            if not p.get("ok"):
                print(f"failed: {r['label']} at {p['f_hz']:.4g} Hz: {p.get('error')}")
    print("bandwidth: closed loop −3 dB relative to the lowest test frequency; PM/GM: open loop measured in the loop, "
          "interpolated between test frequencies", file=sys.stderr)
    print(f"wrote {len(files)} files to {out}", file=sys.stderr)
    return 0
