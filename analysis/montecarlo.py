"""Per-unit figures of a Monte Carlo campaign, evaluated from serialised CasADi Functions (issue 12).

A campaign ships work to its executor (:mod:`analysis.executor`) as *chunks of parameter vectors* plus
one *kernel*: the CasADi Functions a unit's figures need, serialised once on the client
(``Function.serialize``) and deserialised once per worker process (cached by the kernel's hash).  No
symbolic object and no Python closure over one crosses a process boundary.

The kernel holds, for the model variant of the campaign (drive "closed", "open" and "current"):

* the equilibrium residual of the closed loop (:func:`analysis.simulation._rootfinders`, rest at
  x_set = 0), from which each worker builds its Newton and KINSOL rootfinders (KINSOL does not serialise);
* for each small-signal regime of the campaign (``regimes``: "rest" and "sliding" by default,
  :func:`analysis.linearise.regime_options`; "sliding" is the model built with ``friction_law="viscous"``,
  with its own equilibrium residual and state vector): the Jacobians of the closed loop (x_set → x_volt)
  and of the open loop (v_err → v_fb) at a point (:func:`analysis.linearise._jacobian_function`),
  eliminated to a state-space model exactly as :func:`analysis.linearise.linearise` does (algebraic
  variables eliminated, SI states, the bristle state folded into the rod at rest);
* the signals of a unit at rest (coil currents, jet-pipe inlet flows);
* the blocked-rod residual of the current-driven model (rootfinders built likewise): at full-scale current
  ±i_max the rod held at the centre, everything else at steady state; the stall force is (P₁ − P₂)·A
  (§2.4), the smaller of the two directions.

Figures of a unit (all at the operating condition of the campaign):

``bandwidth_hz``       closed-loop −3 dB bandwidth (:func:`analysis.margins.analyse`), worst regime
``phase_margin_deg``   open-loop phase margin, worst regime
``gain_margin_db``     open-loop gain margin, worst regime
``<figure>_<regime>``  each of the three in each regime (e.g. ``gain_margin_db_sliding``; with set
                       amplitudes for the describing regime, ``gain_margin_db_describing0.2``)
``inlet_flow_lpm``     the larger of the two jet pipes' inlet flows at the null
``inlet_flow_pipe1_lpm`` jet pipe 1's inlet flow (the figure the first-order propagation has)
``null_bias_ma``       null bias: the mean coil current at rest with zero rod error -- the current that
                       brings the valve to its hydraulic null (the PI integral supplies it; a single-pipe
                       model, or two equal pipes, has none)
``stall_force_n``      blocked-rod force at full-scale current (the smaller direction)

Each unit is solved from the *nominal* rest state (and, if Newton and KINSOL fail there, by continuation
in the parameters from the nominal unit), never from the previous unit: a unit's figures do not depend on
which worker, chunk or order evaluated it, so the same samples give the same numbers on any executor.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ehsa_sym.controller import set_gain
from ehsa_sym.parameters import ParameterSet

from .simulation import Conditions, _rootfinders, equilibrium, get_model

__all__ = ["FIGURES", "FIGURE_UNITS", "Kernel", "build_kernel", "evaluate_chunk", "evaluate_units", "parameter_vectors"]

FIGURES = ("bandwidth_hz", "phase_margin_deg", "gain_margin_db", "inlet_flow_lpm", "inlet_flow_pipe1_lpm",
           "null_bias_ma", "stall_force_n")
FIGURE_UNITS = {"bandwidth_hz": "Hz", "phase_margin_deg": "deg", "gain_margin_db": "dB", "inlet_flow_lpm": "l/min",
                "inlet_flow_pipe1_lpm": "l/min", "null_bias_ma": "mA", "stall_force_n": "N"}
# the small-signal figures evaluated in each regime (figure_<regime>); the plain name is the worst regime's
REGIME_FIGURES = ("bandwidth_hz", "phase_margin_deg", "gain_margin_db")
DEFAULT_REGIMES = ("rest", "sliding")
for _r in DEFAULT_REGIMES:
    for _f in REGIME_FIGURES:
        FIGURE_UNITS[f"{_f}_{_r}"] = FIGURE_UNITS[_f]


def figure_names(regimes=DEFAULT_REGIMES) -> tuple:
    """Figures a kernel of ``regimes`` returns: :data:`FIGURES` plus ``<figure>_<regime>`` of each regime."""
    return FIGURES + tuple(f"{f}_{r}" for r in regimes for f in REGIME_FIGURES)


def check_regimes(regimes) -> tuple:
    """Validated, de-duplicated tuple of regimes (ValueError naming the bad one and the valid ones)."""
    from .linearise import REGIMES
    regimes = tuple(dict.fromkeys(regimes))
    if not regimes:
        raise ValueError(f"regimes is empty; valid: {', '.join(REGIMES)}")
    for r in regimes:
        if r not in REGIMES:
            raise ValueError(f"regime '{r}' is unknown; valid: {', '.join(REGIMES)}")
    return regimes
_BLOCKED_FIXED = ("x", "v", "x_load", "v_load", "x_cyl", "v_cyl", "z_fr", "y_fb", "yd_fb")
_CURRENT_STEPS = 4


@dataclass(frozen=True)
class Kernel:
    """Serialised CasADi Functions and the numbers that go with them (picklable, no symbolic object).

    Attributes
    ----------
    blobs : dict of str → str
        ``Function.serialize()`` of each Function.
    meta : dict
        Names, scales, index lists, nominal states and inputs (plain Python numbers and lists).
    key : str
        SHA-256 of ``blobs`` and ``meta``: the per-worker cache key.
    """
    blobs: dict
    meta: dict
    key: str


def _blocked_functions(mi):
    """Residual of the blocked rod (current drive): free = states not in _BLOCKED_FIXED, + all algebraic."""
    names = mi.state_names
    free = [i for i, n in enumerate(names) if n not in _BLOCKED_FIXED]
    fixed = [i for i, n in enumerate(names) if n in _BLOCKED_FIXED]
    wf = ca.SX.sym("wf", len(free) + mi.z.numel())
    xfix = ca.SX.sym("xfix", len(fixed))
    xs = [None] * len(names)
    for k, i in enumerate(free):
        xs[i] = wf[k]
    for k, i in enumerate(fixed):
        xs[i] = xfix[k]
    xs = ca.vertcat(*xs)
    zs = wf[len(free):]
    ode, alg = mi.residual_function(steady=True)(xs, zs, mi.u, mi.p, 0)
    g = ca.vertcat(ode[free], alg)
    par = ca.vertcat(xfix, mi.u, mi.p)
    res = ca.Function("blk_res", [wf, par], [g])
    ip1, ip2 = names.index("p1"), names.index("p2")
    dp = xs[ip1] * mi.state_scale[ip1] - xs[ip2] * mi.state_scale[ip2]
    out = ca.Function("blk_dp", [wf, par], [dp])
    return res, out, free, fixed


def build_kernel(conditions: Conditions | None = None, model_options: dict | None = None,
                 regimes=DEFAULT_REGIMES) -> Kernel:
    """Serialise the Functions of one campaign's model variant (built once, on the client).

    Parameters
    ----------
    conditions : Conditions
        Fluid (structural) -- temperature and pressures travel in each unit's parameter vector.
    model_options : dict
        Structural options for ``get_model`` (e.g. ``include_load``).
    regimes : sequence of {"rest", "sliding"}
        Small-signal regimes of the margins and bandwidth (:func:`analysis.linearise.regime_options`):
        each gets its own equilibrium residual and loop Jacobians ("sliding": the model built with
        ``friction_law="viscous"``, its own state vector).
    """
    from .linearise import _jacobian_function, regime_options

    conditions = Conditions() if conditions is None else conditions
    opts = dict(model_options or {})
    regimes = check_regimes(regimes)
    mc = get_model(drive="closed", fluid=conditions.fluid, **opts)
    mo = get_model(drive="open", fluid=conditions.fluid, **opts)
    mi = get_model(drive="current", fluid=conditions.fluid, **opts)
    if mo.state_names != mc.state_names or mi.alg_names != mc.alg_names:
        raise AssertionError("closed, open and current models differ in their variables")
    ps = conditions.apply(ParameterSet())
    x0, z0 = equilibrium(mc, ps, mc.input_vector())
    res = _rootfinders(mc)[0]
    sig_names = ["i_sv1", "i_sv2", "q_in1", "q_in2", "x"] if mc.n_jet_pipes > 1 else ["i_sv", "i_sv", "q_supply",
                                                                                      "q_supply", "x"]
    sig = ca.Function("mc_signals", [mc.x, mc.z, mc.u, mc.p, mc.t], [ca.vertcat(*[mc.signals[n] for n in sig_names])])
    bres, bout, free, fixed = _blocked_functions(mi)
    blobs = {"eq_res": res, "signals": sig, "blk_res": bres, "blk_dp": bout}
    reg_meta = {}
    for r in regimes:
        ro = regime_options(r, opts)
        if ro == opts:                              # the campaign's own model (rest)
            rc, rmo, rx0, rz0 = mc, mo, x0, z0
        else:
            rc = get_model(drive="closed", fluid=conditions.fluid, **ro)
            rmo = get_model(drive="open", fluid=conditions.fluid, **ro)
            rx0, rz0 = equilibrium(rc, ps, rc.input_vector())
            blobs[f"eq_{r}_res"] = _rootfinders(rc)[0]
        blobs[f"jac_closed_{r}"] = _jacobian_function(rc, ("x_volt",))
        blobs[f"jac_open_{r}"] = _jacobian_function(rmo, ("v_fb",))
        reg_meta[r] = {"state_names": list(rc.state_names), "state_scale": [float(v) for v in rc.state_scale],
                       "u_closed": [float(v) for v in rc.input_vector()],
                       "u_open": [float(v) for v in rmo.input_vector(v_err_in=0.0)],
                       "closed_inputs": list(rc.input_names), "param_names": list(rc.param_names),
                       "w_nom": [float(v) for v in np.concatenate([rx0, rz0])], "model_options": ro}
        if reg_meta[r]["param_names"] != list(mc.param_names):
            raise AssertionError(f"regime {r}: the parameter vector differs from the campaign model's")
    blobs = {k: f.serialize() for k, f in blobs.items()}
    si = dict(zip(mc.state_names, x0))
    meta = {
        "param_names": list(mc.param_names), "state_names": list(mc.state_names), "alg_names": list(mc.alg_names),
        "state_scale": [float(v) for v in mc.state_scale], "n_jet_pipes": int(mc.n_jet_pipes),
        "u_closed": [float(v) for v in mc.input_vector()], "u_open": [float(v) for v in mo.input_vector(v_err_in=0.0)],
        "u_current": [float(v) for v in mi.input_vector()], "current_inputs": list(mi.input_names),
        "closed_inputs": list(mc.input_names), "w_nom": [float(v) for v in np.concatenate([x0, z0])],
        "p_nom": [float(v) for v in mc.parameter_vector(ps)],
        "blk_free": free, "blk_fixed": fixed, "current_states": list(mi.state_names),
        "blk_start": [mc.state_names.index(mi.state_names[i]) for i in free],
        "fluid": conditions.fluid, "model_options": opts, "regimes": list(regimes), "regime": reg_meta,
        "figures": list(figure_names(regimes)),
    }
    h = hashlib.sha256()
    for k in sorted(blobs):
        h.update(k.encode())
        h.update(blobs[k].encode())
    h.update(repr(sorted(meta.items())).encode())
    return Kernel(blobs=blobs, meta=meta, key=h.hexdigest())


# ------------------------------------------------------------------------------------------------
# worker side
# ------------------------------------------------------------------------------------------------

_FUNCTIONS: dict = {}        # kernel key → deserialised Functions (one per worker process)


def _functions(kernel: Kernel) -> dict:
    fns = _FUNCTIONS.get(kernel.key)
    if fns is None:
        fns = {k: ca.Function.deserialize(v) for k, v in kernel.blobs.items()}
        # rootfinders are built here from the deserialised residuals (KINSOL does not serialise)
        quiet = {"show_eval_warnings": False}
        for res in ["eq", "blk"] + [f"eq_{r}" for r in kernel.meta["regimes"] if f"eq_{r}_res" in fns]:
            fns[f"{res}_newton"] = ca.rootfinder(f"{res}_newton", "newton", fns[f"{res}_res"],
                                                 {"abstol": 1e-10, "max_iter": 60, "error_on_fail": True, **quiet})
            fns[f"{res}_kinsol"] = ca.rootfinder(f"{res}_kinsol", "kinsol", fns[f"{res}_res"],
                                                 {"abstol": 1e-10, "max_iter": 300, "error_on_fail": True,
                                                  "strategy": "linesearch", "disable_internal_warnings": True,
                                                  **quiet})
        _FUNCTIONS.clear()                      # one campaign at a time per worker
        _FUNCTIONS[kernel.key] = fns
    return fns


def _solve(fns, res_name, solvers, start, par):
    res = fns[res_name]
    for name in solvers:
        try:
            cand = np.array(fns[name](start, par)).ravel()
        except RuntimeError:
            continue
        if np.all(np.isfinite(cand)) and float(np.max(np.abs(np.array(res(cand, par))))) < 1e-6:
            return cand
    return None


def _rest(fns, meta, pvec, eq="eq"):
    """Closed-loop rest state of a unit: from the nominal rest, then by continuation from the nominal unit.

    ``eq`` names the residual (``"eq"``: the campaign model; ``"eq_<regime>"``: a regime's model, whose
    names, scales, inputs and nominal state are in ``meta``).
    """
    u = np.array(meta["u_closed"])
    w_nom, p_nom = np.array(meta["w_nom"]), np.array(meta["p_nom"])
    scale = np.array(meta["state_scale"])
    nx = len(scale)
    res, solvers = f"{eq}_res", (f"{eq}_newton", f"{eq}_kinsol")

    def ok(w):
        return w is not None and _physical_w(meta, w[:nx])

    w = _solve(fns, res, solvers, w_nom, np.concatenate([pvec, u]))
    if ok(w):
        return w
    w, lam, step = w_nom, 0.0, 0.25
    while lam < 1.0:
        nxt = min(1.0, lam + step)
        cand = _solve(fns, res, solvers, w, np.concatenate([p_nom + nxt * (pvec - p_nom), u]))
        if not ok(cand):
            step *= 0.5
            if step < 1.0 / 256:
                return None
            continue
        w, lam, step = cand, nxt, min(2 * step, 0.5)
    return w


def _physical_w(meta, xs):
    sc = meta["state_scale"]
    for i, n in enumerate(meta["state_names"]):
        if (n in ("p1", "p2") or n.startswith("p_n")) and not xs[i] * sc[i] > 0:
            return False
    return True


_JAC_KEYS = ("f_x", "f_z", "f_u", "g_x", "g_z", "g_u", "h_x", "h_z", "h_u")


def _state_space(J, scale, names, col, col_scale):
    """:func:`analysis.linearise.state_space_matrices` on the kernel's raw scaled Jacobians (one input)."""
    from .linearise import state_space_matrices
    A, B, C, D, _ = state_space_matrices(dict(zip(_JAC_KEYS, J)), scale, names, [col], [col_scale])
    return A, B, C, D


