"""Benchmark of the exported plain C (``ehsa export c``): cost per step and the largest step within 1 % of IDAS.

``python -m bench.export_c`` exports the model, compiles ``main.c`` with ``cc -O2``, runs the thesis's
1.5 mm step (§3.1.4, 1 s) with fixed steps h of the 2-stage Radau IIA method for a ladder of h, and
compares the rod position and the chamber pressures with an IDAS run of the same scenario
(``analysis.simulation.simulate``, rtol 1e-8, atol 1e-9).  Writes ``bench/export_c.md`` (and
``bench/export_c.json``).

Cost per step: the C program's own process CPU time (``clock()``) over the loop, in a run that writes
only the last row; wall time of the whole process (start-up included) beside it.  The machine is
shared: the CPU time is the figure to read.  The criterion of the issue: max |x − x_IDAS| ≤ 1 % of the
1.5 mm step over the run; the chamber pressures are reported against 2 % of the supply pressure.
"""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
STEP, PS, T_END = 1.5e-3, 17e6, 1.0
LADDER = (5e-6, 1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 3e-4, 5e-4, 1e-3, 2e-3)
REPEATS = 3


def _codegen_check() -> dict:
    """Which CasADi rootfinder plugins generate C that compiles, on this CasADi (the issue asks to verify it).

    CasADi only warns when a plugin cannot be generated (the file then holds an ``#error``), so each
    generated file is compiled with ``cc -c``.
    """
    import casadi as ca
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    g = ca.Function("g", [x, p], [x ** 3 - p])
    out = {}
    with tempfile.TemporaryDirectory(prefix="ehsa_rf_") as tmp:
        for plugin in ("fast_newton", "newton", "kinsol"):
            name = f"rf_{plugin}"
            ca.rootfinder(name, plugin, g).generate(f"{name}.c", {})
            src = Path(f"{name}.c")
            target = Path(tmp) / src.name
            src.replace(target)
            c = subprocess.run(["cc", "-c", str(target), "-o", str(target.with_suffix(".o"))], capture_output=True)
            out[plugin] = c.returncode == 0
    return out


def _run(exe, h, every):
    t0 = time.perf_counter()
    p = subprocess.run([str(exe), repr(h), repr(T_END), repr(STEP), str(every)], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        return None, p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}", wall
    return p, None, wall


def _parse(stdout):
    lines = stdout.strip().splitlines()
    head = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {name: data[:, k] for k, name in enumerate(head)}


