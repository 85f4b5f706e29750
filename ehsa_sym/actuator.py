"""SCAS actuator with centring springs, seal friction, end stops and external load (thesis §2.4).

Chamber continuity (§2.4), with V₁ = V₀ + A·x, V₂ = V₀ − A·x and the effective
bulk modulus β_e(p, T) of the fluid module (entrained air makes β_e collapse
at low pressure, which keeps pressures physical during cavitation)::

    dP₁/dt = β_e(P₁)/V₁·(Q₁ − Q_l − A·ẋ)
    dP₂/dt = β_e(P₂)/V₂·(Q₂ + Q_l + A·ẋ)

(Q₂ here is the net flow *into* chamber 2; the thesis writes −Q₂ for the
flow out of it.)  The chamber volume is floored smoothly at 2 % of V₀ so that
no trial state of the integrator can divide by a non-positive volume.

Rod (§2.4, Fig. 35, cylinder rigidly mounted as in the thesis's dimensioning)::

    m·ẍ = (P₁ − P₂)·A − F_spring − F_friction − F_endstop − F_load + F_ext

with m the rod's own steel when the load dynamics are on (the data file's 0.5 kg is the load, carried
on its lever; see :func:`moving_mass`) and F_ext the external force input (§2.4.1).

Centring springs (§2.4, F_m = F_m,0 + K·x with a preload F_m,0): caged by default — each spring held at
its preload in a cage, the rod's collar between the two seats with a small clearance — so the preload
gives a break-out force at centre and SCAS-off recentring is exact to the clearance; ``"opposed"``
springs push against each other with one-sided contact (see :func:`spring_force`).  The printed
"preload that cancels each other out in the balance" is the opposed reading; its data give a
contradiction (delta0_la = 1 mm against F_spring0/K_spring = 10 mm), recorded in the registry.

Friction (§2.4): by default a LuGre law (Canudas de Wit, Olsson, Åström & Lischinsky, IEEE TAC 40(3),
1995) with a bristle (pre-sliding) state z::

    ż = v − σ₀·|v|·z/g(v),   F = σ₀·z + σ₁(v)·ż + σ₂·v,
    g(v) = F_st·(1 + a·e^{−(v/v_s)²}),   σ₁(v) = σ₁·e^{−(v/v_d)²} (Olsson et al., Eur. J. Control 1998)

so the running level is F_st = F_c + F_H (Parker's compression and hydraulic terms, the seal data file of
the thesis being missing), the break-away level (1 + a)·F_st, steady sliding gives the Stribeck curve of
§2.4, and at rest the rod sees the spring σ₀ and the damper σ₁ + σ₂ — physical values, not a smoothing
width.  The printed Stribeck law F_st(1 + a·e^{−b|v|}) + γ|v| is not odd in v (friction must oppose
motion); we take its magnitude with the sign of v and a Gaussian decay.  The static law
F = g(v)·tanh(v/v_c) + γ·v is kept as ``friction_law="tanh"``; its width v_coulomb acts as a damper
g/v_c at rest.  F_H is pressure dependent, F_H = c_h·(A_p,piston·|P₁ − P₂| + A_p,rod·(P₁ + P₂)), so
friction falls when the SCAS is switched off and the chambers depressurise.

End stops (Fig. 41): one-sided steel spring–dampers beyond LeM = k_LeM·L_la with a softplus contact of
width w_es; the damper acts only in contact, and the force is clipped at zero so a stop never pulls.

External load (§2.4.1, Fig. 36): a mass m_load coupled to the rod through the
lever stiffness k_load and damping c_load.

Cylinder compliance (Fig. 40, off by default as in the thesis): the cylinder
body of mass m_cyl on a mount K_cyl, C_cyl; the pressure force acts between
rod and cylinder.
"""
from __future__ import annotations

import math

import casadi as ca

from .smooth import smooth_abs, smooth_max, softplus


def piston_area(P):
    """Effective area A = π/4·(D² − d²) [m²] (AeMs = ArMs: double rod)."""
    return math.pi / 4 * (P["D_piston"] ** 2 - P["d_rod"] ** 2)


def centred_volume(P):
    """Chamber volume at x = 0 [m³]: k_V0·A·L_la + V_dead."""
    return P["k_V0"] * piston_area(P) * P["L_la"] + P["V_dead"]


def end_stop_position(P):
    """LeM = k_LeM·L_la [m]."""
    return P["k_LeM"] * P["L_la"]