class _SS:
    """The A, B, C, D that :func:`analysis.margins.analyse` reads (no python-control object needed)."""

    def __init__(self, A, B, C, D):
        self.A, self.B, self.C, self.D = A, B, C, D


def blocked_solutions(fns, meta, pvec, w_rest, params: dict) -> list:
    """Blocked-rod steady states at +i_max and −i_max, by continuation in the current from rest.

    Returns a list of ``(force [N], wf, par, sign)`` (``wf`` the free unknowns, ``par`` = [fixed states,
    inputs, parameters] of the ``blk_res`` residual), or an empty list if a direction fails to solve.
    """
    fixed = meta["blk_fixed"]
    nx = len(meta["state_names"])
    x_rest, z_rest = w_rest[:nx], w_rest[nx:]
    xfix = np.zeros(len(fixed))              # rod centred and at rest, bristle relaxed, LVDT at zero
    w0 = np.concatenate([x_rest[meta["blk_start"]], z_rest])
    ii = meta["current_inputs"].index("i_in")
    area = math.pi / 4 * (params["D_piston"] ** 2 - params["d_rod"] ** 2)
    sols = []
    for sign in (1.0, -1.0):
        u = np.array(meta["u_current"])
        w = w0
        for k in range(1, _CURRENT_STEPS + 1):
            u[ii] = sign * params["i_max"] * k / _CURRENT_STEPS
            par = np.concatenate([xfix, u, pvec])
            w = _solve(fns, "blk_res", ("blk_newton", "blk_kinsol"), w, par)
            if w is None:
                return []
        sols.append((abs(float(fns["blk_dp"](w, par))) * area, w, par, sign))
    return sols


