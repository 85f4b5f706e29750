"""C code generation of the EHSA DAE for export (issue 13).

The exported functions are built from the same symbolic model as every
other analysis (:func:`analysis.simulation.get_model`) and written to C with
CasADi's :class:`casadi.CodeGenerator`; no second model is written by hand.

The semi-explicit index-1 DAE of the thesis model (§2, Figs. 15–17)

    ẋ = f(x, z, u, p, t),   0 = g(x, z, u, p, t)

is exported as eight functions of the *scaled* variables (physical value =
scaled value × scale, see ``EHSAModel.state_scale``):

``ehsa_g``, ``ehsa_gz``
    the algebraic residual g and its Jacobian ∂g/∂z (dense), for the
    Newton iteration that solves the supply-line flow balance z = q_in per
    jet pipe inside the FMU (Model Exchange);
``ehsa_f``
    the scaled state rates f;
``ehsa_y``
    the exported outputs (SI units);
``ehsa_ss``, ``ehsa_ssj``
    the steady-state residual [f_steady; g] of w = [x; z] and its Jacobian
    (``EHSAModel.ode_steady``: the rest condition of the bristle and the
    clamp form of the integral), for the initial equilibrium;
``ehsa_irk``, ``ehsa_irkj``
    the residual of one step of the 2-stage Radau IIA collocation method
    (order 3, L-stable, stiffly accurate) and its Jacobian in the stage
    unknowns, for the fixed-step implicit integrator of the Co-Simulation
    FMU and of the plain-C example.

The FMU's inputs (``x_set``, ``scas``, ``f_ext``) are mapped onto the model's
input vector here: the set point is the constant term ``x_set_c0`` of the
model's set-point law (its ramp and sine terms are 0), so a tool drives the
set point directly.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ehsa_sym.parameters import REGISTRY, ParameterSet

from ..simulation import Conditions, equilibrium, get_model

__all__ = ["ExportError", "ExportModel", "build_export_model", "FMU_INPUTS", "SETPOINT_SINE", "DEFAULT_OUTPUTS", "SIGNAL_INFO",
           "RADAU_A", "RADAU_C", "radau_residual", "validate_outputs"]


class ExportError(ValueError):
    """A bad export request (unknown output, no C compiler, unwritable path, failed compilation)."""


# 2-stage Radau IIA (Hairer & Wanner, Solving ODEs II, §IV.5): order 3, L-stable, c_2 = 1 (stiffly accurate)
RADAU_A = ((5.0 / 12.0, -1.0 / 12.0), (3.0 / 4.0, 1.0 / 4.0))
RADAU_C = (1.0 / 3.0, 1.0)

# FMU input → (unit, description, start, min, max)
FMU_INPUTS = {
    "x_set": ("m", "rod position set point x_set (thesis §2.6; the SCAS command)", 0.0, -0.1, 0.1),
    "scas": ("", "SCAS solenoid-valve command: 1 = on (valves open), 0 = off (thesis §2, Fig. 16)", 1.0, 0.0, 1.0),
    "f_ext": ("N", "external force on the rod, positive toward +x (thesis §2.4.1)", 0.0, -1e6, 1e6),
}
# the model's own set-point sine, exported as tunable FMU parameters (the set point is
# x_set + x_set_amp·sin(2π·x_set_freq·t + x_set_phase)): an exact sine without the importer's input sampling
SETPOINT_SINE = {
    "x_set_amp": ("m", "amplitude of the built-in set-point sine added to the input x_set (§3.1.4)", 0.0, -0.1, 0.1),
    "x_set_freq": ("Hz", "frequency of the built-in set-point sine", 0.0, 0.0, 1e5),
    "x_set_phase": ("rad", "phase of the built-in set-point sine at t = 0", 0.0, -1e3, 1e3),
}

DEFAULT_OUTPUTS = ("x", "v", "i_sv", "x_jp", "p1", "p2", "q_supply", "p_n", "v_fb", "v_com")

# signal name → (unit, description); the per-jet-pipe signals i_sv1, x_jp2, ... take their base entry
SIGNAL_INFO = {
    "x": ("m", "rod position (thesis §2.4)"),
    "v": ("m/s", "rod velocity (§2.4)"),
    "x_set": ("m", "rod position set point (§2.6)"),
    "v_set": ("V", "set-point voltage G·x_set (§2.6)"),
    "v_fb": ("V", "LVDT feedback voltage (§2.5)"),
    "v_err": ("V", "position error voltage V_set − V_fb (§2.6)"),
    "v_com": ("V", "PI controller output, coil command voltage (§2.6)"),
    "i_sv": ("A", "torque-motor coil current, jet pipe 1 (§2.1)"),
    "x_jp": ("m", "jet-pipe nozzle displacement, jet pipe 1 (§2.2)"),
    "v_jp": ("m/s", "jet-pipe nozzle velocity, jet pipe 1 (§2.2)"),
    "torque": ("N.m", "torque-motor torque, jet pipe 1 (§2.1)"),
    "p1": ("Pa", "actuator chamber 1 pressure, absolute (§2.4)"),
    "p2": ("Pa", "actuator chamber 2 pressure, absolute (§2.4)"),
    "p_jp": ("Pa", "captured jet total pressure, jet pipe 1 (§2.3)"),
    "p_n": ("Pa", "supply-pipe volume pressure upstream of the nozzle, jet pipe 1 (§2.3)"),
    "q_supply": ("m3/s", "total supply flow drawn by the jet pipes (§2.3)"),
    "q_nozzle": ("m3/s", "nozzle flow, jet pipe 1 (§2.3)"),
    "q1": ("m3/s", "flow into chamber 1 (§2.3-2.4)"),
    "q2": ("m3/s", "flow into chamber 2 (§2.3-2.4)"),
    "q_return": ("m3/s", "flow to return from the receivers (§2.3)"),
    "q_leak": ("m3/s", "piston leakage flow chamber 1 to 2 (§2.4)"),
    "f_friction": ("N", "seal friction force (§2.4)"),
    "p_rec1": ("Pa", "blocked-receiver pressure 1, jet pipe 1 (§2.3)"),
    "p_rec2": ("Pa", "blocked-receiver pressure 2, jet pipe 1 (§2.3)"),
    "f_ext": ("N", "external force on the rod (§2.4.1)"),
    "f_pressure": ("N", "pressure force (p1 − p2)·A on the piston (§2.4)"),
    "f_spring": ("N", "centring-spring force (§2.4)"),
    "f_endstop": ("N", "end-stop contact force (§2.4)"),
    "f_load": ("N", "force of the attached load on the rod (§2.4.1)"),
    "s_va": ("", "solenoid-valve opening, 0 shut to 1 open (§2, Fig. 16)"),
    "beta1": ("Pa", "effective bulk modulus in chamber 1 (§4.1)"),
    "beta2": ("Pa", "effective bulk modulus in chamber 2 (§4.1)"),
    "V1": ("m3", "chamber 1 volume (§2.4)"),
    "V2": ("m3", "chamber 2 volume (§2.4)"),
    "x_volt": ("V", "LVDT output before its filter (§2.5)"),
    "a_dx": ("m2", "jet area captured by receiver 1, jet pipe 1 (§2.3)"),
    "a_sx": ("m2", "jet area captured by receiver 2, jet pipe 1 (§2.3)"),
    "z_fr": ("m", "LuGre bristle deflection of the seal (§2.4)"),
    "x_load": ("m", "load position (§2.4.1)"),
    "x_cyl": ("m", "cylinder mount displacement (Fig. 40)"),
    "q_in": ("m3/s", "supply flow of one jet pipe (§2.3)"),
}

# registry units → FMI unit names (ASCII, as in the Modelica convention)
_UNIT_FMI = {"-": "1", "": "1", "N·m/m": "N.m/m", "N·m·s/m": "N.m.s/m", "N·m·s^2/m": "N.m.s2/m", "N·s/m": "N.s/m",
             "kg/m^3": "kg/m3", "m^2": "m2", "m^3": "m3", "m^3/(s·Pa^0.5)": "m3/(s.Pa0.5)", "V/V": "1"}

STATE_UNITS = {"I_pi": "V", "s_va": "", "p1": "Pa", "p2": "Pa", "x": "m", "v": "m/s", "z_fr": "m", "x_load": "m",
               "v_load": "m/s", "x_cyl": "m", "v_cyl": "m/s", "y_fb": "V", "yd_fb": "V/s", "i_sv": "A", "x_jp": "m",
               "v_jp": "m/s", "p_n": "Pa", "q_in": "m3/s", "p_jp": "Pa"}


def fmi_unit(unit: str) -> str:
    """The FMI unit name of a registry unit string (dimensionless: "1", as in Modelica)."""
    return _UNIT_FMI.get(unit, unit)


def signal_info(name: str):
    """(unit, description) of an output signal; per-jet-pipe names (``i_sv2``) use their base entry."""
    if name in SIGNAL_INFO:
        return SIGNAL_INFO[name]
    base = name.rstrip("0123456789")
    if base in SIGNAL_INFO:
        unit, desc = SIGNAL_INFO[base]
        k = name[len(base):]
        desc = desc.replace("jet pipe 1", f"jet pipe {k}") if "jet pipe 1" in desc else f"{desc}, jet pipe {k}"
        return unit, desc
    return "", name


def state_unit(name: str) -> str:
    base = name if name in STATE_UNITS else name.rstrip("0123456789")
    return STATE_UNITS.get(base, "")


@dataclass
class ExportModel:
    """The exported functions, their sizes and the stored operating point.

    Attributes
    ----------
    functions : dict of str → casadi.Function
    model : ehsa_sym.model.EHSAModel
    params : ParameterSet
        The exported parameter values (the FMU's parameter start values).
    outputs : list of str
    x0, z0 : numpy.ndarray
        Scaled equilibrium at x_set = 0, SCAS on, no external force, for ``params``.
    u0 : numpy.ndarray
        The inputs of that equilibrium: x_set, scas, f_ext, then the set-point sine's amplitude,
        frequency and phase.
    fluid : str
    """
    functions: dict
    model: object
    params: ParameterSet
    outputs: list
    x0: np.ndarray
    z0: np.ndarray
    u0: np.ndarray
    fluid: str
    info: dict = field(default_factory=dict)

    @property
    def nx(self):
        return len(self.model.state_names)

    @property
    def nz(self):
        return len(self.model.alg_names)

    def fingerprint(self) -> str:
        """A hash of the exported model (functions, parameters, outputs), for the FMU's guid."""
        h = hashlib.sha256()
        for name in sorted(self.functions):
            h.update(self.functions[name].serialize().encode())
        h.update(repr((self.outputs, self.params.vector(self.model.param_names), self.fluid)).encode())
        return h.hexdigest()

    def generate_c(self, path, header: bool = True) -> None:
        """Write all exported functions into one C file ``path`` (and ``path`` with .h if ``header``)."""
        import os
        d, base = os.path.split(str(path))
        cg = ca.CodeGenerator(base, {"with_header": header, "casadi_int": "int", "casadi_real": "double"})
        for name in ("ehsa_g", "ehsa_gz", "ehsa_f", "ehsa_y", "ehsa_ss", "ehsa_ssj", "ehsa_irk", "ehsa_irkj"):
            cg.add(self.functions[name])
        cg.generate((d or ".") + os.sep)

    def work_sizes(self) -> dict:
        """Largest work-array sizes over the exported functions (casadi's sz_arg, sz_res, sz_iw, sz_w)."""
        fs = self.functions.values()
        return {"arg": max(f.sz_arg() for f in fs), "res": max(f.sz_res() for f in fs),
                "iw": max(max(f.sz_iw() for f in fs), 1), "w": max(max(f.sz_w() for f in fs), 1)}


def radau_residual(fg, W, x0, u, p, t, h, nx: int, nz: int):
    """Residual of one 2-stage Radau IIA step of the semi-explicit DAE (stage unknowns W).

    With stages (X_i, Z_i), i = 1..s, at t + c_i·h:

        X_i − x0 − h·Σ_j a_ij·f(X_j, Z_j, u, p, t + c_j·h) = 0,   g(X_i, Z_i, u, p, t + c_i·h) = 0,

    the new point is the last stage (c_s = 1: stiffly accurate, so the algebraic equations hold there).

    Parameters
    ----------
    fg : casadi.Function
        (x, z, u, p, t) → (f, g).
    W : casadi.SX
        Stage unknowns [X_1; Z_1; ...; X_s; Z_s].
    x0, u, p, t, h : casadi.SX
        Initial state, inputs (held over the step), parameters, step start time and length.

    Returns
    -------
    casadi.SX
    """
    s = len(RADAU_C)
    Xs = [W[i * (nx + nz): i * (nx + nz) + nx] for i in range(s)]
    Zs = [W[i * (nx + nz) + nx: (i + 1) * (nx + nz)] for i in range(s)]
    stage = [fg(Xs[j], Zs[j], u, p, t + RADAU_C[j] * h) for j in range(s)]
    res = []
    for i in range(s):
        res.append(Xs[i] - x0 - h * sum(RADAU_A[i][j] * stage[j][0] for j in range(s)))
        if nz:
            res.append(stage[i][1])
    return ca.vertcat(*res)


def validate_outputs(model, outputs) -> list:
    """The requested output names, checked against the model's signals (ExportError naming the bad one)."""
    outs = list(DEFAULT_OUTPUTS if outputs is None else outputs)
    if not outs:
        raise ExportError("outputs: the list is empty; valid: " + ", ".join(model.signal_names()))
    valid = [n for n in model.signal_names() if n not in FMU_INPUTS and n not in REGISTRY and n not in SETPOINT_SINE]
    for o in outs:
        if o in FMU_INPUTS:
            raise ExportError(f"output '{o}' is an input of the FMU already; valid outputs: {', '.join(valid)}")
        if o not in valid:
            raise ExportError(f"output '{o}' does not exist; valid: {', '.join(valid)}")
    if len(set(outs)) != len(outs):
        dup = next(o for o in outs if outs.count(o) > 1)
        raise ExportError(f"output '{dup}' is requested twice")
    return outs


def build_export_model(params: ParameterSet | None = None, fluid: str | None = None, outputs=None,
                       conditions: Conditions | None = None) -> ExportModel:
    """Build the exported CasADi functions of the closed-loop EHSA (default structural options).

    Parameters
    ----------
    params : ParameterSet, optional
        Parameter values of the export (registry defaults otherwise); they become the FMU's parameter
        start values, and the stored equilibrium is solved for them.
    fluid : str, optional
        Hydraulic fluid (fixed at export: its property laws are compiled in).
    outputs : sequence of str, optional
        Signals exported as outputs (default :data:`DEFAULT_OUTPUTS`).
    conditions : Conditions, optional
        Applied on top of ``params`` (temperature, supply and return pressure) when given.

    Returns
    -------
    ExportModel
    """
    params = ParameterSet() if params is None else params
    if conditions is not None:
        params = conditions.apply(params)
        fluid = conditions.fluid if fluid is None else fluid
    from ehsa_sym import fluid as fluid_mod
    fluid = fluid_mod.get_fluid(fluid_mod.DEFAULT_FLUID if fluid is None else fluid).name
    model = get_model(drive="closed", fluid=fluid)
    outs = validate_outputs(model, outputs)

    x, z, p, t = model.x, model.z, model.p, model.t
    # u = [x_set, scas, f_ext, x_set_amp, x_set_freq, x_set_phase]: the FMU inputs, then the sine parameters
    uf = ca.SX.sym("u", len(FMU_INPUTS) + len(SETPOINT_SINE))
    where = {"x_set_c0": 0, "scas": 1, "f_ext": 2, "x_set_amp": 3, "x_set_freq": 4, "x_set_phase": 5}
    u_map = [uf[where[n]] if n in where else ca.SX(0) for n in model.input_names]
    u_model = ca.vertcat(*u_map)
    sub = lambda e: ca.substitute(e, model.u, u_model)
    f = sub(model.ode)
    g = sub(model.alg)
    fs = sub(model.ode_steady)
    y = sub(ca.vertcat(*[model.signals[o] for o in outs]))
    nx, nz = x.numel(), z.numel()

    F = {}
    F["ehsa_g"] = ca.Function("ehsa_g", [x, z, uf, p, t], [g], ["x", "z", "u", "p", "t"], ["g"])
    F["ehsa_gz"] = ca.Function("ehsa_gz", [x, z, uf, p, t], [ca.densify(ca.jacobian(g, z))],
                               ["x", "z", "u", "p", "t"], ["gz"])
    F["ehsa_f"] = ca.Function("ehsa_f", [x, z, uf, p, t], [f], ["x", "z", "u", "p", "t"], ["f"])
    F["ehsa_y"] = ca.Function("ehsa_y", [x, z, uf, p, t], [y], ["x", "z", "u", "p", "t"], ["y"])
    w = ca.vertcat(x, z)
    r_ss = ca.substitute(ca.vertcat(fs, g), t, ca.SX(0))
    F["ehsa_ss"] = ca.Function("ehsa_ss", [w, uf, p], [r_ss], ["w", "u", "p"], ["r"])
    F["ehsa_ssj"] = ca.Function("ehsa_ssj", [w, uf, p], [ca.densify(ca.jacobian(r_ss, w))], ["w", "u", "p"], ["j"])

    # one Radau IIA step from x0 over h: stage unknowns W = [X_1; Z_1; X_2; Z_2]
    W = ca.SX.sym("W", len(RADAU_C) * (nx + nz))
    x0s = ca.SX.sym("x0", nx)
    h = ca.SX.sym("h")
    R = radau_residual(ca.Function("fg", [x, z, uf, p, t], [f, g]), W, x0s, uf, p, t, h, nx, nz)
    s = len(RADAU_C)
    F["ehsa_irk"] = ca.Function("ehsa_irk", [W, x0s, uf, p, t, h], [R], ["W", "x0", "u", "p", "t", "h"], ["r"])
    F["ehsa_irkj"] = ca.Function("ehsa_irkj", [W, x0s, uf, p, t, h], [ca.densify(ca.jacobian(R, W))],
                                 ["W", "x0", "u", "p", "t", "h"], ["j"])

    u0 = np.array([FMU_INPUTS[k][2] for k in FMU_INPUTS] + [SETPOINT_SINE[k][2] for k in SETPOINT_SINE])
    x0, z0 = equilibrium(model, params, model.input_vector())
    return ExportModel(functions=F, model=model, params=params, outputs=outs, x0=np.asarray(x0, float),
                       z0=np.asarray(z0, float), u0=u0, fluid=fluid,
                       info={"stages": s, "nw_irk": s * (nx + nz)})
