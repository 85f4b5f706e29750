"""``ehsa report margins``: stability margins, bandwidth and resonance peak over the envelope.

Exit 0 when the targets of §3.2 (PM > 60°, GM > 8 dB at the worst case) pass, 1 when one fails or an
evaluation failed (the targets not checked everywhere), as ``ehsa validate`` does for its checks; 2 for
bad input.  The report is written either way.

A thin layer over :mod:`analysis.margin_envelope`: every corner of the envelope (fluid, temperature,
supply and return pressure) in every regime (rest, sliding, describing at a set of amplitudes), the worst
case of each figure and where it occurs, and the targets of thesis §3.2 (PM > 60°, GM > 8 dB) checked at
the worst case.  Writes margins_envelope.md / .html (plots embedded) / .json and the PNGs.

``--nonlinear`` adds the thesis's nonlinear sine-test campaign (§3.2.2: the open loop measured inside the
closed loop, one factor at a time around 5 V, 20 °C, 17 MPa; cached) and the trends of §3.2.2 checked on
it.  Trend criterion: along the sorted factor, every step changes the bandwidth in the stated direction or
by less than 1 % against it (interpolation noise of a sampled Bode diagram), and the overall change is at
least 1 % in the stated direction.  Anything else is reported "not confirmed", with the numbers.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

from .bode import _json_clean, add_frequency_args
from .common import fluid_name, load_params
ENVELOPE_CONDITIONS = {"T": "--temperatures (°C)", "p_s": "--pressures (MPa)", "p_r": "--return-pressures (MPa)"}
from .progress import Progress
from .sweep import float_list, families, run_cases, summarise

PM_TARGET = 60.0
GM_TARGET = 8.0
TREND_TOL = 0.01


EXAMPLES = ['ehsa report margins --quick', 'ehsa report margins --regimes rest,sliding --temperatures -40,20,135',
            'ehsa report margins --params out/size/design_params.json --out out/report_design']   # shown by --help


def _fluid_list(text):
    if str(text).strip().lower() == "all":
        return None
    return [fluid_name(t.strip()) for t in str(text).split(",") if t.strip()]


def _regime_list(text):
    from analysis.margin_envelope import REGIMES
    vals = [t.strip() for t in str(text).split(",") if t.strip()]
    bad = [v for v in vals if v not in REGIMES]
    if bad or not vals:
        raise argparse.ArgumentTypeError(f"regimes {text!r}: each must be one of {', '.join(REGIMES)}")
    return vals


def add_parser(sub):
    from analysis.margin_envelope import AMPLITUDES_V, RETURN_MPA, SUPPLY_MPA, TEMPERATURES_C
    p = sub.add_parser("report", help="reports: `report margins` — margins, bandwidth and resonance peak at every "
                                      "corner of the envelope, in every regime, worst case marked (Markdown, HTML, JSON)")
    p._negative_number_matcher = re.compile(r"^-\d+$|^-\d*\.\d+$|^-\.?\d[^\s]*,")   # "-40,20" or "-40,abc": a value
    p.add_argument("kind", choices=["margins"], help="which report")
    g = p.add_argument_group("envelope")
    g.add_argument("--fluids", type=_fluid_list, default=None, metavar="NAME,…|all",
                   help="fluids (default all three)")
    g.add_argument("--temperatures", type=float_list("°C"), default=None, metavar="C,C,…",
                   help="temperatures [°C] (default " + ",".join(f"{t:g}" for t in TEMPERATURES_C) + ")")
    g.add_argument("--pressures", type=float_list("MPa"), default=None, metavar="MPa,…",
                   help="supply pressures [MPa, absolute] (default 17,20)")
    g.add_argument("--return-pressures", type=float_list("MPa"), default=None, metavar="MPa,…",
                   help="return pressures [MPa, absolute] (default 0.3,0.7)")
    g.add_argument("--quick", action="store_true",
                   help="only the 8 extreme corners of MIL-PRF-83282 (−40/135 °C, 17/20, 0.3/0.7 MPa) and the nominal")
    g.add_argument("--regimes", type=_regime_list, default=["rest", "sliding", "describing"], metavar="R,R,…",
                   help="rest, sliding, describing (default all)")
    g.add_argument("--amplitudes", type=float_list("V"), default=None, metavar="V,V,…",
                   help="set amplitudes [V] of the describing regime (default " + ",".join(f"{a:g}" for a in AMPLITUDES_V) + ")")
    g.add_argument("--params", default=None, metavar="FILE", help="JSON file of parameter overrides {name: value} (SI), "
                                                                   "e.g. the design_params.json of `ehsa size`")
    n = p.add_argument_group("nonlinear sine campaign (thesis §3.2.2)")
    n.add_argument("--nonlinear", action="store_true", help="also run the thesis's nonlinear sine-test campaign "
                                                             "(MIL-PRF-83282, 0.3 MPa return) and check its trends")
    n.add_argument("--campaign-amplitudes", type=float_list("V"), default=[2.0, 5.0, 6.0, 8.0], metavar="V,V,…",
                   help="set amplitudes [V] of the campaign (default 2,5,6,8 as the thesis)")
    n.add_argument("--design", choices=["thesis", "full"], default="thesis",
                   help="campaign design: thesis = one factor at a time around 5 V, 20 °C, 17 MPa (default)")
    add_frequency_args(p, 30)
    p.add_argument("--out", default="out/report", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the report data as one JSON object")
    return p


def _check(args):
    from ehsa_sym.fluid import DEFAULT_FLUID
    from analysis.margin_envelope import (AMPLITUDES_V, RETURN_MPA, SUPPLY_MPA, TEMPERATURES_C, envelope_corners,
                                          quick_corners)
    if args.quick:
        given = [o for o, v in (("--fluids", args.fluids), ("--temperatures", args.temperatures),
                                ("--pressures", args.pressures), ("--return-pressures", args.return_pressures))
                 if v is not None]
        if given:
            raise ValueError(f"{given[0]} with --quick: --quick analyses its own 9 corners; drop one of the two")
    if args.amplitudes is not None and "describing" not in args.regimes:
        raise ValueError(f"--amplitudes is only meaningful with the describing regime (got --regimes "
                         f"{','.join(args.regimes)})")
    args.temperatures = list(TEMPERATURES_C) if args.temperatures is None else args.temperatures
    args.pressures = list(SUPPLY_MPA) if args.pressures is None else args.pressures
    args.return_pressures = list(RETURN_MPA) if args.return_pressures is None else args.return_pressures
    args.amplitudes = list(AMPLITUDES_V) if args.amplitudes is None else args.amplitudes
    for a in list(args.amplitudes) + (list(args.campaign_amplitudes) if args.nonlinear else []):
        if not 0 < a <= 10:
            raise ValueError(f"amplitude {a:g} V is outside the valid range (0, 10] V")
    if args.quick:
        corners = quick_corners()
    else:
        corners = envelope_corners(args.fluids, args.temperatures, args.pressures, args.return_pressures)
    if args.params:
        load_params(args.params, ENVELOPE_CONDITIONS)            # a bad file is reported before any work
    camp = None
    if args.nonlinear:
        fl = DEFAULT_FLUID if args.fluids is None or DEFAULT_FLUID in args.fluids else args.fluids[0]
        camp = argparse.Namespace(amplitudes=args.campaign_amplitudes,
                                  temperatures=[t for t in args.temperatures if t <= 130.0] or [20.0],
                                  pressures=args.pressures, design=args.design, fluid=fl,
                                  return_pressure=min(args.return_pressures) * 1e6, params=args.params,
                                  points=args.points, f_min=args.f_min, f_max=args.f_max, workers=args.workers,
                                  cache_dir=args.cache_dir, no_cache=args.no_cache, json=args.json)
        from .sweep import check_campaign_args
        check_campaign_args(camp)
    return corners, camp


def _campaign(camp):
    """The thesis's nonlinear sine campaign and the §3.2.2 trends on it."""
    from analysis.margin_envelope import bandwidth_trend
    cases, results, base = run_cases(camp)
    summ = [{"case": r["case"], "label": r["label"], **summarise(r)} for r in results]
    for s in summ:
        s["pm_pass"] = _passes(s["phase_margin_deg"], PM_TARGET)
        s["gm_pass"] = _passes(s["gain_margin_db"], GM_TARGET)
    fam = families(results, base)
    by_label = {s["label"]: s for s in summ}
    fam_bw = {k: [(v, by_label[r["label"]]["bandwidth_hz"]) for v, r in members] for k, members in fam.items()}
    trends = {"set amplitude (nonlinear)": bandwidth_trend([v for v, _ in fam_bw["amplitude"]],
                                                           [b for _, b in fam_bw["amplitude"]], -1),
              "temperature (nonlinear)": bandwidth_trend([v for v, _ in fam_bw["temperature"]],
                                                         [b for _, b in fam_bw["temperature"]], +1),
              "supply pressure (nonlinear)": bandwidth_trend([v for v, _ in fam_bw["pressure"]],
                                                             [b for _, b in fam_bw["pressure"]], +1)}
    return {"summary": summ, "families": fam_bw, "base": base, "points": camp.points,
            "f_range_hz": [camp.f_min, camp.f_max], "fluid": camp.fluid,
            "return_pressure_mpa": camp.return_pressure / 1e6}, trends