def _stall_force(fns, meta, pvec, w_rest, params: dict):
    """Blocked-rod force at ±i_max: the smaller magnitude of the two directions (NaN if unsolved)."""
    sols = blocked_solutions(fns, meta, pvec, w_rest, params)
    return min(s[0] for s in sols) if sols else float("nan")


def _small_signal(fns, rmeta, reg, w, pvec, params) -> dict:
    """Bandwidth (closed loop) and margins (open loop) of one regime at its rest state ``w``."""
    from . import margins
    scale = np.array(rmeta["state_scale"])
    nx = len(scale)
    x, z = w[:nx], w[nx:]
    i_xset = rmeta["closed_inputs"].index("x_set_c0")
    Jc = fns[f"jac_closed_{reg}"](x, z, rmeta["u_closed"], pvec)
    mcl = margins.analyse(_SS(*_state_space(Jc, scale, rmeta["state_names"], i_xset, 1.0 / set_gain(params))),
                          loop=False)
    Jo = fns[f"jac_open_{reg}"](x, z, rmeta["u_open"], pvec)
    mol = margins.analyse(_SS(*_state_space(Jo, scale, rmeta["state_names"], 0, 1.0)), loop=True)
    return {key: (np.nan if val is None else float(val))
            for key, val in (("bandwidth_hz", mcl.bandwidth_hz), ("phase_margin_deg", mol.phase_margin_deg),
                             ("gain_margin_db", mol.gain_margin_db))}


