"""``python -m bench [--quick]``: run every case, check the targets, write results.json and results.md."""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

MODES = {
    "quick": dict(
        build_rounds=2, scenario_rounds=2, scenario_one_chunk=False, scenario_trace=False, scenario_reference=False,
        sweep_rtols=(1e-4, 1e-6), sweep_rounds=1, sweep_t_end=0.2,
        smoothing_t_end=0.1, jit=False,
        cmp_windows={"step": 0.03, "trapezoid": 0.06, "sine": 0.02}, cmp_rounds=2,
        fix_window=0.002, fix_rounds=2, fix_trace=False,
        lin_rounds=5,
        freq_idx=(0, 13, 26, 39), freq_cases=((5.0, 20.0),),
        ipopt_rounds=1, freq_pool_check=False,
        speed_windows={"step": 0.1, "trapezoid": 0.1, "sine": 0.02}, speed_rounds=2,
        wp_scenarios=(("step", 0.1),), wp_tols=(1e-3, 1e-5, 1e-7), campaign=False, cli_rounds=1,
    ),
    "full": dict(
        build_rounds=5, scenario_rounds=5, scenario_one_chunk=True, scenario_trace=True, scenario_reference=True,
        sweep_rtols=(1e-4, 1e-5, 1e-6, 1e-7, 1e-8), sweep_rounds=3, sweep_t_end=1.0,
        smoothing_t_end=0.2, jit=True,
        cmp_windows={"step": 1.0, "trapezoid": 1.0, "sine": 0.2}, cmp_rounds=2,
        fix_window=0.02, fix_rounds=2, fix_trace=True,
        lin_rounds=20,
        freq_idx=tuple(range(0, 40, 4)) + (39,), freq_cases=((5.0, 20.0), (2.0, -40.0), (8.0, 130.0), (8.0, 20.0)),
        ipopt_rounds=3, freq_pool_check=True,
        speed_windows={"step": 1.0, "trapezoid": 1.0, "sine": 0.2}, speed_rounds=3,
        wp_scenarios=(("step", 1.0), ("sine", 0.2)), wp_tols=(1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8), campaign=True,
        cli_rounds=3,
    ),
}

TARGETS = {
    "rtf14": {"step": 0.03, "trapezoid": 0.03, "sine": 0.1, "sine_aim": 0.05},
    "scipy_casadi": dict(threshold=10.0),
    "cli_s": dict(threshold=1.5),
    "campaign_s": dict(threshold=60.0),
    "scipy_bdf": dict(threshold=10.0, aim=30.0),
    "fixed_step": dict(threshold=50.0),
    "rtf": dict(threshold=0.1, aim=0.02),
    "linearisation_bode_s": dict(threshold=0.1),
}


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def _loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover
        return None


def profile_simulate(name="sine", top=12) -> dict:
    """cProfile of one warm 1-s ``simulate()`` of a scenario: where the Python-visible time goes."""
    from analysis import simulation as S
    from . import cases as C
    sig = C.scenarios()[name]
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    S.simulate(sig, t_end=1.0)
    pr.disable()
    wall = time.perf_counter() - t0
    st = pstats.Stats(pr)
    rows = []
    for (fn, line, func), (cc, nc, tt, ct, _) in sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]:
        rows.append({"function": f"{Path(fn).name}:{line}({func})", "ncalls": nc, "tottime_s": tt, "cumtime_s": ct})
    return {"scenario": name, "wall_s": wall, "top_by_tottime": rows}


