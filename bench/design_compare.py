"""Sizing with exact derivatives (Ipopt) against gradient-free optimisers (issue 7, item 8).

The same problem — the default requirements (``design/requirements_default.toml``), objective "mass" —
solved as a user without exact derivatives would: scipy's Nelder–Mead (bounded) and, in the full run,
differential evolution, over the design variables only.  Every evaluation is a black box through the
analysis code:

    parameters → closed-loop equilibrium → exact linearisation (``analysis.linearise``) → margins and
    bandwidth (``analysis.margins``) → inlet flow at the null, blocked-load stall force, closed-loop poles,
    forces and geometry,

and the constraints enter through an exact L1 penalty, objective + μ·Σ max(0, −g_i), with each g_i
normalised by its requirement (μ = 100 g per unit relative violation, above every multiplier Ipopt reports,
so the penalty minimum is the constrained minimum).  An evaluation that fails (no equilibrium, d ≥ D, an
unstable loop) costs a fixed 1e4 g.

The stall force uses the blocked-load state of :class:`design.problem.SizingProblem` (Newton on the DAE with
the rod blocked and the jet pipe at full deflection), so both optimisers see the same definition; the
bandwidth, margins and flow come from the analysis code (the NLP has its own, equal to round-off, copies).
Ipopt's optimum is then re-evaluated by the very same black box, so the objective and the worst violation
are compared on one yardstick.

    python -m bench.design_compare [--quick] [--out DIR]

``run(quick)`` returns a dict; ``markdown(result)`` the table.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

PENALTY_MU = 100.0
FAIL_VALUE = 1e4


class BlackBox:
    """The sizing problem as a function of the scaled design vector (counts its evaluations)."""

    def __init__(self, problem):
        from ehsa_sym import actuator
        self.problem = problem
        self.req = problem.req
        self.opts = dict(include_load=problem.req.include_load, springs=problem.springs)
        self.actuator = actuator
        self.n_eval = 0
        self.n_fail = 0
        self.time = 0.0
        self.history = []          # best penalised value after each evaluation

    def figures(self, dvec) -> dict:
        """Objective [g], normalised constraints g_i (≥ 0 feasible) and the raw figures at ``dvec``."""
        from analysis import margins
        from analysis.linearise import closed_loop, open_loop, operating_point
        pb, req, act = self.problem, self.req, self.actuator
        lbx, ubx = pb.bounds()
        nd = len(pb.names)
        d = np.clip(np.asarray(dvec, float), lbx[:nd], ubx[:nd])
        ps = pb.params_of(d)                        # raises ValueError for d_rod ≥ D_piston
        cond = pb.conditions
        op = operating_point(cond, ps, drive="closed", model_options=self.opts)
        cl = closed_loop(op=op)
        mcl = margins.analyse(cl, loop=False)
        mol = margins.analyse(open_loop(cond, ps, model_options=self.opts), loop=True)
        max_re = float(np.max(np.linalg.eigvals(np.asarray(cl.A, float)).real))
        q = op.signals["q_in1"] * 6e4
        w0 = np.concatenate([op.x0, op.z0])
        wb = pb._blocked_state(w0, ps)
        mc = pb.mc
        sc = mc.state_scale
        ip1, ip2 = mc.state_names.index("p1"), mc.state_names.index("p2")
        area = float(act.piston_area(ps))
        stall = float((wb[0] * sc[ip1] - wb[1] * sc[ip2]) * area)
        f_fric = float(act.seal_friction_level(ps, ps["p_r"], ps["p_r"]))
        lem = float(act.end_stop_position(ps))
        if pb.springs == "opposed":
            f_rec = 2 * ps["K_spring"] * ps["L_la"]
        else:
            f_rec = ps["F_spring0"]
        f_buckle = math.pi ** 2 * req.rod_modulus * (math.pi * ps["d_rod"] ** 4 / 64) / ps["L_rod"] ** 2
        m = ps["rho_steel"] * math.pi / 4 * (ps["d_rod"] ** 2 * ps["L_rod"]
                                             + (ps["D_piston"] ** 2 - ps["d_rod"] ** 2) * req.piston_length)
        # the first −3 dB crossing: the requirement the NLP imposes (design/verify.py)
        bw, pm, gm = mcl.bandwidth_first_hz, mol.phase_margin_deg, mol.gain_margin_db
        g = {
            "bandwidth": -1.0 if bw is None else (bw - req.bandwidth_hz) / req.bandwidth_hz,
            "phase_margin": -1.0 if pm is None else (pm - req.phase_margin_deg) / max(req.phase_margin_deg, 1.0),
            "gain_margin": -1.0 if gm is None else (gm - req.gain_margin_db) / max(req.gain_margin_db, 1.0),
            "stable": -max_re if max_re > 0 else 0.0,
            "inlet_flow": (req.inlet_flow_lpm_max - q) / req.inlet_flow_lpm_max,
            "stall_force": (stall - req.stall_force_min) / max(req.stall_force_min, 1.0),
            "recentring": (f_rec - (1 + req.recentring_margin) * f_fric) / max((1 + req.recentring_margin) * f_fric, 1e-9),
            "piston_land": (ps["D_piston"] - ps["d_rod"] - 2 * req.land_min) / (2 * req.land_min),
            "rod_buckling": (f_buckle - req.buckling_safety * stall) / max(req.buckling_safety * stall, 1.0),
            "stroke": (ps["L_la"] - req.stroke_min) / req.stroke_min,
        }
        if pb.springs == "opposed":
            g["spring_preload_kept"] = (ps["F_spring0"] - ps["K_spring"] * lem) / max(ps["K_spring"] * lem, 1e-9)
        if max_re >= 0:
            g["stable"] = -1.0 - max_re
        return {"mass_g": m * 1e3, "g": g, "bandwidth_hz": bw, "phase_margin_deg": pm, "gain_margin_db": gm,
                "inlet_flow_lpm": q, "stall_force_n": stall, "max_pole_real": max_re,
                "design": {n: float(ps[n]) for n in pb.names}}

    def __call__(self, dvec) -> float:
        t0 = time.perf_counter()
        self.n_eval += 1
        try:
            f = self.figures(dvec)
            val = f["mass_g"] + PENALTY_MU * sum(max(0.0, -v) for v in f["g"].values())
        except Exception:           # a failed model evaluation is a (bad) value, as in any black box
            self.n_fail += 1
            val = FAIL_VALUE
        if not math.isfinite(val):
            val = FAIL_VALUE
        self.time += time.perf_counter() - t0
        self.history.append(min(val, self.history[-1]) if self.history else val)
        return val


def _evals_to(history, ref, tols=(0.01, 0.001)):
    """Evaluations until the best penalised value is within each relative tolerance of ``ref`` (None: never)."""
    out = {}
    for tol in tols:
        hit = next((i + 1 for i, v in enumerate(history) if v <= ref * (1 + tol)), None)
        out[f"{100 * tol:g}%"] = hit
    return out


def _summary(name, bb, x, wall, extra=None):
    f = bb.figures(x)
    viol = max([0.0] + [-v for v in f["g"].values()])
    out = {"method": name, "model_evaluations": bb.n_eval, "failed_evaluations": bb.n_fail,
           "wall_time_s": wall, "objective_mass_g": f["mass_g"], "max_relative_violation": viol,
           "violated": sorted(k for k, v in f["g"].items() if v < -1e-3),
           "design": f["design"], "bandwidth_hz": f["bandwidth_hz"], "phase_margin_deg": f["phase_margin_deg"],
           "gain_margin_db": f["gain_margin_db"], "inlet_flow_lpm": f["inlet_flow_lpm"],
           "stall_force_n": f["stall_force_n"]}
    if extra:
        out.update(extra)
    return out


def run(quick: bool = True, seed: int = 1) -> dict:
    """Ipopt against Nelder–Mead (and, unless ``quick``, differential evolution) on the default sizing problem.

    ``quick``: Nelder–Mead with a budget of 600 evaluations (well under a minute); otherwise Nelder–Mead with
    3000 and differential evolution (population 10 per variable, at most 50 generations).
    """
    import scipy.optimize

    from design.problem import SizingProblem
    from design.requirements import load_requirements

    req = load_requirements()
    # the black box's problem: the single operating point, linearised at rest (bench/design_envelope.py times the
    # envelope NLP with its rest and sliding regimes)
    req.corners = []
    req.regimes_bandwidth, req.regimes_margins = ["rest"], ["rest"]
    # the design variables and springs of the problem this comparison was set up on (issue 7): without K_p, K_i
    # (the envelope sizing's defaults since issue 11) and with opposed springs
    req.variables = ["D_piston", "d_rod", "L_la", "K_spring", "F_spring0", "d_jet"]
    t0 = time.perf_counter()
    pb = SizingProblem(req, objective="mass", springs="opposed")
    t_build = time.perf_counter() - t0
    t1 = time.perf_counter()
    res = pb.solve()
    t_ipopt = time.perf_counter() - t1
    st = pb.solver.stats()
    lbx, ubx = pb.bounds()
    nd = len(pb.names)
    bounds = list(zip(lbx[:nd], ubx[:nd]))
    x_ip = np.array([res.design[n] / s for n, s in zip(pb.names, pb.nominal)])
    bb_ip = BlackBox(pb)
    calls = {k: int(st.get(k, 0)) for k in ("n_call_nlp_f", "n_call_nlp_g", "n_call_nlp_grad_f", "n_call_nlp_jac_g")}
    rows = [_summary("Ipopt (exact derivatives, CasADi)", bb_ip, x_ip, t_ipopt + t_build,
                     {"model_evaluations": calls["n_call_nlp_f"] + calls["n_call_nlp_g"],
                      "derivative_evaluations": calls["n_call_nlp_grad_f"] + calls["n_call_nlp_jac_g"],
                      "iterations": res.iterations, "status": res.status,
                      "solve_time_s": res.solve_time, "build_time_s": t_build,
                      "nlp_objective_mass_g": res.objective_value})]
    x0 = np.ones(nd)
    budgets = [("Nelder–Mead (scipy, bounded)", 600 if quick else 3000)]
    for name, budget in budgets:
        bb = BlackBox(pb)
        t = time.perf_counter()
        r = scipy.optimize.minimize(bb, x0, method="Nelder-Mead", bounds=bounds,
                                    options={"maxfev": budget, "xatol": 1e-4, "fatol": 1e-5, "adaptive": True})
        wall = time.perf_counter() - t
        rows.append(_summary(name, bb, r.x, wall, {"budget": budget, "message": str(r.message),
                                                    "history": list(bb.history)}))
    if not quick:
        bb = BlackBox(pb)
        t = time.perf_counter()
        r = scipy.optimize.differential_evolution(bb, bounds, popsize=10, maxiter=50, seed=seed, polish=False,
                                                  tol=1e-6, init="sobol", x0=x0)
        wall = time.perf_counter() - t
        rows.append(_summary("differential evolution (scipy)", bb, r.x, wall,
                             {"message": str(r.message), "history": list(bb.history)}))
    ref = rows[0]["objective_mass_g"]
    for r in rows:
        r["objective_gap_pct"] = 100.0 * (r["objective_mass_g"] - ref) / ref
        if "history" in r:
            r["evaluations_to_within"] = _evals_to(r["history"], ref)
            r["seconds_per_evaluation"] = r["wall_time_s"] / max(r["model_evaluations"], 1)
            r["history_every_10"] = r.pop("history")[::10]
    return {"quick": bool(quick), "objective": "mass", "requirements": "design/requirements_default.toml",
            "variables": list(pb.names), "penalty_mu_g": PENALTY_MU, "rows": rows}


def markdown(result: dict) -> str:
    lines = ["| method | model evaluations | to within 1 % / 0.1 % of Ipopt | wall time [s] | mass [g] | gap to Ipopt "
             "| worst violation | violated |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in result["rows"]:
        ev = f"{r['model_evaluations']}"
        if "derivative_evaluations" in r:
            ev += f" (+{r['derivative_evaluations']} derivative)"
        w = r.get("evaluations_to_within")
        within = "—" if w is None else " / ".join("never" if v is None else str(v) for v in w.values())
        lines.append(f"| {r['method']} | {ev} | {within} | {r['wall_time_s']:.2f} | {r['objective_mass_g']:.4f} | "
                     f"{r['objective_gap_pct']:+.2f} % | {100 * r['max_relative_violation']:.2f} % | "
                     f"{', '.join(r['violated']) or '—'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.design_compare", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="Nelder–Mead only, 600 evaluations (under a minute)")
    ap.add_argument("--out", default=None, metavar="DIR", help="write design_compare.json and .md here")
    args = ap.parse_args(argv)
    res = run(quick=args.quick)
    md = markdown(res)
    print(md)
    if args.out:
        from analysis.io import atomic_write_json, atomic_write_text
        out = Path(args.out)
        atomic_write_json(out / "design_compare.json", res)
        atomic_write_text(out / "design_compare.md", md + "\n")
        print(f"wrote {out / 'design_compare.json'}, {out / 'design_compare.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