def evaluate_units(kernel: Kernel, pvecs) -> dict:
    """Figures of each unit (rows of ``pvecs``, full parameter vectors in the kernel's order).

    Returns
    -------
    dict of str → numpy.ndarray
        One array per name in ``kernel.meta["figures"]`` (:func:`figure_names`; NaN where a figure does
        not exist, e.g. no crossover, or a regime's rest state was not found) and ``converged`` (bool: the
        unit's rest state was found).  ``bandwidth_hz``, ``phase_margin_deg`` and ``gain_margin_db`` are the
        smallest over the regimes (the requirement is checked at the worst regime), ``<figure>_<regime>``
        each regime's.
    """
    fns = _functions(kernel)
    meta = kernel.meta
    names = meta["param_names"]
    nx = len(meta["state_scale"])
    pvecs = np.atleast_2d(np.asarray(pvecs, dtype=float))
    regimes = meta["regimes"]
    out = {k: np.full(len(pvecs), np.nan) for k in figure_names(regimes)}
    out["converged"] = np.zeros(len(pvecs), dtype=bool)
    # a regime whose model is the campaign's own (rest) reuses the campaign's rest state
    reg_same = {reg: meta["regime"][reg]["state_names"] == meta["state_names"]
                and meta["regime"][reg]["model_options"] == meta["model_options"] for reg in regimes}
    for r, pvec in enumerate(pvecs):
        params = dict(zip(names, pvec))
        w = _rest(fns, meta, pvec)
        if w is None:
            continue
        out["converged"][r] = True
        x, z = w[:nx], w[nx:]
        i1, i2, q1, q2, _ = np.array(fns["signals"](x, z, meta["u_closed"], pvec, 0.0)).ravel()
        out["null_bias_ma"][r] = 0.5 * (i1 + i2) * 1e3
        out["inlet_flow_lpm"][r] = max(q1, q2) * 6e4
        out["inlet_flow_pipe1_lpm"][r] = q1 * 6e4
        for reg in regimes:
            rmeta = {**meta, **meta["regime"][reg]}
            if reg_same[reg]:
                wr = w
            else:
                wr = _rest(fns, rmeta, pvec, eq=f"eq_{reg}")
                if wr is None:
                    continue                     # figures of this regime stay NaN: the unit fails them
            fig = _small_signal(fns, rmeta, reg, wr, pvec, params)
            for key, val in fig.items():
                out[f"{key}_{reg}"][r] = val
        for key in REGIME_FIGURES:               # the requirement is checked at the worst regime
            vals = [out[f"{key}_{reg}"][r] for reg in regimes]
            out[key][r] = np.nan if any(not np.isfinite(v) for v in vals) else min(vals)
        out["stall_force_n"][r] = _stall_force(fns, meta, pvec, w, params)
    return out


