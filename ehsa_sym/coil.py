"""Coil circuit of the torque motor (thesis §2.1, Fig. 19).

Two identical coils in parallel: V_com = R·i_k + L·di_k/dt for each, and the
differential current i_sv = (i_1 − i_2)/2 of §2.1 equals each coil's current.
The back-EMF term N·dφ/dt of §2.1 is L·di/dt with L = N²/ℛ (Hopkinson's law,
§2.1).  Steady state: i_sv = k_amp·V_com/R.  The *motional* part of N·dφ/dt (the flux
change as the armature turns) is left out: with the thesis's magnetic data it would be
of the order of kV and would damp the armature to a corner of a few Hz, so the data are
not those of a lossless transducer (docs/model.md, known limitations).
"""
from __future__ import annotations

import math

MU_0 = 4e-7 * math.pi  # H/m, vacuum permeability


def magnetic_reluctance(P):
    """Equivalent reluctance ℛ_m = ℛ_f + ℛ_a [1/H] of the torque-motor circuit.

    Implements the data-file relations of §4.2: ℛ_f = 2·l_p/(μ_p·A_p) + 2·L_A/(μ_p·A_p),
    ℛ_a = 4·l_0/(μ_0·A_g).
    """
    mu_p = P["mu_pm_rel"] * MU_0
    r_f = 2 * P["l_pm"] / (mu_p * P["A_pm"]) + 2 * P["L_A"] / (mu_p * P["A_pm"])
    r_a = 4 * P["l_0"] / (MU_0 * P["A_g"])
    return r_f + r_a


def inductance(P):
    """Coil inductance L = N²/ℛ_m [H] (§2.1, ℛ = N²/L)."""
    return P["n_turns"] ** 2 / magnetic_reluctance(P)


def coil_current_rate(P, i_sv, v_com):
    """di_sv/dt [A/s] = (k_amp·V_com − R·i_sv)/L   (§2.1, first equation pair).

    Parameters
    ----------
    i_sv : SX, coil current [A]
    v_com : SX, command voltage at the coil terminals [V]
    """
    return (P["k_amp"] * v_com - P["R_coil"] * i_sv) / inductance(P)


def steady_current(P, v_com):
    """Steady coil current k_amp·V_com/R [A] (§3.1.1)."""
    return P["k_amp"] * v_com / P["R_coil"]
