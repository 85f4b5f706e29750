"""Markdown rendering of bench/results.json (bench/results.md)."""
from __future__ import annotations

from pathlib import Path

try:
    from analysis.simulation import DEFAULT_ATOL as _A, DEFAULT_RTOL as _R
    S_DEFAULTS = (_R, _A)
except ImportError:  # pragma: no cover
    S_DEFAULTS = (float('nan'), float('nan'))


def _s(v):
    """A duration [s] with a readable unit."""
    if v is None:
        return "–"
    v = float(v)
    if v < 1e-3:
        return f"{v * 1e6:.0f} µs"
    if v < 1.0:
        return f"{v * 1e3:.1f} ms"
    if v < 100:
        return f"{v:.2f} s"
    return f"{v:.0f} s"


def _rng(st):
    if not st or st.get("median") is None:
        return "–"
    if st.get("n", 1) <= 1:
        return _s(st["median"])
    return f"{_s(st['median'])} [{_s(st['min'])}–{_s(st['max'])}]"


def _e(v):
    return "–" if v is None else f"{float(v):.2g} m"


def _x(v):
    return "–" if v is None else (f"{v:.0f}×" if v >= 10 else f"{v:.1f}×")


def _mib(v):
    return "–" if v is None else f"{float(v):.1f} MiB"


def _g(v, fmt="{:.3g}"):
    return "–" if v is None else fmt.format(v)


def _table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _machine_line(m):
    return (f"{m['cpu_model']}, {m['logical_cores']} cores, {m.get('memory_gib')} GiB; Python {m['python']}, "
            f"CasADi {m['casadi']}, NumPy {m['numpy']}, SciPy {m['scipy']}"
            + (f", python-control {m['control']}" if m.get("control") else ""))


def readme_section(res) -> str:
    """The short table for the README (latest figures and the machine)."""
    c = res["cases"]
    m = res["machine"]
    shared = res.get("loadavg_start") and max(res["loadavg_start"][:1] + (res.get("loadavg_end") or [0])[:1]) > 1.2
    lines = ["## Performance", "",
             f"Latest `{res['command']}` ({res['machine']['date_utc'][:10]}, commit {m.get('git_commit')}) on "
             f"{_machine_line(m)}; one core"
             + "".join(f"; cases {', '.join(mg['cases'])} re-run at commit {mg['git_commit']} "
                       f"({mg['date_utc'][:16].replace('T', ' ')} UTC) and merged" for mg in res.get("merged", []))
             + (" (the machine was shared with other jobs during the run: wall times carry that noise, CPU "
                "times less)" if shared else "")
             + ". Full tables, tolerances, references and what each solver was given: `bench/results.md`; "
               "work against precision: `bench/work_precision.png`. Regenerate everything with `python -m bench`.",
             ""]
    rows = []
    sc = c.get("scenarios", {})
    sp = c.get("speed_compare", {})
    mt = c.get("methods", {})
    for name, v in sc.items():
        if not isinstance(v, dict) or "wall" not in v:
            continue
        r = [f"{name} (1 s)", _s(v["wall"]["median"]), _s(v["wall"].get("cpu_median")), f"{v['rtf']:.2g}",
             v["integrator_steps"], _e(v.get("error_vs_reference_m"))]
        cc = sp.get(name, {}) if isinstance(sp, dict) else {}
        best = None
        for k, d in cc.items():
            if k.startswith("scipy_") and isinstance(d, dict) and "wall" in d:
                if best is None or d["wall"]["median"] < best[1]["wall"]["median"]:
                    best = (k, d)
        r.append(f"{_x(best[1]['time_over_ours'])} ({best[0].split('_')[1].upper()}, {cc['window_s']:g} s)"
                 if best else "–")
        b = mt.get(name, {}).get("scipy_bdf", {}) if isinstance(mt.get(name), dict) else {}
        r.append(_x(b["wall"]["median"] / mt[name]["ours"]["wall"]["median"]) if "wall" in b else "–")
        rows.append(r)
    if rows:
        lines.append(_table(["scenario", "wall (simulate)", "CPU", "real-time factor", "IDAS steps",
                             "rod error vs 1e-10 ref.", "vs best scipy, same CasADi RHS + exact Jacobian",
                             "vs scipy BDF, pure-Python twin"], rows))
        lines.append("")
    extra = []
    cl = c.get("cli_cold", {})
    if "wall" in cl:
        extra.append(["`ehsa simulate` 1-s step, process start → files written", _s(cl["wall"]["median"])])
    cp = c.get("campaign", {})
    if "wall_s" in cp:
        extra.append([f"`ehsa sweep` thesis campaign ({cp.get('cases', 11)} cases × 40 frequencies, 2 workers)",
                      f"{_s(cp['wall_s'])}" + ("" if cp.get("returncode") == 0 else " (failed)")])
    b = c.get("build", {})
    if "times" in b:
        extra.append(["first simulate() in a process (step 1 s, compiled integrator from the disk cache)",
                      _s(b["times"]["simulate_step_1s_cold"]["median"])])
    lb = c.get("linearisation", {})
    if "warm" in lb:
        extra.append(["linearisation + 1000-point Bode (warm / cold)",
                      f"{_s(lb['warm']['median'])} / {_s(lb['cold']['median'])}"])
    ip = c.get("ipopt_sizing", {})
    if ip.get("status") == "measured":
        extra.append(["Ipopt sizing (build + solve, iterations)",
                      f"{_s(ip['build']['median'])} + {_s(ip['solve']['median'])}, {ip['iterations']} it."])
    if extra:
        lines.append(_table(["task", "time"], extra))
        lines.append("")
    new_ids = ("rtf14", "vs_scipy_casadi", "cli_cold", "campaign")
    for label, sel in (("Targets (issue 14)", lambda t: t["id"] in new_ids),
                       ("Earlier targets (issue 5)", lambda t: t["id"] not in new_ids)):
        met = [f"{'✔' if t['met'] else '✘'} {t['target']}" for t in res.get("targets", []) if sel(t)]
        if met:
            lines.append(f"{label}: " + "; ".join(met) + ".")
            lines.append("")
    lines.append("How: `simulate()` runs one time-scaled IDAS integrator per model and tolerance (the output "
                 "spacing is a parameter; a 1-s run at the 0.1-ms grid is one IDAS call of 10 000 output points, "
                 "the largest IDAS step held at 2 ms), compiled by CasADi's `jit` with the "
                 "system C compiler and cached on disk (`~/.cache/ehsa/compiled`, keyed by the serialised DAE, "
                 "the integrator options, the CasADi version and the compiler flags; `EHSA_CACHE_DIR` moves it, "
                 "`EHSA_COMPILE=0` or no C compiler gives the interpreted path, with the same results; the first run of "
                 "a model and tolerance on a machine pays the compilation, ≈ 5–10 s, later processes load it in "
                 "≈ 10 ms); the DAE given to IDAS has its parameter-only terms (fluid properties, areas, gains) "
                 "hoisted out and computed once per run instead of in every residual and Jacobian call (the same "
                 "numbers; ≈ 13 % less CPU on the 50 Hz sine, 4–17 % on the step and trapezoid); signals "
                 "are computed only when asked for; the default tolerances are rtol 1e-4 / atol 1e-5 (rod and "
                 "load velocities 10× tighter), which keep the rod within 0.1 µm of a 1e-10 reference on the "
                 "three thesis scenarios (a test). `ehsa simulate` draws its dashboard in a second process "
                 "started with the command (matplotlib is imported there while the command imports CasADi and "
                 "simulates), formats the CSV with a vectorised `%.9g` formatter (the same text) while the "
                 "dashboard is drawn, and writes both files together at the end.")
    lines.append("")
    miss = [t for t in res.get("targets", []) if not t["met"] and t["id"] in new_ids]
    if miss:
        lines.append("Missed targets, by how much, and where the time goes: `bench/results.md`, section "
                     "*Issue 14*.")
    return "\n".join(lines) + "\n"


def update_readme(res, path) -> None:
    """Replace the README's ``## Performance`` section (up to the next ``## `` heading) by the new one."""
    from analysis.io import atomic_write_text
    path = Path(path)
    if not path.exists():
        return
    text = path.read_text()
    start = text.find("\n## Performance\n")
    if start < 0:
        return
    end = text.find("\n## ", start + 5)
    end = len(text) if end < 0 else end
    atomic_write_text(path, text[:start + 1] + readme_section(res).rstrip() + "\n" + text[end:])


