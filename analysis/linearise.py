"""Exact linearisation of the EHSA DAE at an operating point (thesis §3.2).

The model is a semi-explicit index-1 DAE in scaled variables (``ehsa_sym.model``)::

    ẋ = f(x, z, u),   0 = g(x, z, u),   y = h(x, z, u)

At an equilibrium (x₀, z₀, u₀) the algebraic variables are eliminated exactly
(implicit-function theorem, g_z invertible for an index-1 DAE)::

    dz = −g_z⁻¹ (g_x dx + g_u du)
    A = f_x − f_z g_z⁻¹ g_x      B = f_u − f_z g_z⁻¹ g_u
    C = h_x − h_z g_z⁻¹ g_x      D = h_u − h_z g_z⁻¹ g_u

Every Jacobian is CasADi algorithmic differentiation of the symbolic DAE
(exact to round-off, no finite differences), evaluated at the point.  The
state scaling of the model is then undone (X = S·x, a similarity transform),
so A, B, C, D and the state names are in SI: p1 [Pa], x [m], v [m/s], i_sv1 [A] …

Operating points
----------------
:func:`operating_point` solves the full DAE for its steady state at a rod set
point (``analysis.simulation.equilibrium``: Newton, KINSOL, then Ipopt).  The
closed loop fixes the PI integral state; the open loop (error as input) has a
one-parameter family of equilibria in that state (İ = 0 for any I inside the
clip), so an open-loop point is the closed-loop equilibrium mapped by state
name with ``v_err_in = 0`` (the error of a steady closed loop).  The coil-
voltage and current drives get ``v_com_in``/``i_in`` from the same
closed-loop point, so every loop is linearised about the *same* physical state.

Regimes (``regime=`` of the loop functions)
------------------------------------------
``"rest"`` linearises the model as built: with the default LuGre friction the
rod at rest holds its seal on the bristles (pre-sliding: the spring σ₀ and the
damper σ₁ + σ₂).  ``"sliding"`` linearises the ``friction_law="viscous"``
model at the same point: while the rod slides, the Coulomb/Stribeck level is a
constant force and only its slope γ acts on a small signal (the least damped,
conservative case).  Nothing else differs between the two: the pre-sliding fold
has no bristle state to fold in the sliding model, and the PI output clip,
anti-windup clamp, jet-pipe stop, cage and end stops are at the same point of
their smooth laws (centred, inside their bands) in both.  For a given set
amplitude, :mod:`analysis.describing` gives the describing-function response.

Moving points (``trajectory_point``)
-----------------------------------
A rod sliding at a steady speed along a set-point ramp is not an equilibrium (ẋ = v ≠ 0, the spring
force and the chamber pressures drift with the position), so :func:`operating_point` cannot give it.
:func:`trajectory_point` takes the state of a simulated trajectory at one instant instead.  The
deviation δ of a second run from that trajectory (the same run with a small superposed input) obeys
δẋ = A(t)·δx + B(t)·δu with the Jacobians along the trajectory: the drift of the trajectory itself
(f ≠ 0) drops out of the deviation, and the slow change of A(t) (spring force, pressures and jet-pipe
deflection along the ramp) is frozen at the chosen instant (the middle of a fit window).  With
``friction_law="viscous"`` the Jacobian is that of the sliding regime's model (γ·v only, no bristle
state) at the trajectory's state; with the model's own LuGre law the bristle state is kept (it does
not fold at a moving point: its row is ż = −σ₀·|v|/g(v)·δz + …, a fast, decoupled relaxation).

How the smoothing widths enter the small-signal model
-----------------------------------------------------
The model is smooth by construction (``ehsa_sym.smooth``); each smoothing
width is a parameter, and at a centred operating point it sets a slope:

* **Seal friction, LuGre law (the default)**: at rest (v = 0, bristle z = 0) the
  friction linearises to the bristle spring σ₀ and the damper σ₁ + σ₂ — registry
  values with their sources, not widths; the bristle rate ż = v − σ₀|v|z/g makes
  z move with x (ż = ẋ), and :func:`linearise` folds z into x (the deviation z − x
  is an uncontrollable mode at s = 0).  The |v| smoothing ``w_lugre`` does not
  enter (∂(|v|·z)/∂v = 0 at z = 0).  This describes pre-sliding: rod amplitudes
  below the pre-sliding displacement F_s/σ₀ ≈ 20 µm.
* **Seal friction, tanh law (``friction_law="tanh"``)**
  ``F_st·(1 + a·e^{−(v/v_s)²})·tanh(v/v_coulomb)``: at v = 0 its slope is
  ``F_st·(1 + a)/v_coulomb`` — a *viscous damper* (≈ 1e4 N·s/m at v_coulomb =
  2 mm/s) set by a smoothing width, which then decides the small-signal margins
  and bandwidth; kept to compare with earlier results.
* **Orifice laminar core p_cr** (``q ∝ Δp/(Δp² + p_cr²)^¼``): finite slope
  ``1/√p_cr`` at Δp = 0 instead of the infinite slope of √Δp.  At the null the
  receiver-to-chamber and chamber-to-return pressure drops are MPa, far above
  p_cr (kPa), so the flow-gain and flow-pressure coefficients come from the
  turbulent law; p_cr matters only for a port whose Δp is near zero.
  Leakage uses ``p_leak_cr`` in the same way.
* **Saturation corners** (PI output clip ±v_max with corner width ``w_sat``,
  anti-windup clip of the integral, jet-pipe travel stop ``w_stop_jp``, end
  stops ``w_es``): softplus corners are exactly linear (slope 1 − O(e^{−d/w}))
  far inside the band, so at a centred point they do not enter; near a limit
  they reduce the small-signal gain smoothly.  The anti-windup term leaves a
  leak of relative size e^{−v_max/w_sat} on the PI integrator: the "integrator"
  pole sits at ≈ 0⁻, not exactly at 0.
* **|Δp| smoothing of the seal hydraulic friction** (1e4 Pa) and the pipe
  velocity smoothing only shape F_st and the pipe loss around zero.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ehsa_sym.controller import set_gain
from ehsa_sym.model import EHSAModel
from ehsa_sym.parameters import ParameterSet

from .simulation import Conditions, equilibrium, get_model

__all__ = ["OperatingPoint", "operating_point", "trajectory_point", "linearise", "open_loop", "closed_loop",
           "jet_pipe", "transfer", "LOOPS", "REGIMES", "regime_options"]

LOOPS = ("open", "closed", "jet-pipe")
REGIMES = ("rest", "sliding")


def regime_options(regime: str = "rest", model_options: dict | None = None) -> dict:
    """Structural model options of a small-signal regime.

    Parameters
    ----------
    regime : {"rest", "sliding"}
        ``"rest"``: the model as given (default LuGre friction: the rod at rest sees the bristle spring
        σ₀ and the damper σ₁ + σ₂, the pre-sliding regime of rod amplitudes below F_st/σ₀ ≈ 20 µm).
        ``"sliding"``: the same model with ``friction_law="viscous"``: the seal friction acts on the
        small signal only through its slope γ, as on a rod in steady sliding (|v| ≫ v_Stribeck); the
        least damped, conservative small-signal model (§2.4 Stribeck law, slope of the running branch).
    model_options : dict, optional
        The other structural options (n_jet_pipes, torque_law, …).

    Returns
    -------
    dict
        ``model_options`` with ``friction_law`` set for the regime.

    Raises
    ------
    ValueError
        Unknown regime, or ``regime="sliding"`` with an explicit ``friction_law`` other than "viscous".
    """
    if regime not in REGIMES:
        raise ValueError(f"regime '{regime}' is unknown; valid: {', '.join(REGIMES)}")
    opts = dict(model_options or {})
    if regime == "sliding":
        law = opts.get("friction_law", "viscous")
        if law != "viscous":
            raise ValueError(f"regime 'sliding' needs friction_law 'viscous' (the slope-only seal friction), "
                             f"got friction_law '{law}'")
        opts["friction_law"] = "viscous"
    return opts


@dataclass
class OperatingPoint:
    """A steady state of the DAE.

    Attributes
    ----------
    model : EHSAModel
    params : ParameterSet  (conditions applied)
    conditions : Conditions
    drive : str
    x_set : float  rod set point [m]
    x0, z0 : numpy.ndarray  scaled differential / algebraic values
    u0 : numpy.ndarray  inputs
    pvec : numpy.ndarray  parameter vector (model order)
    signals : dict  every model signal at the point (SI)
    residual : float  max |scaled residual| at the point
    """
    model: EHSAModel
    params: ParameterSet
    conditions: Conditions
    drive: str
    x_set: float
    x0: np.ndarray
    z0: np.ndarray
    u0: np.ndarray
    pvec: np.ndarray
    signals: dict = field(default_factory=dict)
    residual: float = 0.0

    @property
    def states(self) -> dict:
        """Differential states in SI."""
        return dict(zip(self.model.state_names, (self.x0 * self.model.state_scale).tolist()))

    @property
    def algebraic(self) -> dict:
        """Algebraic variables in SI."""
        return dict(zip(self.model.alg_names, (self.z0 * self.model.alg_scale).tolist()))

    def report(self) -> dict:
        """A JSON-ready summary (SI)."""
        keys = ("x", "v_fb", "v_err", "v_com", "i_sv", "x_jp", "p1", "p2", "p_jp", "p_n", "q_supply", "beta1",
                "f_friction")
        return {"drive": self.drive, "x_set_m": self.x_set, "residual": self.residual,
                "temperature_k": self.conditions.temperature, "supply_pressure_pa": self.conditions.supply_pressure,
                "return_pressure_pa": self.conditions.return_pressure, "fluid": self.conditions.fluid,
                "signals": {k: self.signals[k] for k in keys if k in self.signals}}


def _max_residual(model, x0, z0, u0, pvec):
    ode, alg = model.residual_function()(x0, z0, u0, pvec, 0.0)
    r = np.concatenate([np.array(ode).ravel(), np.array(alg).ravel()])
    return float(np.max(np.abs(r))) if r.size else 0.0


def operating_point(conditions: Conditions | None = None, params: ParameterSet | None = None, x_set: float = 0.0,
                    drive: str = "closed", model_options: dict | None = None) -> OperatingPoint:
    """Equilibrium of the full DAE with the rod held at ``x_set`` [m].

    Parameters
    ----------
    conditions : Conditions
        Fluid, temperature [K], supply / return pressure [Pa] (applied on top of ``params``).
    params : ParameterSet
        Parameter overrides.
    x_set : float
        Rod set point [m] (0 = centred, the thesis's operating point).
    drive : {"closed", "open", "coil_voltage", "current"}
        Which model is linearised later (see module docstring).
    model_options : dict
        Structural options for ``get_model`` (n_jet_pipes, torque_law, include_load, cylinder_compliance).

    Returns
    -------
    OperatingPoint
    """
    conditions = Conditions() if conditions is None else conditions
    params = conditions.apply(ParameterSet() if params is None else params)
    x_set = float(x_set)
    if not np.isfinite(x_set):
        raise ValueError(f"x_set = {x_set!r} is not finite")
    lim = params["L_la"]
    if abs(x_set) > lim:
        raise ValueError(f"x_set = {x_set:g} m is outside the valid range [{-lim:g}, {lim:g}] m (the half stroke)")
    opts = dict(model_options or {})
    cl = get_model(drive="closed", fluid=conditions.fluid, **opts)
    u_cl = cl.input_vector(x_set_c0=x_set)
    x_cl, z_cl = equilibrium(cl, params, u_cl)
    if drive == "closed":
        model, x0, z0, u0 = cl, x_cl, z_cl, u_cl
    else:
        model = get_model(drive=drive, fluid=conditions.fluid, **opts)
        if model.alg_names != cl.alg_names:
            raise AssertionError("closed and driven models differ in their algebraic variables")
        si = dict(zip(cl.state_names, x_cl * cl.state_scale))
        sig_cl = dict(zip(cl.signal_names(),
                          (float(v) for v in cl.signal_function()(x_cl, z_cl, u_cl, cl.parameter_vector(params), 0.0))))
        if drive == "open":
            values = {"v_err_in": 0.0}
        elif drive == "coil_voltage":
            values = {"v_com_in": sig_cl["v_com"]}
        elif drive == "current":
            values = {"i_in": sig_cl["i_sv"]}
        else:
            raise ValueError(f"drive '{drive}' is unknown; valid: closed, open, coil_voltage, current")
        u0 = model.input_vector(**values)
        x0 = np.array([si[n] for n in model.state_names]) / model.state_scale
        z0 = z_cl.copy()
        if _max_residual(model, x0, z0, u0, model.parameter_vector(params)) > 1e-8 and drive != "open":
            x0, z0 = equilibrium(model, params, u0)
    pvec = model.parameter_vector(params)
    vals = model.signal_function()(x0, z0, u0, pvec, 0.0)
    vals = vals if isinstance(vals, (list, tuple)) else [vals]
    signals = {n: float(v) for n, v in zip(model.signal_names(), vals)}
    return OperatingPoint(model=model, params=params, conditions=conditions, drive=drive, x_set=x_set,
                          x0=np.asarray(x0, float), z0=np.asarray(z0, float), u0=np.asarray(u0, float),
                          pvec=pvec, signals=signals, residual=_max_residual(model, x0, z0, u0, pvec))


def trajectory_point(result, t: float, drive: str = "closed", friction_law: str = "viscous") -> OperatingPoint:
    """Operating point at the state of a simulated trajectory at time ``t`` (a moving, non-equilibrium point).

    The small-signal model about it describes the deviation of a neighbouring run from the trajectory
    (see "Moving points" in the module docstring): ``linearise(trajectory_point(res, t), ...)``, or
    ``open_loop(op=trajectory_point(res, t, drive="open"), regime="sliding")``.

    Parameters
    ----------
    result : analysis.simulation.SimulationResult
        A closed-loop run of ``simulate`` (any friction law; the LuGre default keeps its bristle state).
    t : float
        Time [s] within the run; the nearest output point is taken.
    drive : {"closed", "open", "coil_voltage", "current"}
        The model linearised at that state.  ``"open"`` takes the run's error as its input ``v_err_in``,
        ``"coil_voltage"`` the coil voltage ``v_com``, ``"current"`` the coil current ``i_sv``, so that
        every drive is at the *same* physical state.
    friction_law : {"viscous", "lugre", "tanh"}
        The friction law of the linearised model.  ``"viscous"`` (default) is the sliding regime's
        model (``regime_options("sliding")``): its Jacobian at the trajectory's state; the bristle state
        of a LuGre run is dropped.  The run's own law keeps every state.

    Returns
    -------
    OperatingPoint
        ``x_set`` is the set point at ``t``; the set-point input holds that value (``x_set_c0``, as the
        Jacobians are taken with the model's time at 0); ``residual`` is the largest scaled algebraic
        residual only (the state rates are those of the motion, not zero); ``signals`` holds every model
        signal at the point plus ``"t"``.

    Raises
    ------
    ValueError
        ``t`` outside the run, a drive or friction law that is unknown, a run that is not closed-loop,
        or a linearised model that needs a state the run does not have.
    """
    opts = dict(result.model_options)
    if opts.get("drive") != "closed":
        raise ValueError(f"trajectory_point needs a closed-loop run, this one has drive '{opts.get('drive')}'")
    if drive not in ("closed", "open", "coil_voltage", "current"):
        raise ValueError(f"drive '{drive}' is unknown; valid: closed, open, coil_voltage, current")
    from ehsa_sym.actuator import FRICTION_LAWS
    if friction_law not in FRICTION_LAWS:
        raise ValueError(f"friction_law '{friction_law}' is unknown; valid: {', '.join(FRICTION_LAWS)}")
    tt = np.asarray(result.t, dtype=float)
    t = float(t)
    if not (np.isfinite(t) and tt[0] <= t <= tt[-1]):
        raise ValueError(f"t = {t!r} s is outside the run, valid range [{tt[0]:g}, {tt[-1]:g}] s")
    k = int(np.argmin(np.abs(tt - t)))
    fluid = opts.pop("fluid")
    opts.pop("drive")
    run_model = get_model(drive="closed", fluid=fluid, **opts)
    opts["friction_law"] = friction_law
    model = get_model(drive=drive, fluid=fluid, **opts)
    si = dict(zip(run_model.state_names, np.asarray(result.states)[:, k]))
    missing = [n for n in model.state_names if n not in si]
    if missing:
        raise ValueError(f"the run has no state {', '.join(missing)} for the friction_law '{friction_law}' model")
    if model.alg_names != run_model.alg_names:
        raise ValueError("the run and the linearised model differ in their algebraic variables")
    x0 = np.array([si[n] for n in model.state_names]) / model.state_scale
    z0 = np.asarray(result.alg)[:, k] / model.alg_scale
    sig = result.signals
    x_set = float(sig["x_set"][k])
    common = {"f_ext": float(sig["f_ext"][k])}       # and the SCAS on (input_vector's default)
    values = {"closed": {"x_set_c0": x_set}, "open": {"v_err_in": float(sig["v_err"][k])},
              "coil_voltage": {"v_com_in": float(sig["v_com"][k])}, "current": {"i_in": float(sig["i_sv"][k])}}[drive]
    u0 = model.input_vector(**values, **common)
    params = result.params
    pvec = model.parameter_vector(params)
    _, alg = model.residual_function()(x0, z0, u0, pvec, 0.0)
    res_alg = float(np.max(np.abs(np.array(alg)))) if model.z.numel() else 0.0
    vals = model.signal_function()(x0, z0, u0, pvec, 0.0)
    vals = vals if isinstance(vals, (list, tuple)) else [vals]
    signals = {n: float(v) for n, v in zip(model.signal_names(), vals)}
    signals["t"] = float(tt[k])
    T = params["T"]
    conditions = Conditions(fluid=fluid, temperature=T, supply_pressure=params["p_s"], return_pressure=params["p_r"])
    return OperatingPoint(model=model, params=params, conditions=conditions, drive=drive, x_set=x_set, x0=x0, z0=z0,
                          u0=u0, pvec=pvec, signals=signals, residual=res_alg)


@functools.lru_cache(maxsize=64)
def _jacobian_function(model: EHSAModel, outputs: tuple):
    """J(x, z, u, p) → (f_x, f_z, f_u, g_x, g_z, g_u, h_x, h_z, h_u), scaled variables, t = 0."""
    t0 = ca.SX(0)
    f = ca.substitute(model.ode, model.t, t0)
    g = ca.substitute(model.alg, model.t, t0)
    h = ca.substitute(ca.vertcat(*[_output_expr(model, n) for n in outputs]), model.t, t0)
    x, z, u = model.x, model.z, model.u
    jac = [ca.jacobian(e, v) for e in (f, g, h) for v in (x, z, u)]
    return ca.Function("ehsa_jac", [x, z, u, model.p], jac)


def _output_expr(model: EHSAModel, name: str):
    if name in model.signals:
        return model.signals[name]
    if name in model.state_names:
        i = model.state_names.index(name)
        return model.x[i] * model.state_scale[i]
    if name in model.alg_names:
        i = model.alg_names.index(name)
        return model.z[i] * model.alg_scale[i]
    raise ValueError(f"output '{name}' is unknown for drive '{model.drive}'; valid: signals "
                     f"{', '.join(model.signal_names())} or states {', '.join(model.state_names)}")


def _input_columns(op: OperatingPoint, inputs):
    """Map requested input names to (model input index, column scale, name)."""
    model = op.model
    cols = []
    for name in inputs:
        if name in model.input_names:
            cols.append((model.input_names.index(name), 1.0, name))
        elif name in ("v_set", "V_set") and "x_set_c0" in model.input_names:
            # V_set = G·x_set: a volt of set point is 1/G metres of x_set_c0
            cols.append((model.input_names.index("x_set_c0"), 1.0 / float(set_gain(op.params)), "v_set"))
        elif name in ("x_set",) and "x_set_c0" in model.input_names:
            cols.append((model.input_names.index("x_set_c0"), 1.0, "x_set"))
        else:
            extra = ", v_set, x_set" if "x_set_c0" in model.input_names else ""
            raise ValueError(f"input '{name}' is unknown for drive '{model.drive}'; valid: "
                             f"{', '.join(model.input_names)}{extra}")
    return cols


def jacobians(op: OperatingPoint, outputs=()):
    """The raw scaled Jacobians at the point (dict f_x, f_z, …, h_u) — for tests and diagnostics."""
    J = _jacobian_function(op.model, tuple(outputs))(op.x0, op.z0, op.u0, op.pvec)
    keys = ("f_x", "f_z", "f_u", "g_x", "g_z", "g_u", "h_x", "h_z", "h_u")
    return {k: np.array(ca.DM(v)) for k, v in zip(keys, J)}


def linearise(op: OperatingPoint, inputs, outputs, name: str | None = None):
    """Exact small-signal state-space model at ``op`` (SI states, algebraic variables eliminated).

    Parameters
    ----------
    op : OperatingPoint
    inputs : str or list of str
        Model input names (``op.model.input_names``) and, for the closed drive, ``"v_set"``
        (the set-point voltage V_set = G·x_set [V]) or ``"x_set"`` [m].
    outputs : str or list of str
        Signal names (``op.model.signal_names()``), state or algebraic names.

    Returns
    -------
    control.StateSpace
        Named states (model state names, SI), inputs and outputs.
    """
    import control as ct

    inputs = [inputs] if isinstance(inputs, str) else list(inputs)
    outputs = [outputs] if isinstance(outputs, str) else list(outputs)
    if not inputs or not outputs:
        raise ValueError("linearise: give at least one input and one output")
    cols = _input_columns(op, inputs)
    for n in outputs:
        _output_expr(op.model, n)
    A, B, C, D, names = state_space_matrices(jacobians(op, outputs), op.model.state_scale, op.model.state_names,
                                             [c[0] for c in cols], [c[1] for c in cols])
    return ct.ss(A, B, C, D, inputs=[c[2] for c in cols], outputs=list(outputs), states=names,
                 name=name or f"ehsa_{op.drive}")


def state_space_matrices(J: dict, state_scale, state_names, columns, column_scale):
    """(A, B, C, D, state names) of the small-signal model from the scaled DAE Jacobians at a point.

    The algebraic variables are eliminated (δz = −g_z⁻¹(g_x δx + g_u δu), index 1), the states taken to SI
    with ``state_scale``, the input ``columns`` picked and multiplied by ``column_scale`` (e.g. 1/G for a
    set-point voltage), and the LuGre bristle state folded into the rod position (:func:`_fold_presliding`).

    Parameters
    ----------
    J : dict
        ``f_x, f_z, f_u, g_x, g_z, g_u, h_x, h_z, h_u`` (:func:`jacobians`; arrays or CasADi DMs).
    state_scale, state_names : sequence
    columns : sequence of int
    column_scale : sequence of float

    Raises
    ------
    ValueError
        g_z singular (condition > 1e14): the DAE is not index 1 at this point.
    """
    fx, fz, fu, gx, gz, gu, hx, hz, hu = (np.array(ca.DM(J[k])) for k in
                                          ("f_x", "f_z", "f_u", "g_x", "g_z", "g_u", "h_x", "h_z", "h_u"))
    if gz.size:
        cond = np.linalg.cond(gz)
        if not np.isfinite(cond) or cond > 1e14:
            raise ValueError(f"g_z is singular (condition {cond:.3g}) at this point: the DAE is not index 1 here")
        Kx = np.linalg.solve(gz, gx)
        Ku = np.linalg.solve(gz, gu)
        As, Bs = fx - fz @ Kx, fu - fz @ Ku
        Cs, Ds = hx - hz @ Kx, hu - hz @ Ku
    else:
        As, Bs, Cs, Ds = fx, fu, hx, hu
    idx = list(columns)
    colscale = np.asarray(column_scale, dtype=float)
    S = np.asarray(state_scale, dtype=float)
    A = (S[:, None] * As) / S[None, :]
    B = S[:, None] * (Bs[:, idx] * colscale)
    C = Cs / S[None, :]
    A, B, C, names = _fold_presliding(A, B, C, list(state_names))
    return A, B, C, Ds[:, idx] * colscale, names


def _fold_presliding(A, B, C, names):
    """Fold the LuGre bristle state into the rod position where the two move together.

    At rest (v = 0, z = 0) the bristle rate linearises to ż = v = ẋ: the deviation z − x is constant,
    an uncontrollable mode at s = 0 (the family of rest states in which friction holds a different
    force).  For the small-signal response from rest (z − x = 0) δz = δx exactly, so the z column is
    added to the x column and the state removed: the friction acts on the rod as the spring σ₀ and the
    damper σ₁ + σ₂ it is.  Nothing is folded when the rows differ (a moving rod).
    """
    if "z_fr" not in names or "x" not in names:
        return A, B, C, names
    iz, ix = names.index("z_fr"), names.index("x")
    scale = max(np.max(np.abs(A[ix])), 1e-300)
    if np.max(np.abs(A[iz] - A[ix])) > 1e-9 * scale or np.max(np.abs(B[iz] - B[ix]), initial=0.0) > 1e-12:
        return A, B, C, names
    A = A.copy()
    C = C.copy()
    A[:, ix] += A[:, iz]
    C[:, ix] += C[:, iz]
    keep = [i for i in range(len(names)) if i != iz]
    return A[np.ix_(keep, keep)], B[keep], C[:, keep], [names[i] for i in keep]


def _op(op, conditions, params, x_set, drive, model_options, regime="rest"):
    opts = regime_options(regime, model_options)
    if op is not None:
        if op.drive != drive:
            raise ValueError(f"operating point is for drive '{op.drive}', need '{drive}'")
        if regime == "sliding" and op.model.friction_law != "viscous":
            raise ValueError(f"regime 'sliding' needs an operating point of the friction_law='viscous' model, "
                             f"this one has friction_law '{op.model.friction_law}'")
        return op
    return operating_point(conditions, params, x_set=x_set, drive=drive, model_options=opts)


def open_loop(conditions=None, params=None, x_set=0.0, op=None, model_options=None, regime="rest"):
    """The thesis's open loop OL_in = err [V] → OL_out = V_F/B [V] (loop opened at the error).

    ``regime`` ("rest", default, or "sliding") selects the small-signal regime of the seal friction
    (:func:`regime_options`); with ``op`` given, the operating point's model must be that regime's.
    """
    op = _op(op, conditions, params, x_set, "open", model_options, regime)
    return linearise(op, "v_err_in", "v_fb", name="open_loop")


def closed_loop(conditions=None, params=None, x_set=0.0, op=None, model_options=None, regime="rest"):
    """The closed loop V_set [V] → x_volt [V] (the LVDT-scaled rod position, unfiltered).

    ``regime`` ("rest", default, or "sliding") selects the small-signal regime of the seal friction
    (:func:`regime_options`); with ``op`` given, the operating point's model must be that regime's.
    """
    op = _op(op, conditions, params, x_set, "closed", model_options, regime)
    return linearise(op, "v_set", "x_volt", name="closed_loop")


def jet_pipe(conditions=None, params=None, x_set=0.0, op=None, model_options=None, regime="rest"):
    """The jet-pipe stage i_sv [A] → x_jp [m] (coil bypassed: current drive).

    ``regime`` ("rest", default, or "sliding") selects the small-signal regime of the seal friction
    (:func:`regime_options`); with ``op`` given, the operating point's model must be that regime's.
    """
    op = _op(op, conditions, params, x_set, "current", model_options, regime)
    return linearise(op, "i_in", "x_jp", name="jet_pipe")


def transfer(input_name: str, output_name: str, drive: str = "closed", conditions=None, params=None, x_set=0.0,
             op=None, model_options=None, regime="rest"):
    """Any named input/output pair of the given drive (e.g. ``transfer("f_ext", "x")``: the compliance).

    ``regime`` ("rest", default, or "sliding") selects the small-signal regime of the seal friction
    (:func:`regime_options`); with ``op`` given, the operating point's model must be that regime's.
    """
    op = _op(op, conditions, params, x_set, drive, model_options, regime)
    return linearise(op, input_name, output_name, name=f"{input_name}_to_{output_name}")


def loop_system(loop: str, conditions=None, params=None, x_set=0.0, model_options=None, regime="rest"):
    """(StateSpace, OperatingPoint) of ``loop`` in ``LOOPS`` ("open", "closed", "jet-pipe") in ``regime``."""
    drive = {"open": "open", "closed": "closed", "jet-pipe": "current"}.get(loop)
    if drive is None:
        raise ValueError(f"loop '{loop}' is unknown; valid: {', '.join(LOOPS)}")
    op = operating_point(conditions, params, x_set=x_set, drive=drive,
                         model_options=regime_options(regime, model_options))
    fn = {"open": open_loop, "closed": closed_loop, "jet-pipe": jet_pipe}[loop]
    return fn(op=op), op