def evaluate_targets(res: dict) -> list:
    """Each target of issue 5 as met / not met, with the figures behind it."""
    out = []
    def ok(d):
        return {k: v for k, v in (d or {}).items() if isinstance(v, dict) and "failed" not in v}

    # issue 14 -------------------------------------------------------------------------------
    sc = ok(res["cases"].get("scenarios"))
    if sc:
        t = TARGETS["rtf14"]
        per = {k: {"rtf": v["rtf"], "rtf_cpu": v["wall"].get("cpu_median"), "threshold": t[k]}
               for k, v in sc.items() if k in t}
        miss = {k: d["rtf"] / d["threshold"] for k, d in per.items() if d["rtf"] > d["threshold"]}
        out.append({"id": "rtf14", "target": "real-time factor through simulate() defaults, 1-s thesis runs, one "
                                              "core: ≤ 0.03 step and trapezoid, ≤ 0.1 sine (aim 0.05)",
                    "value": max(d["rtf"] / d["threshold"] for d in per.values()),
                    "unit": "× its threshold (worst scenario)", "threshold": 1.0, "met": not miss,
                    "aim_met": bool(not miss and per.get("sine", {}).get("rtf", 1) <= t["sine_aim"]),
                    "per_scenario": per, "missed_by": miss})
    sp = ok(res["cases"].get("speed_compare"))
    if sp:
        per, equal = {}, True
        for name, c in sp.items():
            best = None
            for k, v in c.items():
                if k.startswith("scipy_") and isinstance(v, dict) and "wall" in v:
                    if best is None or v["wall"]["median"] < best[1]["wall"]["median"]:
                        best = (k, v)
            if best is None:
                continue
            equal &= bool(best[1].get("equal_or_better_accuracy"))
            per[name] = {"fastest_scipy": best[0], "speedup_wall": best[1]["time_over_ours"],
                         "speedup_cpu": best[1].get("cpu_over_ours"), "scipy_rtol": best[1]["rtol"],
                         "scipy_error_m": best[1]["error_m"], "ours_error_m": c["ours"]["error_m"],
                         "window_s": c["window_s"]}
        if per:
            worst = min(d["speedup_wall"] for d in per.values())
            out.append({"id": "vs_scipy_casadi", "target": "≥ 10× faster end to end than scipy's best stiff solver "
                                                           "given the same compiled CasADi RHS and exact Jacobian, "
                                                           "equal or better accuracy",
                        "value": worst, "unit": "× (worst scenario)", "threshold": TARGETS["scipy_casadi"]["threshold"],
                        "met": bool(worst >= TARGETS["scipy_casadi"]["threshold"] and equal), "per_scenario": per,
                        "equal_accuracy": equal})
    cl = res["cases"].get("cli_cold")
    if cl and "wall" in cl:
        w = cl["wall"]["median"]
        out.append({"id": "cli_cold", "target": "ehsa simulate of the 1-s step, process start to files written ≤ 1.5 s",
                    "value": w, "unit": "s", "threshold": TARGETS["cli_s"]["threshold"],
                    "met": bool(w <= TARGETS["cli_s"]["threshold"]), "phases_s": cl.get("phases_s")})
    cp = res["cases"].get("campaign")
    if cp and "wall_s" in cp:
        w = cp["wall_s"]
        out.append({"id": "campaign", "target": "thesis nonlinear frequency campaign (ehsa sweep, 11 cases × 40 "
                                                "frequencies) ≤ 60 s on this 2-core machine",
                    "value": w, "unit": "s", "threshold": TARGETS["campaign_s"]["threshold"],
                    "met": bool(w <= TARGETS["campaign_s"]["threshold"] and cp.get("returncode") == 0),
                    "criterion": cp.get("steady_state_criterion")})
    # issue 5 (kept) ---------------------------------------------------------------------------

    cmp = ok(res["cases"].get("methods"))
    # 1. ours vs scipy BDF at equal or better accuracy
    ratios, detail, equal = {}, {}, True
    for name, c in cmp.items():
        b = c.get("scipy_bdf", {})
        if "wall" not in b or "wall" not in c.get("ours", {}):
            continue
        ratios[name] = b["wall"]["median"] / c["ours"]["wall"]["median"]
        cpu = (b["wall"].get("cpu_median") or 0) / max(c["ours"]["wall"].get("cpu_median") or 1e-300, 1e-300)
        equal &= bool(b.get("equal_or_better_accuracy"))
        detail[name] = {"speedup_wall": ratios[name], "speedup_cpu": cpu, "window_s": c["window_s"],
                        "ours_error_m": c["ours"]["error_m"], "bdf_error_m": b["error_m"], "bdf_rtol": b["rtol"],
                        "speedup_core_wall": b["wall"]["median"] / c["ours_core"]["wall"]["median"]}
    if ratios:
        worst = min(ratios.values())
        t = TARGETS["scipy_bdf"]
        out.append({"id": "vs_scipy_bdf", "target": "ours ≥ 10× faster than scipy BDF at equal or better accuracy "
                                                     "(aim 30×)",
                    "value": worst, "unit": "× (worst scenario)", "threshold": t["threshold"], "aim": t["aim"],
                    "met": bool(worst >= t["threshold"] and equal), "aim_met": bool(worst >= t["aim"] and equal),
                    "per_scenario": detail, "equal_accuracy": equal})
    # 2. vs the fixed-step 1 µs method (ode14x) at equal accuracy
    fx = ok(res["cases"].get("fixed_step"))
    sp, det = {}, {}
    for name, c in fx.items():
        o = c.get("ode14x_1us")
        if not o:
            continue
        sp[name] = o["speedup_ours"]
        det[name] = {"speedup": o["speedup_ours"], "ode14x_error_m": o["error_m"],
                     "ours_error_m": o["ours_matched"]["error_window_m"], "ours_rtol": o["ours_matched"]["rtol"],
                     "equal_accuracy": o["ours_matched"]["equal_or_better_accuracy"],
                     "speedup_vs_implicit_euler": c.get("ie_1us", {}).get("speedup_ours")}
    if sp:
        worst = min(sp.values())
        eq = all(d["equal_accuracy"] for d in det.values())
        out.append({"id": "vs_fixed_step", "target": "ours ≥ 50× faster than the thesis's fixed-step 1 µs method "
                                                      "(ode14x) at equal accuracy",
                    "value": worst, "unit": "× (worst scenario)", "threshold": TARGETS["fixed_step"]["threshold"],
                    "met": bool(worst >= TARGETS["fixed_step"]["threshold"] and eq), "per_scenario": det,
                    "equal_accuracy": eq})
    # 3. real-time factor of every 1-s scenario
    sc = ok(res["cases"].get("scenarios"))
    if sc:
        rtf = {k: v["rtf"] for k, v in sc.items()}
        worst = max(rtf.values())
        t = TARGETS["rtf"]
        out.append({"id": "rtf", "target": "every 1-s thesis scenario at real-time factor ≤ 0.1 on one core "
                                            "(aim 0.02), simulate() defaults",
                    "value": worst, "unit": "wall/simulated (worst scenario)", "threshold": t["threshold"],
                    "aim": t["aim"], "met": bool(worst <= t["threshold"]), "aim_met": bool(worst <= t["aim"]),
                    "per_scenario": {k: {"rtf": v["rtf"], "rtf_cpu": v["wall"].get("cpu_median"),
                                         "rtf_dt_out_1ms": v["rtf_dt_out_1ms"]} for k, v in sc.items()}})
    # 4. linearisation + 1000-point Bode
    lb = res["cases"].get("linearisation")
    if lb and "warm" in lb:
        w = lb["warm"]["median"]
        out.append({"id": "linearisation_bode", "target": "linearisation + 1000-point Bode under 0.1 s (warm: "
                                                           "operating point + linearise + Bode)",
                    "value": w, "unit": "s", "threshold": TARGETS["linearisation_bode_s"]["threshold"],
                    "met": bool(w < TARGETS["linearisation_bode_s"]["threshold"]),
                    "cold_s": lb["cold"]["median"]})
    return out


