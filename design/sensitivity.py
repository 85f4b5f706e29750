"""Exact parametric sensitivities of bandwidth, phase margin and inlet flow (issue 7, item 5).

For every registry parameter p that enters the model, the normalised sensitivity (elasticity)

    ε = d ln y / d ln p = (p / y) · dy/dp        (% change of y per % change of p)

of three outputs y at the centred operating point:

* ``bandwidth``: the closed-loop −3 dB bandwidth f_b [Hz] of x_set → x, defined implicitly by
  F(ω_b, w, p) = |T(jω_b)|² / |T(0)|² − ½ = 0 (the last downward crossing: the one ``analysis.margins``
  reports);
* ``phase_margin``: the open-loop phase margin PM = 180° + ∠L(jω_c) [deg] at the gain crossover ω_c,
  defined implicitly by ½·ln|L(jω_c)|² = 0;
* ``inlet_flow``: the inlet flow of one jet pipe at the null, q_in1 [l/min] (an algebraic variable of
  the DAE).

Everything is CasADi algorithmic differentiation of the symbolic DAE, with two implicit-function
theorems: through the equilibrium R(w, p) = 0 (dw/dp = −R_w⁻¹ R_p, w = [x; z] scaled) and through the
frequency that defines the output (dω/dp = −(F_p + F_w·dw/dp) / F_ω).  The linear models are the exact
eliminations of :func:`design.problem.SizingProblem._lin_fn` and the frequency response is
:func:`design.problem.freq_response` (real arithmetic), i.e. the very expressions the sizing NLP uses.

Model variant: the structural options of the sizing problem's default requirements (``include_load`` of
``design/requirements_default.toml``; today true, with the load damping estimated at ζ = 0.1), overridable by
``model_options``.  Parameters that do not enter the variant (cylinder compliance, caged springs, F_spring0 —
opposed springs cancel at the centre —, i_max, and the load parameters without the load) are listed as
skipped.  The operating parameters T, p_s, p_r are
included (they are informative: a temperature elasticity is per % of the *absolute* temperature, so the
per-kelvin derivative is given as well).

:func:`finite_difference` re-solves the equilibrium and the linearisations with a perturbed parameter
through the analysis code (``analysis.linearise`` + ``analysis.margins``) for cross-checks.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from analysis import margins
from analysis.linearise import closed_loop, open_loop, operating_point
from analysis.simulation import Conditions, equilibrium, get_model
from ehsa_sym.parameters import REGISTRY, ParameterSet

from .pi_tuning import default_model_options
from .problem import SizingProblem, freq_response

__all__ = ["OUTPUTS", "SensitivityResult", "sensitivities", "evaluate_outputs",
           "finite_difference"]

OUTPUTS = ("bandwidth", "phase_margin", "inlet_flow")
_LABEL = {"bandwidth": ("closed-loop −3 dB bandwidth", "Hz"),
          "phase_margin": ("open-loop phase margin", "deg"),
          "inlet_flow": ("inlet flow per jet pipe at the null", "l/min")}
_CONDITION_PARAMS = {"T": "temperature", "p_s": "supply_pressure", "p_r": "return_pressure"}


@dataclass
class SensitivityResult:
    """Ranked elasticities of each output.

    ``tables[output]`` is a list of rows ``{"name", "value", "unit", "group", "elasticity",
    "derivative", "derivative_unit"}`` sorted by |elasticity| (largest first); ``values[output]`` the
    output at the nominal point; ``skipped`` the registry parameters that do not enter this model variant.
    """
    values: dict
    tables: dict
    skipped: list
    conditions: dict
    model_options: dict
    checks: dict = field(default_factory=dict)     # output → {"frequency_hz", "residual"}

    def top(self, output: str, n: int | None = None) -> list:
        rows = self.tables[output]
        return rows if n is None else rows[:n]

    def to_dict(self, top: int | None = None) -> dict:
        return {"values": dict(self.values),
                "units": {k: _LABEL[k][1] for k in self.values},
                "tables": {k: self.top(k, top) for k in self.tables},
                "n_parameters": {k: len(v) for k, v in self.tables.items()},
                "skipped": list(self.skipped), "conditions": dict(self.conditions),
                "model_options": dict(self.model_options), "checks": dict(self.checks)}

    def markdown(self, output: str, top: int | None = 10) -> str:
        label, unit = _LABEL[output]
        lines = [f"**{label}** = {self.values[output]:.5g} {unit}", "",
                 "| rank | parameter | value | d ln y / d ln p | dy/dp |", "|---:|---|---:|---:|---:|"]
        for k, r in enumerate(self.top(output, top), 1):
            lines.append(f"| {k} | `{r['name']}` | {r['value']:.4g} {r['unit']} | {r['elasticity']:+.4f} | "
                         f"{r['derivative']:.4g} {r['derivative_unit']} |")
        return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# symbolic pieces (built once per model pair)
# ------------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=8)
def _functions(mc, mo):
    nx, nz = mc.x.numel(), mc.z.numel()
    if mo.state_names != mc.state_names or mo.alg_names != mc.alg_names:
        raise AssertionError("closed and open models differ in their states")
    w = ca.MX.sym("w", nx + nz)
    p = ca.MX.sym("p", mc.p.numel())
    om = ca.MX.sym("om")
    u0 = ca.DM(mc.input_vector())
    ode, alg = mc.residual_function(steady=True)(w[:nx], w[nx:], u0, p, 0)
    R = ca.vertcat(ode, alg)
    fR = ca.Function("sens_R", [w, p], [ca.jacobian(R, w), ca.jacobian(R, p)])
    # closed loop x_set → x (relative magnitude: invariant to the in/out scaling of V_set → x_volt)
    Ac, Bc, Cc, Dc = SizingProblem._lin_fn(mc, "x_set_c0", "x")(w, p)
    re, im = freq_response(Ac, Bc, Cc, Dc, om)
    T0 = Dc - ca.mtimes(Cc, ca.solve(Ac, Bc, "lapacklu", {}))
    Fb = (re * re + im * im) / (T0 * T0) - 0.5
    fB = ca.Function("sens_bw", [w, p, om], [Fb, ca.jacobian(Fb, w), ca.jacobian(Fb, p), ca.jacobian(Fb, om)])
    # open loop v_err → v_fb
    Ao, Bo, Co, Do = SizingProblem._lin_fn(mo, "v_err_in", "v_fb")(w, p)
    reL, imL = freq_response(Ao, Bo, Co, Do, om)
    Fc = 0.5 * ca.log(reL * reL + imL * imL)
    PM = 180.0 + ca.atan2(imL, reL) * (180.0 / math.pi)
    fP = ca.Function("sens_pm", [w, p, om], [Fc, ca.jacobian(Fc, w), ca.jacobian(Fc, p), ca.jacobian(Fc, om),
                                             PM, ca.jacobian(PM, w), ca.jacobian(PM, p), ca.jacobian(PM, om)])
    deps = ca.which_depends(ca.vertcat(mc.ode, mc.alg, mc.signals["x"], mo.ode, mo.alg, mo.signals["v_fb"]),
                            mc.p, 1, False)
    return fR, fB, fP, [bool(d) for d in deps]


def _np(v):
    return np.array(ca.DM(v))


def _newton_frequency(fun, w0, p0, om0, tol=1e-12, max_iter=30):
    """Refine the root of F(ω) = fun(w0, p0, ω)[0] (the first output) from ω0 by Newton's method."""
    om = float(om0)
    for _ in range(max_iter):
        out = fun(w0, p0, om)
        F, dF = float(out[0]), float(out[3])
        if dF == 0 or not math.isfinite(dF):
            break
        step = F / dF
        step = max(min(step, 0.2 * om), -0.2 * om)
        om -= step
        if abs(step) <= tol * om:
            break
    return om, float(fun(w0, p0, om)[0])


