"""Envelope sizing with verification and refinement (issue 11, item 4).

:func:`size_and_verify` solves the envelope NLP, verifies the optimum at every corner
(:func:`design.verify.verify`) and, with ``refine > 0``, adds what the verification found failing to the
NLP and solves again, until it verifies, a round adds nothing new, or the rounds run out:

* a bandwidth dip (first −3 dB crossing below the target at corner k, between the grid frequencies): that
  crossing frequency joins corner k's bandwidth grid (for the bandwidth objective, its fraction of f_bw);
* a limit cycle after a small or large step (a describing-function effect the linearisations cannot see):
  the gain-margin requirement is raised by ``GM_STEP_DB`` at every corner (more gain margin leaves more room
  before the loop gain times the describing function of the friction/saturation reaches −1);
* a 1.5 mm step that does not settle in time (its last 2 % is the hold of the caged springs and the seal,
  removed by the integrator): when K_i is a design variable, the integral-time limit is halved (once: a step
  that stays slow then is limited by the flow, which the linear NLP does not model);
* anything else (a margin the NLP imposed but the analysis code measures at another crossing, a large step
  that does not settle — a large-signal rate limit —, a force within tolerance) cannot be added: it is
  reported with the reason, and the optimum stays unverified.
"""
from __future__ import annotations

import copy

from .problem import SizingProblem
from .verify import verify

GM_STEP_DB = 1.0


def _actions(problem, result, ver, extra, req):
    """What to add to the NLP for the failures in ``ver``: (new extra_bandwidth, new req, actions, unfixable)."""
    extra = {k: list(v) for k, v in extra.items()}
    req2 = req
    actions, unfixable = [], []
    bw_target = result.aux.get("bandwidth_target_hz", req.bandwidth_hz)
    lc = False
    slow = False
    for c in ver["corners"]:
        k = c["index"]
        for chk in c["checks"]:
            if chk["passed"]:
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
            elif nl["id"] == "large_step_settling" and "K_i" in problem.names and not getattr(req, "_ti_halved", False):
                slow = True
            elif nl["id"].endswith("_ran"):
                unfixable.append(f"{nl['id']}@{k + 1}: the nonlinear run failed ({nl.get('note', '')})")
            else:
                unfixable.append(f"{nl['id']}@{k + 1} = {nl['value']!r} ({nl['requirement']}): a large-signal figure "
                                 f"the linear NLP does not model")
    for chk in ver["checks"]:
        if chk.get("corner") is None and not chk["passed"]:
            unfixable.append(f"{chk['name']} = {chk['value']!r} ({chk['requirement']})")
    if lc or slow:
        req2 = copy.deepcopy(req)
    if lc:
        req2.gain_margin_db = req.gain_margin_db + GM_STEP_DB
        actions.append(f"limit cycle: gain margin raised to {req2.gain_margin_db:g} dB at every corner")
    if slow:
        req2.integral_time_max_s = req.integral_time_max_s / 2
        req2._ti_halved = True      # once: a step that stays slow is rate-limited, not integral-limited
        actions.append(f"large step too slow: integral time limited to {req2.integral_time_max_s:g} s")
    return extra, req2, actions, unfixable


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
    extra = {}
    cur_req = req
    rounds = []
    problem = SizingProblem(cur_req, params=params, objective=objective, springs=springs)
    result = problem.solve()
    ver = verify(problem, result, run_nonlinear=run_nonlinear, progress=progress) if result.success else None
    for rnd in range(1, int(refine) + 1):
        if ver is None or ver["verified"]:
            break
        extra, new_req, actions, unfixable = _actions(problem, result, ver, extra, cur_req)
        if not actions:
            rounds.append({"round": rnd, "action": "nothing to add", "unfixable": unfixable})
            break
        rounds.append({"round": rnd, "action": "; ".join(actions), "unfixable": unfixable})
        cur_req = new_req
        problem = SizingProblem(cur_req, params=params, objective=objective, springs=springs, extra_bandwidth=extra)
        result = problem.solve()
        ver = verify(problem, result, run_nonlinear=run_nonlinear, progress=progress) if result.success else None
    why = []
    if ver is not None and not ver["verified"]:
        why = _actions(problem, result, ver, extra, cur_req)[3] or [f["name"] for f in ver["failing"]]
    return {"problem": problem, "result": result, "verification": ver, "rounds": rounds, "why_not": why}