def speed_section(res) -> list:
    """Issue 14: the comparisons with what each solver was given, work–precision, CLI, campaign, misses."""
    c = res["cases"]
    L = ["## Issue 14: speed, and what each solver was given", ""]
    sp = c.get("speed_compare", {})
    if isinstance(sp, dict) and "failed" not in sp:
        L += ["Ours = `simulate()` with its defaults (rtol 1e-4, atol 1e-5 on the O(1)-scaled states, rod and load "
              "velocities 10× tighter), compiled CasADi DAE (`jit`, reloaded from the on-disk cache), exact sparse "
              "AD Jacobian, IDAS; timed end to end in a warm process: equilibrium, chunked integration and reading "
              "`res['x']`. scipy = `solve_ivp` on the same model reduced to an ODE (the algebraic inlet flows solved "
              "in every right-hand-side call by a CasADi Newton rootfinder on the model's own equations; the ODE part "
              "and that residual JIT-compiled like ours) with the exact Jacobian through the rootfinder (`jac=`); its "
              "function building is not timed, the equilibrium start is given. scipy's rtol is tightened (atol = "
              "rtol/10) until its error ≤ ours. Error: max |x − x_ref| of the rod on the 0.1 ms grid against IDAS at "
              "rtol = atol = 1e-10 (its own error against 1e-12 given per scenario).", ""]
        for name, v in sp.items():
            if not isinstance(v, dict) or "ours" not in v:
                continue
            ref = v.get("reference", {})
            L += [f"**{name}**, window {v['window_s']:g} s (reference: {ref.get('nsteps')} IDAS steps, own error "
                  f"≈ {_e(ref.get('self_error_m'))})", ""]
            rows = []
            for k, d in v.items():
                if not isinstance(d, dict) or "wall" not in d:
                    continue
                ev = (f"{d['integrator_steps']} steps / {d['residual_evals']} res" if k == "ours" else
                      f"{d.get('nfev')} RHS / {d.get('njev')} Jac / {d.get('nlu')} LU")
                rows.append([k, d.get("rhs", "–"), f"rtol {d['rtol']:g}, atol {d['atol']:g}", _e(d["error_m"]),
                             _rng(d['wall']), _s(d["wall"].get("cpu_median")),
                             "1.0×" if k == "ours" else _x(d["time_over_ours"]), ev,
                             d.get("startup_included", "–")])
            L += [_table(["method", "right-hand side given", "tolerance", "error", "wall median [min–max]", "CPU",
                          "time / ours", "evaluations", "start-up included"], rows), ""]
            tun = [f"{k}: " + ", ".join(f"rtol {t['rtol']:g} → {_e(t.get('error_m'))}" for t in d.get("tuning", [])
                                        if "error_m" in t)
                   for k, d in v.items() if isinstance(d, dict) and d.get("tuning")]
            if tun:
                L += ["Tolerance tuning: " + "; ".join(tun) + ".", ""]
    wp = c.get("work_precision", {})
    if isinstance(wp, dict) and "failed" not in wp and wp:
        L += ["### Work against precision", "",
              "Each solver over a range of tolerances (rtol; atol = rtol/10), wall time against the rod error "
              "against the 1e-10 reference: `bench/work_precision.png`.", "", "![work–precision](work_precision.png)",
              ""]
        for name, v in wp.items():
            if not isinstance(v, dict) or "curves" not in v:
                continue
            rows = []
            for label, pts in v["curves"].items():
                for p in pts:
                    if "error_m" in p:
                        rows.append([label, f"{p['rtol']:g}", _e(p["error_m"]), _s(p["wall"]["median"]),
                                     _s(p["wall"].get("cpu_median"))])
                    elif "stopped" in p or "failed" in p:
                        rows.append([label, f"{p.get('rtol') or '–'}", p.get("stopped") or p.get("failed"), "–", "–"])
            L += [f"**{name}**, {v['window_s']:g} s", "", _table(["solver", "rtol", "error", "wall", "CPU"], rows), ""]
    cl = c.get("cli_cold", {})
    if "wall" in cl:
        ph = cl.get("phases_s", {})
        L += ["### `ehsa simulate` from process start", "",
              f"`{cl['command']}`: {_rng(cl['wall'])} wall, CPU {_s(cl['cpu_median_s'])} "
              f"(median of {cl['wall']['n']} fresh processes; threshold {cl['threshold_s']:g} s"
              + (f"; 1-min load average {', '.join(f'{x:.1f}' for x in cl['load_average_1min'])}"
                 if cl.get("load_average_1min") else "") + "). Phases of the same "
              "work in a probe process: " + "; ".join(f"{k} {_s(v)}" for k, v in ph.items()) + "."
              + (f" {cl['note'][:1].upper()}{cl['note'][1:]}." if cl.get("note") else ""), ""]
    cp = c.get("campaign", {})
    if "wall_s" in cp:
        L += ["### Nonlinear frequency campaign", "",
              f"`{cp['command']}`: {_s(cp['wall_s'])} wall, {_s(cp['cpu_children_s'])} CPU in the workers "
              f"(return code {cp['returncode']}; threshold {cp['threshold_s']:g} s). Steady-state criterion: "
              f"{cp.get('steady_state_criterion', '–')}.", ""]
    ca = c.get("campaign_accuracy", {})
    if ca.get("cases"):
        L += [f"Accuracy of the campaign's closed-loop ratio against a tight reference ({len(ca.get('frequencies_hz', []))} "
              "thesis frequencies; |CL/CL_ref − 1| of the complex ratio; CPU of the sine tests in this process; "
              f"reference: {ca.get('reference', 'rtol 1e-8, skip max(10 periods, 0.15 s)')}):", "",
              "| case | variant | CPU [s] | max error | median error | max phase error [°] | worst at [Hz] |",
              "|---|---|---|---|---|---|---|"]
        for cs in ca["cases"]:
            for r in cs["rows"]:
                if "cl_error_max" not in r:
                    L.append(f"| {cs['case']} | {r['variant']} | {_s(r['cpu_s'])} | – | – | – | – |")
                    continue
                L.append(f"| {cs['case']} | {r['variant']} | {_s(r['cpu_s'])} | {r['cl_error_max']:.2e} | "
                         f"{r['cl_error_median']:.2e} | {r['phase_error_max_deg']:.2e} | {r['worst_f_hz']:.4g} |")
        failed = [f"{cs['case']}: {', '.join(f'{f:.3g}' for f in cs['reference_failed_hz'])} Hz"
                  for cs in ca["cases"] if cs.get("reference_failed_hz")]
        L += ["", "The campaign keeps rtol 1e-6 (rtol 1e-5 with continuation chains gave a median error of 1.9e-5 "
              "at −40 °C, 4× worse)." + (" Left out where the reference run failed (IDAS too much work at rtol 1e-8): "
                                  + "; ".join(failed) + "." if failed else ""), ""]
    L += _misses(res)
    return L