# ------------------------------------------------------------------------------------------------
# the analysis-code values (and the finite-difference cross-check)
# ------------------------------------------------------------------------------------------------

def _conditions_of(conditions: Conditions, params: ParameterSet) -> Conditions:
    return dataclasses.replace(conditions, temperature=params["T"], supply_pressure=params["p_s"],
                               return_pressure=params["p_r"])


def evaluate_outputs(conditions: Conditions | None = None, params: ParameterSet | None = None,
                     model_options: dict | None = None) -> dict:
    """Bandwidth [Hz], phase margin [deg] and inlet flow per jet pipe [l/min] by the analysis code
    (equilibrium → ``analysis.linearise`` → ``analysis.margins``), plus the crossover frequencies."""
    conditions = Conditions() if conditions is None else conditions
    opts = (default_model_options() if model_options is None else dict(model_options))
    ps = conditions.apply(ParameterSet() if params is None else params)
    opc = operating_point(conditions, ps, drive="closed", model_options=opts)
    mc = margins.analyse(closed_loop(op=opc), loop=False)
    mo = margins.analyse(open_loop(conditions, ps, model_options=opts), loop=True)
    return {"bandwidth": mc.bandwidth_hz, "phase_margin": mo.phase_margin_deg,
            "inlet_flow": opc.signals["q_in1"] * 6e4, "gain_crossover_hz": mo.gain_crossover_hz,
            "gain_margin_db": mo.gain_margin_db}


