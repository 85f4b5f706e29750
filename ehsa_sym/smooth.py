"""Smooth replacements for non-smooth functions, usable on floats and CasADi SX/MX.

The functions take their smoothing width as an argument.  Every width that can shape a result is a
quantity chosen in the parameter set (`ehsa_sym.parameters`, with its reason), and the check that halving
or doubling it leaves the answer in place is in tests/integration/test_widths.py.  A few numerical floors
are module constants, each documented where it is defined and many orders below the signal it smooths:
``V_SMOOTH`` and ``V_SMOOTH_LOCAL`` in ``hydraulics`` (|v| inside the pipe's Reynolds number and local loss,
1e-6 and 1e-3 m/s against ≈ 6.6 m/s) and ``P_FLOOR``/``P_FLOOR_WIDTH`` in ``fluid`` (1 mPa, 10 Pa against
MPa).  The widths enter every linearisation (see ``docs/model.md``), so keep them small against the signal
they smooth but wide enough for the integrator.
"""
from __future__ import annotations

import casadi as ca

__all__ = [
    "smooth_abs",
    "smooth_max",
    "smooth_min",
    "softplus",
    "smooth_clip",
    "smoothstep",
    "regularised_sqrt",
]


def smooth_abs(u, w):
    """|u| smoothed: ``sqrt(u**2 + w**2) - w`` (exact 0 at u = 0, slope 0 there)."""
    return ca.sqrt(u * u + w * w) - w


def smooth_max(a, b, w):
    """max(a, b) smoothed by a hyperbola of width ``w`` (same units as a, b)."""
    d = a - b
    return 0.5 * (a + b + ca.sqrt(d * d + w * w))


def smooth_min(a, b, w):
    """min(a, b) smoothed by a hyperbola of width ``w``."""
    d = a - b
    return 0.5 * (a + b - ca.sqrt(d * d + w * w))


def softplus(u, w):
    """w·log(1 + exp(u/w)), evaluated without overflow for any u.

    Written as ``max(u, 0) + w·log(1 + exp(-|u|/w))``: both pieces are smooth in
    their sum (the kinks cancel), and no exponential can overflow.
    """
    return ca.fmax(u, 0) + w * ca.log1p(ca.exp(-ca.fabs(u) / w))


def smooth_clip(u, lo, hi, w):
    """Clip u to [lo, hi] with softplus corners of width ``w``.

    Exactly linear (slope 1 up to exp(-distance/w)) well inside the band, so a
    small-signal model around the centre is not distorted.
    """
    return u - softplus(u - hi, w) + softplus(lo - u, w)


def smoothstep(u, u0, u1):
    """C¹ cubic step: 0 for u <= u0, 1 for u >= u1, 3s²-2s³ in between.

    A degenerate band (u1 <= u0, e.g. Re_lam = Re_turb, both allowed by the
    registry bounds) becomes a hard step at u0 instead of a division by zero:
    the width is floored at 1e-12 of |u0| + |u1| (unchanged for any real band).
    """
    width = ca.fmax(u1 - u0, 1e-12 * (ca.fabs(u0) + ca.fabs(u1)) + 1e-300)
    s = (u - u0) / width
    s = ca.fmin(ca.fmax(s, 0), 1)
    return s * s * (3 - 2 * s)


def regularised_sqrt(dp, p_cr):
    """Signed square root with a laminar core: ``dp / (dp² + p_cr²)^(1/4)``.

    Odd, smooth, slope ``1/sqrt(p_cr)`` at dp = 0 and ``sign(dp)·sqrt(|dp|)``
    for |dp| >> p_cr.  Units: Pa in, sqrt(Pa) out.  This is the regularisation
    of the orifice law used by Simscape's hydraulic orifices and Hopsan's
    valves (Ellman & Piché, J. Dyn. Sys. Meas. Control 121(4), 1999, show why
    the plain sqrt's infinite slope at zero must be removed).
    """
    return dp / (dp * dp + p_cr * p_cr) ** 0.25