def _misses(res) -> list:
    """For each missed issue-14 target: by how much, and where the remaining time goes (data of this run)."""
    c = res["cases"]
    tg = {t["id"]: t for t in res.get("targets", [])}
    out = []
    t = tg.get("rtf14")
    if t and not t["met"]:
        for name, ratio in t["missed_by"].items():
            v = c["scenarios"][name]
            b = v.get("breakdown", {})
            cpu = v["wall"].get("cpu_median") or v["wall"]["median"]
            line = (f"- **{name}: real-time factor {v['rtf']:.2g} (CPU {cpu:.2g}) against ≤ {t['per_scenario'][name]['threshold']:g}, "
                    f"{ratio:.1f}× over.** {v['integrator_steps']} IDAS steps in the 1-s run, "
                    f"{cpu / max(v['integrator_steps'], 1) * 1e6:.1f} µs of CPU a step, everything included (compiled "
                    f"residual and Jacobian, IDAS's BDF bookkeeping and sparse QR solves, "
                    f"{v.get('chunks', '?')} IDAS start(s), the equilibrium)")
            if b:
                line += (f"; of the instrumented run's {_s(b['total_s'])}, IDAS takes {_s(b['integrator_s'])} "
                         f"({100 * b['integrator_s'] / b['total_s']:.0f} %), the equilibrium {_s(b['equilibrium_s'])}")
            out.append(line + ".")
        rg = c.get("ringing", {})
        if "frequency_hz" in rg:
            out.append(f"  The step count is physics at this accuracy: after each crossing of the cage clearance "
                       f"(and each reversal) the rod rings on the oil columns at ≈ {rg['frequency_hz'] / 1e3:.1f} kHz, "
                       f"its position oscillating by ±{rg['x_amplitude_first_third'] * 1e6:.2g} µm in the first ms "
                       f"and ±{rg['x_amplitude_last_third'] * 1e6:.2g} µm in the third (velocity ±"
                       f"{rg['v_amplitude_first_third']:.2g} → ±{rg['v_amplitude_last_third']:.2g} m/s; "
                       f"`bench.speed.ringing`).")
        out += _sine_anatomy(c)
        out.append("  Measured before (issue 14, 1-s sine, CPU medians of 5): max_order 4 +24 % steps, 1.08× the "
                   "time; max_order 2 or 3: more steps; nonlin_conv_coeff 0.2 / 0.5 −2 % / +2 % steps, 1.02× / "
                   "1.16×; suppress_algebraic +27 % steps, 1.67×; the sparse LU instead of QR, calc_ic off: ±2 %; one "
                   "IDAS start instead of twenty −2.5 % steps. What would lower the steps: damping in the "
                   "collar–seat contact or the oil columns (a model change, ehsa_sym, not done here), or a looser "
                   "rod bound for this scenario.")
        sd = c.get("step_density", {})
        if sd.get("fraction_on_stop") is not None:
            out.append(f"  Step density (IDAS restarted every {sd['window_s'] * 1e3:g} ms): jet pipe on its stop "
                       f"{100 * sd['fraction_on_stop']:.0f} % of the time, median "
                       f"{_g(sd.get('steps_per_window_on_stop_median'))} steps a window there, "
                       f"{_g(sd.get('steps_per_window_off_stop_median'))} off it, worst window {sd['steps_per_window_max']}.")
    t = tg.get("vs_scipy_casadi")
    if t and not t["met"]:
        parts = [f"{k} {_x(d['speedup_wall'])} (CPU {_x(d['speedup_cpu'])}) against {d['fastest_scipy']} at rtol "
                 f"{d['scipy_rtol']:g} ({_e(d['scipy_error_m'])}; ours {_e(d['ours_error_m'])})"
                 for k, d in t["per_scenario"].items()]
        out.append(f"- **Against scipy given the same compiled CasADi model: worst {_x(t['value'])} against ≥ 10×.** "
                   + "; ".join(parts) + ". Given the compiled model through buffered calls (≈ 17 µs a right-hand "
                   "side, ≈ 50 µs an exact Jacobian), LSODA needs few evaluations: it switches to non-stiff Adams "
                   "steps in the smooth stretches and reaches ours's error at its loosest tolerance; BDF and "
                   "Radau are 3–30× slower than LSODA. Ours pays the equilibrium (scipy is handed it) and one "
                   "IDAS start per window; the work–precision table shows the gap per tolerance. The "
                   "issue's ≈ 8× / 21× (integrator alone, old tolerances, unbuffered RHS) is of the same order.")
        need = _per_step_needed(c)
        if need:
            out.append("  " + need)
    t = tg.get("cli_cold")
    if t and not t["met"]:
        ph = t.get("phases_s") or {}
        out.append(f"- **`ehsa simulate`: {_s(t['value'])} against ≤ 1.5 s.** Phases: "
                   + "; ".join(f"{k} {_s(v)}" for k, v in ph.items())
                   + ". The dashboard is drawn by a second process started with the command: its chain (python -S, "
                     "numpy and matplotlib imports ≈ 0.5 s CPU, drawing and PNG ≈ 0.25 s) runs beside the command's "
                     "own (imports, simulate(), the 43 output signals, the CSV: ≈ 0.6 s CPU) and is the longer one: "
                     "with a free core for each process the wall time is about that chain, and on this shared "
                     "machine it follows the load average (both processes wait for a core).")
    t = tg.get("campaign")
    if t and not t["met"]:
        cp = c.get("campaign", {})
        n = 40 * (cp.get("cases") or 11)
        bal = ""
        if cp.get("ideal_wall_s"):
            bal = (f" The tests' own wall times sum to {_s(cp['sum_test_wall_s'])}: {_s(cp['ideal_wall_s'])} a "
                   f"worker with perfect balance; {cp.get('points_settled')} of {cp.get('points')} points settled "
                   f"before the fixed criterion's length, {cp.get('periods_simulated')} periods simulated in all; "
                   f"load average {cp['loadavg_1min_before_after'][0]:.1f} → {cp['loadavg_1min_before_after'][1]:.1f} "
                   f"on 2 cores.")
        out.append(f"- **Frequency campaign: {_s(t['value'])} against ≤ 60 s** ({_s(cp.get('cpu_children_s'))} CPU "
                   f"in the workers, ≈ {_s((cp.get('cpu_children_s') or 0) / n)} a sine test)." + bal +
                   " Criterion: " + (cp.get("steady_state_criterion") or "–") + ". The IDAS steps are the cost "
                   "(≈ 4.6–9 k a period at 1–10 Hz: the rod rings at every reversal); the campaign keeps rtol 1e-6 "
                   "(rtol 1e-5 with continuation chains: median error 1.9e-5 at −40 °C, 4× worse), and where the response still changes by "
                   "1e-5…1e-4 a period after the fixed skip (−40 °C, 5–30 Hz) no shorter run is as accurate.")
    if out:
        out = ["### Missed targets: by how much, and where the time goes", ""] + out + [""]
    return out


def _cheapest_at_bound(wp, bound=1e-7):
    """For each solver of a work–precision case: its cheapest (CPU) tolerance with a rod error ≤ bound."""
    out = {}
    for label, pts in wp.get("curves", {}).items():
        ok = [p for p in pts if "error_m" in p and p["error_m"] <= bound]
        if ok:
            best = min(ok, key=lambda p: p["wall"].get("cpu_median") or p["wall"]["median"])
            out[label] = best
    return out