def finite_difference(name: str, conditions: Conditions | None = None, params: ParameterSet | None = None,
                      model_options: dict | None = None, rel_step: float = 1e-3, outputs=OUTPUTS) -> dict:
    """Central-difference elasticities d ln y / d ln p of ``outputs`` w.r.t. parameter ``name``, each
    side re-solving the equilibrium and the linearisations (one-sided at a registry bound)."""
    if name not in REGISTRY:
        raise ValueError(f"parameter '{name}' is unknown; see `ehsa params` for the valid names")
    conditions = Conditions() if conditions is None else conditions
    ps = conditions.apply(ParameterSet() if params is None else params)
    v = ps[name]
    if v == 0:
        raise ValueError(f"parameter '{name}' is 0: its elasticity is 0 by definition")
    lo, hi = REGISTRY[name].bounds
    h = rel_step * abs(v)
    vp, vm = min(v + h, hi), max(v - h, lo)

    def at(value):
        q = ps.with_values(**{name: value})
        return evaluate_outputs(_conditions_of(conditions, q), q, model_options)

    yp, ym, y0 = at(vp), at(vm), evaluate_outputs(conditions, ps, model_options)
    out = {}
    for k in outputs:
        if yp[k] is None or ym[k] is None or y0[k] is None:
            out[k] = None
            continue
        out[k] = (yp[k] - ym[k]) / (vp - vm) * v / y0[k]
    return out


# ------------------------------------------------------------------------------------------------
# exact sensitivities
# ------------------------------------------------------------------------------------------------


def _per_unit(unit_y: str, unit_p: str) -> str:
    """Unit of dy/dp: "Hz" per "-" is "Hz"; a compound unit of p is bracketed ("Hz/(N·m/m)")."""
    if unit_p in ("-", "", "1"):
        return unit_y
    return f"{unit_y}/({unit_p})" if any(c in unit_p for c in "/·*^ ") else f"{unit_y}/{unit_p}"