def _passes(v, target):
    return True if v is None else bool(v > target)      # no crossing: infinite margin


def _fmt(v, spec=".1f"):
    return "—" if v is None else format(v, spec)


def _pf(ok):
    return "n/a" if ok is None else ("PASS" if ok else "FAIL")


_CLAIM = {"set amplitude (nonlinear)": "bandwidth rises as the set amplitude falls",
          "set amplitude (describing)": "bandwidth rises as the set amplitude falls",
          "temperature (rest)": "bandwidth rises with temperature",
          "temperature (nonlinear)": "bandwidth rises with temperature",
          "supply pressure (rest)": "bandwidth rises with supply pressure",
          "supply pressure (nonlinear)": "bandwidth rises with supply pressure"}


def campaign_markdown(nl, trends) -> str:
    L = ["## Nonlinear sine tests (thesis §3.2.2: open loop measured inside the closed loop)", "",
         f"{nl['fluid']}, return {nl['return_pressure_mpa']:g} MPa; {nl['points']} log-spaced frequencies over "
         f"{nl['f_range_hz'][0]:g}–{nl['f_range_hz'][1]:g} Hz; margins interpolated between test frequencies "
         "(a narrow crossing between two test frequencies is not seen).", "",
         "| case | bandwidth [Hz] | PM [°] | at [Hz] | GM [dB] | at [Hz] | PI saturates from [Hz] | failed | PM | GM |",
         "|---|---:|---:|---:|---:|---:|---:|---:|:--:|:--:|"]
    for s in nl["summary"]:
        L.append(f"| {s['label']} | {_fmt(s['bandwidth_hz'], '.2f')} | {_fmt(s['phase_margin_deg'])} | "
                 f"{_fmt(s['gain_crossover_hz'], '.1f')} | {_fmt(s['gain_margin_db'])} | "
                 f"{_fmt(s['phase_crossover_hz'], '.0f')} | {_fmt(s['saturated_from_hz'], '.1f')} | "
                 f"{s['n_failed']} | {_pf(s['pm_pass'])} | {_pf(s['gm_pass'])} |")
    return "\n".join(L) + "\n"


