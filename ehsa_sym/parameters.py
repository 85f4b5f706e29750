"""The parameter registry: every number of the model, declared once.

Each :class:`Parameter` carries its value (SI), unit, description, source
(thesis section or data-file line of §4.2), the physical bounds used both for
input validation and by ``design/`` as optimisation bounds, and -- where we
differ from the printed thesis (an OCR copy, garbled in places) -- the printed
value and the reason for the change.

Equations live in the subsystem modules, values live here, solvers live in
``analysis/``.  The model takes all of these as CasADi symbols, so any of them
can be differentiated, swept or optimised without rebuilding expressions.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, asdict
from pathlib import Path
from typing import Iterable, Mapping

__all__ = ["Parameter", "ParameterSet", "REGISTRY", "DATA_FILE", "PER_PIPE", "PIPE_SUFFIX", "parameter_table",
           "pipe_deviation_name"]

DATA_FILE = "thesis §4.2 data file"


@dataclass(frozen=True)
class Parameter:
    """One model parameter.

    Attributes
    ----------
    name : str
        Code name (also the CasADi symbol name).
    value : float
        Default value in SI units.
    unit : str
        SI unit of ``value``.
    description : str
        What it is.
    source : str
        Where the value comes from.
    bounds : (float, float)
        Physically plausible range; input validation and design bounds.
    symbol : str
        Thesis symbol / data-file name.
    printed : float or None
        Printed thesis value when ours differs.
    reason : str
        Why ours differs (empty when it does not).
    group : str
        Subsystem.
    """

    name: str
    value: float
    unit: str
    description: str
    source: str
    bounds: tuple[float, float]
    symbol: str = ""
    printed: float | None = None
    reason: str = ""
    group: str = ""

    def __post_init__(self):
        lo, hi = self.bounds
        if not (lo <= self.value <= hi):
            raise AssertionError(f"registry default {self.name}={self.value} outside {self.bounds}")


def _p(group, name, value, unit, description, source, bounds, symbol="", printed=None, reason=""):
    return Parameter(name, float(value), unit, description, source, (float(bounds[0]), float(bounds[1])),
                     symbol, printed, reason, group)


_D = DATA_FILE
_REG: list[Parameter] = [
    # ---------------- operating condition -----------------------------------------------------
    _p("operating", "T", 293.15, "K", "fluid temperature", "§3.1.4 test conditions (20 °C)",
       (233.15, 408.15), "T"),
    _p("operating", "p_s", 17e6, "Pa", "supply pressure (absolute)", f"{_D}: Ps = Ps_min = 17 MPa",
       (0.5e6, 40e6), "Ps"),
    _p("operating", "p_r", 0.3e6, "Pa", "return pressure (absolute)", f"{_D}: Pr = Pr_min = 0.3 MPa",
       (0.02e6, 5e6), "Pr"),
    _p("operating", "air_fraction", 0.005, "-", "entrained air volume fraction at atmospheric pressure",
       "assumption: 0.5 % (typical of a bled aircraft circuit); §4.1 gives the mixture law, no value",
       (0.0, 0.1), "f"),
    _p("operating", "n_poly", 1.4, "-", "polytropic index of the entrained air",
       "adiabatic air (fast pressure cycles); assumption", (1.0, 1.4), "n"),
    _p("operating", "p_atm", 101325.0, "Pa", "atmospheric pressure (air fraction reference)", "ISA",
       (9e4, 1.1e5)),
    # ---------------- coil circuit §2.1 ---------------------------------------------------------
    _p("coil", "v_max", 10.0, "V", "controller output / coil voltage limit", f"{_D}: Vrif_max = 10",
       (1.0, 30.0), "Vrif_max"),
    _p("coil", "k_amp", 0.8, "-", "coil drive amplifier gain", f"{_D}: k_amp = 0.8", (0.1, 2.0), "k_amp"),
    _p("coil", "R_coil", 500.0, "Ohm", "rated coil resistance (two coils in parallel, per torque motor)",
       "calibrated to §3.1.1 (8 mA at 5 V: k_amp·5/R = 8 mA); the thesis contradicts itself: §3.1.2 (V_rif = "
       "V_rif,max/10 = 1 V gives x_f,max/10, with i_sv,max = 10 mA at x_f,max) and imax_sv = 10e-3 of the data file "
       "imply k_amp·10 V/R = 10 mA, R = 800 Ω; 500 Ω drives 16 mA at the 10 V PI limit (50 Hz, 0.5 mm sine: "
       "0.374 mm / 1.61 ms delay with 500 Ω, 0.324 mm / 2.13 ms with 800 Ω; thesis Fig. 61: 0.45 mm / 2 ms)", (50.0, 1e5), "Rc_sv", printed=5e4,
       reason="printed 5e4 Ω gives 0.08 mA at 5 V, a factor 100 below the 8 mA reported in §3.1.1"),
    _p("coil", "n_turns", 3020.0, "-", "coil turns", f"{_D}: n1_sv = n2_sv = 3020", (100.0, 2e4), "n1_sv"),
    _p("coil", "i_max", 10e-3, "A", "maximum (full-scale) coil current", f"{_D}: imax_sv = 10e-3; §3.1.2",
       (1e-3, 0.1), "imax_sv"),
    # ---------------- torque motor §2.1 -----------------------------------------------------------
    _p("torque_motor", "L_A", 54.5e-3, "m", "distance between left and right pole", f"{_D}: la_sv",
       (1e-3, 0.2), "la_sv"),
    _p("torque_motor", "l_pm", 25e-3, "m", "length of permanent magnet", f"{_D}: lp_sv", (1e-3, 0.1), "lp_sv"),
    _p("torque_motor", "A_pm", 660e-6, "m^2", "cross-section of permanent magnet", f"{_D}: Ap_sv",
       (1e-6, 1e-2), "Ap_sv"),
    _p("torque_motor", "mu_pm_rel", 1.1, "-", "relative permeability of the magnet", f"{_D}: mup_sv = 1.1·4π·1e-7",
       (1.0, 2.0), "mup_sv"),
    _p("torque_motor", "A_g", 5.7165e-4, "m^2", "air-gap cross-section",
       "calibrated: steady x_jp(10 mA) = 0.104 mm with Kf_sv and k_a by the simplified law of §2.1 (the model default)", (1e-6, 1e-2), "Ag_sv", printed=0.01,
       reason=("printed 0.01 m² makes the magnetic spring 2.6e6 N/m, 37× the armature stiffness: the "
               "armature would be statically unstable and the coil torque 64 N·m at 10 mA instead of the "
               "reported 8 N·m. A_g is the one datum that scales both coil torque and magnetic spring")),
    _p("torque_motor", "l_0", 2e-4, "m", "nominal air gap", f"{_D}: l0_sv (printed '10 sv')", (2e-5, 2e-3), "l0_sv"),
    _p("torque_motor", "V_p", 10.67e3, "A", "magnetomotive force of the permanent magnet", f"{_D}: Vp_sv",
       (1e2, 1e5), "Vp_sv"),
    _p("torque_motor", "B_0", 0.860, "T", "normalising flux density", f"{_D}: B0_sv", (0.05, 2.0), "B0_sv"),
    _p("torque_motor", "k_a", 4.2850, "-", "lever ratio x_jp/x_a = r_n/r_p (nozzle lever / pole arm L_A/2)",
       "calibrated: magnetic spring K_m/k_a = 0.5·K_f (net armature stiffness half the flexure's; see "
       "docs/model.md §armature) with 10 mA → 0.104 mm; gives the pivot-to-nozzle lever r_n = k_a·L_A/2 = 117 mm",
       (0.1, 20.0), "k_a", printed=None,
       reason=("not printed (the thesis defines k_a = x_jp/x_a without a value); with k_a = 1 the A_g "
               "calibration left the magnetic spring at 81 % of the flexure, a near-unstable armature whose "
               "bandwidth elasticity to the magnet was ≈ ±11")),
    # ---------------- jet-pipe armature §2.2 -------------------------------------------------------
    _p("armature", "J_a", 1.9575e-5, "N·m·s^2/m", "armature inertia per metre of nozzle travel (J_θ/r_n)",
       f"{_D}: Ja_sv [Nm/(m/s2)]", (1e-7, 1e-3), "Ja_sv"),
    _p("armature", "b_a", 0.56, "N·m·s/m", "armature damping per metre of nozzle travel (B_θ/r_n)",
       f"{_D}: bf_sv [Nm/(m/s)]", (1e-3, 100.0), "bf_sv"),
    _p("armature", "K_f", 7.073e4, "N·m/m", "flexure stiffness per metre of nozzle travel (K_θ/r_n)",
       f"{_D}: Kf_sv [Nm/m]", (1e3, 1e7), "Kf_sv"),
    _p("armature", "x_jp_max", 1.04e-4, "m", "jet-pipe stroke at full-scale current", f"{_D}: xf_sv_max",
       (1e-5, 1e-3), "xf_sv_max"),
    _p("armature", "k_jp_sat", 1.15, "-", "hard limit of the jet-pipe travel / x_jp_max", f"{_D}: xf_sv_max_sat",
       (1.0, 2.0), "xf_sv_max_sat"),
    _p("armature", "K_stop_jp", 7.073e5, "N·m/m", "stiffness of the smooth jet-pipe travel stop (torque per metre)",
       "chosen: 10·Kf_sv keeps the overtravel at 16 mA at ≈ 2 % of x_jp_max (2.2 µm), inside the thesis's 15 % "
       "saturation band (§2.2.1 uses an integrator reset and a saturation instead)", (1e4, 1e8)),
    _p("armature", "C_stop_jp", 3.7, "N·m·s/m", "contact damping of the jet-pipe travel stop (acts only on the stop)",
       "chosen: ζ = 0.5 of the armature on the stop, 2·0.5·sqrt(K_stop_jp·J_a); without it the armature rings "
       "at 32 kHz with ζ = 0.07 on the stop and IDAS needs ~20 µs steps (bench/results.md)", (0.0, 1e3)),
    _p("armature", "w_stop_jp", 2e-8, "m", "smoothing width of the jet-pipe stop contact (numerical)",
       "chosen: ≈ 1 % of the stop's overtravel (2.2 µm at 16 mA), so that the stop force is K_stop_jp times the "
       "penetration; the earlier 1 µm (1 % of the stroke, half the overtravel) set the answer: halving / doubling "
       "it moved the rod of the 50 Hz sine by 1.3 / 4.1 µm, at 2e-8 m by ≤ 4 nm (tests/integration/test_widths.py)",
       (1e-9, 1e-5)),
    # ---------------- supply line, solenoid valve, nozzle §2.3 ---------------------------------------------
    _p("supply", "A_va", 2e-6, "m^2", "solenoid valve full passage area", f"{_D}: A_va_max", (1e-8, 1e-4), "A_va_max"),
    _p("supply", "Cd_va", 0.7, "-", "solenoid valve discharge coefficient", "assumption (= Cd_orifice of §4.2)",
       (0.3, 1.0)),
    _p("supply", "tau_va", 35e-3, "s", "solenoid energisation delay (first-order)", f"{_D}: tau_va",
       (1e-4, 1.0), "tau_va"),
    _p("supply", "L_pipe", (45 + 136 + math.pi * 20 + 163) / 5000, "m", "supply pipe equivalent length",
       f"{_D}: Lt_pipe = (45+136+π·20+163)/(5·1000)", (1e-3, 2.0), "Lt_pipe"),
    _p("supply", "D_pipe", 6e-3 / 5, "m", "supply pipe diameter", f"{_D}: Dt_pipe = 6e-3/5", (2e-4, 2e-2), "Dt_pipe"),
    _p("supply", "eps_pipe", 0.1e-6, "m", "pipe wall roughness", f"{_D}: eps_pipe 'Roughness Ra: 0.1' read as 0.1 µm",
       (0.0, 1e-4), "eps_pipe"),
    _p("supply", "K_bend", 0.072, "-", "local loss coefficient of the 180° bend (R0/D = 16.7)",
       "Idelchik, Handbook of Hydraulic Resistance, smooth bends: ζ = A1·B1 with A1 = 1.4 (δ = 180°), "
       "B1 = 0.21/sqrt(R0/D); data-file delta_idr = π, r0_idr = 0.02", (0.0, 5.0)),
    _p("supply", "Re_lam", 2000.0, "-", "upper Reynolds number of laminar pipe flow", "§2.3 (Re < 2000 laminar)",
       (1000.0, 3000.0)),
    _p("supply", "Re_turb", 4000.0, "-", "lower Reynolds number of Colebrook turbulent flow",
       "common blend limit (e.g. Modelica.Fluid wall friction)", (3000.0, 1e4)),
    _p("supply", "d_jet", 2e-4 * 1.25, "m", "projector jet nozzle diameter", f"{_D}: d_jet = 2e-4·Gd_jet",
       (5e-5, 1e-3), "d_jet"),
    _p("supply", "Cd_jet", 0.775, "-", "jet nozzle discharge coefficient (momentum receiver model)",
       "calibrated: null flow 0.45 l/min per jet pipe at 17 MPa, 20 °C (requirements table of §2)", (0.3, 1.0), "Cdj",
       printed=0.91,
       reason=("with the nozzle discharging into the casing at return pressure (momentum model) the printed 0.91 "
               "passes 0.53 l/min, 18 % above the 0.45 l/min requirement; 0.775 = C_c·C_v with C_c = 0.80, "
               "usual for a short sharp-edged nozzle (Idelchik, Handbook of Hydraulic Resistance, ch. 4)")),
    _p("supply", "Cv_jet", 0.97, "-", "jet nozzle velocity coefficient (v_j = C_v·sqrt(2Δp/ρ))",
       "typical of convergent nozzles, 0.95–0.99 (Idelchik, Handbook of Hydraulic Resistance, ch. 4; "
       "Merritt, Hydraulic Control Systems, 1967, §3.3)", (0.5, 1.0)),
    _p("supply", "C_eff", 0.91, "-", "efflux coefficient of the nozzle 'orifice loss' (bridge receiver model)",
       f"{_D}: C_eff = Cdj = 0.91", (0.3, 1.0), "C_eff"),
    _p("supply", "Re_cr", 12.0, "-", "critical Reynolds number of the orifice laminar core",
       "usual value for sharp-edged orifices (the default of Simscape's hydraulic orifices)", (1.0, 1000.0)),
    # ---------------- receivers §2.3 -----------------------------------------------------------
    _p("receiver", "d_r", 0.279e-3, "m", "receiver hole diameter", f"{_D}: d_r", (5e-5, 1e-3), "d_r"),
    _p("receiver", "k_rr", 1.93, "-", "receiver flow radius / hole radius",
       "calibrated to the ramp lag (0.8 ms, Fig. 58) and the 50 Hz sine delay (2 ms, Fig. 61) with the bridge "
       "receiver model, the only one whose flows it sets; the default momentum model uses the jet radius "
       "(Cd_jet, Cv_jet, S_jet, NSD) and the geometric mouth d_r/2 instead, and k_rr enters there only the "
       "passage-area outputs (a_dx, a_sx), Fig. 51's check and the equilibrium's first guess", (0.5, 3.0),
       "r_r", printed=1.5,
       reason=("with the printed 1.5 the flow gain is high and the flow limit late: ramp lag 0.37 ms and "
               "sine delay 0.8 ms against the reported 0.8 ms and 2 ms; 1.93 gives 0.61 ms and 2.44 ms, "
               "balancing the two figures, which pull the flow limit in opposite directions "
               "(the receiver flow radius is itself an empirical factor of the data file)")),
    _p("receiver", "k_rjp", 1.3069 * 1.5, "-", "jet flow radius / nozzle radius (bridge receiver model; the momentum model's jet radius is jet_radius())",
       f"{_D}: r_jp = d_jet/2·1.3069·1.5",
       (0.5, 4.0)),
    _p("receiver", "e_jp", 1e-7, "m", "distance between the two receiver holes (bridge)", f"{_D}: e_jp = 0.0001e-3",
       (0.0, 1e-4), "e_jp"),
    _p("receiver", "Cd_r", 0.7, "-", "receiver discharge coefficient", f"{_D}: Cd_orifice = C_dr = 0.7", (0.3, 1.0), "C_dr"),
    _p("receiver", "NSD", (0.1524e-3 + 0.2032e-3) / 2, "m", "jet-to-receiver clearance (momentum model)",
       f"{_D}: x_jet = (NSD_max + NSD_min)/2", (1e-5, 2e-3), "x_jet"),
    _p("receiver", "S_jet", 0.1, "-", "growth rate dr_j/dx of the jet's momentum-equivalent radius over the clearance",
       "far-field spreading rate of a round turbulent jet, 0.094–0.102 (Pope, Turbulent Flows, 2000, §5.1); an "
       "upper estimate at NSD/d_jet = 0.7, inside the potential core, where the jet spreads less", (0.0, 0.5)),
    _p("receiver", "eta_rec", 0.85, "-", "receiver pressure recovery efficiency (share of the captured stagnation pressure)",
       "assumption: entry and diffusion losses of a receiver cost 10–20 % of the captured total pressure; no "
       "published value for this valve (docs/model.md states the blocked-load figure it implies)", (0.05, 1.0)),
    _p("receiver", "Cd_rs", 0.7, "-", "discharge coefficient of the receiver-to-return spill (A_dx,R, A_sx,R)",
       f"{_D}: Cd_orifice = C_dr = 0.7 (one coefficient for every receiver passage)", (0.05, 1.0), "C_dr"),
    _p("receiver", "x_null", 0.0, "m", "null offset: nozzle axis minus the receivers' midplane at zero current "
       "(adds to the jet-pipe deflection seen by the receivers)",
       "assumption: an ideal assembly (0); the thesis gives no null tolerance -- the Monte Carlo tolerance file "
       "scatters it (analysis/data/tolerances_default.toml)", (-5e-5, 5e-5)),
    # ---------------- actuator §2.4 -------------------------------------------------------------
    _p("actuator", "D_piston", 0.011, "m", "piston (bore) diameter", f"{_D}: D_la", (5e-3, 0.05), "D_la"),
    _p("actuator", "d_rod", 0.0045, "m", "rod diameter (both sides: double rod, equal areas)", f"{_D}: d_la",
       (1e-3, 0.04), "d_la"),
    _p("actuator", "L_la", 3.35e-3, "m", "half stroke", f"{_D}: L_la", (5e-4, 0.05), "L_la"),
    _p("actuator", "k_LeM", 1.05, "-", "end-stop position / half stroke", f"{_D}: LeM = L_la + 0.05·L_la; Fig. 41",
       (1.0, 1.5), "LeM"),
    _p("actuator", "k_V0", 1.01, "-", "swept part of the centred chamber volume / (A·L_la)", f"{_D}: VeMs = AeMs·L_la·1.01",
       (1.0, 3.0), "VeMs"),
    _p("actuator", "V_dead", 8e-8, "m^3", "dead volume per chamber (ports, passages, receiver line)",
       "added: with VeMs alone the chamber volume turns negative at the end stop (1.01·L_la < 1.05·L_la)",
       (0.0, 1e-5), printed=0.0,
       reason="printed VeMs = A·L_la·1.01 is smaller than A·LeM: a chamber at the stop would have negative volume"),
    _p("actuator", "k_V_floor", 0.02, "-", "smooth lower floor of a chamber volume / V₀ (numerical guard)",
       "chosen: never reached in operation (the end stops keep V ≥ 10 % of V₀)", (1e-4, 0.2)),
    _p("actuator", "L_rod", 0.1, "m", "rod length", f"{_D}: L_rod", (1e-2, 1.0), "L_rod"),
    _p("actuator", "d_rod_bore", 0.0, "m", "rod inner (hollow) diameter", f"{_D}: d_lai", (0.0, 0.03), "d_lai",
       printed=0.005, reason="printed 5 mm exceeds the 4.5 mm rod: negative rod area and mass; solid rod taken"),
    _p("actuator", "rho_steel", 7850.0, "kg/m^3", "rod material density", f"{_D}: 7850", (2000.0, 9000.0)),
    _p("actuator", "m_attached", 0.5, "kg", "attached load carried rigidly by the rod when the load dynamics are off",
       f"{_D}: Mrod = 7850·A_rod·L_rod + 0.5 'considering the attached loads' -- the same 0.5 kg as m_ld, so it is "
       "counted once: on the lever as m_load when include_load, else rigidly here", (0.0, 20.0)),
    _p("actuator", "K_es", 5e8, "N/m", "end-stop stiffness", "steel-on-steel stop of a small cylinder: 1e8–1e9 N/m "
       "(Hertzian contact of the piston shoulder on the head)", (1e4, 1e10), "K_endstop", printed=3e6,
       reason="printed 3e6 N/m lets the rod sink 0.4 mm into the stop under the 1.3 kN stall force"),
    _p("actuator", "C_es", 2000.0, "N·s/m", "end-stop contact damping", "chosen: ζ = C/(2·sqrt(K_es·m)) = 0.4 on the "
       "12.5 g rod (the load rides on its soft lever); the force is clipped so the stop never pulls", (0.0, 1e6),
       "C_endstop", printed=1e2, reason="printed 1e2 N·s/m with the steel stop would give ζ = 0.02 (rings at contact)"),
    _p("actuator", "w_es", 1e-8, "m", "smoothing width of the end-stop contact",
       "chosen: 0.5 % of the penetration under the stall force (K_es·w_es·ln2 = 3.5 N at first touch)",
       (1e-10, 1e-4)),
    _p("actuator", "w_es_force", 0.1, "N", "smoothing width of the no-pull clip of the end-stop force", "chosen",
       (1e-4, 100.0)),
    _p("actuator", "K_spring", 1e4, "N/m", "stiffness of each centring spring (left = right)", f"{_D}: Kc_laS ('le4')",
       (1e2, 1e6), "Kc_laS"),
    _p("actuator", "F_spring0", 100.0, "N", "preload of each centring spring",
       f"{_D}: Fc0_la; the data file's precompression delta0_la = 1 mm contradicts it (K·1 mm = 10 N): we keep "
       "the force and take the precompression F_spring0/K_spring = 10 mm for the opposed arrangement", (0.0, 2000.0),
       "Fc0_la"),
    _p("actuator", "w_spring", 1e-6, "m", "smoothing width of the one-sided contact of opposed springs", "chosen",
       (1e-9, 1e-4)),
    _p("actuator", "c_cage", 2e-5, "m", "axial clearance of the spring collar in its cage, each side of centre",
       "assumption: a caged pair needs a small clearance so both seats rest on their housing shoulders at centre; "
       "inside it no spring acts, so SCAS-off recentring is exact to within ±c_cage", (0.0, 1e-3)),
    _p("actuator", "K_cage", 1e8, "N/m", "contact stiffness of a spring seat lifting off its shoulder (steel seat)",
       "as the steel end stops (1e8–1e9 N/m); the preload builds up over F_spring0/K_cage = 1 µm", (1e5, 1e10)),
    _p("actuator", "w_cage", 1e-8, "m", "smoothing width of the collar–seat contact (numerical)",
       "chosen: 1 % of the seat's preload deflection F_spring0/K_cage", (1e-11, 1e-5)),
    _p("actuator", "K_leak", 7.9e-14, "m^3/(s·Pa^0.5)", "internal (cross-piston) leakage coefficient",
       f"{_D}: Kli1_SC", (0.0, 1e-10), "Kli1_SC"),
    _p("actuator", "p_leak_cr", 1e4, "Pa", "laminar core of the leakage square-root law", "chosen", (1.0, 1e6)),
    # friction (Data seal SCAS is missing from the thesis): Parker O-ring handbook method
    _p("friction", "f_c_seal", 263.0, "N/m", "seal compression friction per unit seal circumference (F_c = f_c·L_p)",
       "Parker O-Ring Handbook ORD 5700 §5.11 (≈1.5 lbf/in, 70 Shore, 15 % squeeze); 'Data seal SCAS' missing",
       (0.0, 5000.0)),
    _p("friction", "c_h_seal", 0.016, "-", "seal hydraulic friction per unit projected area and pressure (F_H = f_h·A_p)",
       "Parker O-Ring Handbook ORD 5700 §5.11 (f_h ≈ 40 psi at 2500 psi)", (0.0, 0.2)),
    _p("friction", "w_seal", 1.8e-3, "m", "radial projected width of each seal", "AS568-0xx cross-section 1.78 mm",
       (1e-4, 5e-3)),
    _p("friction", "w_seal_dp", 1e4, "Pa", "smoothing width of |P₁ − P₂| and max(P − p_atm, 0) in F_H",
       "chosen: 0.1 % of the working pressures", (1.0, 1e6)),
    _p("friction", "a_stribeck", 0.2, "-", "break-out excess over running friction", f"{_D}: kstdi = 0.2; §2.4 (a)",
       (0.0, 3.0), "kstdi"),
    _p("friction", "v_stribeck", 0.02, "m/s", "Stribeck velocity (friction decay), 1/b of §2.4",
       "assumption (hydraulic seals: 5–50 mm/s)", (1e-4, 1.0)),
    _p("friction", "v_coulomb", 2e-3, "m/s", "smoothing width of the Coulomb friction tanh (friction_law='tanh' only)",
       "chosen: F_C/v_coulomb acts as a damper in the small-signal model (see docs/model.md)", (1e-5, 0.1)),
    _p("friction", "sigma0", 1e6, "N/m", "LuGre bristle (pre-sliding) stiffness",
       "Canudas de Wit et al., IEEE TAC 40(3) 1995 (form); scaled to a pre-sliding displacement F_s/σ₀ ≈ 20 µm, "
       "the order reported for elastomer hydraulic seals (assumption within 5–50 µm)", (1e3, 1e9)),
    _p("friction", "sigma1", 700.0, "N·s/m", "LuGre micro-damping at rest",
       "chosen by the rule of Canudas de Wit et al. 1995, σ₁ = sqrt(σ₀·m), with m = 0.5 kg, the data file's rod mass "
       "with its attached load; on the 12.5 g rod alone (the load rides on its lever) it overdamps the bristle "
       "mode (ζ ≈ 3). The rest bandwidth's elasticity to it is −0.04", (0.0, 1e5)),
    _p("friction", "v_sigma1", 2e-3, "m/s", "velocity taper of the micro-damping σ₁·exp(−(v/v_d)²)",
       "Olsson et al., Eur. J. Control 4(3) 1998 (taper keeps the model dissipative); chosen 10 % of v_stribeck",
       (1e-5, 1.0)),
    _p("friction", "w_lugre", 1e-6, "m/s", "smoothing width of |v| in the bristle equation (numerical)",
       "chosen: 0.05 % of v_stribeck; enters no linearisation at rest (∂(|v|z)/∂v = 0 at z = 0)", (1e-9, 1e-3)),
    _p("friction", "b_visc", 1e-4, "N·s/m", "viscous friction coefficient γ", f"{_D}: Gamma = 1e-4", (0.0, 1e4), "Gamma"),
    # ---------------- external load §2.4.1 ---------------------------------------------------------
    _p("load", "m_load", 0.5, "kg", "translating mass of the external load", f"{_D}: m_ld", (1e-3, 50.0), "m_ld"),
    _p("load", "k_load", 1e3, "N/m", "lever stiffness between rod and load", f"{_D}: k_ld (= krod)", (1.0, 1e8), "k_ld"),
    _p("load", "c_load", 4.5, "N·s/m", "load damping (ζ = 0.1 of the 7 Hz load mode)",
       "estimate: structural damping of a lever linkage, ζ ≈ 0.1: c = 2ζ·sqrt(k_load·m_load)", (0.0, 1e5), "c_ld",
       printed=1e-5,
       reason=("printed 1e-5 N·s/m gives the load mode ζ = 2e-7: it rings for minutes, puts a 12.7 dB spike in "
               "the closed loop at 7.1 Hz and a third gain crossover with a 13° phase margin in the open loop, "
               "none of which the thesis's Bode diagrams show; a real linkage has structural damping")),
    # ---------------- cylinder compliance Fig. 40 (option) ------------------------------------------------------
    _p("cylinder", "m_cyl", 7850 * math.pi / 4 * 0.011 ** 2 * 0.007 + 0.22, "kg", "cylinder mass with attachments",
       f"{_D}: MAct = 7850·(π·D_la²/4)·L_bp + 0.22", (1e-3, 20.0), "MAct"),
    _p("cylinder", "K_cyl", 5e7, "N/m", "cylinder mounting stiffness", "not printed; assumption (stiff mount)", (1e4, 1e10)),
    _p("cylinder", "C_cyl", 2e3, "N·s/m", "cylinder mounting damping", "not printed; assumption", (0.0, 1e6)),
    # ---------------- LVDT §2.5 ----------------------------------------------------------------
    _p("lvdt", "f_lvdt", 500.0, "Hz", "LVDT demodulation filter natural frequency", f"{_D}: f_fb", (10.0, 1e5), "f_fb"),
    _p("lvdt", "zeta_lvdt", 0.5, "-", "LVDT filter damping", f"{_D}: z_fb", (0.05, 2.0), "z_fb"),
    _p("lvdt", "v_fb_max", 10.0, "V", "LVDT output at the half stroke (gain = v_fb_max/L_la)", f"{_D}: Vfb_max",
       (0.1, 30.0), "Vfb_max"),
    # ---------------- PI controller §2.6 -------------------------------------------------------------
    _p("controller", "K_p", 32.474, "V/V", "proportional gain", f"{_D}: Ka", (0.0, 1e3), "Ka"),
    _p("controller", "K_i", 1.27, "1/s", "integral gain (u = K_p·e + K_i·∫e)", f"{_D}: Ki", (0.0, 1e6), "Ki"),
    _p("controller", "T_aw", 1e-3, "s", "relaxation time of the smooth clamp that keeps the PI integral inside ±v_max",
       "chosen", (1e-6, 10.0)),
    _p("controller", "w_sat", 0.05, "V", "corner width of the smooth ±v_max output clip", "chosen", (1e-4, 1.0)),
    _p("controller", "w_err_aw", 1e-3, "V", "error width of the conditional-integration switch", "chosen",
       (1e-6, 1.0)),
]

# ---------------- per-pipe parameters ------------------------------------------------------------------
# The two jet-pipe stages of one actuator are built separately, so each has its own coil, torque motor,
# armature, supply line, nozzle and receivers.  Jet pipe 1 reads the shared entry ``X``; jet pipe 2 reads
# ``X + X_dev2``, its deviation from the shared value (default 0: both pipes equal, the thesis's model).
# Entries are appended, so the parameter vector of the model only grows at its end; a deviation of 0 is
# exact (X + 0.0 == X), so identical pipes give bit-identical results.  Pipes 3… (n_jet_pipes > 2) read
# the shared values.
PER_PIPE: tuple[str, ...] = (
    "R_coil", "n_turns",                                      # coil
    "A_g", "l_0", "V_p",                                      # torque motor
    "J_a", "b_a", "K_f",                                      # armature
    "D_pipe", "d_jet", "Cd_jet", "Cv_jet", "C_eff",           # supply line and nozzle
    "d_r", "k_rr", "k_rjp", "Cd_r", "Cd_rs", "NSD", "S_jet", "eta_rec", "x_null",   # receivers
)
PIPE_SUFFIX = "_dev2"


def pipe_deviation_name(name: str) -> str:
    """Registry name of jet pipe 2's deviation from the shared parameter ``name``."""
    if name not in PER_PIPE:
        raise ValueError(f"parameter '{name}' is not a per-pipe parameter; per-pipe: {', '.join(PER_PIPE)}")
    return name + PIPE_SUFFIX


