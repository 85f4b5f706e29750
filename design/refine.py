"""Envelope sizing with verification and refinement (issue 11, item 4).

:func:`size_and_verify` solves the envelope NLP, verifies the optimum at every corner
(:func:`design.verify.verify`) and, with ``refine > 0``, adds what the verification found failing to the
NLP and solves again, until it verifies, a round adds nothing new, or the rounds run out:

* a bandwidth dip (first −3 dB crossing below the target at corner k, between the grid frequencies): that
  crossing frequency joins corner k's bandwidth grid (for the bandwidth objective, its fraction of f_bw);
* a limit cycle after a small or large step (a describing-function effect the linearisations cannot see):
  the gain-margin requirement is raised by ``GM_STEP_DB`` at every corner (more gain margin leaves more room
  before the loop gain times the describing function of the friction/saturation reaches −1);
* a 1.5 mm step that does not settle in time at corner k: the NLP's large-step slew constraint there (rod
  speed at full jet-pipe deflection ≥ (1 + m_k)·step/settling time) is tightened from the measured time,
  1 + m_k ← (1 + m_k)·max(1.05, 1.05·t_measured/t_max) -- unless the NLP's slew continuation did not reach the
  full requirement (then the step is reported as out of the NLP's reach, with the fraction it reached and the
  max-slew-speed NLP's answer), or the step is not slew-limited (slew time < ``SLEW_LIMITED``·measured: the
  rod arrives early and the proportional error creeps out through the integrator), then the integral-time
  limit T_i ≤ ``integral_time_max_s`` is set to max(0.5, 0.8·t_max/t_measured) of the design's T_i = K_p/K_i
  (with K_p or K_i a design variable);
* a moving-point sliding margin below its target at corner k while the centred one, the NLP's own
  linearisation, meets it there (``phase_margin_deg:sliding_moving`` / ``gain_margin_db:sliding_moving`` of
  :mod:`design.verify`: the margins of the sliding regime at the state of a rod on the 50 mm/s set-point ramp,
  as ``ehsa report margins`` computes them): the NLP's sliding margin target is raised by the measured gap
  (centred − moving, the largest over the failing corners) plus a small step (``MOVING_STEP``: 0.5°, 0.1 dB),
  and never by less than the previous raise plus that step, so a round always moves; the raise lives in
  ``req.nlp_margin_raise["sliding"]`` and only the NLP reads it (the verification still judges against
  ``phase_margin_deg`` / ``gain_margin_db``).  Where the row is at the centred point (the rod does not follow
  the ramp) or the moving point is not the worse one, nothing can be added (reported);
* anything else (a margin the NLP imposed but the analysis code measures at another crossing, a large step
  that does not settle — a large-signal rate limit —, a force within tolerance) cannot be added: it is
  reported with the reason, and the optimum stays unverified.
"""
from __future__ import annotations

import copy

from .problem import SizingProblem
from .verify import SLIDING_MOVING, verify

GM_STEP_DB = 1.0
# the step added to the measured moving-point gap when the NLP's sliding margin target is raised
MOVING_STEP = {"phase_margin_deg": 0.5, "gain_margin_db": 0.1}
_UNIT = {"phase_margin_deg": "°", "gain_margin_db": " dB"}
# a large step is slew-limited when the NLP's slew time (step/slew speed) is at least this fraction of the
# measured settling time (the cold steps at the thesis's supply pipe: 0.9–1.1); below it the tail after the slew
# (the proportional error creeping out through the integrator) sets the settling
SLEW_LIMITED = 0.5


def _slew_limit_note(lim):
    """What the max-slew-speed NLP found (``result.aux["slew_limit"]``), as a clause of the why-not text."""
    if not lim:
        return ""
    bind = sorted({a["name"] + (f"@{a['corner'] + 1}" if a.get("corner") is not None else "")
                   for a in lim["active"] if a["name"] != "large_step_slew"})
    return (f"; the max-slew-speed NLP reaches at most {lim['speed_m_s'] * 1e3:.2f} mm/s at corner {lim['corner'] + 1} "
            f"({'enough' if lim['reaches'] else 'short of the ' + format(lim['required_m_s'] * 1e3, '.2f') + ' mm/s required'}"
            f"; binding {', '.join(bind) or 'none'}; nozzle at {lim['nozzle_pressure_pa'] / 1e6:.2f} MPa)")