def describing_names(amplitudes_v) -> tuple:
    """Figures of the describing-function regime at each set amplitude: ``<figure>_describing<A>``."""
    names = tuple(f"{f}_describing{a:g}" for a in amplitudes_v for f in REGIME_FIGURES)
    for n in names:
        FIGURE_UNITS.setdefault(n, FIGURE_UNITS[n.rsplit("_", 1)[0]])
    return names


def describing_figures(params: ParameterSet, amplitudes_v, conditions: Conditions | None = None,
                       model_options: dict | None = None) -> dict:
    """Margins and bandwidth of one unit in the describing-function regime at each set amplitude [V]
    (:func:`analysis.describing.describing_margins`, evaluated by the worker on its own model: the harmonic
    balance is a Python iteration over linearised blocks, not one CasADi Function).  NaN where it fails or
    the balance does not converge at every frequency."""
    from .describing import describing_margins
    out = {}
    for a in amplitudes_v:
        try:
            d = describing_margins(float(a), conditions=conditions, params=params, model_options=model_options)
            ok = bool(d.get("all_converged"))
        except Exception:        # recorded as NaN: the unit fails the figure, the campaign goes on
            d, ok = {}, False
        for f in REGIME_FIGURES:
            v = d.get(f)            # None (e.g. no crossover): NaN, a figure that does not exist fails, as above
            out[f"{f}_describing{a:g}"] = float(v) if (ok and v is not None) else float("nan")
    return out