def trends_markdown(trends) -> str:
    L = ["## Trends of §3.2.2", "",
         f"Criterion: along the sorted factor every step moves the bandwidth in the stated direction or by less "
         f"than {TREND_TOL * 100:g} % against it, and the overall change is at least {TREND_TOL * 100:g} %.", "",
         "| trend | status | values | bandwidth [Hz] |", "|---|---|---|---|"]
    for k, t in trends.items():
        vals = ", ".join(f"{v:g}" for v in t.get("values", []))
        bws = ", ".join(_fmt(b, ".2f") for b in t.get("bandwidth_hz", []))
        L.append(f"| {_CLAIM.get(k, k)} — {k} | **{t['status']}**{(' (' + t['reason'] + ')') if 'reason' in t else ''}"
                 f" | {vals} | {bws} |")
    return "\n".join(L) + "\n"


def run(args) -> int:
    from analysis import margin_envelope as me
    from analysis.io import atomic_write_json, atomic_write_text
    corners, camp = _check(args)
    params = load_params(args.params, ENVELOPE_CONDITIONS) if args.params else None
    n_tasks = sum(len(args.amplitudes) if r == "describing" else 1 for r in args.regimes) * len(corners)
    bar = Progress(n_tasks, args)

    def progress(k, n, row):
        bar.step(f"{row['label']}, {row['regime']}" + (f" {row['amplitude_v']:g} V" if row["amplitude_v"] else ""), k)

    rep = me.margin_envelope(corners, args.regimes, args.amplitudes, params=params, workers=args.workers,
                             progress=progress)
    bar.done()
    rep["trends"] = me.envelope_trends(rep)
    extra_md = ""
    if camp is not None:
        rep["nonlinear"], tr = _campaign(camp)
        rep["trends"].update(tr)
        extra_md = campaign_markdown(rep["nonlinear"], tr)
    extra_md += trends_markdown(rep["trends"])
    out = Path(args.out)
    files = me.write_report(rep, out, extra_markdown=extra_md)
    rep["files"] = [str(f) for f in files]
    t = rep["targets"]
    failed = [k for k in ("phase_margin_deg", "gain_margin_db") if t[k]["pass"] is False]
    if rep["n_failed"]:
        failed.append(f"{rep['n_failed']} evaluation{'s' if rep['n_failed'] != 1 else ''} failed: targets not checked")
    if args.json:
        from .jsonout import dumps
        print(dumps(_json_clean(me.json_safe(rep))))
        return 1 if failed else 0
    print(f"{rep['n_corners']} corner{'s' if rep['n_corners'] != 1 else ''} × regimes {', '.join(rep['regimes'])}: {rep['n_evaluations']} evaluations "
          f"({rep['n_failed']} failed) in {rep['elapsed_s']:.0f} s")
    for key, unit, short in (("phase_margin_deg", "°", "PM"), ("gain_margin_db", "dB", "GM")):
        d = t[key]
        sep = "" if unit == "°" else " "
        print(f"  worst {short} {_fmt(d['worst'])}{sep}{unit} (target > {d['target']:g}{sep}{unit}) at "
              f"{(d['where'] or {}).get('label', '—')}: {_pf(d['pass'])}")
    for key in ("bandwidth_hz", "resonance_peak_db"):
        d = rep["worst"][key]
        small = d["value"] is not None and abs(d["value"]) < 1       # e.g. a cold describing bandwidth
        w = d["where"] or {}
        print(f"  worst {d['label']} {_fmt(d['value'], '.3g' if small else '.2f')} {d['unit']} at "
              f"{w.get('label', '—')}")
        if key == "bandwidth_hz":
            note = _plateau_note(rep, w)
            if note:
                print(f"    {note}")
    for r in rep["nominal"]:
        if "error" not in r:
            print(f"  nominal {me._regime_label(r):<17} PM {_fmt(r['phase_margin_deg'])}°  GM {_fmt(r['gain_margin_db'])} dB"
                  f"  BW {_fmt(r['bandwidth_hz'], '.1f')} Hz  peak {_fmt(r['resonance_peak_db'], '.2f')} dB")
    for r in rep["rows"]:
        if "error" in r:
            print(f"  failed: {r['label']}, {me._regime_label(r)}: {r['error']}")
    if rep.get("nonlinear"):
        print("nonlinear:")
        for s in rep["nonlinear"]["summary"]:
            print(f"  {s['label']:<36} BW {_fmt(s['bandwidth_hz'], '.2f')} Hz  PM {_fmt(s['phase_margin_deg'])}°  "
                  f"GM {_fmt(s['gain_margin_db'])} dB  {_pf(s['pm_pass'] and s['gm_pass'])}"
                  + (f"  ({s['n_failed']} points failed)" if s["n_failed"] else ""))
    print("trends:")
    for k, tr in rep["trends"].items():
        print(f"  {k:<30} {tr['status']}" + (f" ({tr['reason']})" if tr.get("reason") else ""))
    print(f"wrote {', '.join(rep['files'])}", file=sys.stderr)
    if failed:
        print(f"target{'s' if len(failed) > 1 else ''} missed: "
              + ", ".join({"phase_margin_deg": "PM", "gain_margin_db": "GM"}.get(k, k) for k in failed)
              + " (exit 1)", file=sys.stderr)
    return 1 if failed else 0