def _actions(problem, result, ver, extra, req, slew=None):
    """What to add to the NLP for the failures in ``ver``: (new extra_bandwidth, new req, actions, unfixable,
    new slew margins)."""
    extra = {k: list(v) for k, v in extra.items()}
    slew = dict(slew or {})
    lam = result.aux.get("slew_fraction", 1.0)
    req2 = req
    actions, unfixable = [], []
    bw_target = result.aux.get("bandwidth_target_hz", req.bandwidth_hz)
    lc = False
    ti_new = None
    gaps = {}       # margin → (gap centred − moving, corner, label, moving value, centred value), the largest gap
    for c in ver["corners"]:
        k = c["index"]
        passed = {chk["name"]: chk["passed"] for chk in c["checks"]}
        for chk in c["checks"]:
            if chk["passed"]:
                continue
            base, _, rg = chk["name"].partition(":")
            if rg == SLIDING_MOVING:
                cen = c["regimes"].get("sliding", {}).get(base)
                mv = chk["value"]
                if (chk.get("point") == "moving" and mv is not None and cen is not None and cen > mv
                        and passed.get(f"{base}:sliding", False)):
                    if base not in gaps or cen - mv > gaps[base][0]:
                        gaps[base] = (cen - mv, k, c["corner"]["label"], mv, cen)
                elif chk.get("point") is None:
                    unfixable.append(f"{chk['name']}@{k + 1}: the moving-point linearisation failed ({chk.get('note')})")
                elif chk.get("point") == "centred":
                    unfixable.append(f"{chk['name']}@{k + 1} = {mv!r} ({chk['requirement']}): the rod does not "
                                     f"follow the ramp, so this is the centred linearisation the NLP imposes")
                else:
                    why = "fails too" if not passed.get(f"{base}:sliding", False) else "is not better"
                    unfixable.append(f"{chk['name']}@{k + 1} = {mv!r} ({chk['requirement']}): the centred sliding "
                                     f"row {why} ({cen!r}), so no gap to add to the NLP's sliding target")
                continue
            if chk["name"].startswith("bandwidth_hz") and chk["value"] is not None and chk["value"] > 0:
                f1 = float(chk["value"])
                val = f1 / bw_target if problem.objective == "bandwidth" else f1
                if all(abs(val - e) > 1e-9 * max(1.0, val) for e in extra.get(k, [])):
                    extra.setdefault(k, []).append(val)
                    actions.append(f"bandwidth imposed at {f1:.4g} Hz at corner {k + 1} ({c['corner']['label']})")
                else:
                    unfixable.append(f"{chk['name']}@{k + 1}: already imposed at {f1:.4g} Hz, still below target")
            else:
                unfixable.append(f"{chk['name']}@{k + 1} = {chk['value']!r} ({chk['requirement']}): imposed in the "
                                 f"NLP at this corner; the analysis code measures it elsewhere (e.g. another crossover)")
        for nl in c["nonlinear"]:
            if nl["passed"]:
                continue
            if nl["id"].endswith("_limit_cycle"):
                lc = True
            elif nl["id"] == "large_step_settling":
                row = result.aux["corners"][k]
                t_pred = row.get("slew_time_s")
                t_max = req.step_settling_max_s
                t_meas = nl["value"]
                if lam is None or lam < 1.0:
                    unfixable.append(
                        f"large_step_settling@{k + 1} ({c['corner']['label']}): measured "
                        f"{'no settling' if t_meas is None else format(t_meas * 1e3, '.0f') + ' ms'} vs required "
                        f"{t_max * 1e3:.0f} ms; the NLP's slew constraint reached only "
                        f"{0 if lam is None else lam:.2f} of the required rod speed at the key corners (the next "
                        f"continuation step did not converge): slew at full jet-pipe deflection "
                        f"{row.get('slew_speed_m_s', float('nan')) * 1e3:.2f} mm/s, i.e. "
                        f"{(t_pred or float('nan')) * 1e3:.0f} ms for the step"
                        + _slew_limit_note(result.aux.get("slew_limit")))
                elif (t_meas is not None and t_pred is not None and t_pred < SLEW_LIMITED * t_meas
                      and ("K_p" in problem.names or "K_i" in problem.names)):
                    # not slew-limited: the rod arrives within a fraction of the time and the proportional
                    # error left by the springs and the seal creeps out through the integrator -- a tail
                    # ∝ T_i = K_p/K_i, so the integral-time limit is tightened (once per round)
                    if ti_new is None:
                        # from the design's own T_i (the limit need not be active: K_p, K_i are not unique);
                        # at −40 °C 17/0.7 MPa 1.3 × K_i took a 207 ms step to 166 ms, 1.2 × K_p to 218 ms
                        ps = getattr(result, "params", None)
                        ti = req.integral_time_max_s if ps is None else min(req.integral_time_max_s,
                                                                            float(ps["K_p"]) / float(ps["K_i"]))
                        ti_new = ti * max(0.5, 0.8 * t_max / t_meas)
                        actions.append(f"large step at corner {k + 1} ({c['corner']['label']}) took "
                                       f"{t_meas * 1e3:.0f} ms but its slew only {t_pred * 1e3:.0f} ms (the "
                                       f"integrator's tail): integral_time_max_s {req.integral_time_max_s:.3g} → "
                                       f"{ti_new:.3g} s")
                else:
                    m_old = problem.slew_margin(k)
                    fac = max(1.05, 1.05 * (t_meas / t_max if t_meas is not None else 2.0))
                    slew[k] = (1 + m_old) * fac - 1
                    actions.append(f"large step at corner {k + 1} ({c['corner']['label']}) took "
                                   f"{'> run' if t_meas is None else format(t_meas * 1e3, '.0f') + ' ms'} "
                                   f"(NLP slew estimate {(t_pred or float('nan')) * 1e3:.0f} ms): slew margin "
                                   f"{m_old:.3g} → {slew[k]:.3g}")
            elif nl["id"].endswith("_ran"):
                unfixable.append(f"{nl['id']}@{k + 1}: the nonlinear run failed ({nl.get('note', '')})")
            else:
                unfixable.append(f"{nl['id']}@{k + 1} = {nl['value']!r} ({nl['requirement']}): a large-signal figure "
                                 f"the linear NLP does not model")
    for chk in ver["checks"]:
        if chk.get("corner") is None and not chk["passed"]:
            unfixable.append(f"{chk['name']} = {chk['value']!r} ({chk['requirement']})")
    if lc or ti_new is not None or gaps:
        req2 = copy.deepcopy(req)
    if ti_new is not None:
        req2.integral_time_max_s = ti_new
    if gaps:
        up = dict(req.nlp_margin_raise.get("sliding", {}))
        for base, (gap, k, label, mv, cen) in gaps.items():
            target = getattr(req, base)
            new = max(up.get(base, 0.0) + MOVING_STEP[base], gap + MOVING_STEP[base])
            up[base] = new
            u = _UNIT[base]
            actions.append(f"{base}:{SLIDING_MOVING} at corner {k + 1} ({label}) {mv:.2f}{u} against the centred "
                           f"{cen:.2f}{u} (target {target:g}{u}): the NLP's sliding target raised by {new:.3g}{u} to "
                           f"{target + new:.4g}{u}")
        req2.nlp_margin_raise = {**req.nlp_margin_raise, "sliding": up}
    if lc:
        req2.gain_margin_db = req.gain_margin_db + GM_STEP_DB
        actions.append(f"limit cycle: gain margin raised to {req2.gain_margin_db:g} dB at every corner")
    return extra, req2, actions, unfixable, slew