def sensitivities(conditions: Conditions | None = None, params: ParameterSet | None = None,
                  model_options: dict | None = None, outputs=OUTPUTS) -> SensitivityResult:
    """Exact elasticities of ``outputs`` (subset of :data:`OUTPUTS`) w.r.t. every model parameter.

    Parameters
    ----------
    conditions : Conditions
        Operating condition (applied on top of ``params``).
    params : ParameterSet
        Parameter overrides.
    model_options : dict
        Structural options for ``get_model`` (default: those of the default requirements).
    """
    outputs = list(outputs)
    for o in outputs:
        if o not in OUTPUTS:
            raise ValueError(f"output '{o}' is unknown; valid: {', '.join(OUTPUTS)}")
    conditions = Conditions() if conditions is None else conditions
    opts = (default_model_options() if model_options is None else dict(model_options))
    ps = conditions.apply(ParameterSet() if params is None else params)
    mc = get_model(drive="closed", fluid=conditions.fluid, **opts)
    mo = get_model(drive="open", fluid=conditions.fluid, **opts)
    fR, fB, fP, deps = _functions(mc, mo)
    x0, z0 = equilibrium(mc, ps, mc.input_vector())
    w0 = np.concatenate([x0, z0])
    p0 = mc.parameter_vector(ps)
    Rw, Rp = (_np(v) for v in fR(w0, p0))
    Wp = -np.linalg.solve(Rw, Rp)                       # dw/dp (scaled w), n_w × n_p
    ref = evaluate_outputs(conditions, ps, opts)
    values, derivs, checks = {}, {}, {}
    if "bandwidth" in outputs:
        if ref["bandwidth"] is None:
            raise ValueError("the closed loop has no −3 dB bandwidth at this point (no sensitivity)")
        om, res = _newton_frequency(fB, w0, p0, 2 * math.pi * ref["bandwidth"])
        _, Fw, Fp, Fo = (_np(v) for v in fB(w0, p0, om))
        dom = -(Fp + Fw @ Wp).ravel() / float(Fo.ravel()[0])
        values["bandwidth"] = om / (2 * math.pi)
        derivs["bandwidth"] = dom / (2 * math.pi)
        checks["bandwidth"] = {"frequency_hz": om / (2 * math.pi), "residual": res,
                               "analysis_bandwidth_hz": ref["bandwidth"]}
    if "phase_margin" in outputs:
        if ref["gain_crossover_hz"] is None:
            raise ValueError("the open loop has no gain crossover at this point (no phase margin)")
        om, res = _newton_frequency(fP, w0, p0, 2 * math.pi * ref["gain_crossover_hz"])
        _, Fw, Fp, Fo, PM, Pw, Pp, Po = (_np(v) for v in fP(w0, p0, om))
        dom = -(Fp + Fw @ Wp).ravel() / float(Fo.ravel()[0])
        values["phase_margin"] = float(PM.ravel()[0])
        derivs["phase_margin"] = (Pp + Pw @ Wp).ravel() + float(Po.ravel()[0]) * dom
        checks["phase_margin"] = {"frequency_hz": om / (2 * math.pi), "residual": res,
                                  "analysis_phase_margin_deg": ref["phase_margin"]}
    if "inlet_flow" in outputs:
        nx = mc.x.numel()
        iq = mc.alg_names.index("q_in1")
        sc = mc.alg_scale[iq] * 6e4
        values["inlet_flow"] = float(w0[nx + iq] * sc)
        derivs["inlet_flow"] = Wp[nx + iq, :] * sc
        checks["inlet_flow"] = {"analysis_inlet_flow_lpm": ref["inlet_flow"]}
    names = mc.param_names
    skipped = [n for n, d in zip(names, deps) if not d]
    tables = {}
    for o in outputs:
        y = values[o]
        unit_y = _LABEL[o][1]
        rows = []
        for i, n in enumerate(names):
            if not deps[i]:
                continue
            reg = REGISTRY[n]
            d = float(derivs[o][i])
            rows.append({"name": n, "value": float(p0[i]), "unit": reg.unit, "group": reg.group,
                         "elasticity": float(p0[i] * d / y) if y != 0 else None,
                         "derivative": d, "derivative_unit": _per_unit(unit_y, reg.unit)})
        rows.sort(key=lambda r: -abs(r["elasticity"] or 0.0))
        tables[o] = rows
    cond = {"fluid": conditions.fluid, "temperature_k": ps["T"], "supply_pressure_pa": ps["p_s"],
            "return_pressure_pa": ps["p_r"]}
    return SensitivityResult(values=values, tables=tables, skipped=skipped, conditions=cond,
                             model_options=opts, checks=checks)