def run(mode="quick", out_dir=HERE, only=None, merge=False) -> dict:
    from . import cases as C
    from .machine import machine_facts

    cfg = MODES[mode]
    t_start = time.perf_counter()
    res = {"schema": 1, "mode": mode, "command": f"python -m bench{' --quick' if mode == 'quick' else ''}",
           "machine": machine_facts(), "loadavg_start": _loadavg(), "settings": {
               k: (v if not isinstance(v, tuple) else list(v)) for k, v in cfg.items()},
           "conventions": {
               "wall": "time.perf_counter, GC off, warm caches unless stated; median and [min, max] over rounds",
               "rounds": "cases run round-robin (interleaved) so ratios hold on a noisy machine",
               "cpu": "time.process_time of the same runs (less sensitive to other load on the machine)",
               "error": "max |x − x_ref| of the rod position [m] on the output grid; reference IDAS rtol = atol = "
                        "1e-10 (scaled states), its own error estimated against 1e-12",
               "memory": "rss_peak_mib: rise of the kernel's RSS high-water mark during a timed run (every "
                         "allocation, incl. CasADi/SUNDIALS C++; can under-read when memory is reused); "
                         "python_heap_peak_mib: tracemalloc peak of a separate untimed run (Python/numpy "
                         "allocations only)",
               "threads": "OMP/OPENBLAS/MKL threads pinned to 1 by python -m bench"},
           "cases": {}}
    sel = (lambda k: True) if not only else (lambda k: k in only)

    def step(key, fn):
        if not sel(key):
            return
        _log(f"[bench] {key} …")
        t0 = time.perf_counter()
        try:
            res["cases"][key] = fn()
        except Exception as exc:  # a failed case is recorded, the run goes on
            import traceback
            res["cases"][key] = {"failed": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()[-2000:]}
        _log(f"[bench] {key} done in {time.perf_counter() - t0:.1f} s")

    step("build", lambda: C.build_times(cfg["build_rounds"]))
    step("scenarios", lambda: C.scenario_runs(cfg["scenario_rounds"], one_chunk=cfg["scenario_one_chunk"],
                                                   trace=cfg["scenario_trace"],
                                                   with_reference=cfg["scenario_reference"]))
    step("tolerance_sweep", lambda: C.tolerance_sweep("sine", cfg["sweep_rtols"], cfg["sweep_rounds"],
                                                           cfg["sweep_t_end"]))
    step("smoothing_sensitivity", lambda: C.smoothing_sensitivity("sine", cfg["smoothing_t_end"]))
    step("step_density", lambda: C.step_density("sine"))
    if cfg["jit"]:
        step("jit_sensitivity", lambda: C.jit_sensitivity("sine"))
    step("methods", lambda: {n: C.method_comparison(n, w, cfg["cmp_rounds"], trace_scipy=False, log=_log)
                             for n, w in cfg["cmp_windows"].items()})
    step("fixed_step", lambda: {n: C.fixed_step_comparison(n, cfg["fix_window"], cfg["fix_rounds"],
                                                           trace=cfg["fix_trace"], log=_log)
                                for n in C.scenarios()})
    from . import speed as SP
    step("speed_compare", lambda: {n: SP.casadi_rhs_comparison(n, w, cfg["speed_rounds"], log=_log)
                                   for n, w in cfg["speed_windows"].items()})
    step("work_precision", lambda: {n: SP.work_precision(n, w, cfg["wp_tols"], log=_log)
                                    for n, w in cfg["wp_scenarios"]})
    step("cli_cold", lambda: SP.cli_cold(cfg["cli_rounds"]))
    step("ringing", lambda: SP.ringing(diagnostics=(mode == "full"), log=_log))
    if cfg["campaign"]:
        step("campaign", lambda: SP.campaign(log=_log))
        step("campaign_accuracy", lambda: SP.campaign_accuracy(log=_log))
    step("linearisation", lambda: C.linearisation_bode(cfg["lin_rounds"]))
    step("frequency_campaign", lambda: C.frequency_campaign(cfg["freq_idx"], cfg["freq_cases"], log=_log,
                                                                   pool_check=cfg["freq_pool_check"]))
    step("ipopt_sizing", lambda: C.ipopt_sizing(run=True, rounds=cfg["ipopt_rounds"], log=_log))
    step("profile", lambda: profile_simulate("sine"))
    step("input_timing", C.input_timing_check)
    step("signal_evaluation", C.signal_eval_check)
    out_dir = Path(out_dir)
    if merge and (out_dir / "results.json").exists():
        import json
        old = json.loads((out_dir / "results.json").read_text())
        if old.get("mode") != mode:
            raise SystemExit(f"--merge: {out_dir / 'results.json'} is a '{old.get('mode')}' run, this is '{mode}'")
        old.setdefault("merged", []).append({"cases": sorted(res["cases"]), "date_utc": res["machine"]["date_utc"],
                                             "git_commit": res["machine"]["git_commit"],
                                             "loadavg": _loadavg()})
        old["cases"].update(res["cases"])
        res = old
        res["targets"] = evaluate_targets(res)
    else:
        res["targets"] = evaluate_targets(res)
        res["loadavg_end"] = _loadavg()
        res["total_wall_s"] = time.perf_counter() - t_start
    _render(res, out_dir)
    return res


