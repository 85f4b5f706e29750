"""``ehsa tune-pi``: Ziegler–Nichols on the model (thesis §2.6) against an optimised PI (Ipopt)."""
from __future__ import annotations

import sys
from pathlib import Path

from .common import add_condition_args, add_load_arg, conditions_from, finite, params_from


EXAMPLES = ['ehsa tune-pi --json', 'ehsa tune-pi --envelope --quick']   # shown by --help


def add_parser(sub):
    p = sub.add_parser("tune-pi", help="Ziegler–Nichols PI (critical gain found automatically) vs an "
                                       "optimised PI (max bandwidth under PM/GM); 1.5 mm step responses")
    p.add_argument("--requirements", default=None, metavar="FILE",
                   help="requirements TOML for the phase/gain/pole margins (default: the shipped one)")
    p.add_argument("--pole-margin", type=finite, default=None, metavar="S",
                   help="every closed-loop pole left of −S [1/s] (default: the requirements' pole_margin)")
    p.add_argument("--quick", action="store_true",
                   help="skip the nonlinear ZN bisection and the step simulations (linear results only)")
    p.add_argument("--no-robust", action="store_true",
                   help="skip the robust variant (margins also on the large-amplitude linearisation)")
    p.add_argument("--envelope", action="store_true",
                   help="also tune the max-bandwidth PI against the worst corner and regime of the requirements' "
                        "[envelope] and [regimes] (margins and bandwidth at every corner), with its 1.5 mm step at "
                        "the coldest and hottest corner")
    add_load_arg(p)
    add_condition_args(p)
    p.add_argument("--out", default="out/tune_pi", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    return p


def _fmt(v, spec):
    width = int(spec.split(".")[0]) if spec[:1].isdigit() else 0
    return f"{'—':>{width}}" if v is None else format(v, spec)


def run(args) -> int:
    from design.pi_tuning import tune_pi
    from design.requirements import load_requirements

    from analysis.io import atomic_write_json

    req = load_requirements(args.requirements)
    pole_margin = req.pole_margin if args.pole_margin is None else args.pole_margin
    if pole_margin < 0:
        raise ValueError(f"--pole-margin = {pole_margin:g} 1/s is invalid: give a value ≥ 0")
    cond = conditions_from(args)
    params = params_from(args)
    out = Path(args.out)
    opts = {"include_load": bool(req.include_load) and not args.no_load}
    res = tune_pi(cond, params, opts, nonlinear_zn=not args.quick, robust=not args.no_robust, steps=not args.quick,
                  out_dir=None if args.quick else out, phase_margin_deg=req.phase_margin_deg,
                  gain_margin_db=req.gain_margin_db, pole_margin=pole_margin,
                  envelope=req.envelope() if args.envelope else None,
                  regimes=req.regimes() if args.envelope else None,
                  bandwidth_regimes=req.regimes_bandwidth if args.envelope else None)
    from .jsonout import dumps, strict
    d = strict(res.to_dict())
    path = out / "pi_tuning.json"
    d["files"] = list(d["files"]) + [str(path)]
    atomic_write_json(path, d)
    if args.json:
        print(dumps(d))
        return 0
    zn = res.zn
    print(f"Ziegler–Nichols, linearised loop (K_i = 0): K_p0 = {zn.kp0:.5g}, T_0 = {zn.t0_s * 1e3:.4g} ms "
          f"({zn.f0_hz:.4g} Hz); K_p·10^(GM/20) = {zn.kp0_from_gain_margin:.5g}")
    print(f"  ZN PI: K_p = 0.45·K_p0 = {zn.kp:.5g}, T_i = T_0/1.2 = {zn.ti_s * 1e3:.4g} ms, K_i = K_p/T_i = {zn.ki:.5g} 1/s")
    if res.zn_nonlinear is not None:
        z = res.zn_nonlinear
        print(f"Ziegler–Nichols, {z.method}: K_p0 = {z.kp0:.4g}, T_0 = {z.t0_s * 1e3:.4g} ms; "
              f"ZN PI K_p = {z.kp:.4g}, K_i = {z.ki:.4g} 1/s")
    o = res.optimisation
    print(f"optimised PI (max bandwidth, PM ≥ {req.phase_margin_deg:g}°, GM ≥ {req.gain_margin_db:g} dB, poles < "
          f"−{pole_margin:g} 1/s): {o['status']}, {o['iterations']} iterations, K_p = {o['K_p']:.5g}, "
          f"K_i = {o['K_i']:.5g} 1/s; active: {', '.join(a['name'] for a in o['active_constraints'])}")
    oe = d.get("optimisation_envelope")
    if oe:
        worst = max(oe["scenarios"], key=lambda s: s["max_pole_real"])
        print(f"optimised PI over the envelope ({len(oe['scenarios'])} corner × regime scenarios, bandwidth of the worst "
              f"one maximised): {oe['status']}, {oe['iterations']} iterations, K_p = {oe['K_p']:.5g}, K_i = {oe['K_i']:.5g} "
              f"1/s, worst-scenario bandwidth {oe['bandwidth_hz_nlp']:.4g} Hz; slowest pole {worst['max_pole_real']:.3g} "
              f"1/s at {worst['name']}; active: {', '.join(a['name'] for a in oe['active_constraints'])}")
        for c in d["candidates"]:
            for st in c.get("envelope_steps", []):
                ts = st.get("settling_time_s")
                print(f"  1.5 mm step at {st['corner']}: overshoot {_fmt(st.get('overshoot_pct'), '.1f')} %, settling "
                      f"{_fmt(None if ts is None else ts * 1e3, '.1f')} ms, residual oscillation "
                      f"{_fmt(None if 'residual_oscillation_m' not in st else st['residual_oscillation_m'] * 1e6, '.2f')} µm")
    width = max([len("candidate")] + [len(c["name"]) for c in d["candidates"]]) + 1    # whole names, not cut
    print(f"{'candidate':<{width}}{'K_p':>9}{'K_i':>10}{'PM°':>7}{'GM dB':>7}{'BW Hz':>8}{'max Re':>9}"
          f"{'OS %':>7}{'t_s ms':>8}{'LC µm':>7}")
    for c in d["candidates"]:
        s = c.get("step", {})
        ts = s.get("settling_time_s")
        print(f"{c['name']:<{width}}{c['K_p']:>9.4g}{c['K_i']:>10.4g}{_fmt(c['phase_margin_deg'], '7.1f')}"
              f"{_fmt(c['gain_margin_db'], '7.1f')}{_fmt(c['bandwidth_hz'], '8.1f')}{c['max_pole_real']:>9.3g}"
              f"{_fmt(s.get('overshoot_pct'), '7.1f')}{_fmt(None if ts is None else ts * 1e3, '8.1f')}"
              f"{_fmt(None if 'residual_oscillation_m' not in s else s['residual_oscillation_m'] * 1e6, '7.1f')}")
    print(f"wrote {', '.join(d['files'])}", file=sys.stderr)
    return 0