def main(argv=None) -> int:
    from analysis.export import export_c
    from analysis.io import atomic_write_text
    from analysis.signals import Step
    from analysis.simulation import simulate
    from bench.machine import machine_facts

    facts = machine_facts()
    c0 = time.process_time()
    ref = simulate(Step(STEP), t_end=T_END, dt_out=1e-5, rtol=1e-8, atol=1e-9)
    t_ref_cpu = time.process_time() - c0
    rows = []
    with tempfile.TemporaryDirectory(prefix="ehsa_bench_c_") as tmp:
        d = export_c(Path(tmp) / "c")
        exe = Path(tmp) / "ehsa_step"
        t0 = time.perf_counter()
        subprocess.run(["cc", "-O2", "-std=c99", "-o", str(exe), "main.c", "ehsa_core.c", "ehsa_model.c", "-lm"],
                       cwd=d, check=True, capture_output=True)
        t_compile = time.perf_counter() - t0
        src_kib = sum(f.stat().st_size for f in Path(d).glob("*.[ch]")) / 1024
        for h in LADDER:
            n = int(round(T_END / h))
            every = max(1, int(round(1e-4 / h)))
            p, err, _ = _run(exe, h, every)
            row = {"h_s": h, "steps": n}
            if p is None:
                row.update(failed=err)
                rows.append(row)
                print(f"h = {h:g} s: failed ({err})", file=sys.stderr)
                continue
            res = _parse(p.stdout)
            t = res["t"]
            ex = np.max(np.abs(res["x"] - np.interp(t, ref.t, ref["x"])))
            ep = max(np.max(np.abs(res[q] - np.interp(t, ref.t, ref[q]))) for q in ("p1", "p2"))
            cpu_us, wall_s, newton = [], [], None
            for _ in range(REPEATS):
                q, _, wall = _run(exe, h, n)
                m = re.search(r"cpu_per_step_us ([0-9.eE+-]+)\s+newton_iters (\d+)", q.stderr)
                cpu_us.append(float(m.group(1)))
                newton = int(m.group(2))
                wall_s.append(wall)
            row.update(x_err_pct_of_step=100 * ex / STEP, p_err_pct_of_ps=100 * ep / PS,
                       cpu_us_per_step=float(np.median(cpu_us)), cpu_us_per_step_min=float(np.min(cpu_us)),
                       wall_s_process=float(np.median(wall_s)), newton_per_step=newton / n,
                       rtf_cpu=float(np.median(cpu_us)) * 1e-6 / h,
                       x_final_mm=float(res["x"][-1]) * 1e3)
            rows.append(row)
            print(f"h = {h:g} s: x err {row['x_err_pct_of_step']:.3g} % of the step, p err "
                  f"{row['p_err_pct_of_ps']:.3g} % of Ps, {row['cpu_us_per_step']:.3g} µs/step CPU", file=sys.stderr)
    ok = [r for r in rows if "failed" not in r and r["x_err_pct_of_step"] <= 1.0]
    ok_both = [r for r in ok if r["p_err_pct_of_ps"] <= 2.0]
    h_x = max((r["h_s"] for r in ok), default=None)
    h_both = max((r["h_s"] for r in ok_both), default=None)
    rf = _codegen_check()
    result = {"machine": facts, "scenario": "step 1.5 mm, 1 s (§3.1.4), 17 MPa, 20 °C, MIL-PRF-83282",
              "reference": "IDAS via analysis.simulation.simulate, rtol 1e-8, atol 1e-9, 10 µs output grid",
              "reference_cpu_s": t_ref_cpu, "compile_s_O2": t_compile, "source_kib": src_kib, "rows": rows,
              "largest_h_x_within_1pct": h_x, "largest_h_x1pct_and_p2pct": h_both,
              "rootfinder_codegen": rf}
    atomic_write_text(HERE / "export_c.json", json.dumps(result, indent=1) + "\n")
    md = [
        "# Exported plain C: cost per step and accuracy (`python -m bench.export_c`)\n",
        f"Run {facts['date_utc']}, commit {facts['git_commit']}; {facts['cpu_model']}, "
        f"{facts['cores_available']} cores available (shared with other work: read the CPU column), "
        f"CasADi {facts['casadi']}.\n",
        "Scenario: the thesis step of 1.5 mm (§3.1.4) over 1 s, 17 MPa, 20 °C, MIL-PRF-83282, from the stored "
        "equilibrium at x_set = 0.  The C program (`ehsa export c`, `main.c`) takes fixed steps h of the 2-stage "
        "Radau IIA method (order 3, L-stable) with Newton's method on the CasADi-generated residual and "
        "Jacobian (42 unknowns: 19 states + 2 algebraic per stage), compiled with `cc -O2`.  Reference: IDAS "
        "(`simulate`, rtol 1e-8, atol 1e-9).  Error: max over the run of |x − x_IDAS| (rod) and "
        "|p − p_IDAS| (both chambers) on the C program's output points (every max(1, 0.1 ms / h) steps).\n",
        f"Generated sources {src_kib:.0f} KiB; `cc -O2` compile {t_compile:.1f} s (wall).\n",
        "| h | steps | x error [% of 1.5 mm] | p error [% of Ps] | CPU per step [µs] (median of 3; min) | "
        "Newton iterations per step | CPU / simulated time | final x [mm] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "failed" in r:
            md.append(f"| {r['h_s']:g} s | {r['steps']} | failed: {r['failed']} | | | | | |")
        else:
            md.append(f"| {r['h_s']:g} s | {r['steps']} | {r['x_err_pct_of_step']:.3g} | {r['p_err_pct_of_ps']:.3g} | "
                      f"{r['cpu_us_per_step']:.3g} ({r['cpu_us_per_step_min']:.3g}) | {r['newton_per_step']:.2f} | "
                      f"{r['rtf_cpu']:.3g} | {r['x_final_mm']:.5f} |")
    md += [
        "",
        f"**Largest step within 1 % of IDAS (rod position): "
        f"{'none of the ladder' if h_x is None else f'{h_x:g} s'}**; with the chamber pressures also within "
        f"2 % of Ps: {'none of the ladder' if h_both is None else f'{h_both:g} s'}.  (Ladder: "
        + ", ".join(f"{h:g}" for h in LADDER) + " s; the limit lies between the last passing and the next "
        "step.)\n",
        "Rootfinder plugins whose generated C compiles on this CasADi (`cc -c` of `rootfinder(...).generate()`): "
        + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in rf.items())
        + ".  The export does not use them: Newton's method is in `ehsa_core.c` on generated residuals and "
        "Jacobians.\n",
        f"IDAS reference run: {t_ref_cpu:.2f} s CPU (10 µs output grid, tight tolerances; not a speed comparison).\n",
    ]
    atomic_write_text(HERE / "export_c.md", "\n".join(md))
    print(f"wrote {HERE / 'export_c.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