def _render(res: dict, out_dir: Path) -> None:
    """Write results.json, results.md and the work–precision plot; the README section when ``out_dir`` is bench/."""
    from analysis.io import atomic_write_json
    from .report import update_readme, write_markdown
    wp = res["cases"].get("work_precision")
    if isinstance(wp, dict) and "failed" not in wp:
        from .speed import plot_work_precision
        res["work_precision_plot"] = plot_work_precision(wp, out_dir / "work_precision.png")
    atomic_write_json(out_dir / "results.json", _json_safe(res))
    write_markdown(res, out_dir / "results.md")
    if out_dir.resolve() == HERE.resolve():
        update_readme(res, HERE.parent / "README.md")


def render_only(out_dir=HERE) -> int:
    """Re-render results.md, the work–precision plot and the README section from results.json (no runs)."""
    import json
    out_dir = Path(out_dir)
    res = json.loads((out_dir / "results.json").read_text())
    res["targets"] = evaluate_targets(res)
    _render(res, out_dir)
    print(f"rendered {out_dir / 'results.md'} from {out_dir / 'results.json'}", file=sys.stderr)
    return 0


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    return obj


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument("--quick", action="store_true", help="reduced rounds and windows (< 2 min on 2 cores)")
    ap.add_argument("--out", default=str(HERE), metavar="DIR", help="folder for results.json / results.md "
                                                                     "(default: bench/)")
    ap.add_argument("--only", nargs="*", metavar="CASE", help="run only these cases (build, scenarios, "
                    "tolerance_sweep, smoothing_sensitivity, step_density, jit_sensitivity, methods, fixed_step, linearisation, "
                    "frequency_campaign, ipopt_sizing, profile, input_timing, signal_evaluation, speed_compare, work_precision, "
                    "cli_cold, ringing, campaign, campaign_accuracy)")
    ap.add_argument("--merge", action="store_true", help="with --only: update those cases in the existing "
                    "results.json of the same mode instead of replacing the file")
    ap.add_argument("--render", action="store_true", help="only re-render results.md, the targets, the "
                    "work–precision plot and the README section from the existing results.json")
    args = ap.parse_args(argv)
    if args.render:
        return render_only(args.out)
    mode = "quick" if args.quick else "full"
    res = run(mode, args.out, args.only, args.merge)
    for t in res["targets"]:
        flag = "MET" if t["met"] else "NOT MET"
        aim = ""
        if "aim" in t:
            aim = f" (aim {t['aim']:g}: {'met' if t.get('aim_met') else 'not met'})"
        print(f"{flag:8s} {t['target']}: {t['value']:.4g} {t['unit']}, threshold {t['threshold']:g}{aim}")
    print(f"results: {Path(args.out) / 'results.json'}, {Path(args.out) / 'results.md'} "
          f"({res.get('total_wall_s', 0):.0f} s, {mode}{', merged' if args.merge else ''})")
    return 0
