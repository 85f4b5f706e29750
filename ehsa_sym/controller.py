"""Set gain and PI controller (thesis §2, Fig. 15, and §2.6).

Set gain: V_set = x_set·V_rif/L_la (the thesis writes V_rif/(L_la·1000) for x_set in mm), with V_rif the
set-point voltage at the half stroke.  The thesis's data file gives V_rif = Vrif_max = 10 V and the LVDT's
V_fb,max = 10 V: the loop compares V_set with V_f/b = x·V_fb,max/L_la (§2.5), so the rod follows x_set
only when the two scales are equal.  The set gain is therefore the LVDT's gain V_fb,max/L_la (the same
10 V/L_la with the thesis's data); ``v_max`` is only the PI output (coil voltage) limit.  (Before, the set
gain read ``v_max``: with a PI limit other than the LVDT's full scale the rod settled at
x_set·v_max/v_fb_max — e.g. half the commanded position with a 5 V limit.)

PI: u = K_p·e + I with İ = K_i·e (I the integral term in volts), V_com = sat(u)
clipped to ±v_max with smooth (softplus) corners of width w_sat, exactly
linear inside.  Anti-windup by conditional integration: while the output is
saturated in the direction of the error the integral stops charging (a smooth
switch over w_sat and w_err_aw), so a faster integral gain does not wind up and
overshoot; in addition the integral term itself is held inside the output range
by a smooth clamp, İ += (sat(I) − I)/T_aw.  (Back-calculation on the whole
output, İ = K_i·e + (sat(u) − u)/T_aw, fails here: the proportional term alone
saturates the output for errors above ≈ 0.3 V, and the tracking then drives I
to large negative values that hold the rod short of a large step for tens of
seconds.)  The thesis's Simulink PID block does not say which anti-windup it uses.
"""
from __future__ import annotations

import casadi as ca

from .smooth import smooth_clip


def set_gain(P):
    """V_set/x_set [V/m] = V_rif/L_la with V_rif = V_fb,max: the LVDT's gain (:func:`ehsa_sym.lvdt.gain`)."""
    return P["v_fb_max"] / P["L_la"]


def pi_output(P, error, integral):
    """(u, V_com): unsaturated and saturated PI output [V]; ``integral`` is I [V]."""
    u = P["K_p"] * error + integral
    return u, smooth_clip(u, -P["v_max"], P["v_max"], P["w_sat"])


def integral_rate(P, error, integral, u=None):
    """İ [V/s]: conditional integration, with the integral term clamped (smoothly) to ±v_max.

    Conditional integration (clamping): while the output u is saturated *in the direction of the error*
    (u > v_max with e > 0, or u < −v_max with e < 0) the integral stops charging; it discharges freely.
    The switch is smooth: σ((u − v_max)/w_sat)·σ(e/w_err_aw) with σ the logistic function.  ``u=None``
    keeps only the clamp (the behaviour of earlier versions).
    """
    clamped = smooth_clip(integral, -P["v_max"], P["v_max"], P["w_sat"])
    charge = P["K_i"] * error
    if u is not None:
        sig = lambda s: 0.5 * (1 + ca.tanh(0.5 * s))
        e_pos = sig(error / P["w_err_aw"])
        hold = sig((u - P["v_max"]) / P["w_sat"]) * e_pos + sig((-P["v_max"] - u) / P["w_sat"]) * (1 - e_pos)
        charge = charge * (1 - hold)
    return charge + (clamped - integral) / P["T_aw"]