def evaluate_chunk(kernel: Kernel, chunk: dict) -> dict:
    """One executor task: ``chunk = {"index": k, "start": i0, "pvecs": array}`` → figures + the same index.

    With ``chunk["describing"]`` (a list of set amplitudes [V]) each unit's describing-function figures are
    added (:func:`describing_figures`) and the worst-regime figures (``bandwidth_hz``, ``phase_margin_deg``,
    ``gain_margin_db``) take them into account.
    """
    res = evaluate_units(kernel, chunk["pvecs"])
    amps = list(chunk.get("describing") or ())
    if amps:
        names = kernel.meta["param_names"]
        rows = []
        for r, pvec in enumerate(np.atleast_2d(chunk["pvecs"])):
            ps = ParameterSet(dict(zip(names, pvec)))
            c = Conditions(fluid=kernel.meta["fluid"], temperature=ps["T"], supply_pressure=ps["p_s"],
                           return_pressure=ps["p_r"])
            rows.append(describing_figures(ps, amps, c, kernel.meta["model_options"]) if res["converged"][r]
                        else {k: float("nan") for k in describing_names(amps)})
        for k in describing_names(amps):
            res[k] = np.array([row[k] for row in rows])
        for key in REGIME_FIGURES:           # the requirement is checked at the worst regime, describing included
            for a in amps:
                dv = res[f"{key}_describing{a:g}"]
                res[key] = np.where(np.isfinite(res[key]) & np.isfinite(dv), np.minimum(res[key], dv), np.nan)
    res = {k: v.tolist() for k, v in res.items()}
    res.update(index=int(chunk["index"]), start=int(chunk["start"]), n=len(chunk["pvecs"]))
    return res


def parameter_vectors(kernel: Kernel, units) -> np.ndarray:
    """Full parameter vectors (kernel order) of ``units`` (a list of ParameterSet)."""
    names = kernel.meta["param_names"]
    return np.array([[ps[n] for n in names] for ps in units], dtype=float)


# ------------------------------------------------------------------------------------------------
# nonlinear figures (--nonlinear): the thesis's step, trapezoid and sine, shortened
# ------------------------------------------------------------------------------------------------