def _deviation_entry(base: Parameter) -> Parameter:
    lo, hi = base.bounds
    return Parameter(base.name + PIPE_SUFFIX, 0.0, base.unit,
                     f"jet pipe 2's deviation from {base.name} ({base.description}); pipe 2 has "
                     f"{base.name} + {base.name}{PIPE_SUFFIX}",
                     f"per-pipe mismatch; default 0 (pipe 2 = the shared {base.name})", (lo - hi, hi - lo),
                     "", None, "", base.group)


_BY_NAME = {p.name: p for p in _REG}
_REG += [_deviation_entry(_BY_NAME[n]) for n in PER_PIPE]

REGISTRY: dict[str, Parameter] = {p.name: p for p in _REG}


def _unit(p: Parameter) -> str:
    """The unit as printed after a number ('' for a dimensionless parameter, registered as '-')."""
    return "" if p.unit in ("-", "") else f" {p.unit}"


def _fmt_range(p: Parameter) -> str:
    return f"[{p.bounds[0]:g}, {p.bounds[1]:g}]{_unit(p)}"


class ParameterSet(Mapping[str, float]):
    """An immutable, validated set of parameter values (SI), keyed by registry name.

    Examples
    --------
    >>> ps = ParameterSet().with_values(T=253.15, p_s=20e6)
    >>> ps["T"]
    253.15
    """

    def __init__(self, values: Mapping[str, float] | None = None):
        vals = {k: p.value for k, p in REGISTRY.items()}
        if values:
            for k, v in values.items():
                vals[k] = self._check(k, v)
        self._values = vals
        self._cross_check()

    @staticmethod
    def _check(name: str, value) -> float:
        if name not in REGISTRY:
            raise ValueError(f"parameter '{name}' is unknown; see `ehsa params` for the valid names")
        p = REGISTRY[name]
        if isinstance(value, (bool, str)):     # JSON true/false or a quoted number: not a value of a quantity
            raise ValueError(f"parameter '{name}' = {value!r} is not a number; valid range {_fmt_range(p)}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter '{name}' = {value!r} is not a number; valid range {_fmt_range(p)}") from None
        if not math.isfinite(v) or not (p.bounds[0] <= v <= p.bounds[1]):
            raise ValueError(f"parameter '{name}' = {v:g}{_unit(p)} is outside the valid range {_fmt_range(p)}")
        return v

    def _cross_check(self):
        v = self._values
        if v["p_s"] <= v["p_r"]:
            raise ValueError(f"parameter 'p_s' = {v['p_s']:g} Pa must exceed the return pressure "
                             f"p_r = {v['p_r']:g} Pa; valid range ({v['p_r']:g}, {REGISTRY['p_s'].bounds[1]:g}] Pa")
        if v["d_rod"] >= v["D_piston"]:
            raise ValueError(f"parameter 'D_piston' = {v['D_piston']:g} m must exceed the rod diameter "
                             f"d_rod = {v['d_rod']:g} m; valid range ({v['d_rod']:g}, {REGISTRY['D_piston'].bounds[1]:g}] m")
        if v["d_rod_bore"] >= v["d_rod"]:
            raise ValueError(f"parameter 'd_rod_bore' = {v['d_rod_bore']:g} m must be smaller than the rod "
                             f"diameter d_rod = {v['d_rod']:g} m; valid range [0, {v['d_rod']:g}) m")
        if v["Re_turb"] <= v["Re_lam"]:
            raise ValueError(f"parameter 'Re_turb' = {v['Re_turb']:g} must exceed Re_lam = {v['Re_lam']:g}; "
                             f"valid range ({v['Re_lam']:g}, {REGISTRY['Re_turb'].bounds[1]:g}]")
        if v["Cd_jet"] > v["Cv_jet"]:
            raise ValueError(f"parameter 'Cd_jet' = {v['Cd_jet']:g} must not exceed the velocity coefficient "
                             f"Cv_jet = {v['Cv_jet']:g} (C_d = C_c·C_v with C_c ≤ 1); valid range "
                             f"[{REGISTRY['Cd_jet'].bounds[0]:g}, {v['Cv_jet']:g}]")
        if v["p_s"] <= v["p_atm"]:
            raise ValueError(f"parameter 'p_s' = {v['p_s']:g} Pa must exceed atmospheric pressure")
        for n in PER_PIPE:
            dev = v[n + PIPE_SUFFIX]
            if dev == 0.0:
                continue
            lo, hi = REGISTRY[n].bounds
            v2 = v[n] + dev
            if not (lo <= v2 <= hi):
                raise ValueError(f"parameter '{n}{PIPE_SUFFIX}' = {dev:g} {REGISTRY[n].unit} puts jet pipe 2's {n} at "
                                 f"{v2:g}, outside the valid range {_fmt_range(REGISTRY[n])}; valid range "
                                 f"[{lo - v[n]:g}, {hi - v[n]:g}] {REGISTRY[n].unit}")
        if self.pipe("Cd_jet", 2) > self.pipe("Cv_jet", 2):
            # name both deviations: either one (or the common Cd_jet / Cv_jet) can be the one the user set
            raise ValueError(f"parameters 'Cd_jet{PIPE_SUFFIX}' = {v['Cd_jet' + PIPE_SUFFIX]:g} and "
                             f"'Cv_jet{PIPE_SUFFIX}' = {v['Cv_jet' + PIPE_SUFFIX]:g} make jet pipe 2's "
                             f"Cd_jet = {self.pipe('Cd_jet', 2):g} exceed its Cv_jet = {self.pipe('Cv_jet', 2):g} "
                             f"(C_d = C_c·C_v with C_c ≤ 1); valid: Cv_jet{PIPE_SUFFIX} ≥ "
                             f"{self.pipe('Cd_jet', 2) - v['Cv_jet']:g}")

    # Mapping protocol
    def __getitem__(self, k):
        return self._values[k]

    def __iter__(self):
        return iter(self._values)

    def __len__(self):
        return len(self._values)

    def __repr__(self):
        changed = {k: v for k, v in self._values.items() if v != REGISTRY[k].value}
        return f"ParameterSet({changed})"

    def with_values(self, **kw) -> "ParameterSet":
        """A copy with some values replaced (validated)."""
        d = dict(self._values)
        d.update(kw)
        return ParameterSet(d)

    def pipe(self, name: str, k: int) -> float:
        """Value of a per-pipe parameter for jet pipe ``k`` (1, 2, …; pipes other than 2 read the shared value)."""
        if name not in PER_PIPE:
            return self._values[name]
        return self._values[name] + (self._values[name + PIPE_SUFFIX] if k == 2 else 0.0)

    def with_pipe_values(self, k: int, **kw) -> "ParameterSet":
        """A copy with jet pipe ``k``'s values of per-pipe parameters set (the other pipe keeps its values).

        Pipe 1 reads the shared entry: setting it keeps pipe 2's absolute value by adjusting its deviation.
        """
        d = dict(self._values)
        for n, val in kw.items():
            if n not in PER_PIPE:
                raise ValueError(f"parameter '{n}' is not a per-pipe parameter; per-pipe: {', '.join(PER_PIPE)}")
            val = float(val)
            if k == 2:
                d[n + PIPE_SUFFIX] = val - d[n]
            elif k == 1:
                v2 = d[n] + d[n + PIPE_SUFFIX]
                d[n] = val
                d[n + PIPE_SUFFIX] = v2 - val
            else:
                raise ValueError(f"jet pipe {k!r} has no own parameters; valid pipes: 1, 2")
        return ParameterSet(d)

    def vector(self, names: Iterable[str]) -> list[float]:
        return [self._values[n] for n in names]

    def to_dict(self) -> dict[str, float]:
        return dict(self._values)

    @classmethod
    def from_file(cls, path: str | Path) -> "ParameterSet":
        """Load overrides from a JSON file ``{"name": value, ...}`` (SI units)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"parameter file '{path}' does not exist") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"parameter file '{path}' is not valid JSON: {exc.msg} (line {exc.lineno})") from None
        except UnicodeDecodeError:
            raise ValueError(f"parameter file '{path}' cannot be decoded as UTF-8 text") from None
        except OSError as exc:
            raise ValueError(f"parameter file '{path}' cannot be read: {exc.strerror or exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"parameter file '{path}' must hold one JSON object of name: value")
        return cls(data)


def parameter_table() -> list[dict]:
    """The registry as a list of plain dicts (for `ehsa params` and docs/parameters.md)."""
    out = []
    for p in _REG:
        d = asdict(p)
        d["bounds"] = list(p.bounds)
        out.append(d)
    return out
