"""Time-domain simulation of the EHSA DAE with CasADi's IDAS integrator (thesis §3.1).

Façade::

    from analysis import simulate, Step, Conditions
    res = simulate(Step(1.5e-3), t_end=1.0)
    res["x"]          # rod position [m] on res.t

Runs start from a consistent equilibrium (rod at the initial set point,
chamber pressures at the null balance), found by a Newton rootfinder on the
full DAE (``equilibrium``).  The horizon is integrated in chunks (10 000 output
points each by default: a 1-s run at the default 0.1-ms spacing is one IDAS call)
by one integrator whose DAE is time-scaled (the output spacing and a time offset
are parameters); a chunk that fails is re-run in 500-point pieces, so a failure
reports the time reached (to within one piece) and the last good state, and
partial results are never returned.

Speed (issue 14): the integrator is built once per model and tolerance and
reused for every output spacing, chunk and run; it is compiled to machine code
by CasADi's ``jit`` and cached on disk (``analysis.compiled``; ``EHSA_COMPILE=0``
or a machine without a C compiler runs the same integrator interpreted).  The
DAE that IDAS evaluates has its parameter-only terms hoisted out (``hoist_parameter_terms``:
fluid properties, areas, gains, computed once per run instead of at every residual and Jacobian
call; the same numbers, ≈ 13 % less CPU on the sine).  The named output signals are evaluated only
when asked for (``SimulationResult``).
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
import re
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ehsa_sym import fluid as fluid_mod
from ehsa_sym.model import SETPOINT_INPUTS, EHSAModel, build_model
from ehsa_sym.parameters import REGISTRY, ParameterSet

from .signals import Step, as_signal

__all__ = ["Conditions", "SimulationError", "SimulationResult", "simulate", "equilibrium", "get_model",
           "ScasSchedule"]


DEFAULT_RTOL = 1e-4     # IDAS relative tolerance of simulate() (rod within 0.05 µm of a 1e-10 reference)
DEFAULT_ATOL = 1e-5     # IDAS absolute tolerance on the O(1)-scaled states
MAX_OUTPUT_POINTS = 2_000_000   # ≈ 80 doubles per point (states, signals, inputs): ≈ 1.3 GB at the limit


class SimulationError(RuntimeError):
    """The integrator failed; carries the scenario, the time reached and the last good state.

    Attributes
    ----------
    t_reached : float or None
        Time [s] of ``last_state`` (the last output point integrated without error).
    last_state : dict or None
        Differential states (SI) at ``t_reached``.
    t_failed : float or None
        Time [s] at which IDAS gave up, when it reported one (inside the failing chunk).
    cause : str or None
        Failure kind: ``"too much work"``, ``"error test"``, ``"convergence"``, ``"residual"``,
        ``"non-finite"``, ``"initial conditions"``, ``"equilibrium"`` (no starting point) or ``"other"``.
    """

    def __init__(self, message, t_reached=None, last_state=None, t_failed=None, cause=None):
        super().__init__(message)
        self.t_reached = t_reached
        self.last_state = last_state
        self.t_failed = t_failed
        self.cause = cause


# IDAS return flags → (kind, likely cause in the EHSA model)
_FAILURE_KINDS = (
    ("IDA_TOO_MUCH_WORK", "too much work",
     "more than max_num_steps steps in one output interval: a very fast or chattering mode (a stiff contact -- "
     "end stop or jet-pipe stop --, a friction or saturation corner narrower than the motion) or an unstable loop"),
    ("IDA_ERR_FAIL", "error test",
     "the local error test failed repeatedly at the minimum step: a near-discontinuity (a contact or saturation "
     "corner much sharper than the step size) or a state running away"),
    ("IDA_CONV_FAIL", "convergence",
     "the Newton corrector did not converge: a nearly singular or badly scaled Jacobian, e.g. a chamber "
     "cavitating (the entrained-air bulk modulus collapses at low pressure) or the algebraic flow balance "
     "losing its solution"),
    ("IDA_LINESEARCH_FAIL", "initial conditions",
     "no consistent initial algebraic state (calc_ic line search failed): the chunk starts far from the "
     "algebraic manifold"),
    ("IDA_NO_RECOVERY", "initial conditions",
     "no consistent initial algebraic state (calc_ic could not recover from a residual failure)"),
    ("IDA_RES_FAIL", "residual", "the residual could not be evaluated (non-finite value at a trial state)"),
    ("IDA_FIRST_RES_FAIL", "residual", "the residual is not finite at the start of the chunk"),
    ("IDA_REP_RES_ERR", "residual", "the residual failed repeatedly (non-finite values at trial states)"),
    ("non-finite state", "non-finite", "the integrated state became non-finite"),
)


def _classify_failure(text: str):
    """(kind, likely cause) of an IDAS failure from the exception text."""
    for flag, kind, cause in _FAILURE_KINDS:
        if flag in text:
            return kind, cause
    return "other", "an integrator failure of an unlisted kind; check the inputs and the smoothing widths"


@contextlib.contextmanager
def _captured_stderr():
    """Capture what IDAS prints during the block, from Python's ``sys.stderr`` and from fd 2.

    IDAS reports each failure itself (``At t = ... the corrector convergence
    failed ...``): through CasADi's message hook, which writes to Python's
    ``sys.stderr``, or straight to file descriptor 2 from C.  A CLI must keep
    stderr to one line per error, so both are captured; the text is handed
    back (``box["text"]``) so the time IDAS reached can go into the error
    message.  If fd 2 cannot be duplicated, only ``sys.stderr`` is captured.
    """
    import io
    box = {"text": ""}
    py_buf = io.StringIO()
    try:
        saved = os.dup(2)
        tmp = tempfile.TemporaryFile()
    except OSError:
        saved, tmp = None, None
    try:
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError, OSError):
            pass
        if saved is not None:
            os.dup2(tmp.fileno(), 2)
        try:
            with contextlib.redirect_stderr(py_buf):
                yield box
        finally:
            if saved is not None:
                os.dup2(saved, 2)
                tmp.seek(0)
                box["text"] = tmp.read().decode("utf-8", errors="replace")
            box["text"] = py_buf.getvalue() + box["text"]
    finally:
        if saved is not None:
            os.close(saved)
            tmp.close()


_AT_T = re.compile(r"At t\s*=\s*([-+0-9.eE]+)")


@dataclass(frozen=True)
class Conditions:
    """Operating condition (SI units: K, Pa).

    Parameters
    ----------
    fluid : str
        Hydraulic fluid name (see ``ehsa_sym.fluid.FLUID_NAMES``).
    temperature : float
        Fluid temperature [K].
    supply_pressure, return_pressure : float
        [Pa], absolute.
    """
    fluid: str = fluid_mod.DEFAULT_FLUID
    temperature: float = 293.15
    supply_pressure: float = 17e6
    return_pressure: float = 0.3e6

    def validate(self) -> "fluid_mod.Fluid":
        fl = fluid_mod.get_fluid(self.fluid)
        try:
            t = float(self.temperature)
        except (TypeError, ValueError):
            raise ValueError(f"temperature = {self.temperature!r} is not a number") from None
        fluid_mod.check_temperature(fl, t)
        return fl

    def apply(self, params: ParameterSet) -> ParameterSet:
        self.validate()
        # a temperature converted from °C sits a rounding error outside the range ends
        # (−40 + 273.15 = 233.14999999999998): snap it, with the fluid check's 1e-9 K tolerance
        t = float(self.temperature)
        lo, hi = REGISTRY["T"].bounds
        t = lo if lo - 1e-9 <= t < lo else hi if hi < t <= hi + 1e-9 else t
        return params.with_values(T=t, p_s=self.supply_pressure, p_r=self.return_pressure)


@functools.lru_cache(maxsize=32)
def get_model(drive="closed", fluid=fluid_mod.DEFAULT_FLUID, n_jet_pipes=2, torque_law="simplified",
              include_load=True, cylinder_compliance=False, springs="caged", receiver_model="momentum",
              friction_law="lugre") -> EHSAModel:
    """Build (once, cached) the model for these structural options."""
    return build_model(n_jet_pipes=n_jet_pipes, fluid=fluid_mod.get_fluid(fluid).name, drive=drive,
                       torque_law=torque_law, include_load=include_load, cylinder_compliance=cylinder_compliance,
                       springs=springs, receiver_model=receiver_model, friction_law=friction_law)


# ------------------------------------------------------------------------------------------------
# equilibrium
# ------------------------------------------------------------------------------------------------

def _invert_orifice(q, k, p_cr):
    """Δp ≥ 0 that passes q ≥ 0 through q = k·Δp/(Δp² + p_cr²)^¼ (closed form of the regularised law)."""
    y4 = (q / k) ** 4
    return math.sqrt(0.5 * (y4 + math.sqrt(y4 * y4 + 4.0 * y4 * p_cr * p_cr)))


def _bracketed_root(f, a: float, b: float, xtol: float = 1e-14, rtol: float = 1e-12, maxiter: int = 300) -> float:
    """Root of a continuous scalar ``f`` on a bracket [a, b] (f(a)·f(b) ≤ 0).

    Regula falsi with the Illinois modification (the retained end's value is halved when the same end
    is kept twice, which restores superlinear convergence), with a bisection step whenever the
    interpolated point would shrink the bracket by less than half.  It stops when the bracket is
    narrower than ``xtol + rtol·|x|``.  (A few lines here in place of ``scipy.optimize.brentq``, whose
    import costs ≈ 0.3 s of a fresh process's first ``simulate``.)
    """
    fa, fb = f(a), f(b)
    if fa == 0:
        return a
    if fb == 0:
        return b
    if fa * fb > 0:
        raise ValueError(f"bracket [{a:g}, {b:g}] does not change sign: f = {fa:g}, {fb:g}")
    side = 0
    for _ in range(maxiter):
        width = abs(b - a)
        c = (a * fb - b * fa) / (fb - fa)
        if not (min(a, b) < c < max(a, b)):
            c = 0.5 * (a + b)
        fc = f(c)
        if fc == 0:
            return c
        if fc * fb < 0:          # root in [c, b]: a ← c
            a, fa = c, fc
            if side == -1:
                fb *= 0.5
            side = -1
        else:                    # root in [a, c]: b ← c
            b, fb = c, fc
            if side == 1:
                fa *= 0.5
            side = 1
        if abs(b - a) > 0.5 * width:         # slow progress: bisect
            m = 0.5 * (a + b)
            fm = f(m)
            if fm == 0:
                return m
            if fm * fb < 0:
                a, fa = m, fm
            else:
                b, fb = m, fm
            side = 0
        if abs(b - a) <= xtol + rtol * abs(0.5 * (a + b)):
            break
    return 0.5 * (a + b)


def _null_chain(model: EHSAModel, pv: dict, opening: float):
    """Null-point flow and pressures of one jet pipe at x_jp = 0: (q, p_n, p_jp, p_c).

    Solves the series chain solenoid valve → pipe → nozzle → two receivers →
    two spills → return with the model's own regularised orifice and pipe laws
    at the run's temperature, so the guess is right both for turbulent
    orifices (warm, thin fluid) and for nearly laminar ones (cold soak: at
    −40 °C MIL-PRF-83282's p_cr of the receivers is several MPa).
    """
    from ehsa_sym import fluid as fluid_mod_, hydraulics, jet_pipe
    ps, pr = pv["p_s"], pv["p_r"]
    T = pv["T"]
    rho = float(fluid_mod_.density(model.fluid, T, 0.5 * (ps + pr)))
    nu = float(fluid_mod_.kinematic_viscosity(model.fluid, T))
    momentum = model.receiver_model == "momentum"
    a_dx, _, a_rdx, _ = (float(a) for a in jet_pipe.receiver_areas(pv, 0.0))
    a_jet = math.pi * pv["d_jet"] ** 2 / 4
    a_va = pv["A_va"] * min(max(opening, 0.0), 1.0)
    root = math.sqrt(2.0 / rho)
    pcr = lambda cd, d: float(hydraulics.orifice_p_cr(rho, nu, cd, d, pv["Re_cr"]))
    k_va, c_va = pv["Cd_va"] * a_va * root, pcr(pv["Cd_va"], math.sqrt(4 * pv["A_va"] / math.pi))
    cd_noz = pv["Cd_jet"] if momentum else pv["C_eff"]
    k_jet, c_jet = cd_noz * a_jet * root, pcr(cd_noz, pv["d_jet"])
    k_r, c_r = pv["Cd_r"] * a_dx * root, pcr(pv["Cd_r"], pv["d_r"])
    k_s = pv["Cd_rs"] * a_rdx * root

    def pipe(q):
        return float(hydraulics.pipe_pressure_drop(q, rho, nu, pv["L_pipe"], pv["D_pipe"],
                                                   pv["eps_pipe"] / pv["D_pipe"], pv["Re_lam"], pv["Re_turb"],
                                                   pv["K_bend"]))

    if momentum:
        if k_va <= 0:
            return 0.0, pr, pr, pr
        excess_m = lambda q: _invert_orifice(q, k_va, c_va) + pipe(q) + _invert_orifice(q, k_jet, c_jet) - (ps - pr)
        q_hi = 1e-6
        while excess_m(q_hi) < 0 and q_hi < 1.0:
            q_hi *= 4
        q = _bracketed_root(excess_m, 0.0, q_hi, xtol=1e-16, rtol=1e-12)
        p_n = ps - _invert_orifice(q, k_va, c_va) - pipe(q)
        p_t = float(jet_pipe.captured_total_pressure(pv, q, rho, pr))
        return q, p_n, p_t, float(jet_pipe.blocked_receiver_pressures(pv, 0.0, q, rho, pr)[0])

    def drops(q):
        d_va = _invert_orifice(q, k_va, c_va)
        return (d_va, pipe(q), _invert_orifice(q, k_jet, c_jet), _invert_orifice(q / 2, k_r, c_r),
                _invert_orifice(q / 2, k_s, c_r))

    ks = (k_va, k_jet, k_r, k_s)          # elements upstream of p_n, p_jp, p_c and of the return
    if min(ks) <= 0:
        # a closed element (SCAS off, or a jet that covers or misses the receivers): no flow; each node
        # sits at p_r if an open path leads to return, else at p_s if one leads to supply
        nodes = []
        for i in range(3):
            to_return = all(k > 0 for k in ks[i + 1:])
            to_supply = all(k > 0 for k in ks[:i + 1])
            nodes.append(pr if to_return else ps if to_supply else 0.5 * (ps + pr))
        return (0.0, *nodes)
    excess = lambda q: sum(drops(q)) - (ps - pr)
    q_hi = 1e-6
    while excess(q_hi) < 0 and q_hi < 1.0:
        q_hi *= 4
    q = _bracketed_root(excess, 0.0, q_hi, xtol=1e-16, rtol=1e-12)
    d_va, d_pipe, d_jet, d_rec, d_spill = drops(q)
    p_n = ps - d_va - d_pipe
    return q, p_n, p_n - d_jet, pr + d_spill


def _contact_rest(model: EHSAModel, pv: dict, which: str, drive: float) -> float:
    """Rest position [m] on a travel stop, from the model's own force laws (a guess for Newton).

    ``which="x_jp"``: the armature at coil current ``drive`` [A] (torque = flexure + stop torque);
    ``which="x"``: the rod under load pressure ``drive`` [Pa] (pressure force = springs + end stop).
    The stops' contact laws are steep; starting Newton on them from the stop position itself leaves
    force residuals of 10⁴ N that it cannot recover from.
    """
    from ehsa_sym import actuator, jet_pipe, torque_motor
    if which == "x_jp":
        f = lambda x: float(jet_pipe.armature_acceleration(
            pv, torque_motor.torque(pv, drive, x / pv["k_a"], model.torque_law), x, 0.0))
        lim = pv["k_jp_sat"] * pv["x_jp_max"]
    else:
        area = float(actuator.piston_area(pv))
        f = lambda x: drive * area - float(actuator.spring_force(pv, x, model.springs)) \
            - float(actuator.end_stop_force(pv, x, 0.0))
        lim = float(actuator.end_stop_position(pv))
    sg = math.copysign(1.0, drive)
    a, b = 0.0, sg * 1.5 * lim
    if f(a) * f(b) > 0:
        return sg * lim
    return _bracketed_root(f, min(a, b), max(a, b), xtol=1e-14)


def _initial_guess(model: EHSAModel, pv: dict, inputs: np.ndarray):
    """Physical first guess of [x; z] (scaled) for the Newton iteration.

    The null pressures come from the series chain of regularised orifices
    (solenoid valve, pipe, nozzle, receiver inflow areas, receiver-to-return
    areas) at x_jp = 0, evaluated with the fluid's density and viscosity
    (``_null_chain``).
    """
    opening = 1.0
    if "scas" in model.input_names:
        opening = float(inputs[model.input_names.index("scas")])
    q, p_n, p_jp, p_c = _null_chain(model, pv, opening)
    x_set0 = 0.0
    if "x_set_c0" in model.input_names:
        x_set0 = float(inputs[model.input_names.index("x_set_c0")])
    lem = pv["k_LeM"] * pv["L_la"]
    x_rod = min(max(x_set0, -lem), lem)        # a set point beyond the stroke leaves the rod on its end stop
    guess_x = {"p1": p_c, "p2": p_c, "x": x_rod, "s_va": opening,
               "y_fb": pv["v_fb_max"] / pv["L_la"] * x_rod, "x_load": x_rod}
    if abs(x_set0) > lem and opening > 0 and "I_pi" in model.state_names:
        # held on the stop: the loop saturates, the jet pipe sits on its own stop and the load pressure
        # presses the rod into the end stop (a guess near the corner of the stop's contact law)
        sg = math.copysign(1.0, x_set0)
        i_sat = sg * pv["k_amp"] * pv["v_max"] / pv["R_coil"]
        x_jp = _contact_rest(model, pv, "x_jp", i_sat)
        if model.receiver_model == "momentum":
            from ehsa_sym import fluid as fluid_mod_, jet_pipe
            rho = float(fluid_mod_.density(model.fluid, pv["T"], 0.5 * (pv["p_s"] + pv["p_r"])))
            b1, b2 = (float(v) for v in jet_pipe.blocked_receiver_pressures(pv, x_jp, q, rho, pv["p_r"]))
            hi, lo = max(b1, b2), min(b1, b2)           # the fed and the drained receiver, blocked
        else:
            hi, lo = p_c + 0.8 * (p_jp - p_c), pv["p_r"] + 0.1 * (p_c - pv["p_r"])
        # the integral held just inside its clamp (the clamp term then vanishes), the output saturated
        guess_x.update(I_pi=sg * (pv["v_max"] - 5 * pv["w_sat"]), p1=hi if sg > 0 else lo, p2=lo if sg > 0 else hi)
        guess_x.update({f"i_sv{k}": i_sat for k in range(1, model.n_jet_pipes + 1)})
        guess_x.update({f"x_jp{k}": x_jp for k in range(1, model.n_jet_pipes + 1)})
        guess_x["x"] = _contact_rest(model, pv, "x", (guess_x["p1"] - guess_x["p2"]))
        guess_x["x_load"] = guess_x["x"]
        guess_x["y_fb"] = pv["v_fb_max"] / pv["L_la"] * guess_x["x"]
    xs = np.zeros(len(model.state_names))
    for i, n in enumerate(model.state_names):
        xs[i] = p_n if n.startswith("p_n") else guess_x.get(n, 0.0)
    zs = np.zeros(len(model.alg_names))
    for i, n in enumerate(model.alg_names):
        zs[i] = q if n.startswith("q_in") else p_jp
    return xs / model.state_scale, zs / model.alg_scale


@functools.lru_cache(maxsize=64)
def _rootfinders(model: EHSAModel):
    w = ca.vertcat(model.x, model.z)
    pu = ca.vertcat(model.p, model.u)
    g = ca.substitute(ca.vertcat(model.ode_steady, model.alg), model.t, ca.SX(0))
    res = ca.Function("eq_res", [w, pu], [g])
    quiet = {"show_eval_warnings": False}     # a NaN at a trial point is handled here, not printed
    newton = ca.rootfinder("eq_newton", "newton", res, {"abstol": 1e-10, "max_iter": 60, "error_on_fail": True,
                                                         **quiet})
    kinsol = ca.rootfinder("eq_kinsol", "kinsol", res, {"abstol": 1e-10, "max_iter": 300, "error_on_fail": True,
                                                           "strategy": "linesearch",
                                                           "disable_internal_warnings": True, **quiet})
    nlp = {"x": w, "p": pu, "f": 0.5 * ca.sumsqr(g)}
    ipopt = ca.nlpsol("eq_ipopt", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False,
                                                  "ipopt.tol": 1e-16, "ipopt.max_iter": 500,
                                                  "ipopt.sb": "yes", **quiet})
    return res, newton, kinsol, ipopt


_LAST_EQUILIBRIUM: dict = {}


def _physical(model: EHSAModel, w) -> bool:
    """Every pressure state above 0 Pa abs.  A root with a chamber at or below vacuum is spurious: there
    the entrained-air bulk modulus vanishes, so dp/dt = 0 holds whatever the flow imbalance."""
    for i, n in enumerate(model.state_names):
        if (n in ("p1", "p2") or n.startswith("p_n")) and not w[i] * model.state_scale[i] > 0:
            return False
    return True


def _solve_from(model, start, pu):
    """Newton, then KINSOL, from ``start``; the solution or None."""
    res, newton, kinsol, _ = _rootfinders(model)
    for solver in (newton, kinsol):
        try:
            cand = np.array(solver(start, pu)).ravel()
        except RuntimeError:
            continue
        if np.all(np.isfinite(cand)) and np.max(np.abs(np.array(res(cand, pu)))) < 1e-6 and _physical(model, cand):
            return cand
    return None


def _continuation(model: EHSAModel, pv: dict, pvec, inputs, min_step=1.0 / 512):
    """Equilibrium by continuation u(λ) = u₀ + λ·(u − u₀), λ: 0 → 1, from the set point 0.

    The step in λ doubles after a success and halves after a failure; None if
    it falls below ``min_step`` or the null itself cannot be solved.
    """
    if "x_set_c0" not in model.input_names:
        return None
    u0 = np.array(inputs, dtype=float)
    u0[model.input_names.index("x_set_c0")] = 0.0
    xg, zg = _initial_guess(model, pv, u0)
    w = _solve_from(model, np.concatenate([xg, zg]), np.concatenate([pvec, u0]))
    if w is None:
        return None
    lam, step = 0.0, 0.25
    while lam < 1.0:
        nxt = min(1.0, lam + step)
        cand = _solve_from(model, w, np.concatenate([pvec, u0 + nxt * (inputs - u0)]))
        if cand is None:
            step *= 0.5
            if step < min_step:
                return None
            continue
        w, lam, step = cand, nxt, min(2 * step, 0.5)
    return w


def equilibrium(model: EHSAModel, params: ParameterSet | None = None, inputs=None):
    """Steady state of the full DAE for constant inputs.

    Tries Newton, then KINSOL with line search, then a continuation in the
    set point from the null (whose guess is exact; it finds, e.g., the rod held
    in the end stop by a set point beyond it), then Ipopt on the squared
    residual (the fallback of a rootfinder that fails far from the solution).

    Returns
    -------
    x0, z0 : numpy.ndarray
        Scaled differential and algebraic values (multiply by
        ``model.state_scale``/``model.alg_scale`` for SI).
    """
    params = ParameterSet() if params is None else params
    inputs = model.input_vector() if inputs is None else np.asarray(inputs, dtype=float)
    pv = params.to_dict()
    pvec = model.parameter_vector(params)
    res, newton, kinsol, ipopt = _rootfinders(model)
    xg, zg = _initial_guess(model, pv, inputs)
    w0 = np.concatenate([xg, zg])
    pu = np.concatenate([pvec, inputs])
    sol = None
    starts = [w0] + ([_LAST_EQUILIBRIUM[id(model)]] if id(model) in _LAST_EQUILIBRIUM else [])
    for solver in (newton, kinsol):
        for start in starts:
            try:
                cand = np.array(solver(start, pu)).ravel()
            except RuntimeError:
                continue
            if np.all(np.isfinite(cand)) and np.max(np.abs(np.array(res(cand, pu)))) < 1e-6 and _physical(model, cand):
                sol = cand
                break
        if sol is not None:
            break
    if sol is None:
        sol = _continuation(model, pv, pvec, inputs)
    if sol is None:
        r = ipopt(x0=w0, p=pu)
        cand = np.array(r["x"]).ravel()
        try:
            cand = np.array(newton(cand, pu)).ravel()
        except RuntimeError:
            pass
        resid = np.max(np.abs(np.array(res(cand, pu))))
        if not np.isfinite(resid) or resid > 1e-6 or not _physical(model, cand):
            raise SimulationError(f"no equilibrium found (residual {resid:.3g}) for inputs "
                                  f"{dict(zip(model.input_names, inputs))}")
        sol = cand
    _LAST_EQUILIBRIUM[id(model)] = sol
    nx = len(model.state_names)
    return sol[:nx], sol[nx:]


# ------------------------------------------------------------------------------------------------
# result
# ------------------------------------------------------------------------------------------------

@dataclass
class SimulationResult:
    """Time vector and every named signal (SI units).

    Index with a signal name (``res["x"]``); ``res.signals`` is a read-only mapping of every named
    signal, each computed on first access (a state is read as is, any other is evaluated over the
    output points when first asked for; ``items()``, ``values()`` and ``to_csv`` evaluate all in one
    pass): a caller that reads only the rod position pays for no output evaluation.
    """
    t: np.ndarray
    signals: Mapping
    states: np.ndarray
    alg: np.ndarray
    model_options: dict
    params: ParameterSet
    scenario: str = ""
    stats: dict = field(default_factory=dict)

    def __getitem__(self, name):
        return self.signals[name]

    def __contains__(self, name):
        return name in self.signals

    @property
    def names(self):
        return list(self.signals)

    def final_state(self):
        """(x, z) at the last output point in the scaled units of ``simulate(initial=...)``: the start of
        a run that continues this one (a new IDAS start, as at every chunk boundary)."""
        sig = self.signals
        if hasattr(sig, "_X"):
            return np.array(sig._X[:, -1]), np.array(sig._Z[:, -1])
        raise ValueError("final_state needs a result of simulate() (its scaled states)")

    def to_csv(self, path, names=None):
        """Write t and the signals (SI) to CSV, atomically."""
        from .io import atomic_write_text
        names = self.names if names is None else list(names)
        if hasattr(self.signals, "evaluate"):
            self.signals.evaluate(names)
        cols = np.column_stack([self.t] + [self.signals[n] for n in names])
        row = ",".join(["{:.9g}"] * cols.shape[1])       # the same text as numpy.savetxt(fmt="%.9g"), faster
        text = ",".join(["t"] + names) + "\n" + "\n".join([row.format(*r) for r in cols.tolist()]) + "\n"
        atomic_write_text(path, text)


# ------------------------------------------------------------------------------------------------
# integration
# ------------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=16)
def _dae_digest(model: EHSAModel) -> str:
    """SHA-256 of the serialised DAE (every equation and its structure): the model part of a cache key."""
    import hashlib
    d = model.dae()
    f = ca.Function("ehsa_dae", [d["x"], d.get("z", ca.SX(0, 1)), d["p"], d["u"], d["t"]],
                    [d["ode"], d.get("alg", ca.SX(0, 1))])
    return hashlib.sha256(f.serialize().encode()).hexdigest()


# Absolute tolerance of a state relative to the scalar ``atol`` (which applies to the O(1)-scaled states):
# the rod and load velocities are held 10× tighter, so that a velocity error sustained for 0.1 s moves the
# rod by no more than the position's own tolerance (atol·x_scale = 10 nm at the default).  Without it a rod
# held by stiction creeps: SCAS-off recentring on opposed springs ended 7 µm off a 1e-10 reference (0.02 µm
# with it), for ≈ 5 % more steps on the sine.  Every other state keeps the scalar atol: loosening any one of
# them 100× changed the 0.2-s sine's step count by under 7 % (measured for issue 14).
STATE_ATOL_FACTOR = {"v": 0.1, "v_load": 0.1}


def state_tolerances(model: EHSAModel, atol: float) -> list:
    """Absolute tolerances of [x; z] (scaled units): ``atol`` times ``STATE_ATOL_FACTOR`` of each state."""
    names = list(model.state_names) + list(model.alg_names)
    return [float(atol) * STATE_ATOL_FACTOR.get(n, 1.0) for n in names]


def hoist_parameter_terms(p: ca.SX, others: list, outputs: list):
    """Split ``outputs(p, others)`` into parameter terms ``q = g(p)`` and ``outputs(q, others)``.

    Every subexpression that depends on the parameters ``p`` alone (fluid properties at the run's
    temperature, areas, gains, the nozzle's critical pressure: ≈ 27 % of the EHSA residual's operations,
    among them power laws and exponentials) is computed once per run by ``g`` instead of at every residual
    and Jacobian call inside IDAS.  The outputs are rebuilt operation by operation from the SX algorithm of
    ``outputs``, with each parameter-only operand of a state-dependent operation replaced by one new symbol
    of ``q``: the same operations on the same values, so the results are the same to rounding.

    Parameters
    ----------
    p : casadi.SX
        Parameter symbols (purely symbolic column).
    others : list of casadi.SX
        The other inputs (states, inputs, time; purely symbolic).
    outputs : list of casadi.SX
        Expressions of ``p`` and ``others``.

    Returns
    -------
    (q, g, new_outputs)
        ``q``: the new parameter symbols (column); ``g``: ``casadi.Function`` p → q; ``new_outputs``: the
        outputs as expressions of ``q`` and ``others`` (same sparsity).
    """
    f = ca.Function("ehsa_hoist", [p] + list(others), list(outputs))
    ins = [p] + list(others)
    work = {}                         # work index → (SX value, parameter-only?, producing instruction)
    hoisted = {}                      # producing instruction → symbol of q
    q_syms, q_exprs = [], []
    outs = [[None] * o.nnz() for o in outputs]

    def operand(j):
        val, p_only, src = work[j]
        if not p_only or val.is_constant():
            return val
        if src not in hoisted:
            s = ca.SX.sym(f"q_{len(q_syms)}")
            hoisted[src] = s
            q_syms.append(s)
            q_exprs.append(val)
        return hoisted[src]

    for k in range(f.n_instructions()):
        op, i, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            work[o[0]] = (ins[i[0]].nz[i[1]], i[0] == 0, k)
        elif op == ca.OP_CONST:
            work[o[0]] = (ca.SX(f.instruction_constant(k)), True, k)
        elif op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = operand(i[0])
        else:
            args = [work[j] for j in i]
            if all(a[1] for a in args):       # parameter-only: part of g
                vals = [a[0] for a in args]
                dep = True
            else:
                vals = [operand(j) for j in i]
                dep = False
            val = ca.SX.unary(op, vals[0]) if len(vals) == 1 else ca.SX.binary(op, vals[0], vals[1])
            work[o[0]] = (val, dep, k)
    new = []
    for o, nz in zip(outputs, outs):
        e = ca.SX(o.sparsity())
        for kk, v in enumerate(nz):
            e.nz[kk] = ca.SX(0) if v is None else v
        new.append(e)
    q = ca.vertcat(*q_syms) if q_syms else ca.SX(0, 1)
    g = ca.Function("ehsa_parameter_terms", [p], [ca.vertcat(*q_exprs) if q_exprs else ca.SX(0, 1)])
    return q, g, new


@functools.lru_cache(maxsize=16)
def _hoisted_dae(model: EHSAModel):
    """The model's DAE with its parameter-only terms hoisted: (q, g, ode, alg) (``hoist_parameter_terms``)."""
    dae = model.dae()
    others = [dae["x"], dae.get("z", ca.SX(0, 1)), model.u, model.t]
    outs = [dae["ode"], dae.get("alg", ca.SX(0, 1))]
    q, g, (ode, alg) = hoist_parameter_terms(dae["p"], others, outs)
    return q, g, ode, alg


class _GridIntegrator:
    """The output-grid integrator of ``simulate``: ``F(x0, z0, p=[params; t_off], u)`` on ``n_out`` steps of h
    (IDAS itself gets [q; t_off; h], q = ``terms(params)`` the hoisted parameter terms).

    Wraps one time-scaled IDAS integrator (``_scaled_integrator``) that runs on the unit grid
    τ = 0, 1, …, n_out with t = t_off + h·τ and dx/dτ = h·f: the output spacing h is a parameter, so one
    integrator (compiled once, cached on disk) serves every output spacing and chunk length.  Time
    scaling leaves IDAS's error test unchanged (the same states, the same tolerances); only the step
    sizes are expressed in units of h.
    """

    def __init__(self, F, h: float, how: str, terms=None):
        self.F = F
        self.h = float(h)
        self.how = how
        self.terms = terms
        self._last_stats = None
        self._last_terms = (None, None)

    def integrator_parameters(self, p) -> np.ndarray:
        """IDAS's parameter vector [q; t_off; h] for ``p`` = [model parameters; t_off]: q = the hoisted
        parameter terms of the model parameters (``hoist_parameter_terms``; computed once per parameter
        vector and kept), or the model parameters themselves when nothing is hoisted."""
        p = np.asarray(p, dtype=float).ravel()
        head = p[:-1]
        if self.terms is not None:
            key = head.tobytes()
            if self._last_terms[0] != key:
                self._last_terms = (key, np.asarray(self.terms(head), dtype=float).ravel())
            head = self._last_terms[1]
        return np.concatenate([head, p[-1:], [self.h]])

    def __call__(self, x0, z0, p, u):
        self._last_stats = None
        return self.F(x0=x0, z0=z0, p=self.integrator_parameters(p), u=u)

    def run(self, x0, z0, p, u, x_rows=None, z_rows=None):
        """States on the chunk's grid, (X, Z) as numpy arrays (n_x × n_out+1, n_z × n_out+1).

        Through CasADi's buffer interface: IDAS reads the inputs from and writes the outputs into numpy
        memory directly (no DM round trip; ≈ 0.6 ms a chunk saved on the 1-s step).  ``x_rows``,
        ``z_rows``: C-contiguous (n_out+1) × n arrays to write into (one row per output point, IDAS's own
        layout; e.g. a row slice of the run's state array), returned transposed (views).  A failure
        raises the same RuntimeError as a plain call.
        """
        u = np.asarray(u, dtype=float)
        args = [np.ascontiguousarray(x0, dtype=float).ravel(), np.ascontiguousarray(z0, dtype=float).ravel(),
                self.integrator_parameters(p), np.ascontiguousarray(u.T)]
        xf = np.empty((u.shape[1], args[0].size)) if x_rows is None else x_rows
        zf = np.empty((u.shape[1], args[1].size)) if z_rows is None else z_rows
        for a, n in ((xf, args[0].size), (zf, args[1].size)):
            if a.shape != (u.shape[1], n) or a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError(f"output rows of shape {a.shape} ({a.dtype}); need a C-contiguous float64 "
                                 f"array of shape {(u.shape[1], n)}")
        buf, evaluate = self.F.buffer()
        for i, a in enumerate(args):
            buf.set_arg(i, memoryview(a))
        buf.set_res(0, memoryview(xf))
        buf.set_res(1, memoryview(zf))
        self._last_stats = None
        try:
            evaluate()
        finally:
            try:
                self._last_stats = buf.stats()
            except RuntimeError:
                self._last_stats = None
        return xf.T, zf.T

    def stats(self):
        """IDAS statistics of the last call (``run`` or a plain call)."""
        return self._last_stats if self._last_stats is not None else self.F.stats()


@functools.lru_cache(maxsize=64)
def _scaled_integrator(model: EHSAModel, solver: str, n_out: int, rtol: float, atol: float, max_step_h: float):
    """IDAS on the unit grid 0…n_out for dx/dτ = h·f(x, z, q, u, t_off + h·τ), p = [q; t_off; h] with q the hoisted
    parameter terms (``_hoisted_dae``); compiled when possible."""
    from . import compiled
    t_off, h = ca.SX.sym("t_off"), ca.SX.sym("h")
    dae = model.dae()
    q, _, ode, alg = _hoisted_dae(model)       # parameter-only terms computed once per run, not in IDAS
    tau = model.t
    sub = lambda e: ca.substitute(e, tau, t_off + h * tau)
    d = {"x": dae["x"], "p": ca.vertcat(q, t_off, h), "u": model.u, "t": tau, "ode": h * sub(ode)}
    if "z" in dae:
        d["z"] = dae["z"]
        d["alg"] = sub(alg)
    grid = np.arange(n_out + 1, dtype=float)
    opts = {"reltol": rtol, "abstolv": state_tolerances(model, atol), "max_num_steps": 20000,
            "max_step_size": max_step_h}
    if solver == "idas":
        opts["calc_ic"] = True
    parts = {"dae": _dae_digest(model), "solver": solver, "n_out": int(n_out), "opts": opts, "time_scaled": 1,
             "hoisted_parameter_terms": 1}
    return compiled.cached_function(parts, lambda extra: ca.integrator("ehsa_" + solver, solver, d, 0.0, grid,
                                                                       {**opts, **extra}), name="ehsa_" + solver)


# Chunks and the largest step (issue 14).  A chunk is one IDAS call: one start at order 1 with a tiny first step and
# a calc_ic.  The largest step is a separate limit, MAX_STEP [s], expressed in output intervals rounded down to a
# 1-2-5 ladder (so that a few compiled integrators serve every output spacing).  It is what keeps a rod held by
# stiction where it is: SCAS-off recentring on opposed springs (1 s, the hold from ≈ 0.5 s; reference drift over
# t > 0.6 s 0.550 µm) drifts 0.547 / 0.551 / 0.86 / 0.75 / 1.26 µm with a largest step of 1 / 2 / 3 / 5 / ≥ 10 ms
# (1-ms grid, one chunk; the former 500-point chunks hid it by restarting IDAS every 0.5 s), while the three thesis
# runs take 2381 / 3562 / 113 794 steps at 2 ms against 2097 / 3349 / 113 794 without a limit (measured for
# issue 14).
CHUNK_POINTS = 10_000                                 # output points per chunk by default (1 s at dt_out = 0.1 ms)
MAX_STEP = 2e-3                                       # s: largest IDAS step (≥ 0.4·MAX_STEP after the rounding)
FALLBACK_POINTS = 500                                 # a failed longer chunk is re-run in pieces of this size
_CHUNK_LADDER = (10_000, 5000, 2000, 1000, 500, 200, 100, 50, 20, 10, 5, 2, 1)  # sizes that make up a remainder


def _max_step_points(n_chunk: int, dt: float) -> float:
    """Largest IDAS step of a chunk of ``n_chunk`` output intervals of ``dt`` [s], in output intervals.

    ``MAX_STEP / dt`` rounded down to 1, 2 or 5 times a power of ten (between 0.4·MAX_STEP and MAX_STEP in
    seconds), at most the chunk itself.
    """
    limit = MAX_STEP / float(dt)
    decade = 10.0 ** math.floor(math.log10(limit))
    q = next(m * decade for m in (5, 2, 1, 0.5) if m * decade <= limit * (1 + 1e-9))
    return float(min(float(n_chunk), float(f"{q:.6g}")))


def _chunk_sizes(n_total: int, n_chunk: int | None = None) -> list:
    """Output points of each chunk: whole chunks of ``n_chunk`` (default ``CHUNK_POINTS``), then the
    remainder split greedily into the sizes of ``_CHUNK_LADDER``.

    Chunks are counted in output points, not seconds, so that every run (any output spacing, any
    horizon) is made of a handful of chunk sizes, each one integrator compiled once per machine.
    """
    n_chunk = CHUNK_POINTS if n_chunk is None else int(n_chunk)
    q, r = divmod(int(n_total), n_chunk)
    sizes = [n_chunk] * q
    for s in _CHUNK_LADDER:
        if s < n_chunk:
            while r >= s:
                sizes.append(s)
                r -= s
    assert r == 0 and sum(sizes) == n_total
    return sizes


@functools.lru_cache(maxsize=64)
def _integrator(model: EHSAModel, solver: str, n_out: int, t_chunk: float, rtol: float, atol: float,
                max_step: float):
    """The integrator of one chunk: ``n_out`` output steps over ``t_chunk`` [s], p = [params; t_off].

    Returns a callable ``F(x0=, z0=, p=, u=)`` with ``.stats()`` (a :class:`_GridIntegrator` on the
    shared time-scaled integrator).
    """
    h = t_chunk / n_out
    F, how = _scaled_integrator(model, solver, int(n_out), float(rtol), float(atol),
                                float(round(max_step / h, 9)))
    return _GridIntegrator(F, h, how, terms=_hoisted_dae(model)[1])


_SIGNAL_BLOCK = 2500


@functools.lru_cache(maxsize=64)
def _signal_map(model: EHSAModel, n: int, names: tuple | None = None):
    """The named signals (default: all) as one (n_signals × n) matrix over n output points."""
    names = tuple(model.signal_names()) if names is None else names
    f = ca.Function("ehsa_signal_vec", [model.x, model.z, model.u, model.p, model.t],
                    [ca.vertcat(*[model.signals[k] for k in names])])
    return f.map(n)


@functools.lru_cache(maxsize=16)
def _direct_signals(model: EHSAModel) -> dict:
    """Signals that are a state or an algebraic variable times its scale: name → ("x" | "z", index).

    Found numerically (the signal function against every scaled variable at two random points, to a
    relative 1e-13): such a signal is read from the integrated states without evaluating anything.
    """
    f = ca.Function("ehsa_signal_probe", [model.x, model.z, model.u, model.p, model.t],
                    [ca.vertcat(*[model.signals[k] for k in model.signal_names()])])
    rng = np.random.default_rng(12345)
    trials = []
    for _ in range(2):
        x = rng.uniform(0.3, 1.7, model.x.numel())
        z = rng.uniform(0.3, 1.7, model.z.numel())
        u = rng.uniform(0.3, 1.7, model.u.numel())
        p = rng.uniform(0.3, 1.7, model.p.numel())
        with np.errstate(all="ignore"):
            s = np.array(f(x, z, u, p, 0.37)).ravel()
        trials.append((s, x * model.state_scale, z * model.alg_scale))
    out = {}
    for k, name in enumerate(model.signal_names()):
        for kind, col in (("x", 1), ("z", 2)):
            ref = [tr[col] for tr in trials]
            hits = [i for i in range(len(ref[0]))
                    if all(np.isfinite(tr[0][k]) and abs(tr[0][k] - r[i]) <= 1e-13 * abs(r[i]) for tr, r in
                           zip(trials, ref))]
            if hits:
                out[name] = (kind, hits[0])
                break
    return out


class _LazySignals(Mapping):
    """The named signals of a run (SI), computed on first access.

    A signal that is a state or algebraic variable (``x``, ``p1``, ``x_jp1``, …) is a row of the
    integrated states, taken as is; any other is evaluated when first asked for, by a blockwise CasADi
    map over the output points (one conversion to numpy), and kept.  ``evaluate(names)`` computes a
    batch in one pass (``items()``, ``values()`` and ``SimulationResult.to_csv`` use it).  A signal
    that comes out non-finite raises :class:`SimulationError` at that point.
    """

    def __init__(self, model, t, X, Z, U, pvec, scenario=""):
        self._model, self._t, self._X, self._Z, self._U, self._p = model, t, X, Z, U, pvec
        self._scenario = scenario
        self._names = model.signal_names()
        self._direct = _direct_signals(model)
        self._values = {}

    def __iter__(self):
        return iter(self._names)

    def __len__(self):
        return len(self._names)

    def __contains__(self, name):
        return name in self._model.signals

    def __getitem__(self, name):
        if name in self._values:
            return self._values[name]
        if name not in self._model.signals:
            raise KeyError(name)
        if name in self._direct:
            kind, i = self._direct[name]
            v = (self._X[i] * self._model.state_scale[i]) if kind == "x" else (self._Z[i] * self._model.alg_scale[i])
            self._values[name] = v
            return v
        self.evaluate([name])
        return self._values[name]

    def evaluate(self, names):
        """Evaluate the named signals not yet known in one pass (a batch is cheaper than one by one)."""
        names = tuple(dict.fromkeys(k for k in names if k not in self._values and k not in self._direct))
        for k in names:
            if k not in self._model.signals:
                raise KeyError(k)
        if not names:
            return
        n = self._X.shape[1]
        S_ = np.empty((len(names), n))
        for k0 in range(0, n, _SIGNAL_BLOCK):     # blockwise: bounded memory, one matrix per block
            k1 = min(n, k0 + _SIGNAL_BLOCK)
            S_[:, k0:k1] = _signal_map(self._model, k1 - k0, names)(
                self._X[:, k0:k1], self._Z[:, k0:k1], self._U[:, k0:k1], self._p, self._t[None, k0:k1]).full()
        bad = ~np.all(np.isfinite(S_), axis=1)
        if np.any(bad):
            raise SimulationError(f"{self._scenario or 'simulation'}: signal '{names[int(np.argmax(bad))]}' "
                                  f"became non-finite")
        self._values.update({k: S_[i] for i, k in enumerate(names)})

    def items(self):
        self.evaluate(self._names)
        return super().items()

    def values(self):
        self.evaluate(self._names)
        return super().values()

    def __repr__(self):
        return f"<signals of a run: {len(self._names)} names, {len(self._values)} evaluated>"


@dataclass(frozen=True)
class ScasSchedule:
    """SCAS ON/OFF command as a list of (time [s], on: bool); the state before the first entry is ON."""
    events: tuple = ()

    def value(self, t):
        t = np.asarray(t, dtype=float)
        out = np.ones_like(t)
        for te, on in sorted(self.events):
            out[t >= te] = 1.0 if on else 0.0
        return out


F_EXT_MAX = 1e6      # N: bound of the external-force input (far above any stall force of the registry range)


def _external_force(f_ext, tt: np.ndarray) -> np.ndarray:
    """The external force on the output grid ``tt`` [N], validated (finite, |F| ≤ F_EXT_MAX)."""
    if callable(f_ext):
        try:
            vals = np.asarray(f_ext(tt), dtype=float) * np.ones_like(tt)
        except (TypeError, ValueError):
            vals = np.array([float(f_ext(float(t))) for t in tt])
    else:
        try:
            vals = np.full_like(tt, float(f_ext))
        except (TypeError, ValueError):
            raise ValueError(f"f_ext = {f_ext!r} is not a number or a function of t; "
                             f"valid range [−{F_EXT_MAX:g}, {F_EXT_MAX:g}] N") from None
    bad = ~np.isfinite(vals) | (np.abs(vals) > F_EXT_MAX)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(f"f_ext = {vals[k]:g} N at t = {tt[k]:g} s is outside the valid range "
                         f"[−{F_EXT_MAX:g}, {F_EXT_MAX:g}] N")
    return vals


def _check_setpoint_within_stops(sig, params, t_end):
    """ValueError unless the set point's largest excursion lies within the end stops ±k_LeM·L_la (§2.4)."""
    name, peak = sig.peak(t_end)
    lim = float(params["k_LeM"]) * float(params["L_la"])
    if peak > lim * (1 + 1e-12):
        raise ValueError(f"set-point {name} = {peak:g} m ({peak * 1e3:g} mm) is outside the valid range "
                         f"[-{lim:.6g}, {lim:.6g}] m (±k_LeM·L_la = ±{lim * 1e3:.4g} mm, the end stops of the "
                         "parameters in use)")


def simulate(setpoint=None, t_end: float = 1.0, conditions: Conditions | None = None,
             params: ParameterSet | None = None, *, drive: str = "closed", drive_value=None,
             scas=True, f_ext=0.0, dt_out: float = 1e-4, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
             chunk: float | None = None, model_options: dict | None = None, scenario: str = "",
             initial=None, allow_beyond_stops: bool = False) -> SimulationResult:
    """Simulate the EHSA.

    Parameters
    ----------
    setpoint : signal
        ``Step``, ``Ramp``, ``Trapezoid``, ``Sine``, ``Table``, ``FunctionSignal`` (closed loop).
    t_end : float
        Simulated time [s] (> 0).
    conditions : Conditions
        Fluid, temperature [K], supply and return pressure [Pa].
    params : ParameterSet
        Overrides of the registry (conditions are applied on top).
    drive : {"closed", "open", "coil_voltage", "current"}
        With a non-closed drive, ``drive_value`` is a callable of t (numpy) or a constant giving
        the input (V error, V coil voltage or A current).
    scas : bool or ScasSchedule
        SCAS solenoid command (True = on throughout).
    f_ext : float or callable
        External force on the rod [N] (§2.4.1), positive in +x: a constant or a function of t [s]
        (numpy-vectorised or scalar; e.g. ``lambda t: np.interp(t, times, forces)`` for a table), held
        constant over each output interval like the inputs.  The run starts from the equilibrium under
        the force at t = 0.
    dt_out : float
        Output spacing [s].
    rtol, atol : float
        IDAS tolerances (atol on the O(1)-scaled states).  The defaults (``DEFAULT_RTOL`` = 1e-4,
        ``DEFAULT_ATOL`` = 1e-5) keep the rod position within 0.05 µm of a tight-tolerance (1e-10)
        reference on the three 1-s thesis scenarios (tests/integration/test_accuracy_reference.py holds
        it to 0.1 µm); tighten them for studies that need more.
    chunk : float or None
        Length [s] of the pieces the horizon is integrated in (each one IDAS call, each a new start at
        order 1 with a calc_ic).  Default: ``CHUNK_POINTS`` = 10 000 output points (1 s at the default
        spacing).  Independently of it, IDAS's largest step is ``MAX_STEP`` = 2 ms (rounded down to 1, 2 or
        5 times a power of ten output intervals: exactly 2 ms at 0.1 ms or 1 ms spacing): without it, a
        rod held by stiction drifts by up to twice the reference drift once the steps grow (the former
        500-point chunks hid that by restarting IDAS).  One long chunk instead of twenty 500-point ones
        saves 2.5 % of the sine's steps and, with the 2-ms limit, 3 % of the step's and 6 % of the
        trapezoid's, and 60 % of their Jacobian updates (≈ 19 % of their CPU time with the other changes
        of issue 14: no per-chunk set-up, no copies; 3 % of the sine's), and moves the rod by under 0.03 µm
        (tests/unit/test_chunks.py).  A chunk that fails is
        re-run in ``FALLBACK_POINTS`` = 500-point pieces (each retried once at 100× tighter tolerances), so
        the error reports the last good time to within 500 output intervals.  A remainder is split into a
        few standard sizes, so a run of any length and spacing reuses the same (compiled, cached)
        integrators.
    initial : (x0, z0) or None
        Scaled initial state; default: the equilibrium at the initial set point.
    allow_beyond_stops : bool
        A closed-loop set point must stay within the end stops, |x_set| ≤ k_LeM·L_la (§2.4, Fig. 41) of the
        parameters in use, or a ValueError naming the signal's amplitude is raised before any integration;
        ``True`` lets it through (to study the rod held on its stop).

    Returns
    -------
    SimulationResult
    """
    try:
        t_end = float(t_end)
    except (TypeError, ValueError):
        raise ValueError(f"t_end = {t_end!r} is not a number; valid range (0, 1e4] s") from None
    if not math.isfinite(t_end) or not 0 < t_end <= 1e4:
        raise ValueError(f"t_end = {t_end:g} s is outside the valid range (0, 1e4] s")
    if not (math.isfinite(dt_out) and 0 < dt_out <= t_end):
        raise ValueError(f"dt_out = {dt_out:g} s is outside the valid range (0, t_end] s")
    if t_end / dt_out > MAX_OUTPUT_POINTS:
        raise ValueError(f"t_end = {t_end:g} s at dt_out = {dt_out:g} s gives {t_end / dt_out:.3g} output points, "
                         f"more than the {MAX_OUTPUT_POINTS:.0e} that fit in memory; raise dt_out or shorten t_end")
    conditions = Conditions() if conditions is None else conditions
    params = conditions.apply(ParameterSet() if params is None else params)
    model = get_model(drive=drive, fluid=conditions.fluid, **(model_options or {}))
    sched = scas if isinstance(scas, ScasSchedule) else ScasSchedule(() if scas else ((0.0, False),))

    # output grid
    n_total = max(1, int(round(t_end / dt_out)))
    dt = t_end / n_total
    t = np.arange(n_total + 1) * dt
    sizes = _chunk_sizes(n_total, None if chunk is None else max(1, int(round(min(t_end, chunk) / dt))))

    # inputs per output interval (piecewise constant on [t_k, t_k+1): evaluated at the interval start)
    names = model.input_names
    U = np.zeros((len(names), n_total + 1))
    tt = np.arange(U.shape[1]) * dt
    if drive == "closed":
        sig = as_signal(Step(0.0) if setpoint is None else setpoint)
        if not allow_beyond_stops:
            _check_setpoint_within_stops(sig, params, t_end)
        for seg in sig.segments(t_end):
            # the segment applies on grid intervals whose start lies in [t_start, t_stop)
            m = (tt >= seg.t_start - 0.5 * dt) & (tt < seg.t_stop - 0.5 * dt)
            for key, val in zip(SETPOINT_INPUTS, (seg.c0, seg.c1, seg.amp, seg.freq, seg.phase)):
                U[names.index(key), m] = val
        u0 = model.input_vector(x_set_c0=sig.initial_value())
    else:
        key = names[0]
        if callable(drive_value):
            U[0] = np.asarray(drive_value(tt), dtype=float) * np.ones_like(tt)
        else:
            U[0] = float(0.0 if drive_value is None else drive_value)
        if not np.all(np.isfinite(U[0])):
            raise ValueError(f"{key} is not finite")
        u0 = model.input_vector()
    U[names.index("scas"), :] = sched.value(tt)
    f_vals = _external_force(f_ext, tt)
    U[names.index("f_ext"), :] = f_vals
    u0[names.index("scas")] = 1.0
    u0[names.index("f_ext")] = f_vals[0]

    pvec = model.parameter_vector(params)
    if initial is None:
        try:
            x0, z0 = equilibrium(model, params, u0)
        except SimulationError as exc:
            raise SimulationError(f"{scenario or 'simulation'}: {exc}", t_reached=None, last_state=None,
                                  cause="equilibrium") from None
    else:
        x0, z0 = (np.asarray(a, dtype=float) for a in initial)

    # one row per output point (IDAS's own output layout: each chunk writes its rows in place, no copy)
    XT = np.empty((n_total + 1, len(x0)))
    ZT = np.empty((n_total + 1, len(z0)))
    XT[0], ZT[0] = x0, z0
    stats = {"nsteps": 0, "nfevals": 0, "njevals": 0, "retries": 0, "chunks": 0, "last_step_s": None,
             "idas_messages": []}

    def note(text):   # IDAS's own messages (kept off stderr): the first few, for the record
        for line in text.splitlines():
            if line.strip() and len(stats["idas_messages"]) < 10:
                stats["idas_messages"].append(f"chunk from t = {k0 * dt:.6g} s: {line.strip()[:200]}")
    xk, zk = np.array(x0, dtype=float), np.array(z0, dtype=float)     # the chunk's start (copies)
    k0 = 0
    pending = list(sizes)
    while pending:
        n_chunk = pending.pop(0)
        F = _integrator(model, "idas", n_chunk, n_chunk * dt, rtol, atol, _max_step_points(n_chunk, dt) * dt)
        # CasADi holds input column j on the interval (t_{j-1}, t_j] of the output grid: column j carries
        # the input of the interval that *ends* at grid point j (U[:, k] is the input on [t_k, t_{k+1}))
        uc = np.concatenate([U[:, k0:k0 + 1], U[:, k0:k0 + n_chunk]], axis=1)
        pc = np.concatenate([pvec, [k0 * dt]])
        out = None
        t_failed, err_texts = None, []
        # a long chunk that fails is re-run as FALLBACK_POINTS pieces (the last good time is then known to
        # within one piece, and each piece gets the tighter retry); a piece is retried at 100× tighter tolerances
        tries = ((rtol, atol),) if n_chunk > FALLBACK_POINTS else ((rtol, atol), (rtol * 0.01, atol * 0.01))
        for attempt, (rt, at) in enumerate(tries):
            Fi = F if attempt == 0 else _integrator(model, "idas", n_chunk, n_chunk * dt, rt, at, dt)
            try:
                rows = slice(k0, k0 + n_chunk + 1)
                with _captured_stderr() as cap:
                    if hasattr(Fi, "run"):                   # straight into the run's rows
                        Fi.run(xk, zk, pc, uc, XT[rows], ZT[rows])
                    else:                                      # any CasADi integrator (tests swap it in)
                        out = Fi(x0=xk, z0=zk, p=pc, u=uc)
                        XT[rows], ZT[rows] = out["xf"].full().T, out["zf"].full().T
                out = True
                # the chunk's first row is its start: the previous chunk's end (IDAS wrote its own start there,
                # z after calc_ic)
                XT[k0], ZT[k0] = xk, zk
                if not (np.isfinite(XT[rows]).all() and np.isfinite(ZT[rows]).all()):
                    raise RuntimeError("non-finite state")
                st = Fi.stats()
                stats["nsteps"] += int(st.get("nsteps", 0))
                stats["nfevals"] += int(st.get("nfevals", 0))
                stats["njevals"] += int(st.get("nlinsetups", 0))
                stats["chunks"] += 1
                # IDAS's current step at the chunk end (time-scaled integrators count in output intervals)
                stats["last_step_s"] = float(st.get("hcur", float("nan"))) * getattr(Fi, "h", 1.0)
                note(cap["text"])
                break
            except RuntimeError as exc:
                out = None
                err = str(exc).splitlines()[-1][:200] if str(exc) else "integrator failure"
                err_texts.append(str(exc))
                note(cap["text"])
                m_t = _AT_T.findall(cap["text"])
                if m_t:
                    try:
                        # IDAS reports its own time: output intervals for the time-scaled integrator
                        t_failed = k0 * dt + float(m_t[-1]) * getattr(Fi, "h", 1.0)
                    except ValueError:
                        pass
                stats["retries"] += 1
        if out is None and n_chunk > FALLBACK_POINTS:
            pending[:0] = _chunk_sizes(n_chunk, FALLBACK_POINTS)
            continue
        if out is None:
            last = dict(zip(model.state_names, (xk * model.state_scale).tolist()))
            kind, cause = _classify_failure(err_texts[-1] if err_texts else "")
            where = f" at t = {t_failed:.6g} s" if t_failed is not None else ""
            raise SimulationError(
                f"{scenario or 'simulation'}: IDAS failed{where} (chunk t = {k0 * dt:.6g} s to "
                f"{(k0 + n_chunk) * dt:.6g} s) even with 100x tighter tolerances: {kind} ({err}). "
                f"Likely cause: {cause}. Last good state (t = {k0 * dt:.6g} s): "
                + ", ".join(f"{k}={v:.4g}" for k, v in last.items()) + ".",
                t_reached=k0 * dt, last_state=last, t_failed=t_failed, cause=kind)
        xk, zk = XT[k0 + n_chunk].copy(), ZT[k0 + n_chunk].copy()
        k0 += n_chunk

    # every row was checked finite with its chunk; the run's states as (n_x × n_out+1) views
    X, Z = XT.T, ZT.T
    signals = _LazySignals(model, t, X, Z, U, pvec, scenario)
    return SimulationResult(t=t, signals=signals, states=X * model.state_scale[:, None],
                            alg=Z * model.alg_scale[:, None], model_options=model.options, params=params,
                            scenario=scenario, stats=stats)