def _solve(req, params, objective, springs, extra=None, slew=None):
    """One staged NLP solve; with the describing regime among the margins, the fixed-point iteration of
    :func:`design.describing.solve_describing` (every round one NLP over every corner and regime)."""
    if "describing" in req.regimes_margins:
        from .describing import solve_describing
        return solve_describing(req, params=params, objective=objective, springs=springs, extra_bandwidth=extra,
                                slew_margins=slew)
    problem = SizingProblem(req, params=params, objective=objective, springs=springs, extra_bandwidth=extra,
                            slew_margins=slew)
    return problem, problem.solve()


def size_and_verify(req, objective="mass", springs="caged", params=None, refine=0, run_nonlinear=True,
                    progress=None):
    """Solve, verify and (``refine`` rounds at most) refine.

    Returns
    -------
    dict
        ``problem``, ``result`` (the last :class:`~design.problem.SizingResult`), ``verification``,
        ``rounds`` (one record per refinement round: round, action, unfixable) and ``why_not`` (the reasons
        the optimum is still not verified, empty if it is).
    """
    extra, slew = {}, {}
    cur_req = req
    rounds = []
    problem, result = _solve(cur_req, params, objective, springs)
    ver = verify(problem, result, run_nonlinear=run_nonlinear, progress=progress) if result.success else None
    for rnd in range(1, int(refine) + 1):
        if ver is None or ver["verified"]:
            break
        extra, new_req, actions, unfixable, slew = _actions(problem, result, ver, extra, cur_req, slew)
        if not actions:
            rounds.append({"round": rnd, "action": "nothing to add", "unfixable": unfixable})
            break
        rounds.append({"round": rnd, "action": "; ".join(actions), "unfixable": unfixable})
        cur_req = new_req
        problem, result = _solve(cur_req, params, objective, springs, extra, slew)
        ver = verify(problem, result, run_nonlinear=run_nonlinear, progress=progress) if result.success else None
    why = []
    if ver is not None and not ver["verified"]:
        _, _, acts, unfix, _ = _actions(problem, result, ver, extra, cur_req, slew)
        why = unfix + ([f"{', '.join(f['name'] for f in ver['failing'])}: a --refine round would add: "
                        f"{'; '.join(acts)}"] if acts else [])
        why = why or [f["name"] for f in ver["failing"]]
    return {"problem": problem, "result": result, "verification": ver, "rounds": rounds, "why_not": why}
