"""Wiring of the subsystems into one semi-explicit index-1 DAE (thesis §2, Figs. 15–17).

    ẋ = f(x, z, u, p, t),   0 = g(x, z, u, p, t)

All states are scaled to O(1) (``state_scale``): the DAE is written in the
scaled variables so that one absolute tolerance fits every state.  The
parameters p are CasADi symbols named after the registry
(:mod:`ehsa_sym.parameters`), so every later analysis can differentiate
with respect to them.  This module only wires; the physics is in the
subsystem modules.

Signal chain: x_set → V_set = G·x_set → e = V_set − V_fb → PI (±v_max) → coil
(per jet pipe) → torque motor → armature → supply line (solenoid valve, pipe,
pipe volume, nozzle) → receivers (jet momentum recovery, or the thesis's bridge) → chambers → rod (+ seal
friction state, load, external force) → LVDT → V_fb.

Drive modes (``drive``):

``"closed"``        the position loop of the thesis (inputs: the set point).
``"open"``          the loop opened at the error: e is an input (OL_in of §4.2.1).
``"coil_voltage"``  V_com is an input (controller bypassed; §3.1.1 test).
``"current"``       i_sv is an input (coil bypassed; §3.1.2 and §3.2.1 tests).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import actuator, coil, controller, fluid as fluid_mod, hydraulics, jet_pipe, lvdt, solenoid_valve, torque_motor
from .parameters import PER_PIPE, PIPE_SUFFIX, REGISTRY, ParameterSet

DRIVES = ("closed", "open", "coil_voltage", "current")

# Set-point inputs: x_set(t) = c0 + c1·t + amp·sin(2π·freq·t + phase)
SETPOINT_INPUTS = ("x_set_c0", "x_set_c1", "x_set_amp", "x_set_freq", "x_set_phase")


@dataclass(eq=False)
class EHSAModel:
    """The symbolic DAE and its metadata.

    Attributes
    ----------
    x, z, u, p, t : casadi.SX
        Scaled differential states, scaled algebraic variables, inputs,
        parameters (registry order, SI) and time.
    ode, alg : casadi.SX
        Scaled state rates and scaled algebraic residuals.
    state_names, alg_names, input_names, param_names : list of str
    state_scale, alg_scale : numpy.ndarray
        Physical value = scaled value × scale (SI).
    signals : dict of str → casadi.SX
        Named outputs in SI units (see :meth:`signal_names`).
    """

    drive: str
    n_jet_pipes: int
    fluid: "fluid_mod.Fluid"
    torque_law: str
    include_load: bool
    cylinder_compliance: bool
    springs: str
    receiver_model: str
    friction_law: str
    x: ca.SX
    z: ca.SX
    u: ca.SX
    p: ca.SX
    t: ca.SX
    ode: ca.SX
    alg: ca.SX
    state_names: list
    alg_names: list
    input_names: list
    param_names: list
    state_scale: np.ndarray
    alg_scale: np.ndarray
    signals: dict = field(default_factory=dict)
    ode_steady: ca.SX = None

    @property
    def options(self) -> dict:
        return dict(drive=self.drive, n_jet_pipes=self.n_jet_pipes, fluid=self.fluid.name,
                    torque_law=self.torque_law, include_load=self.include_load,
                    cylinder_compliance=self.cylinder_compliance, springs=self.springs,
                    receiver_model=self.receiver_model, friction_law=self.friction_law)

    def options_structural(self) -> dict:
        """The structural options other than the drive and fluid (``get_model(**...)`` keywords)."""
        return {k: v for k, v in self.options.items() if k not in ("drive", "fluid")}

    def signal_names(self) -> list:
        return list(self.signals)

    def dae(self) -> dict:
        """The DAE dict for ``casadi.integrator``."""
        d = {"x": self.x, "p": self.p, "u": self.u, "t": self.t, "ode": self.ode}
        if self.z.numel():
            d["z"] = self.z
            d["alg"] = self.alg
        return d

    def residual_function(self, steady: bool = False) -> ca.Function:
        """F(x, z, u, p, t) → (ode, alg), scaled, for rootfinding and tests.

        ``steady=True`` uses ``ode_steady`` (the rest condition z = 0 in place of the bristle rate),
        for steady-state solves.
        """
        ode = self.ode_steady if steady else self.ode
        return ca.Function("ehsa_residual", [self.x, self.z, self.u, self.p, self.t], [ode, self.alg],
                           ["x", "z", "u", "p", "t"], ["ode", "alg"])

    def signal_function(self, names=None) -> ca.Function:
        """S(x, z, u, p, t) → one output per named signal (SI)."""
        names = list(self.signals) if names is None else list(names)
        return ca.Function("ehsa_signals", [self.x, self.z, self.u, self.p, self.t],
                           [self.signals[n] for n in names], ["xs", "zs", "us", "ps", "ts"], names)

    def parameter_vector(self, params: ParameterSet | None = None) -> np.ndarray:
        params = ParameterSet() if params is None else params
        return np.array(params.vector(self.param_names), dtype=float)

    def input_vector(self, **values) -> np.ndarray:
        """Input vector with defaults 0 (SCAS on: ``scas`` defaults to 1)."""
        vec = np.zeros(len(self.input_names))
        if "scas" in self.input_names:
            vec[self.input_names.index("scas")] = 1.0
        for k, v in values.items():
            if k not in self.input_names:
                raise ValueError(f"input '{k}' is unknown for drive '{self.drive}'; valid: {', '.join(self.input_names)}")
            vec[self.input_names.index(k)] = v
        return vec


def _pipe_parameters(P: dict, k: int) -> dict:
    """The parameter symbols jet pipe ``k`` reads: pipe 2 has ``X + X_dev2`` for every per-pipe ``X``."""
    if k != 2:
        return P
    Pk = dict(P)
    for n in PER_PIPE:
        Pk[n] = P[n] + P[n + PIPE_SUFFIX]
    return Pk


class _Builder:
    def __init__(self):
        self.xs, self.xn, self.xsc, self.rates = [], [], [], []
        self.zs, self.zn, self.zsc, self.res = [], [], [], []

    def state(self, name, scale):
        s = ca.SX.sym(name)
        self.xs.append(s), self.xn.append(name), self.xsc.append(scale)
        self.rates.append(None)
        return s * scale

    def rate(self, name, value):
        i = self.xn.index(name)
        self.rates[i] = value / self.xsc[i]

    def alg(self, name, scale):
        s = ca.SX.sym(name)
        self.zs.append(s), self.zn.append(name), self.zsc.append(scale)
        self.res.append(None)
        return s * scale

    def residual(self, name, value, scale):
        self.res[self.zn.index(name)] = value / scale


def build_model(n_jet_pipes: int = 2, fluid: str = fluid_mod.DEFAULT_FLUID, drive: str = "closed",
                torque_law: str = "simplified", include_load: bool = True,
                cylinder_compliance: bool = False, springs: str = "caged", receiver_model: str = "momentum",
                friction_law: str = "lugre") -> EHSAModel:
    """Assemble the compact-EHSA DAE.

    Parameters
    ----------
    n_jet_pipes : int
        Number of identical jet-pipe first stages in parallel (2 in the thesis).
    fluid : str
        MIL-PRF-83282 (default), MIL-PRF-5606 or MIL-PRF-87257.
    drive : {"closed", "open", "coil_voltage", "current"}
        Where the model is driven (see module docstring).
    torque_law : {"simplified", "full"}
        The thesis's final (simplified, linear in i and x) law of §2.1 by default -- the one
        whose results chapter 3 reports (its jet-pipe figures are linear: 0.0104 mm per mA);
        ``"full"`` keeps the ξ-dependence of the magnetic circuit (its magnetic spring
        softens with deflection: with the same A_g the stroke at 10 mA is 9 % larger).
    include_load : bool
        External load dynamics of §2.4.1.
    cylinder_compliance : bool
        Cylinder mount dynamics of Fig. 40 (off in the thesis).
    springs : {"caged", "opposed"}
        Centring-spring arrangement (see :func:`ehsa_sym.actuator.spring_force`); caged by default.
    receiver_model : {"momentum", "bridge"}
        Jet-pipe receivers with jet momentum recovery (default) or the thesis's orifice bridge of §2.3
        (see :mod:`ehsa_sym.jet_pipe`).
    friction_law : {"lugre", "tanh", "viscous"}
        Seal friction with a pre-sliding (bristle) state (LuGre, default), the static tanh–Stribeck
        law, or only its viscous slope γ·v -- the small-signal model of a rod in steady sliding, used by
        the sliding-regime linearisation (see :mod:`ehsa_sym.actuator`).

    The returned model's ``ode_steady`` is ``ode`` with two rows made definite for steady-state solves:
    the bristle rate is replaced by the bristle deflection itself (at rest the LuGre law leaves z
    undetermined: ż = 0 for every z when v = 0; the relaxed bristle z = 0 is taken), and the integral
    rate by its clamp-only form (with the output saturated, conditional integration leaves I undetermined;
    the integral charged to its limit is taken).  Where the loop is not saturated both rows agree with
    ``ode`` at the solution.

    Returns
    -------
    EHSAModel
    """
    if drive not in DRIVES:
        raise ValueError(f"drive '{drive}' is unknown; valid: {', '.join(DRIVES)}")
    if not isinstance(n_jet_pipes, (int, np.integer)) or not 1 <= n_jet_pipes <= 8:
        raise ValueError(f"n_jet_pipes = {n_jet_pipes!r} is invalid; valid range: integers 1..8")
    if springs not in ("opposed", "caged"):
        raise ValueError(f"springs '{springs}' is unknown; valid: opposed, caged")
    if torque_law not in ("full", "simplified"):
        raise ValueError(f"torque_law '{torque_law}' is unknown; valid: full, simplified")
    if receiver_model not in jet_pipe.RECEIVER_MODELS:
        raise ValueError(f"receiver_model '{receiver_model}' is unknown; valid: {', '.join(jet_pipe.RECEIVER_MODELS)}")
    if friction_law not in actuator.FRICTION_LAWS:
        raise ValueError(f"friction_law '{friction_law}' is unknown; valid: {', '.join(actuator.FRICTION_LAWS)}")
    fl = fluid_mod.get_fluid(fluid)

    names = list(REGISTRY)
    p = ca.SX.sym("p", len(names))
    P = {n: p[i] for i, n in enumerate(names)}
    t = ca.SX.sym("t")
    b = _Builder()

    # ---------------- inputs ----------------------------------------------------------
    in_names = []
    if drive == "closed":
        in_names += list(SETPOINT_INPUTS)
    elif drive == "open":
        in_names += ["v_err_in"]
    elif drive == "coil_voltage":
        in_names += ["v_com_in"]
    else:
        in_names += ["i_in"]
    in_names += ["scas", "f_ext"]
    u = ca.SX.sym("u", len(in_names))
    U = {n: u[i] for i, n in enumerate(in_names)}

    # ---------------- fluid (§4.1) ------------------------------------------------------
    T = P["T"]
    p_ref = 0.5 * (P["p_s"] + P["p_r"])
    rho = fluid_mod.density(fl, T, p_ref)
    nu = fluid_mod.kinematic_viscosity(fl, T)

    def beta(pp):
        return fluid_mod.effective_bulk_modulus(fl, T, pp, P["air_fraction"], P["n_poly"], P["p_atm"])

    # ---------------- states -------------------------------------------------------------
    sig = {}
    x_set = ca.SX(0)
    if drive == "closed":
        x_set = U["x_set_c0"] + U["x_set_c1"] * t + U["x_set_amp"] * ca.sin(2 * math.pi * U["x_set_freq"] * t + U["x_set_phase"])
    v_set = controller.set_gain(P) * x_set

    if drive in ("closed", "open"):
        I_pi = b.state("I_pi", 1.0)
    s_va = b.state("s_va", 1.0)
    p1 = b.state("p1", 1e7)
    p2 = b.state("p2", 1e7)
    x = b.state("x", 1e-3)
    v = b.state("v", 0.1)
    if friction_law == "lugre":
        z_fr = b.state("z_fr", 1e-5)
    if include_load:
        x_l = b.state("x_load", 1e-3)
        v_l = b.state("v_load", 0.1)
    if cylinder_compliance:
        x_c = b.state("x_cyl", 1e-5)
        v_c = b.state("v_cyl", 1e-2)
    else:
        x_c, v_c = 0, 0
    y_fb = b.state("y_fb", 1.0)
    yd_fb = b.state("yd_fb", 1e4)

    v_fb = y_fb
    if drive == "closed":
        v_err = v_set - v_fb
    elif drive == "open":
        v_err = U["v_err_in"]
    else:
        v_err = ca.SX(0)
    if drive in ("closed", "open"):
        u_pi, v_com = controller.pi_output(P, v_err, I_pi)
        b.rate("I_pi", controller.integral_rate(P, v_err, I_pi, u_pi))
    elif drive == "coil_voltage":
        v_com = U["v_com_in"]
    else:
        v_com = ca.SX(0)

    # ---------------- solenoid valves ----------------------------------------------------
    b.rate("s_va", solenoid_valve.opening_rate(P, s_va, U["scas"]))
    a_va = solenoid_valve.area(P, s_va)

    # ---------------- jet pipes -----------------------------------------------------------------
    pcr_va = hydraulics.orifice_p_cr(rho, nu, P["Cd_va"], ca.sqrt(4 * P["A_va"] / math.pi), P["Re_cr"])
    q1_tot, q2_tot, q_in_tot = 0, 0, 0
    per_jp = []
    for k in range(1, n_jet_pipes + 1):
        # each jet pipe (coil, torque motor, armature, supply line, nozzle, receivers) reads its own parameters:
        # pipe 2 the shared value plus its deviation (ehsa_sym.parameters.PER_PIPE), the others the shared value
        Pk = _pipe_parameters(P, k)
        a_jet = math.pi * Pk["d_jet"] ** 2 / 4
        a_pipe = math.pi * Pk["D_pipe"] ** 2 / 4
        v_pipe = a_pipe * Pk["L_pipe"]
        pcr_r = hydraulics.orifice_p_cr(rho, nu, Pk["Cd_r"], Pk["d_r"], Pk["Re_cr"])
        pcr_jet = hydraulics.orifice_p_cr(rho, nu, Pk["Cd_jet"], Pk["d_jet"], Pk["Re_cr"])
        pcr_jet_b = hydraulics.orifice_p_cr(rho, nu, Pk["C_eff"], Pk["d_jet"], Pk["Re_cr"])
        pcr_rec = hydraulics.orifice_p_cr(rho, nu, Pk["Cd_r"], Pk["d_r"], Pk["Re_cr"])
        if drive == "current":
            i_sv = U["i_in"]
        else:
            i_sv = b.state(f"i_sv{k}", 1e-2)
            b.rate(f"i_sv{k}", coil.coil_current_rate(Pk, i_sv, v_com))
        x_jp = b.state(f"x_jp{k}", 1e-4)
        v_jp = b.state(f"v_jp{k}", 1.0)
        p_n = b.state(f"p_n{k}", 1e7)
        q_in = b.alg(f"q_in{k}", 1e-5)
        if receiver_model == "bridge":
            p_jp = b.alg(f"p_jp{k}", 1e7)

        tq = torque_motor.torque(Pk, i_sv, x_jp / Pk["k_a"], torque_law)
        b.rate(f"x_jp{k}", v_jp)
        b.rate(f"v_jp{k}", jet_pipe.armature_acceleration(Pk, tq, x_jp, v_jp))

        # supply line: solenoid valve → pipe (friction + bend) → pipe volume p_n (§2.3, "hydraulic capacity")
        dp_pipe = hydraulics.pipe_pressure_drop(q_in, rho, nu, Pk["L_pipe"], Pk["D_pipe"], Pk["eps_pipe"] / Pk["D_pipe"],
                                                Pk["Re_lam"], Pk["Re_turb"], Pk["K_bend"])
        q_va = hydraulics.orifice_flow(P["Cd_va"], a_va, P["p_s"] - p_n - dp_pipe, rho, pcr_va)
        b.residual(f"q_in{k}", q_in - q_va, 1e-5)
        if receiver_model == "bridge":
            # nozzle (the §2.3 "orifice loss", C_eff = Cdj) → jet pressure p_jp → receiver bridge
            q_noz = hydraulics.orifice_flow(Pk["C_eff"], a_jet, p_n - p_jp, rho, pcr_jet_b)
            q_dx, q_sx, q_rdx, q_rsx, q1k, q2k = jet_pipe.bridge_flows(Pk, x_jp + Pk["x_null"], p_jp, p1, p2, P["p_r"], rho, pcr_r)
            b.residual(f"p_jp{k}", q_noz - q_dx - q_sx, 1e-5)
            q_retk = q_rdx + q_rsx
            p_rec1, p_rec2 = p_jp, p_jp
        else:
            # nozzle into the casing (return) → jet momentum → recovered receiver pressures → chambers
            q_noz = jet_pipe.jet_flow(Pk, p_n, P["p_r"], rho, pcr_jet)
            q1k, q2k, q_retk, p_jp, p_rec1, p_rec2 = jet_pipe.momentum_flows(Pk, x_jp + Pk["x_null"], q_noz, p1, p2, P["p_r"],
                                                                             rho, pcr_rec)
            # p_jp: the captured jet's total pressure p_t; p_rec1/2: blocked-receiver pressures
        b.rate(f"p_n{k}", beta(p_n) / v_pipe * (q_in - q_noz))
        q1_tot += q1k
        q2_tot += q2k
        q_in_tot += q_in
        per_jp.append(dict(i_sv=i_sv, x_jp=x_jp, v_jp=v_jp, p_n=p_n, p_jp=p_jp, q_in=q_in, q_noz=q_noz,
                           torque=tq, q_ret=q_retk, p_rec1=p_rec1, p_rec2=p_rec2))

    # ---------------- actuator (§2.4) -----------------------------------------------------------------
    x_rel = x - x_c
    v_rel = v - v_c
    V1, V2 = actuator.chamber_volumes(P, x_rel)
    beta1, beta2 = beta(p1), beta(p2)
    q_leak = actuator.leakage_flow(P, p1, p2)
    dp1, dp2 = actuator.chamber_pressure_rates(P, beta1, beta2, V1, V2, q1_tot, q2_tot, q_leak, v_rel)
    b.rate("p1", dp1)
    b.rate("p2", dp2)
    area = actuator.piston_area(P)
    f_press = (p1 - p2) * area
    f_st = actuator.seal_friction_level(P, p1, p2)
    if friction_law == "lugre":
        g_fr = actuator.stribeck_level(P, f_st, v_rel)
        zdot = actuator.lugre_bristle_rate(P, g_fr, z_fr, v_rel)
        b.rate("z_fr", zdot)
        f_fric = actuator.lugre_force(P, z_fr, zdot, v_rel)
    elif friction_law == "viscous":
        f_fric = actuator.sliding_friction_force(P, v_rel)
    else:
        f_fric = actuator.friction_force(P, f_st, v_rel)
    f_spring = actuator.spring_force(P, x_rel, springs)
    f_es = actuator.end_stop_force(P, x_rel, v_rel)
    f_load = actuator.load_force(P, x, v, x_l, v_l) if include_load else ca.SX(0)
    m = actuator.moving_mass(P, include_load)
    f_int = f_press - f_spring - f_fric - f_es        # forces between rod and cylinder
    b.rate("x", v)
    b.rate("v", (f_int - f_load + U["f_ext"]) / m)
    if include_load:
        b.rate("x_load", v_l)
        b.rate("v_load", actuator.load_acceleration(P, f_load))
    if cylinder_compliance:
        b.rate("x_cyl", v_c)
        b.rate("v_cyl", (-f_int - P["K_cyl"] * x_c - P["C_cyl"] * v_c) / P["m_cyl"])

    # ---------------- LVDT (§2.5) ---------------------------------------------------------------------
    yd, ydd = lvdt.lvdt_rates(P, x, y_fb, yd_fb)
    b.rate("y_fb", yd)
    b.rate("yd_fb", ydd)

    # ---------------- signals ---------------------------------------------------------------------------
    jp1 = per_jp[0]
    sig.update(
        x=x, v=v, x_set=x_set, v_set=v_set, v_fb=v_fb, v_err=v_err, v_com=v_com,
        i_sv=jp1["i_sv"], x_jp=jp1["x_jp"], v_jp=jp1["v_jp"], torque=jp1["torque"], p1=p1, p2=p2,
        p_jp=jp1["p_jp"], p_n=jp1["p_n"], q_supply=q_in_tot, q_nozzle=jp1["q_noz"], q1=q1_tot, q2=q2_tot,
        q_return=sum(d["q_ret"] for d in per_jp), q_leak=q_leak, f_friction=f_fric,
        p_rec1=jp1["p_rec1"], p_rec2=jp1["p_rec2"], f_ext=U["f_ext"],
        f_pressure=f_press, f_spring=f_spring, f_endstop=f_es, f_load=f_load, s_va=s_va,
        beta1=beta1, beta2=beta2, V1=V1, V2=V2, x_volt=lvdt.gain(P) * x,
    )
    if receiver_model == "bridge":
        a_dx, a_sx, _, _ = jet_pipe.receiver_areas(P, jp1["x_jp"] + P["x_null"])
    else:
        f_dx, f_sx = jet_pipe.capture_fractions(P, jp1["x_jp"] + P["x_null"])
        a_j = math.pi * jet_pipe.jet_radius(P) ** 2
        a_dx, a_sx = f_dx * a_j, f_sx * a_j
    sig.update(a_dx=a_dx, a_sx=a_sx)
    if friction_law == "lugre":
        sig["z_fr"] = z_fr
    if include_load:
        sig["x_load"] = x_l
    if cylinder_compliance:
        sig["x_cyl"] = x_c
    for k, d in enumerate(per_jp, start=1):
        if n_jet_pipes > 1:
            for key in ("i_sv", "x_jp", "p_jp", "q_in"):
                sig[f"{key}{k}"] = d[key]
    sig = {k: (vv if isinstance(vv, ca.SX) else ca.SX(vv)) for k, vv in sig.items()}

    missing = [n for n, r in zip(b.xn, b.rates) if r is None] + [n for n, r in zip(b.zn, b.res) if r is None]
    assert not missing, missing
    steady_rates = list(b.rates)
    if drive in ("closed", "open"):
        # a saturated loop at rest: conditional integration leaves the integral wherever it was when the
        # output saturated (İ = 0 for any I); steady-state solves take the clamp's value (the integral
        # charged up to its limit), the rate without the hold
        steady_rates[b.xn.index("I_pi")] = controller.integral_rate(P, v_err, I_pi) / b.xsc[b.xn.index("I_pi")]
    if friction_law == "lugre":
        steady_rates[b.xn.index("z_fr")] = b.xs[b.xn.index("z_fr")]
    return EHSAModel(
        drive=drive, n_jet_pipes=n_jet_pipes, fluid=fl, torque_law=torque_law, include_load=include_load,
        cylinder_compliance=cylinder_compliance, springs=springs, receiver_model=receiver_model,
        friction_law=friction_law, x=ca.vertcat(*b.xs), z=ca.vertcat(*b.zs), u=u, p=p, t=t,
        ode=ca.vertcat(*b.rates), alg=ca.vertcat(*b.res),
        state_names=b.xn, alg_names=b.zn, input_names=in_names, param_names=names,
        state_scale=np.array(b.xsc, dtype=float), alg_scale=np.array(b.zsc, dtype=float), signals=sig,
        ode_steady=ca.vertcat(*steady_rates),
    )