def _sine_anatomy(c) -> list:
    """Why the 50 Hz sine takes its steps and what a step costs: the lines of the ``ringing`` diagnostics."""
    rg = c.get("ringing", {})
    sc = c.get("scenarios", {}).get("sine", {})
    out = []
    an = rg.get("step_anatomy", {})
    if an.get("status") == "ok":
        n = an["steps_counted"]
        oc = an["order_counts"]
        near = sum(b["steps"] for b in an["by_time_since_crossing"] if (b["to_ms"] or 1e9) <= 2.0)
        far = [b for b in an["by_time_since_crossing"] if b["to_ms"] is None][0]
        lim = an["limiting_state"][0]
        out.append(
            f"  Where the steps are (IDAS monitored step by step: the system's SUNDIALS IDAS in one-step mode on the "
            f"same generated DAE, tolerances and step limit, {an['totals']['nsteps']} steps in 1 s against ours "
            f"{sc.get('integrator_steps', '?')}; statistics from t = {an['statistics_from_s']:g} s): "
            f"{an['steps_per_s']:.0f} steps a second, of orders 1–5 "
            + " / ".join(f"{100 * oc[str(k)] / n:.0f}" if str(k) in oc else f"{100 * oc[k] / n:.0f}" for k in range(1, 6))
            + f" %, median step {an['median_step_us']:.1f} µs = {an['steps_per_ringing_period_at_median_step']:.0f} "
            f"steps a {an['ringing_hz_assumed'] / 1e3:.1f}-kHz period; {an['clearance_crossings_per_s']:.0f} clearance "
            f"crossings and {an['velocity_sign_changes_per_s']:.0f} rod-velocity sign changes a second; "
            f"{100 * near / n:.0f} % of the steps lie within 2 ms of a crossing, {100 * far['steps'] / n:.0f} % more "
            f"than 5 ms after one (median step there {far['median_step_us']:.1f} µs; "
            + (f"{100 * an['of_those_within_2ms_after_a_reversal'] / max(an['steps_over_5ms_after_a_crossing'], 1):.0f} "
               f"% of them within 2 ms after one of the {an['reversals_per_s']:.0f} rod reversals a second: the "
               f"reversals ring too" if "reversals_per_s" in an else "the reversals") + "). "
            f"The state whose local error limits the step is the rod velocity `{lim['state']}` in "
            f"{100 * lim['steps'] / n:.0f} % of the steps ({100 * lim['median_share_of_error_norm']:.0f} % of the "
            f"error norm): its weight is rtol·|v| + atol_v, so the ringing velocity is followed to ≈ 1e-4 of the "
            f"rod speed; the order is high (4–5 in {100 * (oc.get('4', oc.get(4, 0)) + oc.get('5', oc.get(5, 0))) / n:.0f} "
            f"% of the steps, ≈ {an['steps_per_ringing_period_at_median_step']:.0f} steps a ringing period): the "
            f"steps are set by the local error of a resolved oscillation, not by BDF's stability sector (a stability "
            f"limit would show as drops to the A-stable orders 1–2 and longer steps).")
    elif an.get("status"):
        out.append(f"  Step-by-step IDAS monitor: {an['status']}.")
    st = rg.get("state_tolerances", {})
    if st.get("rows"):
        base = st["rows"][0]
        parts = []
        for r in st["rows"][1:]:
            ds = 100 * (r["sine"]["nsteps"] / base["sine"]["nsteps"] - 1)
            parts.append(f"{r['variant']}: sine {ds:+.0f} % steps, rod error step / trapezoid / sine "
                         f"{r['step']['error_m'] * 1e9:.0f} / {r['trapezoid']['error_m'] * 1e9:.0f} / "
                         f"{r['sine']['error_m'] * 1e9:.0f} nm, stiction hold {r['stiction_hold']['error_m'] * 1e6:.2g} µm off")
        out.append(f"  Per-state tolerances (atol of a state = atol × factor; bound 0.1 µm on every scenario and on "
                   f"the SCAS-off stiction hold; default: sine {base['sine']['nsteps']} steps, "
                   f"{base['sine']['error_m'] * 1e9:.0f} nm, hold {base['stiction_hold']['error_m'] * 1e9:.0f} nm): "
                   + "; ".join(parts) + ". The velocity tolerance is what the stiction hold needs (any "
                   "looser one lets a held rod creep by µm), and the pressures carry the rod's force: no per-state "
                   "choice keeps every bound and saves steps.")
    sw = rg.get("smoothing_widths", {})
    if sw.get("rows"):
        n0 = sw["nsteps_default"]
        dn = [abs(r["nsteps"] / n0 - 1) for r in sw["rows"]]
        worst = max(sw["rows"], key=lambda r: r["rod_change_m"])
        out.append(f"  Smoothing widths halved and doubled ({', '.join(sorted({r['width'] for r in sw['rows']}))}): the "
                   f"steps change by at most {100 * max(dn):.0f} %, so no width sets the step count; the rod "
                   f"trajectory (at rtol {sw['tight_tol']:g}) changes by up to {worst['rod_change_m'] * 1e6:.2g} µm "
                   f"({worst['width']} ×{worst['factor']:g}) — "
                   + ", ".join(f"{r['width']} ×{r['factor']:g} {r['rod_change_m'] * 1e9:.3g} nm" for r in sw["rows"])
                   + ": where a width moves the rod by more than the 0.1 µm bound the answer depends on it (a model "
                     "question for ehsa_sym, reported, not changed here).")
    wp = c.get("work_precision", {}).get("sine", {})
    best = _cheapest_at_bound(wp)
    if best:
        win = wp.get("window_s", 0.2)
        items = sorted(best.items(), key=lambda kv: kv[1]["wall"].get("cpu_median") or kv[1]["wall"]["median"])
        out.append(f"  Cheapest run within the 0.1 µm bound over every tolerance and method measured (work–precision, "
                   f"sine, {win:g}-s window, CPU): "
                   + "; ".join(f"{k} at rtol {p['rtol']:g}: {_s(p['wall'].get('cpu_median') or p['wall']['median'])} "
                               f"({_e(p['error_m'])})" for k, p in items)
                   + f" — the best is {_s((items[0][1]['wall'].get('cpu_median') or items[0][1]['wall']['median']) / win)} "
                     f"per simulated second against the ≤ 0.1 s target.")
    pc = rg.get("per_step_cost", {})
    if pc.get("status") == "ok":
        floor = pc["functions_us_per_step"]
        rows = st.get("rows", [])
        bounds = lambda r: all(r[k]["error_m"] <= 1e-7 for k in ("step", "trapezoid", "sine"))
        kept = [r["sine"]["nsteps"] for r in rows if bounds(r) and r["stiction_hold"]["error_m"] <= 1e-7]
        fewest_all = min(kept + [sc.get("integrator_steps") or 10 ** 9])
        fewest_no_hold = min([r["sine"]["nsteps"] for r in rows if bounds(r)] + [fewest_all])
        share = 100 * pc["rest_us_per_step"] / pc["us_per_step"]
        tail = []
        for label, n_st in (("with every bound kept, the stiction hold included", fewest_all),
                            ("the stiction hold set aside", fewest_no_hold)):
            cpu_floor = n_st * floor * 1e-6
            verdict = ("above the ≤ 0.1 s target" if cpu_floor > 0.1 else
                       "just within the target, but only if IDAS, its solves and CasADi's wrapper "
                       f"(today {share:.0f} % of a step) cost nothing")
            tail.append(f"{label}: {n_st} steps × {floor:.2f} µs = {cpu_floor:.3f} s of CPU a simulated second, "
                        f"{verdict}")
        out.append(f"  The per-step floor: {pc['us_per_step']:.1f} µs of CPU a step (median of 5 warm 1-s runs); the "
                   f"compiled residual takes {pc['residual_us']:.2f} µs ({pc['residual_operations']} operations, "
                   f"parameter terms hoisted) × {pc['residuals_per_step']:.2f} a step and the exact Jacobian "
                   f"{pc['jacobian_us']:.2f} µs × {pc['jacobians_per_step']:.3f} a step (timed alone in a C loop): "
                   f"{floor:.2f} µs ({100 * floor / pc['us_per_step']:.0f} %); the other "
                   f"{pc['rest_us_per_step']:.1f} µs are IDAS's BDF bookkeeping, its sparse QR solves and CasADi's "
                   f"wrapper around every call (a perf profile of 8 warm 1-s sine runs, issue 14, whole process: compiled "
                   f"functions with libm 37 %, CasADi's clock readings for its per-call timing statistics 15 %, IDAS "
                   f"13 %, QR 11 %, CasADi's call wrapper and locks 12 %, Python and start-up 8 %; CasADi times every "
                   f"residual and Jacobian call and offers no option to stop it). The fewest steps measured for a 1-s "
                   f"sine at the functions' cost alone — " + "; ".join(tail) + ". Cheaper steps alone cannot reach "
                   f"≤ 0.1 while the ringing is resolved to the bound.")
    dr = rg.get("c_driver", {})
    if dr.get("status") == "ok" and pc.get("status") == "ok":
        out.append("  " + _driver_sentence(dr, pc))
    return out


def _driver_sentence(dr, pc) -> str:
    """The C-driver diagnostic (``bench.idas_monitor.driver_cost``) as one sentence of the sine bullet."""
    k, d = dr["klu"], dr["dense"]
    ok = lambda v: isinstance(v, dict) and "us_per_step" in v
    floor = pc["functions_us_per_step"]
    parts = []
    for label, v in (("KLU sparse LU", k), ("dense LU", d)):
        if ok(v):
            parts.append(f"{label} {v['us_per_step']:.1f} µs a step ({v['nsteps']} steps, {_s(v['cpu_s'])} CPU; "
                         f"IDAS and its linear solver {v['us_per_step'] - floor:.1f} µs of it)")
    if not parts:
        return "Without CasADi's wrapper: the C driver failed (" + str(k.get("status")) + ")."
    return (f"Without CasADi's wrapper (the same hoisted DAE as generated C in a plain C driver of the system's "
            f"SUNDIALS IDAS, `bench/idas_driver.c`, normal mode, best CPU of {dr['reps']}, 1-s sine): "
            + "; ".join(parts) + f" — against {pc['us_per_step']:.1f} µs a step through CasADi's IDAS. A driver of our own "
            f"over the system's SUNDIALS is no faster than CasADi's integrator, wrapper and timing statistics "
            f"included: IDAS's own work a step (BDF bookkeeping and vector operations on 21 unknowns, Newton "
            f"iterations, linear solves) costs more than the compiled functions themselves.")