def moving_mass(P, include_load=False):
    """Moving mass of the rod [kg]: ρ_steel·π/4·(d² − d_i²)·L_rod, plus m_attached when the load is rigid.

    The data file's 0.5 kg "attached loads" on the rod and its 0.5 kg external-load mass m_ld are one
    and the same load: with the load dynamics on (``include_load``) it rides on the lever as m_load and
    the rod carries only its own steel; with them off it is carried rigidly (m_attached).
    """
    rod = P["rho_steel"] * math.pi / 4 * (P["d_rod"] ** 2 - P["d_rod_bore"] ** 2) * P["L_rod"]
    return rod if include_load else rod + P["m_attached"]


def chamber_volumes(P, x_rel):
    """(V₁, V₂) [m³], each floored smoothly at k_V_floor·V₀ (corner width half of that)."""
    v0 = centred_volume(P)
    a = piston_area(P)
    vmin = P["k_V_floor"] * v0
    w = 0.5 * P["k_V_floor"] * v0
    return (smooth_max(v0 + a * x_rel, vmin, w), smooth_max(v0 - a * x_rel, vmin, w))


def chamber_pressure_rates(P, beta1, beta2, v1, v2, q1, q2, q_leak, vel_rel):
    """(dP₁/dt, dP₂/dt) [Pa/s] from continuity (§2.4)."""
    a = piston_area(P)
    return beta1 / v1 * (q1 - q_leak - a * vel_rel), beta2 / v2 * (q2 + q_leak + a * vel_rel)


def leakage_flow(P, p1, p2):
    """Internal leakage Q_l = K_leak·(P₁ − P₂)/((P₁ − P₂)² + p_cr²)^¼ [m³/s] (data file: Kli_SC)."""
    dp = p1 - p2
    return P["K_leak"] * dp / (dp * dp + P["p_leak_cr"] ** 2) ** 0.25


def seal_friction_level(P, p1, p2):
    """Running friction level F_st = F_c + F_H [N] (Parker O-ring handbook method, §2.4)."""
    circumference = math.pi * (P["D_piston"] + 2 * P["d_rod"])      # piston seal + two rod seals
    f_c = P["f_c_seal"] * circumference
    a_piston = math.pi * P["D_piston"] * P["w_seal"]
    a_rod = math.pi * P["d_rod"] * P["w_seal"]
    p_amb = P["p_atm"]
    w = P["w_seal_dp"]
    dp_abs = smooth_abs(p1 - p2, w)
    f_h = P["c_h_seal"] * (a_piston * dp_abs
                           + a_rod * (smooth_max(p1 - p_amb, 0, w) + smooth_max(p2 - p_amb, 0, w)))
    return f_c + f_h


FRICTION_LAWS = ("lugre", "tanh", "viscous")


def stribeck_level(P, f_st, vel_rel):
    """g(v) = F_st·(1 + a·e^{−(v/v_s)²}) [N]: running level F_st, break-away level (1 + a)·F_st (§2.4)."""
    return f_st * (1 + P["a_stribeck"] * ca.exp(-(vel_rel / P["v_stribeck"]) ** 2))


def lugre_bristle_rate(P, g, z, vel_rel):
    """ż [m/s] of the LuGre bristle deflection: ż = v − σ₀·|v|·z/g(v) (Canudas de Wit et al. 1995)."""
    return vel_rel - P["sigma0"] * smooth_abs(vel_rel, P["w_lugre"]) * z / g


def lugre_force(P, z, zdot, vel_rel):
    """LuGre friction [N]: σ₀·z + σ₁(v)·ż + σ₂·v, σ₁(v) = σ₁·e^{−(v/v_d)²} (Olsson et al. 1998), σ₂ = γ.

    About rest (z = 0, v = 0) this is a spring σ₀ and a damper σ₁ + σ₂ on the rod -- physical values,
    not a smoothing width -- and in steady sliding it is the Stribeck law g(v)·sign(v) + γ·v of §2.4.
    """
    s1 = P["sigma1"] * ca.exp(-(vel_rel / P["v_sigma1"]) ** 2)
    return P["sigma0"] * z + s1 * zdot + P["b_visc"] * vel_rel


