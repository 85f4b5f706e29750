"""Static (steady-flow) characteristics of the jet-pipe stage on the actuator (thesis §3.1.3, Figs. 14, 52, 53).

The steady load flow at a given jet-pipe deflection and load pressure
P_L = P₁ − P₂ is found from the same DAE residuals as the simulation (no
second set of equations): the chambers are at steady flow (dP/dt = 0) with
the rod moving at the velocity the flow allows, the supply line is at steady
flow, and the algebraic equations hold.  The load flow is Q_L = A·v.
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from ehsa_sym.model import EHSAModel
from ehsa_sym.parameters import ParameterSet

from .simulation import Conditions, _physical, equilibrium, get_model


@functools.lru_cache(maxsize=16)
def _static_solver(model: EHSAModel):
    names = model.state_names
    free_states = ["p1", "p2", "v"] + [n for n in names if n.startswith("p_n")]
    idx_free = [names.index(n) for n in free_states]
    idx_eq = [names.index(n) for n in ["p1", "p2"] + [n for n in names if n.startswith("p_n")]]
    w = ca.SX.sym("w", len(idx_free) + model.z.numel())
    xfix = ca.SX.sym("xfix", model.x.numel())
    p_load = ca.SX.sym("p_load")
    xs = ca.vertcat(*[w[idx_free.index(i)] if i in idx_free else xfix[i] for i in range(model.x.numel())])
    zs = w[len(idx_free):]
    ode_alg = ca.Function("oa", [model.x, model.z, model.u, model.p, model.t], [model.ode, model.alg])
    ode, alg = ode_alg(xs, zs, model.u, model.p, 0)
    ip1, ip2 = names.index("p1"), names.index("p2")
    dp_scaled = (xs[ip1] * model.state_scale[ip1] - xs[ip2] * model.state_scale[ip2] - p_load) / 1e7
    g = ca.vertcat(ode[idx_eq], alg, dp_scaled)
    res = ca.Function("static_res", [w, ca.vertcat(xfix, model.u, model.p, p_load)], [g])
    newton = ca.rootfinder("static", "newton", res, {"abstol": 1e-10, "max_iter": 80, "error_on_fail": True})
    kinsol = ca.rootfinder("static_ls", "kinsol", res, {"abstol": 1e-10, "max_iter": 300, "error_on_fail": True,
                                                        "strategy": "linesearch", "disable_internal_warnings": True})

    def solver(w, pu):
        """Newton, then KINSOL with a line search (Newton alone stalls where β_e(p) bends at low pressure)."""
        try:
            return newton(w, pu)
        except RuntimeError:
            return kinsol(w, pu)
    return solver, idx_free


def blocked_load_pressure(x_jp: float, conditions: Conditions | None = None, params: ParameterSet | None = None,
                          n_jet_pipes: int = 2, p_max: float | None = None, n: int = 60,
                          model_options: dict | None = None) -> float:
    """Load pressure P₁ − P₂ [Pa] at which the steady load flow vanishes (blocked rod) at deflection ``x_jp``."""
    conditions = Conditions() if conditions is None else conditions
    p_max = conditions.supply_pressure if p_max is None else p_max
    grid = np.linspace(0.0, p_max, n) * np.sign(x_jp if x_jp != 0 else 1.0)
    r = load_flow(x_jp, grid, conditions, params, n_jet_pipes, model_options)
    q = r["q_load"]
    ok = np.isfinite(q)
    idx = np.nonzero(ok[:-1] & ok[1:] & (np.sign(q[:-1]) != np.sign(q[1:])))[0]
    if len(idx) == 0:
        # the continuation in p_load can fail just past the zero of the load flow (a 7 mm bore at 135 °C: q fell
        # to 0.4 % of its blocked-free value, then no convergence): the same continuation with the step after
        # the last converged point split in ten
        bad = np.nonzero(ok[:-1] & ~ok[1:])[0]
        if len(bad) == 0:
            return float("nan")
        k = bad[0]
        grid = np.concatenate([grid[:k + 1], np.linspace(grid[k], grid[k + 1], 11)[1:]])
        q = load_flow(x_jp, grid, conditions, params, n_jet_pipes, model_options)["q_load"]
        ok = np.isfinite(q)
        idx = np.nonzero(ok[:-1] & ok[1:] & (np.sign(q[:-1]) != np.sign(q[1:])))[0]
        if len(idx) == 0:
            return float("nan")
    k = idx[0]
    return float(grid[k] - q[k] * (grid[k + 1] - grid[k]) / (q[k + 1] - q[k]))


def load_flow(x_jp: float, p_load, conditions: Conditions | None = None, params: ParameterSet | None = None,
              n_jet_pipes: int = 2, model_options: dict | None = None):
    """Steady load flow Q_L [m³/s] (all jet pipes) at deflection ``x_jp`` [m] and load pressures ``p_load`` [Pa].

    ``model_options``: structural options of the model (e.g. ``{"receiver_model": "bridge"}``).

    Returns
    -------
    dict of numpy arrays: ``p_load``, ``q_load`` (A·v), ``q_supply``, ``p1``, ``p2``, ``converged``.
    """
    conditions = Conditions() if conditions is None else conditions
    params = conditions.apply(ParameterSet() if params is None else params)
    model = get_model(drive="current", fluid=conditions.fluid, n_jet_pipes=n_jet_pipes, **(model_options or {}))
    solver, idx_free = _static_solver(model)
    u = model.input_vector()
    x0, z0 = equilibrium(model, params, u)
    xfix = x0.copy()
    for k in range(1, n_jet_pipes + 1):
        xfix[model.state_names.index(f"x_jp{k}")] = x_jp / 1e-4
    pvec = model.parameter_vector(params)
    sig = model.signal_function(["q_supply", "p1", "p2", "v"])
    w = np.concatenate([x0[idx_free], z0])
    out = {k: [] for k in ("p_load", "q_load", "q_supply", "p1", "p2", "converged")}
    from ehsa_sym.actuator import piston_area
    area = float(piston_area(params))
    pls = np.atleast_1d(np.asarray(p_load, dtype=float))
    p_prev = 0.0
    w = np.array(solver(w, np.concatenate([xfix, u, pvec, [0.0]]))).ravel()
    for pl in pls:
        # continuation in the load pressure: sub-step from the last converged point when Newton fails
        ok = False
        for n_sub in (1, 4, 16, 64):
            w_try = w.copy()
            try:
                for pk in np.linspace(p_prev, pl, n_sub + 1)[1:]:
                    w_try = np.array(solver(w_try, np.concatenate([xfix, u, pvec, [pk]]))).ravel()
                    xs_try = xfix.copy()
                    xs_try[idx_free] = w_try[:len(idx_free)]
                    if not (np.all(np.isfinite(w_try)) and _physical(model, xs_try)):
                        raise RuntimeError("spurious root")     # a chamber at vacuum: β_e = 0 there
                ok = True
            except RuntimeError:
                ok = False
            if ok:
                w, p_prev = w_try, pl
                break
        xs = xfix.copy()
        xs[idx_free] = w[:len(idx_free)]
        qs, p1, p2, v = (float(s) for s in sig(xs, w[len(idx_free):], u, pvec, 0))
        out["p_load"].append(pl)
        out["q_load"].append(area * v if ok else np.nan)
        out["q_supply"].append(qs if ok else np.nan)
        out["p1"].append(p1 if ok else np.nan)
        out["p2"].append(p2 if ok else np.nan)
        out["converged"].append(ok)
    return {k: np.array(v) for k, v in out.items()}
