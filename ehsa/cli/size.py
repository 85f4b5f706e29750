"""``ehsa size``: optimal sizing with Ipopt over the envelope, verified by the nonlinear model at every corner."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from .progress import message


EXAMPLES = ['ehsa size --no-nonlinear', 'ehsa size --refine 3 --out out/size',
            'ehsa size --single-point --objective mass --pareto 10,20,30,38',
            'ehsa bode --params out/size/design_params.json --temperature -20']   # shown by --help


def add_parser(sub):
    p = sub.add_parser("size", help="size bore, rod, stroke, springs, nozzle and PI with Ipopt over the envelope; "
                                    "verify the optimum at every corner")
    p.add_argument("--requirements", default=None, metavar="FILE",
                   help="requirements TOML (default: the thesis's requirements table and envelope, "
                        "design/requirements_default.toml)")
    p.add_argument("--objective", choices=["mass", "volume", "bandwidth"], default="mass")
    p.add_argument("--springs", choices=["caged", "opposed"], default="caged",
                   help="centring springs (default caged: the model's default and the thesis design's)")
    p.add_argument("--single-point", action="store_true",
                   help="size at the [operating_point] alone, ignoring the [envelope] corners")
    p.add_argument("--refine", type=int, default=0, metavar="N",
                   help="up to N rounds: add what the verification finds failing to the NLP and solve again")
    p.add_argument("--pareto", default=None, metavar="HZ,HZ,...",
                   help="also sweep these bandwidth targets (imposed at every corner: the worst-corner bandwidth; "
                        "mass/volume objective) and plot the front")
    p.add_argument("--no-nonlinear", action="store_true", help="skip the nonlinear re-check (faster; not verified)")
    p.add_argument("--out", default="out/size", metavar="DIR")
    p.add_argument("--json", action="store_true")
    return p


def _corner_label(problem, k):
    return None if k is None else f"{k + 1}: {problem.corners[k].label}"


def _summary(problem, res, ver, rounds=()):
    from design.report import corner_row
    req = problem.req
    active = [c for c in res.constraints if c["active"]]
    table = []
    for c in ver["corners"]:
        row = corner_row(c, req.regimes_bandwidth, req.regimes_margins)
        row["label"] = c["corner"]["label"]
        table.append(row)
    return {"status": res.status, "success": res.success, "iterations": res.iterations, "objective": res.objective,
            "objective_value": res.objective_value, "design": res.design, "n_corners": len(problem.corners),
            "corners": [c.to_dict() for c in problem.corners],
            "regimes_bandwidth": list(req.regimes_bandwidth), "regimes_margins": list(req.regimes_margins),
            "springs": problem.springs,
            "bandwidth_hz": ver["bandwidth_hz"], "phase_margin_deg": ver["phase_margin_deg"],
            "gain_margin_db": ver["gain_margin_db"], "inlet_flow_lpm": ver["inlet_flow_lpm"],
            "stall_force_n": ver["stall_force_n"], "moving_mass_kg": res.aux["moving_mass_kg"],
            "envelope_volume_cm3": res.aux["envelope_volume_m3"] * 1e6, "verified": ver["verified"],
            "linear_verified": bool(all(c["passed"] for c in ver["checks"])),
            "active_constraints": [{"name": c["name"], "corner": c.get("corner"),
                                    "corner_label": _corner_label(problem, c.get("corner")), "value": c["value"],
                                    "multiplier": c["multiplier"]} for c in active],
            "corner_table": table, "verification": ver, "solve_time_s": res.solve_time, "stats": res.stats,
            "refine": list(rounds), "describing": res.aux.get("describing")}


def _limiting(res, problem):
    """Constraints violated at Ipopt's last iterate, worst first, with their corners (what makes it infeasible)."""
    viol = []
    for c in res.constraints:
        v = max(c["lower"] - c["value"], c["value"] - c["upper"], 0.0)
        if v > 1e-6 * max(1.0, abs(c["lower"]) if np.isfinite(c["lower"]) else 1.0):
            ref = (abs(c["lower"]) if np.isfinite(c["lower"]) and c["lower"] else
                   abs(c["upper"]) if np.isfinite(c["upper"]) and c["upper"] else 1.0)
            viol.append((v / max(1e-12, ref), c))
    out = []
    for _, c in sorted(viol, key=lambda t: -t[0]):
        out.append({"name": c["name"], "constraint": c.get("constraint", c["name"]), "corner": c.get("corner"),
                    "corner_label": _corner_label(problem, c.get("corner")), "value": c["value"],
                    "lower": c["lower"], "upper": c["upper"]})
    return out