def _per_step_needed(c) -> str:
    """What a step would have to cost for ≥ 10× over the fastest scipy run at equal accuracy (the sine)."""
    sc = c.get("speed_compare", {}).get("sine", {})
    ours = sc.get("ours", {})
    rivals = [(k, v) for k, v in sc.items() if k.startswith("scipy_") and k.endswith("_casadi")
              and isinstance(v, dict) and v.get("equal_or_better_accuracy") and v.get("wall")]
    if not (rivals and ours.get("integrator_steps") and ours.get("wall")):
        return ""
    name, best = min(rivals, key=lambda kv: kv[1]["wall"].get("cpu_median") or kv[1]["wall"]["median"])
    t_sc = best["wall"].get("cpu_median") or best["wall"]["median"]
    t_ours = ours["wall"].get("cpu_median") or ours["wall"]["median"]
    n = ours["integrator_steps"]
    need = t_sc / 10 / n * 1e6
    pc = c.get("ringing", {}).get("per_step_cost", {})
    dr = c.get("ringing", {}).get("c_driver", {})
    floor = ""
    if pc.get("status") == "ok":
        floor = f"; the compiled functions alone take {pc['functions_us_per_step']:.2f} µs a step"
        k = dr.get("klu") if dr.get("status") == "ok" else None
        if isinstance(k, dict) and "us_per_step" in k:
            floor += (f", IDAS's own work {k['us_per_step'] - pc['functions_us_per_step']:.1f} µs more (C driver, "
                      f"KLU)")
        # the perf profile quoted in the sine bullet: CasADi's call wrapper and locks 12 %, its clock readings 15 %
        floor += (f"; CasADi's IDAS step less its wrapper and clock readings (27 % of a step in the perf profile) "
                  f"would still cost ≈ {0.73 * pc['us_per_step']:.1f} µs")
    return (f"For ≥ 10× on the sine ({sc.get('window_s', 0.2):g}-s window) at ours's {n} steps, a step would have to "
            f"cost ≤ {need:.1f} µs of CPU everything included ({name}: {_s(t_sc)} CPU; ours {_s(t_ours)}, "
            f"{t_ours / n * 1e6:.1f} µs a step){floor}: below what one IDAS step costs with no wrapper at all. "
            f"Fewer steps would need a looser rod bound or damping the model does not have (see the sine bullet).")


def where_time_goes(res) -> list:
    """Data-driven explanations (one bullet each)."""
    c = res["cases"]
    out = []
    sc = c.get("scenarios", {})
    for name, v in sc.items():
        b = v.get("breakdown") if isinstance(v, dict) else None
        if not b:
            continue
        tot = b["total_s"]
        out.append(
            f"**{name}, simulate() defaults ({v.get('dt_out_s', 0) * 1e6:.0f} µs output grid):** {_s(tot)} in the instrumented run — "
            f"equilibrium {_s(b['equilibrium_s'])} ({100 * b['equilibrium_s'] / tot:.0f} %), IDAS "
            f"{_s(b['integrator_s'])} in {b['integrator_calls']} chunk calls ({100 * b['integrator_s'] / tot:.0f} %; "
            + (f"of which residual evaluations {_s(b['t_wall_daeF'])} for {b['n_call_daeF']} calls and Jacobians "
               f"{_s(b['t_wall_jacF'])}" if b.get("n_call_daeF") else "through the buffered interface")
            + f"), output signals {_s(b['signals_s'])} "
            f"({100 * b['signals_s'] / tot:.0f} %; computed on demand, none requested here), the rest "
            f"(input grid, bookkeeping, checks) {_s(b['other_s'])} "
            f"({100 * b['other_s'] / tot:.0f} %). With a 1 ms output grid the same run takes "
            f"{_s(v['wall_dt_out_1ms']['median'])} (RTF {v['rtf_dt_out_1ms']:.2g}).")
    sw = c.get("tolerance_sweep", {})
    if sw.get("rows"):
        parts = [f"rtol {r['rtol']:g}: {r['nsteps']} steps, {_s(r['wall']['median'])}, error {_e(r['error_m'])}"
                 for r in sw["rows"]]
        out.append(f"**Tolerances ({sw['scenario']}, {sw['t_end_s']:g} s):** " + "; ".join(parts) + ". The default rtol 1e-4 / "
                   "atol 1e-5 on the O(1)-scaled states keeps the rod within 0.05 µm of the 1e-10 reference "
                   "(tests/integration/test_accuracy_reference.py holds it to 0.1 µm); the step count, not the "
                   "cost per step, sets the time.")
    sm = c.get("smoothing_sensitivity", {})
    if sm.get("rows"):
        base = sm["rows"][0]["nsteps"]
        parts = [f"{r['variant']}: {r['nsteps']} steps ({r['nsteps'] / base:.2f}×)" for r in sm["rows"][1:]]
        out.append(f"**Smoothing widths and contacts ({sm['scenario']}, {sm['t_end_s']:g} s, default {base} steps):** "
                   + "; ".join(parts) + ".")
    js = c.get("jit_sensitivity", {})
    if js.get("variants"):
        v, j = js["variants"]["sx_vm"], js["variants"]["jit_O1"]
        out.append(f"**Cost per step ({js['scenario']}, {js['t_end_s']:g} s, IDAS alone):** SX virtual machine "
                   f"{_s(v['wall']['median'])} for {v['nsteps']} steps "
                   f"({v['wall']['median'] / v['nsteps'] * 1e6:.1f} µs/step, residuals {_s(v['t_wall_daeF'])}, "
                   f"Jacobians {_s(v['t_wall_jacF'])}); the same DAE JIT-compiled by gcc -O1 "
                   f"{_s(j['wall']['median'])} ({js['speedup_jit']:.2f}×, compile {_s(j['first_call_incl_build_s'])} "
                   f"once; simulate() itself now runs a -O2 compiled integrator from the on-disk cache). The rest of a step is IDAS itself (BDF bookkeeping, the sparse LU of the 22×22 "
                   f"iteration matrix).")
    pr = c.get("profile", {})
    if pr.get("top_by_tottime"):
        top = pr["top_by_tottime"][:4]
        out.append(f"**cProfile of a warm 1-s {pr['scenario']} simulate() ({_s(pr['wall_s'])}):** "
                   + "; ".join(f"`{r['function']}` {_s(r['tottime_s'])} self ({r['ncalls']} calls)" for r in top)
                   + ". No Python runs inside the integrator (no callback): the time is in CasADi's C++ "
                     "(IDAS and the SX virtual machine) and in the output post-processing.")
    fx = c.get("fixed_step", {})
    for name, v in list(fx.items())[:1]:
        o, ie = v.get("ode14x_1us"), v.get("ie_1us")
        if o and ie:
            out.append(f"**Fixed step:** one implicit-Euler step (2 Newton iterations, exact Jacobian, SX "
                       f"symbolic solve, {ie['instructions_per_step']} instructions) costs "
                       f"{ie['per_step_us']:.0f} µs, an ode14x step (10 sub-steps, {o['instructions_per_step']} "
                       f"instructions) {o['per_step_us']:.0f} µs: at 1 µs that is "
                       f"{_s(ie['wall_per_simulated_s'])} and {_s(o['wall_per_simulated_s'])} per simulated "
                       f"second, whatever happens in the model.")
    mt = c.get("methods", {})
    ov = []
    for name, v in mt.items():
        if isinstance(v, dict) and "wall" in v.get("ours", {}) and "wall" in v.get("ours_core", {}):
            ov.append(f"{name} ({v['window_s']:g} s): simulate() {_s(v['ours']['wall']['median'])}, IDAS alone "
                      f"{_s(v['ours_core']['wall']['median'])}")
    if ov:
        out.append("**simulate() against the bare integrator (0.1 ms output):** " + "; ".join(ov) + ". The "
                   "difference is the equilibrium, the chunking (10 000 output points a chunk: one IDAS start for "
                   "these windows) and reading the rod position; signals are computed only on demand.")
    for name, v in mt.items():
        b = v.get("scipy_bdf", {}) if isinstance(v, dict) else {}
        if "n_rhs" in b and "wall" in b:
            out.append(f"**scipy BDF ({name}, {v['window_s']:g} s):** {b['n_rhs']} RHS calls "
                       f"({b['nfev']} by the integrator + finite-difference Jacobians, {b['njev']} of them), "
                       f"{b['newton_iterations']} scalar Newton iterations for the algebraic flows: "
                       f"{b['wall']['median'] / max(b['n_rhs'], 1) * 1e6:.0f} µs per RHS call in Python.")
            break
    return out


def write_markdown(res, path):
    from analysis.io import atomic_write_text
    atomic_write_text(path, render(res))


