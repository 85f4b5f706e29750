"""Generic hydraulic resistances: regularised orifice and pipe friction (thesis §2.3)."""
from __future__ import annotations

import math

import casadi as ca

from .smooth import regularised_sqrt, smooth_abs, smoothstep


def orifice_p_cr(rho, nu, cd, d_h, re_cr):
    """Pressure drop [Pa] at which the orifice law turns from laminar to turbulent.

    p_cr = (ρ/2)·(Re_cr·ν/(C_d·D_h))² -- the pressure drop at which the
    turbulent law gives the critical Reynolds number Re_cr on the hydraulic
    diameter D_h.
    """
    return 0.5 * rho * (re_cr * nu / (cd * d_h)) ** 2


def orifice_flow(cd, area, dp, rho, p_cr):
    """Volume flow [m³/s] through an orifice, Q = C_d·A·sqrt(2/ρ)·dp/(dp² + p_cr²)^¼.

    The law of §2.3 (Q = C_d·A·sqrt(2Δp/ρ)) with a laminar core below p_cr so
    that the slope at Δp = 0 is finite (odd and smooth in Δp).
    """
    return cd * area * math.sqrt(2.0) / ca.sqrt(rho) * regularised_sqrt(dp, p_cr)


def _colebrook(re, rel_rough, iterations=4):
    """Darcy λ from Colebrook–White (§2.3), by fixed-point iteration from Haaland.

    The thesis prints 1/√λ = −2.03·log(2.51/(Re√λ) + (ε/D)/3.71); the usual
    Colebrook coefficient is 2.0, which we use (2.03 is the OCR reading or a
    rounded fit; the difference is 3 % in λ).  Four iterations from Haaland's
    explicit estimate converge to < 1e-6 relative for Re ≥ 2000.
    """
    inv_sqrt = -1.8 * ca.log10((rel_rough / 3.7) ** 1.11 + 6.9 / re)
    for _ in range(iterations):
        inv_sqrt = -2.0 * ca.log10(rel_rough / 3.7 + 2.51 * inv_sqrt / re)
    return 1.0 / (inv_sqrt * inv_sqrt)


def darcy_times_re(re, rel_rough, re_lam, re_turb):
    """λ·Re, blending laminar 64 and turbulent Colebrook·Re with a C¹ cubic.

    Using λ·Re rather than λ keeps the pipe loss linear and finite at zero flow.
    Re is clipped below at 1 inside the turbulent branch so that the Colebrook
    logarithm never sees an invalid argument (both branches are evaluated).
    """
    re_t = ca.fmax(re, re_lam * 0.5)
    lam_turb_re = _colebrook(re_t, rel_rough) * re_t
    s = smoothstep(re, re_lam, re_turb)
    return (1 - s) * 64.0 + s * lam_turb_re


def darcy_friction_factor(re, rel_rough, re_lam=2000.0, re_turb=4000.0):
    """Darcy λ(Re) with the laminar–turbulent blend (for tests and reports)."""
    return darcy_times_re(re, rel_rough, re_lam, re_turb) / re


V_SMOOTH = 1e-6      # m/s: |v| smoothing inside Re (a numerical floor, ≈ 1.5e-7 of the pipe's working velocity)
V_SMOOTH_LOCAL = 1e-3  # m/s: |v| smoothing of the local loss v·|v| (0.015 % of the working velocity, ≈ 6.6 m/s)


def pipe_pressure_drop(q, rho, nu, length, diameter, rel_rough, re_lam, re_turb, k_local=0.0):
    """Signed pressure drop [Pa] of a straight pipe plus local losses at flow q [m³/s].

    Darcy–Weisbach Δp = λ·(L/D)·(ρ/2)·v|v| (§2.3).  The printed formula
    ``λ·(L/D)·8·Q²·D⁴·ρ/π²`` has D⁴ in the numerator: dimensionally it must be
    8·ρ·Q²/(π²·D⁴), which we use.  Local losses add K·(ρ/2)·v|v| (with a
    smoothed |v| of width V_SMOOTH_LOCAL = 1 mm/s so the term stays differentiable at q = 0;
    at the ≈ 6.6 m/s of the Ø 1.2 mm supply pipe at the null flow, 20 °C, both widths are negligible).
    """
    area = math.pi * diameter ** 2 / 4
    v = q / area
    re = smooth_abs(v, V_SMOOTH) * diameter / nu + 1e-9
    friction = (length / diameter) * 0.5 * rho * (nu / diameter) * v * darcy_times_re(re, rel_rough, re_lam, re_turb)
    local = k_local * 0.5 * rho * v * ca.sqrt(v * v + V_SMOOTH_LOCAL ** 2)
    return friction + local