def sliding_friction_force(P, vel_rel):
    """Seal friction of the *sliding* regime [N] (friction_law='viscous'): γ·v only.

    While the rod slides in one direction at speeds well above the Stribeck velocity, the Coulomb level
    g(v)·sign(v) is a constant force and the friction acts on small perturbations only through its
    slope dF/dv = g'(v) + γ → γ (g' vanishes for |v| ≫ v_s).  Dropping the constant leaves the least
    damped, conservative small-signal model of a moving rod (the "sliding linearisation" of the margins
    report); it is not a model of a rod that stops.
    """
    return P["b_visc"] * vel_rel


def friction_force(P, f_st, vel_rel):
    """Static (tanh) Stribeck seal friction [N], odd in the relative velocity (§2.4; friction_law='tanh')."""
    v_s = P["v_stribeck"]
    mag = f_st * (1 + P["a_stribeck"] * ca.exp(-(vel_rel / v_s) ** 2))
    return mag * ca.tanh(vel_rel / P["v_coulomb"]) + P["b_visc"] * vel_rel


def spring_force(P, x_rel, arrangement="caged"):
    """Net restoring force of the centring springs [N].

    ``"opposed"``: two springs, each of rate K_spring precompressed by δ₀ = F_spring0/K_spring, pushing
    against each other; each is in one-sided contact and goes slack once the rod has moved past its
    precompression: F = K·max(δ₀ + x, 0) − K·max(δ₀ − x, 0) (= 2·K·x for |x| < δ₀; the contacts are
    smoothed over w_spring).  With the data-file values δ₀ = 10 mm exceeds the 3.35 mm stroke.  Opposed
    springs do not recentre exactly: the rod stops where 2K·x equals the break-away friction.
    ``"caged"`` (default; the thesis's F_m = F_m,0 + K·x of §2.4 with a preload): each spring is held in
    a cage at its preload, and the rod's collar sits between the two seats with an axial clearance c_cage
    each side.  Inside the clearance no spring acts; past it the collar lifts one seat off its shoulder:
    the contact force rises at the seat stiffness K_cage up to the preload F_spring0, then the spring
    rate K_spring adds: F = sign(x)·[min(K_cage·δ, F_spring0) + K_spring·δ], δ = max(|x| − c_cage, 0)
    (contact smoothed over w_cage, the min over K_cage·w_cage).  The preload gives a break-out force that
    beats stiction down to the clearance: fail-safe recentring to within ±c_cage.
    """
    if arrangement == "opposed":
        d0 = P["F_spring0"] / P["K_spring"]
        w = P["w_spring"]
        return P["K_spring"] * (smooth_max(d0 + x_rel, 0, w) - smooth_max(d0 - x_rel, 0, w))
    if arrangement == "caged":
        w, c = P["w_cage"], P["c_cage"]
        d_pos = softplus(x_rel - c, w)
        d_neg = softplus(-x_rel - c, w)

        def side(d):      # seat contact up to the preload (a − softplus(a − F0): exact at both ends), then K
            kd = P["K_cage"] * d
            return kd - softplus(kd - P["F_spring0"], P["K_cage"] * w) + P["K_spring"] * d
        return side(d_pos) - side(d_neg)
    raise ValueError(f"spring arrangement '{arrangement}' is unknown; valid: opposed, caged")


def end_stop_force(P, x_rel, vel_rel):
    """Smooth one-sided end-stop force [N] (Fig. 41), positive when pushing back a positive overtravel.

    Each stop is a spring–damper K_es·δ + C_es·δ̇ on the penetration δ (softplus of width w_es), active
    only in contact, and clipped at zero (smoothly, width w_es_force) so that a rod leaving the stop is
    never pulled back by the damper.
    """
    lem = end_stop_position(P)
    w = P["w_es"]
    wf = P["w_es_force"]
    pen_pos = softplus(x_rel - lem, w)
    pen_neg = softplus(-x_rel - lem, w)
    c_pos = pen_pos / (pen_pos + w)          # 0 free, → 1 in contact
    c_neg = pen_neg / (pen_neg + w)
    f_pos = c_pos * smooth_max(P["K_es"] * pen_pos + P["C_es"] * vel_rel, 0, wf)
    f_neg = c_neg * smooth_max(P["K_es"] * pen_neg - P["C_es"] * vel_rel, 0, wf)
    return f_pos - f_neg


def load_force(P, x, v, x_l, v_l):
    """Force of the external load on the rod [N] (§2.4.1)."""
    return P["k_load"] * (x - x_l) + P["c_load"] * (v - v_l)


def load_acceleration(P, f_load):
    """ẍ_l of the load mass [m/s²]."""
    return f_load / P["m_load"]