NONLINEAR_FIGURES = ("step_overshoot_pct", "step_rise_time_ms", "step_settling_time_ms", "trapezoid_lag_ms",
                     "sine_delay_ms", "sine_attenuation_pct")
FIGURE_UNITS.update({"step_overshoot_pct": "%", "step_rise_time_ms": "ms", "step_settling_time_ms": "ms",
                     "trapezoid_lag_ms": "ms", "sine_delay_ms": "ms", "sine_attenuation_pct": "%"})
TRAPEZOID_RATE = 0.05      # m/s, as analysis.validation


def nonlinear_figures(params: ParameterSet, conditions: Conditions | None = None, model_options: dict | None = None) -> dict:
    """Time-domain figures of one unit by IDAS (:func:`analysis.simulation.simulate`).

    Shortened versions of the thesis's scenarios (§3.1.4, Figs. 54–62) to keep a unit cheap: a 1.5 mm step
    over 0.15 s (overshoot, 10–90 % rise time, 2 % settling time), a −2 mm ramp at 0.05 m/s (lag between set
    point and rod on the ramp, Fig. 58), a 0.5 mm, 50 Hz sine over 0.2 s (delay by cross-correlation and
    peak attenuation over the last 0.1 s, Fig. 61).  These integrate the model the worker builds itself
    (the integrators are not part of the serialised kernel).  NaN where a simulation fails.
    """
    from . import metrics
    from .signals import Sine, Step, Trapezoid
    from .simulation import simulate

    conditions = Conditions() if conditions is None else conditions
    opts = dict(model_options or {})
    out = {k: float("nan") for k in NONLINEAR_FIGURES}
    try:
        r = simulate(Step(1.5e-3), t_end=0.15, conditions=conditions, params=params, dt_out=2e-5,
                     model_options=opts, scenario="montecarlo step")
        sm = metrics.step_metrics(r.t, r["x"], 1.5e-3)
        out.update(step_overshoot_pct=sm["overshoot_pct"], step_rise_time_ms=sm["rise_time"] * 1e3,
                   step_settling_time_ms=sm["settling_time"] * 1e3)
    except Exception:          # recorded as NaN: the unit fails the figure, the campaign goes on
        pass
    try:
        t_ramp = 2e-3 / TRAPEZOID_RATE
        r = simulate(Trapezoid(-2e-3, t_ramp, 0.01, t0=0.01), t_end=0.01 + t_ramp, conditions=conditions,
                     params=params, dt_out=1e-5, model_options=opts, scenario="montecarlo trapezoid")
        out["trapezoid_lag_ms"] = metrics.ramp_lag(r.t, r["x"], r["x_set"], 0.01 + 0.3 * t_ramp,
                                                   0.01 + 0.95 * t_ramp) * 1e3
    except Exception:
        pass
    try:
        f = 50.0
        r = simulate(Sine(0.5e-3, f), t_end=0.2, conditions=conditions, params=params, dt_out=1e-5,
                     model_options=opts, scenario="montecarlo sine")
        m = r.t >= 0.1
        out["sine_attenuation_pct"] = (1 - metrics.peak_amplitude(r["x"][m]) / 0.5e-3) * 100
        out["sine_delay_ms"] = metrics.delay_by_xcorr(r.t[m], r["x_set"][m], r["x"][m], 1 / f / 2) * 1e3
    except Exception:
        pass
    return {k: float(v) for k, v in out.items()}


def evaluate_chunk_nonlinear(kernel: Kernel, chunk: dict) -> dict:
    """:func:`evaluate_chunk` plus :func:`nonlinear_figures` of each unit."""
    res = evaluate_chunk(kernel, chunk)
    names = kernel.meta["param_names"]
    cond = Conditions(fluid=kernel.meta["fluid"])
    rows = []
    for pvec in np.atleast_2d(chunk["pvecs"]):
        ps = ParameterSet(dict(zip(names, pvec)))
        c = cond.__class__(fluid=cond.fluid, temperature=ps["T"], supply_pressure=ps["p_s"], return_pressure=ps["p_r"])
        rows.append(nonlinear_figures(ps, c, kernel.meta["model_options"]))
    for k in NONLINEAR_FIGURES:
        res[k] = [r[k] for r in rows]
    return res