def render(res) -> str:
    c = res["cases"]
    m = res["machine"]
    L = [f"# EHSA benchmarks", "",
         f"`{res['command']}` — mode **{res['mode']}**, {m['date_utc']}, total {_s(res.get('total_wall_s'))}, "
         f"commit {m.get('git_commit')}.", "",
         f"Machine: {_machine_line(m)}; {m['platform']}. Load average at start {res.get('loadavg_start')}, "
         f"at end {res.get('loadavg_end')} (other processes share this 2-core machine: absolute times carry "
         f"that noise, the interleaved ratios much less; CPU times are given where it matters).", "",
         "Conventions: " + "; ".join(f"*{k}*: {v}" for k, v in res.get("conventions", {}).items()) + ".", ""]
    for mg in res.get("merged", []):
        L += [f"Cases {', '.join(mg['cases'])} re-run and merged on {mg['date_utc']} (commit {mg['git_commit']}, "
              f"load {mg.get('loadavg')}).", ""]

    # targets
    tg = res.get("targets", [])
    if tg:
        L += ["## Targets", ""]
        rows = []
        for t in tg:
            aim = f", aim {t['aim']:g}: {'met' if t.get('aim_met') else 'not met'}" if "aim" in t else ""
            rows.append([t["target"], f"{t['value']:.3g} {t['unit']}", f"{t['threshold']:g}{aim}",
                         "**met**" if t["met"] else "**not met**"])
        L += [_table(["target", "value", "threshold", "status"], rows), ""]
        for t in tg:
            if t.get("per_scenario"):
                parts = []
                for k, d in t["per_scenario"].items():
                    if t["id"] == "vs_scipy_bdf":
                        parts.append(f"{k} {_x(d['speedup_wall'])} (CPU {_x(d['speedup_cpu'])}, IDAS core "
                                     f"{_x(d['speedup_core_wall'])})")
                    elif t["id"] == "vs_fixed_step":
                        parts.append(f"{k} {_x(d['speedup'])} (vs implicit Euler 1 µs "
                                     f"{_x(d['speedup_vs_implicit_euler'])})")
                    elif t["id"] == "rtf14":
                        parts.append(f"{k} {d['rtf']:.2g} (CPU {_g(d['rtf_cpu'], '{:.2g}')}; threshold "
                                     f"{d['threshold']:g})")
                    elif t["id"] == "vs_scipy_casadi":
                        parts.append(f"{k} {_x(d['speedup_wall'])} vs {d['fastest_scipy']} (CPU "
                                     f"{_x(d['speedup_cpu'])}; scipy rtol {d['scipy_rtol']:g}: {_e(d['scipy_error_m'])}, "
                                     f"ours {_e(d['ours_error_m'])}; {d['window_s']:g} s window)")
                    elif t["id"] == "rtf":
                        parts.append(f"{k} {d['rtf']:.2g} (CPU {_g(d['rtf_cpu'], '{:.2g}')}; 1 ms output grid "
                                     f"{d['rtf_dt_out_1ms']:.2g})")
                L.append(f"- {t['id']}: " + "; ".join(parts))
            if t["id"] == "linearisation_bode":
                L.append(f"- linearisation_bode: cold (first call, caches empty) {_s(t['cold_s'])}")
        if res.get("mode") == "quick":
            L.append("- --quick compares the integrators on short windows (tens of ms: mostly the transient), "
                     "where simulate()'s per-output-point cost weighs little; the full run's 1-s windows are "
                     "the reference figures for the ratios.")
        L.append("")
    L += speed_section(res)

    # scenarios
    sc = c.get("scenarios", {})
    if sc and "failed" not in sc:
        L += [f"## The three 1-s thesis scenarios (`simulate()` defaults: rtol {S_DEFAULTS[0]:g}, atol {S_DEFAULTS[1]:g}, "
              "0.1 ms output grid)", ""]
        rows = []
        for name, v in sc.items():
            rows.append([name, _rng(v["wall"]), _s(v["wall"].get("cpu_median")), f"{v['rtf']:.3g}",
                         f"{v['rtf_dt_out_1ms']:.3g}", v["integrator_steps"], v["residual_evals"],
                         v["jacobian_evals"], _e(v.get("error_vs_reference_m")), _mib(v["wall"].get("rss_peak_mib")),
                         _mib(v.get("python_heap_peak_mib"))])
        L += [_table(["scenario", "wall median [min–max]", "CPU", "RTF", "RTF, 1 ms grid", "IDAS steps",
                      "residual evals", "Jacobian evals", "error vs reference", "RSS peak rise", "Python heap peak"],
                     rows), ""]
        rows = []
        for name, v in sc.items():
            b = v["breakdown"]
            rows.append([name, _s(b["total_s"]), _s(b["equilibrium_s"]), _s(b["integrator_s"]), _s(b["t_wall_daeF"]),
                         _s(b["t_wall_jacF"]), _s(b["signals_s"]), _s(b["other_s"])])
        L += ["Phases of one instrumented run:", "",
              _table(["scenario", "total", "equilibrium", "IDAS calls", "…residuals", "…Jacobians",
                      "signals (on demand: none read)", "rest: inputs, bookkeeping, checks"], rows), ""]

    # methods
    mt = c.get("methods", {})
    if mt and "failed" not in mt:
        L += ["## The same model by other integrators (side by side, equal or better accuracy)", "",
              "Ours = `simulate()` started from the equilibrium (output 0.1 ms); IDAS core = the integrator "
              "alone over the window (states only); scipy = `solve_ivp` on `bench/numpy_model.py` (plain "
              "Python/`math`, the algebraic flows solved by scalar Newton in every RHS call, finite-difference "
              "Jacobian, same scaled states), its rtol tightened (atol = rtol/10) until its error ≤ ours. "
              "Every method here runs the model with the thesis's bridge receivers and the static tanh friction "
              "(`bench.numpy_model.NUMPY_OPTIONS`: the plain-Python twin implements only those); the scenario "
              "table above is the default model.", ""]
        for name, v in mt.items():
            if "failed" in v:
                L += [f"**{name}**: failed — {v['failed']}", ""]
                continue
            ow = v["ours"]["wall"]["median"]
            rows = []
            for k, lab in (("ours", "ours (simulate)"), ("ours_core", "IDAS core"), ("scipy_bdf", "scipy BDF"),
                           ("scipy_lsoda", "scipy LSODA")):
                d = v.get(k)
                if not d or "wall" not in d:
                    continue
                evals = (f"{d.get('residual_evals')} res / {d.get('jacobian_evals')} Jac" if k.startswith("ours")
                         else f"{d.get('n_rhs')} RHS / {d.get('njev')} FD-Jac / {d.get('nlu')} LU")
                rows.append([lab, f"rtol {d['rtol']:g}, atol {d['atol']:g}", _e(d["error_m"]), _rng(d["wall"]),
                             _s(d["wall"].get("cpu_median")), _x(d["wall"]["median"] / ow), evals,
                             _mib(d["wall"].get("rss_peak_mib"))])
            ref = v["reference"]
            L += [f"**{name}**, window {v['window_s']:g} s (reference: {ref['nsteps']} IDAS steps, own error "
                  f"≈ {_e(ref.get('self_error_m'))})", "",
                  _table(["method", "tolerance", "error", "wall median [min–max]", "CPU", "time / ours",
                          "evaluations", "RSS peak rise"], rows), ""]
            tun = []
            for k in ("scipy_bdf", "scipy_lsoda"):
                d = v.get(k, {})
                if d.get("tuning"):
                    tun.append(f"{k}: " + ", ".join(
                        f"rtol {t['rtol']:g} → {_e(t.get('error_m'))}" for t in d["tuning"]))
            if tun:
                L += ["Tolerance tuning: " + "; ".join(tun) + ".", ""]

    # fixed step
    fx = c.get("fixed_step", {})
    if fx and "failed" not in fx:
        L += ["## The thesis's method: fixed-step implicit integration at 1 µs", "",
              "`bench/fixed_step.py`: implicit Euler (2 Newton iterations, exact AD Jacobian, index-1 DAE solved "
              "as a whole) and an emulation of Simulink's ode14x with its defaults (extrapolation order 4 on "
              "implicit Euler, sub-steps 1/2/3/4, one Newton iteration each, Jacobian once per step), both "
              "compiled into one CasADi SX graph per step and chained with `mapaccum` (no Python in the loop). "
              "Run over the window, scaled to 1 s; ours tightened until its error over the window is ≤ the "
              "fixed-step error (plus the reference's own error, below which the comparison cannot resolve a "
              "difference), then timed on the whole 1-s scenario (0.1 ms output). Per-step times are "
              "wall (CPU).", ""]
        rows = []
        for name, v in fx.items():
            if "failed" in v:
                rows.append([name, "failed", v["failed"][:80]] + [""] * 7)
                continue
            for k in ("ie_1us", "ode14x_1us"):
                d = v.get(k)
                if not d:
                    continue
                om = d["ours_matched"]
                rows.append([name, k.replace("_1us", ""),
                             f"{v.get('window_start_s', 0) * 1e3:g}–{(v.get('window_start_s', 0) + v['window_s']) * 1e3:g} ms",
                             f"{d['per_step_us']:.0f} µs (CPU {d.get('per_step_cpu_us', 0):.0f})",
                             _s(d["wall_per_simulated_s"]), _e(d["error_m"]), f"{om['rtol']:g}",
                             _e(om["error_window_m"]), _rng(om["wall_1s"]), _x(d["speedup_ours"])])
        L += [_table(["scenario", "scheme", "window", "per step", "per simulated second", "error (window)",
                      "ours rtol", "ours error (window)", "ours, 1 s", "speed-up"], rows), ""]

    # build
    b = c.get("build", {})
    if "times" in b:
        rows = [[k.replace("_", " "), _rng(v), b["notes"].get(k, "")] for k, v in b["times"].items()]
        ms = b["model_size"]
        L += ["## Build time versus solve time", "",
              f"Model: {ms['states']} states, {ms['algebraic']} algebraic, {ms['inputs']} inputs, "
              f"{ms['parameters']} parameters, {ms['signals']} signals; residual {ms['residual_instructions']} SX "
              f"instructions, signals {ms['signal_instructions']}. Build total (model + integrator + signal map + "
              f"equilibrium solvers): {_s(b['build_total_s'])}.", "",
              _table(["phase", "median [min–max]", "what"], rows), ""]

    lb = c.get("linearisation", {})
    if "warm" in lb:
        ph = lb["warm_phases"]
        L += ["## Linearisation + 1000-point Bode", "",
              f"API: {lb['api']} ({lb['states']} states). Warm {_rng(lb['warm'])} = operating point "
              f"{_s(ph['operating_point']['median'])} + linearise {_s(ph['linearise']['median'])} + Bode "
              f"{_s(ph['bode_1000']['median'])}; cold {_rng(lb['cold'])} ({lb['cold_note']}); "
              f"`import control` {_s(lb['import_control_s'])} once per process (in a fresh interpreter; "
              f"part of the first call of a CLI run, not of the cold figure above); `margins.analyse` (margins, "
              f"bandwidth, peaks on a dense grid) {_rng(lb['margins_analyse'])}.", ""]
    elif lb:
        L += ["## Linearisation + 1000-point Bode", "", f"failed: {lb.get('failed')}", ""]

    fr = c.get("frequency_campaign", {})
    if fr.get("pool_check") and "startup_overhead_s" not in fr["pool_check"]:      # results from an older run
        pc = fr["pool_check"]
        pc["startup_overhead_s"] = max(0.0, pc["workers_2_s"] - pc["workers_1_s"] / 2)
        fr["extrapolated_2_workers_s"] = fr["extrapolated_serial_s"] / 2 + pc["startup_overhead_s"]
        fr["note"] = ("2 workers: half the serial time plus the pool start-up measured by the pool check (time "
                      "with 2 workers − half the time with 1); cache disabled (every point computed)")
    if "measured" in fr:
        rows = [[f"{r['f_hz']:.3g}", f"{r['amplitude_v']:g} V", f"{r['temperature_c']:g} °C", _s(r["t_sim_s"]),
                 _s(r["wall_s"]), f"{r['rtf']:.2g}", "ok" if r["ok"] else "failed"] for r in fr["measured"]]
        cp = fr["campaign"]
        L += ["## Nonlinear frequency-response campaign", "",
              f"API: {fr['api']}. Measured points:", "",
              _table(["f [Hz]", "amplitude", "temperature", "simulated", "wall", "RTF", ""], rows), "",
              f"Extrapolation: {_s(fr['per_case_40_freqs_s'])} per case over the 40 frequencies (base "
              f"{fr['base_case']['amplitude_v']:g} V, {fr['base_case']['temperature_c']:g} °C"
              + ("; other cases relative to it: " + ", ".join(f"{k} {v:.2f}×" for k, v in fr["case_ratios"].items())
                 + f", mean factor {fr['mean_case_factor']:.2f}" if fr.get("case_ratios") else "")
              + f"); thesis campaign {cp['frequencies']} frequencies × amplitudes "
              f"{cp['amplitudes_v']} V × temperatures {cp['temperatures_c']} °C = {cp['points']} sine tests: "
              f"**{_s(fr['extrapolated_serial_s'])} on one core, ≈ {_s(fr['extrapolated_2_workers_s'])} with "
              f"`run_campaign(workers=2)`**; the thesis's own one-factor-at-a-time design "
              f"({fr['thesis_design_cases']} cases) ≈ {_s(fr['extrapolated_thesis_design_serial_s'])} on one core. "
              f"Simulated time per case: {_s(fr['simulated_time_per_case_s'])}. {fr['note']}."
              + (f" Pool check: `run_campaign` on {fr['pool_check']['points']} points took "
                 f"{_s(fr['pool_check']['workers_1_s'])} with 1 worker and {_s(fr['pool_check']['workers_2_s'])} "
                 f"with 2 ({fr['pool_check']['speedup']:.2f}×)." if fr.get("pool_check") else ""), ""]

    ip = c.get("ipopt_sizing", {})
    if ip:
        L += ["## Ipopt sizing", ""]
        if ip.get("status") == "measured":
            L += [f"API: `{ip['api']}`: build {_rng(ip['build'])}, solve {_rng(ip['solve'])} (Ipopt alone "
                  f"{_s(ip['ipopt_s'])}), {ip['iterations']} iterations, {ip['return_status']}. {ip['note']}.", ""]
        else:
            L += [f"{ip.get('status')}: {ip.get('detail', '')}", ""]

    wt = where_time_goes(res)
    if wt:
        L += ["## Where the time goes", ""] + [f"- {w}" for w in wt] + [""]
        L += model_findings(res) + [""]

    sw = c.get("tolerance_sweep", {})
    if sw.get("rows"):
        rows = [[f"{r['rtol']:g}", f"{r['atol']:g}", r["nsteps"], _rng(r["wall"]), _e(r["error_m"])] for r in sw["rows"]]
        L += [f"### Tolerance sweep ({sw['scenario']}, 1 s, 0.1 ms output)", "",
              _table(["rtol", "atol", "IDAS steps", "wall", "error"], rows), ""]
    sm = c.get("smoothing_sensitivity", {})
    if sm.get("rows"):
        rows = [[r["variant"], r["values"] or "", r["nsteps"], r["residual_evals"], _s(r["wall_s"])] for r in sm["rows"]]
        L += [f"### Sensitivity of the step count to smoothing widths and contacts ({sm['scenario']}, "
              f"{sm['t_end_s']:g} s; diagnosis only, the model defaults are unchanged)", "",
              _table(["variant", "parameter", "IDAS steps", "residual evals", "wall"], rows), ""]
    pr = c.get("profile", {})
    if pr.get("top_by_tottime"):
        rows = [[f"`{r['function']}`", r["ncalls"], _s(r["tottime_s"]), _s(r["cumtime_s"])] for r in pr["top_by_tottime"]]
        L += [f"### cProfile, warm 1-s {pr['scenario']} simulate() ({_s(pr['wall_s'])})", "",
              _table(["function", "calls", "self", "cumulative"], rows), ""]

    # memory summary
    mem = []
    for name, v in sc.items() if isinstance(sc, dict) else []:
        if isinstance(v, dict) and "wall" in v:
            mem.append([f"simulate {name} 1 s", _mib(v["wall"].get("rss_peak_mib")), _mib(v.get("python_heap_peak_mib"))])
    for name, v in mt.items() if isinstance(mt, dict) else []:
        for k in ("ours", "ours_core", "scipy_bdf", "scipy_lsoda"):
            d = v.get(k, {}) if isinstance(v, dict) else {}
            if "wall" in d:
                mem.append([f"{k} {name} {v['window_s']:g} s", _mib(d["wall"].get("rss_peak_mib")),
                            _mib(d.get("python_heap_peak_mib"))])
    for name, v in fx.items() if isinstance(fx, dict) else []:
        for k in ("ie_1us", "ode14x_1us"):
            d = v.get(k, {}) if isinstance(v, dict) else {}
            if "wall_window" in d:
                mem.append([f"{k} {name} {v['window_s'] * 1e3:g} ms", _mib(d["wall_window"].get("rss_peak_mib")),
                            _mib(d.get("python_heap_peak_mib"))])
    if "times" in b:
        for k, v in b["times"].items():
            mem.append([k.replace("_", " "), _mib(v.get("rss_peak_mib")), "–"])
    if "warm" in lb:
        mem.append(["linearisation + Bode (warm)", _mib(lb["warm"].get("rss_peak_mib")), "–"])
    if mem:
        L += ["## Peak memory", "",
              "RSS peak rise: growth of the kernel's high-water mark during the run (all allocations, CasADi/"
              "SUNDIALS included; memory already held by the allocator is not counted again). Python heap: "
              "tracemalloc peak of a separate run (not run for scipy: tracemalloc slows its pure-Python RHS "
              "≈ 17×).", "",
              _table(["case", "RSS peak rise", "Python heap peak"], mem), ""]

    L += ["## README section", "", "Paste into README.md:", "", "```markdown", readme_section(res).rstrip(), "```", ""]
    return "\n".join(L)