def slew_infeasible_text(lim: dict, req) -> str:
    """One line: the large-step slew requirement is out of the design space's reach (the max-slew-speed NLP's
    answer at its corner: largest speed, binding constraints with their corners, pressure left at the nozzle,
    the simulated step of that design)."""
    bind = []
    for a in lim["active"]:
        if a["name"] == "large_step_slew":
            continue
        nm = a["name"] + (f" at {a['corner'] + 1}: {a['corner_label']}" if a.get("corner") is not None else "")
        if nm not in bind:
            bind.append(nm)
    ts = lim.get("settling_s")
    return (f"infeasible: the {req.large_step_m * 1e3:g} mm step in {req.step_settling_max_s:g} s needs a slew speed "
            f"of {lim['required_m_s'] * 1e3:.2f} mm/s at corner {lim['corner'] + 1} ({lim['corner_label']}); the "
            f"largest any design reaches there (max-slew-speed NLP, {lim['status']}) is {lim['speed_m_s'] * 1e3:.2f} "
            f"mm/s ({lim['step_time_s'] * 1e3:.0f} ms for the step; simulated settling of that design "
            f"{'no settling' if ts is None else format(ts * 1e3, '.0f') + ' ms'}), limited by "
            f"{', '.join(bind) if bind else 'no active constraint found'}; supply pressure left at the nozzle "
            f"{lim['nozzle_pressure_pa'] / 1e6:.2f} MPa ({lim['nozzle_fraction'] * 100:.0f} % of the supply)")


def _write_params(out: Path, design: dict):
    """DIR/design_params.json: the optimum as a parameter-override file for ``--params`` (design variables only,
    so every command still sets temperature and pressures itself)."""
    from analysis.io import atomic_write_json
    from ehsa_sym.parameters import ParameterSet
    ParameterSet(design)                                  # every value inside the registry ranges
    path = out / "design_params.json"
    atomic_write_json(path, {k: float(v) for k, v in design.items()})
    return path


def _pareto_targets(text, objective):
    """The --pareto bandwidth targets [Hz], or None; a ValueError before any solve when they are not valid."""
    if text is None:
        return None
    try:
        targets = [float(s) for s in text.split(",")]
    except ValueError:
        raise ValueError(f"--pareto = {text!r} is not a comma-separated list of bandwidth targets in Hz "
                         f"(valid: numbers > 0, e.g. 10,20,30)") from None
    if not targets or not all(np.isfinite(t) and t > 0 for t in targets):
        raise ValueError(f"--pareto = {text!r}: every bandwidth target must be a finite number > 0 Hz")
    if objective == "bandwidth":
        raise ValueError("--pareto needs --objective mass or volume (the front trades that objective against the "
                         "bandwidth target; got --objective bandwidth)")
    return targets


# the CLI's engineering units for the registry's SI units (SI inside; mm, mm/s at the edges)
_EDGE = {"m": (1e3, "mm"), "N/m": (1e-3, "N/mm"), "1/s": (1.0, "1/s"), "N": (1.0, "N")}
# the units of the verification's worst-case figures (design.verify: SI or %), shown at the CLI edge
_WORST_UNITS = {"phase_margin_deg": (1.0, "°"), "gain_margin_db": (1.0, "dB"), "max_pole_real_part": (1.0, "1/s"),
                "bandwidth_hz": (1.0, "Hz"), "inlet_flow_lpm": (1.0, "l/min"), "stall_force_n": (1.0, "N")}