def _plateau_note(rep, where):
    """A line when the worst bandwidth is a rest-regime figure far below its row's gain crossover (set by the
    seal's pre-sliding stiffness and the PI integrator, not by the moving rod); ``None`` otherwise."""
    from .bode import REST_PLATEAU_RATIO
    if not where or where.get("regime") not in ("rest", "describing"):
        return None
    keys = ("fluid", "temperature_c", "supply_mpa", "return_mpa", "regime", "amplitude_v")
    row = next((r for r in rep["rows"] if "error" not in r and all(r.get(k) == where.get(k) for k in keys)), None)
    if row is None:
        return None
    bw, fc = row.get("bandwidth_hz"), row.get("gain_crossover_hz")
    if where["regime"] == "describing":
        if bw is None or not bw < 1.0:
            return None
        return (f"(describing regime at {row['amplitude_v']:g} V: the closed loop stays more than 3 dB below the "
                f"command down to {bw:.3g} Hz — the rod cannot follow a sine of that amplitude any faster at this "
                "corner (a large-signal rate/stall limit, not a small-signal bandwidth; docs/margins_envelope.md)")
    if bw is None or fc is None or not bw < REST_PLATEAU_RATIO * fc:
        return None
    return (f"(rest regime: {bw:.3g} Hz lies far below its gain crossover, {fc:.3g} Hz: set by the seal's pre-sliding "
            "stiffness and the PI integrator, not by the moving rod; the sliding rows give the moving-rod bandwidth, "
            "as `ehsa bode --regime sliding`)")