def _density(d) -> str:
    if not d or d.get("fraction_on_stop") is None:
        return ""
    on, off = d.get("steps_per_window_on_stop_median"), d.get("steps_per_window_off_stop_median")
    txt = (f"Measured ({d['scenario']}, 0.5 ms windows): the jet pipe is on its stop {100 * d['fraction_on_stop']:.0f} % "
           f"of the time, where IDAS takes a median {_g(on, '{:.0f}')} steps per 0.5 ms (≈ "
           f"{_g(d.get('mean_step_on_stop_us'), '{:.0f}')} µs per step, although the motion there is a steady "
           f"ramp)")
    if off is not None:
        txt += f", and {_g(off, '{:.0f}')} per 0.5 ms while it crosses from stop to stop"
    return txt + f" (worst window {d['steps_per_window_max']}). "


def model_findings(res) -> list:
    """What in the model makes it slow or stiff (measured in this run)."""
    c = res["cases"]
    out = ["### What in the model makes it slow or stiff", ""]
    sm = c.get("smoothing_sensitivity", {})
    rows = {r["variant"]: r["nsteps"] for r in sm.get("rows", [])}
    base = rows.get("default")
    if base:
        def rel(k):
            return f"{rows[k] / base:.2f}×" if k in rows else "–"
        am = sm.get("armature_modes", {})
        on, fr = am.get("on_stop", {}), am.get("free", {})
        out.append(
            f"- In the 0.5 mm / 50 Hz sine the error saturates the ±10 V command and the jet pipe rides its "
            f"1.15·x_max stop almost all the time, switching stop to stop twice a period. On the stop the armature is "
            f"a stiff, lightly damped oscillator: K_f + K_stop_jp with J_a and b_a gives "
            f"{_g(on.get('f_hz', 0) / 1e3, '{:.0f}')} kHz at ζ = {_g(on.get('zeta'), '{:.2f}')} (off the stop "
            f"{_g(fr.get('f_hz', 0) / 1e3, '{:.1f}')} kHz, ζ = {_g(fr.get('zeta'), '{:.2f}')}). "
            + _density(c.get("step_density", {}))
            + "Step count relative to the default: "
            f"w_stop_jp ×10 {rel('w_stop_jp ×10')}, K_stop_jp ÷10 {rel('K_stop_jp ÷10')}, armature damping "
            f"b_a ×4 {rel('b_a ×4 (armature damping)')}; the Coulomb friction width {rel('v_coulomb ×10')}, the "
            f"PI clip corner {rel('w_sat ×10')} and the end-stop width {rel('w_es ×20')} barely matter. A "
            f"contact damper on the jet-pipe stop (like C_es on the rod end stops) would remove most of it without "
            f"touching the free-flight dynamics.")
    sw = c.get("tolerance_sweep", {})
    if sw.get("rows"):
        r4 = [r for r in sw["rows"] if r["rtol"] == 1e-4]
        r6 = [r for r in sw["rows"] if r["rtol"] == 1e-6]
        if r4 and r6:
            out.append(f"- The default tolerance is far tighter than any engineering use needs: rtol 1e-4 gives a "
                       f"rod error of {_e(r4[0]['error_m'])} with {r4[0]['nsteps']} steps against "
                       f"{_e(r6[0]['error_m'])} and {r6[0]['nsteps']} at 1e-6.")
    sc = c.get("scenarios", {})
    if "step" in sc and "breakdown" in sc["step"]:
        b = sc["step"]["breakdown"]
        out.append(f"- Step, `simulate()` defaults: of {_s(b['total_s'])}, IDAS takes {_s(b['integrator_s'])}, the "
                   f"output signals {_s(b['signals_s'])} (evaluated blockwise, 2500 points per block), the "
                   f"equilibrium {_s(b['equilibrium_s'])} and the rest {_s(b['other_s'])}.")
    it = c.get("input_timing", {})
    if it.get("trapezoid_plain_vs_exact"):
        rr = "; ".join(f"dt_out {r['dt_out_s'] * 1e6:g} µs: set-point jumps of rate·dt_out = "
                       f"{_e(r['set_point_jump_m'])} at the ramp corners, rod position off by up to "
                       f"{_e(r['max_dx_m'])}" for r in it["trapezoid_plain_vs_exact"])
        out.append("- **Input timing in simulate() (a bug, analysis/simulation.py):** CasADi applies input column k on "
                   "the interval (t_{k−1}, t_k] that ends at output k (a CVODES check here gives x = "
                   f"{it['casadi_cvodes_xdot_u_grid_0_1_2_u_10_20_30']} for ẋ = u, u = [10, 20, 30] on the grid "
                   "[0, 1, 2]), but simulate() fills column k with the set point of [t_k, t_{k+1}): every "
                   "segment change, SCAS switch and `drive_value` sample acts one output interval early. For the "
                   f"trapezoid: {rr}. The benchmark's comparisons use the wrapper `bench.cases.ExactTiming` so that "
                   "every integrator solves the same equations; the fix in simulate() is to fill column k from the "
                   "interval that ends at t_k (shift U one column right).")
    chunk = []
    for name, v in sc.items():
        if "wall_chunk_500" in v:
            a, b1 = v["wall"], v["wall_chunk_500"]
            chunk.append(f"{name} {_s(a['median'])} (CPU {_s(a.get('cpu_median') or a['median'])}, "
                         f"{v['integrator_steps']} steps) in one chunk vs {_s(b1['median'])} (CPU "
                         f"{_s(b1.get('cpu_median') or b1['median'])}, {v.get('integrator_steps_chunk_500')} steps) "
                         f"in twenty")
    se = c.get("signal_evaluation", {})
    bt = c.get("build", {}).get("times", {})
    if se.get("one_map_50001"):
        a, b2 = se["one_map_50001"], se["chunked_2501"]
        out.append(f"- Memory: every 1-s `simulate()` peaks ≈ {_mib(sc.get('step', {}).get('wall', {}).get('rss_peak_mib'))} "
                   f"above its start, almost all of it the CasADi map of the signal Function over "
                   f"{se['points']} points (creating that map raised the RSS by "
                   f"{_mib(bt.get('signal_map_creation', {}).get('rss_peak_mib'))} in the build case; evaluating it: "
                   f"{_rng(a)}, RSS peak rise "
                   f"{_mib(a.get('rss_peak_mib'))}). The same map over 2501-point chunks, one call per chunk: "
                   f"{_rng(b2)}, RSS peak rise {_mib(b2.get('rss_peak_mib'))}.")
    out.append("- Not an issue here: no Python callback runs inside the integration (the set point is symbolic, "
               "inputs are piecewise per output interval); the state scaling to O(1) makes one scalar atol "
               "sensible for every state; simulate() integrates a 1-s run at the 0.1-ms grid in one chunk of "
               "10 000 output points (one IDAS start, one calc_ic) with the largest step held at 2 ms (a rod "
               "held by stiction drifts wrongly with longer steps), instead of the former twenty 500-point chunks "
               "(each a new start at order 1)"
               + (f" (simulate() defaults against twenty chunks, chunk=0.05, the same 2-ms limit: {'; '.join(chunk)})"
                  if chunk else "") + ".")
    return out