_NL_UNITS = {"s": (1e3, "ms"), "m": (1e6, "µm"), "%": (1.0, "%")}


def _eng(name, value):
    """A design variable in engineering units with its unit (from the parameter registry)."""
    from ehsa_sym.parameters import REGISTRY
    unit = REGISTRY[name].unit if name in REGISTRY else ""
    scale, shown = _EDGE.get(unit, (1.0, unit))
    return f"{value * scale:.5g} {shown}".rstrip()


def _worst_value(name, w):
    """A worst-case figure of the verification with its unit."""
    scale, unit = _WORST_UNITS.get(name.split(":")[0], _NL_UNITS.get(w.get("unit"), (1.0, w.get("unit") or "")))
    return f"{w['value'] * scale:.4g} {unit}".rstrip()


def run(args) -> int:
    from design import load_requirements
    from design.problem import SizingResult
    from design.refine import size_and_verify
    from design.report import corner_row, step_overlay, write_design_report
    from design.verify import verify
    if args.refine < 0:
        raise ValueError(f"--refine = {args.refine} is invalid: give a number of rounds ≥ 0")
    targets = _pareto_targets(args.pareto, args.objective)       # checked before any solve or file
    req = load_requirements(args.requirements)
    if args.single_point:
        req.corners = []
        if "D_pipe" in req.variables:
            # the supply pipe bore is sized for the cold corners' flow; at the operating point alone it only
            # duplicates the nozzle's throttling of the inlet flow (a flat direction: the bandwidth objective
            # then runs out of iterations), so it stays at its parameter value there
            req.variables = [v for v in req.variables if v != "D_pipe"]
            message("single point: D_pipe (sized for the cold corners' supply flow) is held at its parameter value",
                    args)
    n_c = len(req.envelope())
    message(f"solving ({args.objective}, {len(req.variables)} design variables, {n_c} corner(s), regimes "
            f"{'/'.join(req.regimes())}) ...", args)
    prog = None if getattr(args, "quiet", False) or args.json else (
        lambda k, n, lab: print(f"  verifying corner {k + 1}/{n}: {lab}", file=sys.stderr, flush=True))
    sv = size_and_verify(req, objective=args.objective, springs=args.springs, refine=args.refine,
                         run_nonlinear=not args.no_nonlinear, progress=prog)
    problem, res, ver = sv["problem"], sv["result"], sv["verification"]
    out = Path(args.out)
    if not res.success:
        lim = _limiting(res, problem)
        names = [f"{c['constraint']} at {c['corner_label']}" if c["corner"] is not None else c["constraint"]
                 for c in lim]
        seen = []
        for n in names:
            if n not in seen:
                seen.append(n)
        msg = (f"no feasible design: Ipopt {res.status} after {res.iterations} iterations; limiting constraint(s): "
               f"{', '.join(seen[:6]) if seen else 'not identified'}")
        if args.json:
            print(json.dumps({"status": res.status, "success": False, "iterations": res.iterations,
                              "limiting_constraints": lim, "design": res.design, "verified": False}, default=float))
        print(f"ehsa: {msg}", file=sys.stderr)
        return 1
    summary = _summary(problem, res, ver, sv["rounds"])
    summary["why_not_verified"] = sv["why_not"]
    lim = res.aux.get("slew_limit")
    infeasible = None
    if lim is not None:
        summary["slew_limit"] = {k: v for k, v in lim.items() if k != "design"} | {"design": lim["design"]}
        if not lim["reaches"]:
            infeasible = slew_infeasible_text(lim, req)
            summary["infeasible"] = infeasible
    # the thesis design, through the same verification
    thesis = problem.params_of(np.ones(len(problem.names)))
    tres = SizingResult(status="thesis", success=True, iterations=0, objective=args.objective,
                        objective_value=float("nan"), design={n: thesis[n] for n in problem.names}, params=thesis,
                        aux={"bandwidth_target_hz": req.bandwidth_hz})
    message("verifying the thesis design the same way ...", args)
    tver = verify(problem, tres, run_nonlinear=not args.no_nonlinear)
    m_th = problem.report_fn(problem.initial_guess())
    thesis_summary = {"design": tres.design, "bandwidth_hz": tver["bandwidth_hz"],
                      "phase_margin_deg": tver["phase_margin_deg"], "gain_margin_db": tver["gain_margin_db"],
                      "inlet_flow_lpm": tver["inlet_flow_lpm"], "stall_force_n": tver["stall_force_n"],
                      "moving_mass_kg": float(m_th[0]), "envelope_volume_cm3": float(m_th[1]) * 1e6,
                      "corner_table": [dict(corner_row(c, req.regimes_bandwidth, req.regimes_margins),
                                            label=c["corner"]["label"]) for c in tver["corners"]],
                      "worst": tver["worst"], "verified_against_requirements": tver["verified"]}
    figs = []
    k_cold = problem.key_corners()[0]
    step_overlay(thesis, res.params, out / "step_thesis_vs_optimum.png", model_options=problem.model_options("rest"),
                 conditions=problem.corner_conditions[k_cold])
    figs.append("step_thesis_vs_optimum.png")
    if args.pareto:
        from design.pareto import pareto_front, plot_front
        message(f"Pareto front over {len(targets)} bandwidth targets ...", args)
        front = pareto_front(req, targets, objective=args.objective, springs=args.springs)
        plot_front(front, out / "pareto.png", args.objective)
        figs.append("pareto.png")
        summary["pareto"] = front
    write_design_report(out, summary, thesis_summary, figs)
    ppath = _write_params(out, res.design)
    from analysis.io import atomic_write_json
    summary["thesis"] = thesis_summary
    summary["design_params_file"] = str(ppath)
    atomic_write_json(out / "size.json", json.loads(json.dumps(summary, default=float)))
    if args.json:
        print(json.dumps(summary, default=float))
    else:
        st = res.stats
        print(f"status      {res.status} ({res.iterations} Ipopt iterations, {res.solve_time:.2f} s; "
              f"{len(problem.corners)} corner(s) × regimes {'/'.join(problem.regimes)}; "
              f"{st.get('model_evaluations', {}).get('nlp_jac_g', 0)} constraint-Jacobian evaluations)")
        dfi = res.aux.get("describing")
        if dfi and dfi.get("rounds") and len(dfi["rounds"]) > 1:
            print(f"describing  margins at {', '.join(f'{a:g}' for a in req.describing_amplitudes_v)} V in the NLP: "
                  f"{len(dfi['rounds']) - 1} fixed-point round(s) after round 0, "
                  f"{'converged' if dfi['converged'] else 'NOT converged'} (largest gain change "
                  f"{dfi['gain_change']:.2g}, tolerance {dfi['tolerance']:g}); {res.stats.get('total_iterations')} "
                  f"Ipopt iterations in all, {res.stats.get('total_wall_s', 0):.1f} s wall / "
                  f"{res.stats.get('total_cpu_s', 0):.1f} s CPU")
            for r in dfi["nlp_margins"]:
                gm = r["gain_margin_db"]
                print(f"  {r['corner'] + 1}: {r['label']:<26} {r['amplitude_v']:g} V  NLP PM "
                      f"{r['phase_margin_deg']:.1f}° at {r['gain_crossover_hz']:.3g} Hz, GM "
                      f"{'—' if gm is None else format(gm, '.2f')} dB at {r['phase_crossover_hz']:.3g} Hz")
        for k, v in res.design.items():
            print(f"  {k:<10} {_eng(k, v)}   (thesis {_eng(k, thesis[k])})")
        print(f"moving mass {res.aux['moving_mass_kg'] * 1e3:.3f} g (thesis {float(m_th[0]) * 1e3:.3f} g)")
        print("per corner (thesis / optimum; PM, GM the worst over the margin regimes, the sliding regime at the "
              "NLP's centred point and at the margin report's moving point; sliding pt: the point of those rows, "
              "centred where the rod cannot follow the 50 mm/s ramp):")
        hdr = f"  {'corner':<28}{'BW Hz':>15}{'PM °':>13}{'GM dB':>13}{'Q l/min':>15}{'F_st N':>13}" \
              f"{'OS %':>13}{'t_s ms':>13}{'LC':>8}{'sliding pt':>17}"
        print(hdr)

        def f(v, spec):
            return "—" if v is None else (("y" if v else "n") if isinstance(v, bool) else format(v, spec))
        for k, row in enumerate(summary["corner_table"]):
            th = thesis_summary["corner_table"][k]
            cells = "".join(f"{f(th[key], sp) + '/' + f(row[key], sp):>{w}}" for key, sp, w in
                            (("bandwidth_hz", ".0f", 15), ("phase_margin_deg", ".1f", 13), ("gain_margin_db", ".1f", 13),
                             ("inlet_flow_lpm", ".3f", 15), ("stall_force_n", ".0f", 13), ("overshoot_pct", ".1f", 13),
                             ("settling_ms", ".1f", 13), ("limit_cycle", "", 8), ("sliding_point", "", 17)))
            print(f"  {str(k + 1) + ': ' + row['label']:<28}{cells}")
        print("worst corner of each requirement (optimum):")
        for name, w in ver["worst"].items():
            print(f"  {name:<32} {_worst_value(name, w)} at {w['corner'] + 1}: {w['label']}"
                  f"{'' if w['passed'] else '   FAIL'}")
        print("active constraints:")
        for c in summary["active_constraints"]:
            print(f"  {c['name']:<30} multiplier {c['multiplier']:.4g}")
        lam = res.aux.get("slew_fraction")
        print(f"large-step slew (NLP: rod speed at full jet-pipe deflection at {req.large_step_m * 1e3:g} mm ≥ "
              f"(1 + {req.slew_margin:g})·{req.large_step_m * 1e3:g} mm/{req.step_settling_max_s:g} s"
              + ("" if lam == 1.0 else f"; imposed at only {0 if lam is None else lam:.2f} of it: the continuation "
                                       f"did not converge further") + "):")
        for k, row in enumerate(res.aux["corners"]):
            meas = next((nl["value"] for nl in ver["corners"][k]["nonlinear"] if nl["id"] == "large_step_settling"),
                        None) if ver["corners"][k]["nonlinear"] else None
            print(f"  {str(k + 1) + ': ' + problem.corners[k].label:<28} slew {row['slew_speed_m_s'] * 1e3:7.2f} mm/s "
                  f"→ {row['slew_time_s'] * 1e3:6.0f} ms   measured settling "
                  f"{'—' if meas is None else format(meas * 1e3, '.0f') + ' ms'}")
        for r in sv["rounds"]:
            print(f"refine round {r['round']}: {r['action']}")
        if not ver["verified"]:
            reasons = sv["why_not"] or [x["name"] for x in ver["failing"]]
            print("not verified: " + ("nonlinear re-check skipped (--no-nonlinear)" if args.no_nonlinear and not
                                      ver["failing"] else "; ".join(reasons[:8])))
        if infeasible:
            print(infeasible)
        print(f"verified    {'yes' if ver['verified'] else 'NO'}; report: {out / 'design_report.md'}; "
              f"parameters: {ppath}")
    if infeasible:
        print(f"ehsa: {infeasible}", file=sys.stderr)
        return 1
    return 0 if ver["verified"] else 1
