"""Describing-function frequency response of the closed loop at a given set amplitude (thesis §3.2).

The sine-input describing function (DF) of a nonlinearity is the complex ratio of the fundamental of its
output to its sinusoidal input.  Here the hard nonlinearities of the loop are replaced by their DFs
at the amplitude their input actually has at each test frequency, and everything else is the exact
linearisation at the centred operating point (:mod:`analysis.linearise`, rest regime):

* **Seal friction** (LuGre law, §2.4): the DF of the whole bristle model for a rod displacement
  x = X·cos ωt, computed numerically over one period (:func:`lugre_df`).  It is a complex stiffness
  N_f = k_f + jω·c_f.  Below the pre-sliding range (X ≪ F_st/σ₀ ≈ 20 µm) it tends to the rest values
  k_f = σ₀, c_f = σ₁ + σ₂; in gross sliding the bristle spring fades and the Coulomb/Stribeck level g acts
  as the equivalent viscous damper c_f → 4·ḡ/(π·V) (V = ωX the velocity amplitude, ḡ the Stribeck level
  averaged over the cycle: :func:`coulomb_df`).  It enters the linear model as σ₀ → k_f and
  σ₁ → c_f − σ₂ (the rest linearisation of the LuGre law is exactly the spring σ₀ and the damper σ₁ + σ₂).
* **Spring cage** (the collar's clearance ±c_cage, then the preload F_spring0 and the rate K_spring):
  the DF of the static spring law on the same X (:func:`static_df`), less its rest slope, added to σ₀.
* **PI output saturation** ±v_max **and jet-pipe travel stop** at x_lim = k_jp_sat·x_jp_max: described
  (in the fundamental-only balance) together, as one quasi-static chain u → sat → x_jp → stop
  (:func:`jet_pipe_chain_df`; the ideal saturation alone is :func:`saturation_df`), on the amplitude
  of the unsaturated PI output u = K_p·e + I, and entered as K_p → N·K_p, K_i → N·K_i (so the
  fundamental of x_jp is N times the linear one).  In series the two must be described as one
  element: a saturated u drives the armature with a square wave whose flat top can stay below the stop
  while its fundamental (4/π larger) would pass it.  The conditional integration of the anti-windup
  is not described (its effect on the fundamental is small above the PI corner K_i/K_p, 0.006 Hz),
  nor the stop's contact damper.

The amplitudes (X at the rod, |u| at the PI) depend on the DFs: at each frequency they are found by a
damped fixed-point iteration, with Powell's hybrid method where it cycles (harmonic balance: the
amplitudes of the linear loop with the DFs are the amplitudes the DFs were evaluated at).  The DF values
enter the linear model affinely, so one Jacobian per substituted parameter gives the loop at any of
them (:meth:`_Loop.prepare` checks this).  The open loop reported is the in-loop one of the
thesis's ``rf_ana``, V_F/B/err from the same balanced closed loop (§4.2.1); compare it with the nonlinear
sine sweep of :func:`analysis.frequency.response_point` in ``"closed"`` mode.

**Near and past the saturation of the PI output** (``harmonics`` > 1, default 7; where the
fundamental-only balance has the PI output above ``ONSET_FRACTION`` = ½ of its nearer limit, the clip or
the voltage that reaches the stop) the fundamental-only balance above is the start of an odd-harmonic
balance (:class:`_MultiHarmonic`; harmonic balance with the elements
evaluated on their time waveforms over one period and Fourier-analysed):

* the loop at ω carries complex quasi-linear gains: friction + cage (σ₀', σ₁' as above), the chain
  gain k_s (complex: a third harmonic in the error shifts the fundamental of the clipped output) and
  the **receiver-flow DF** N_q1, N_q2, complex factors on the jet-pipe deflection's part of the linear
  net chamber flows (q_i = L_i + (N_qi − 1)·L_i,jp: the net flow itself vanishes in the quasi-static
  limit, where a factor on it ran away);
* at 3ω, 5ω, … Kω the same gains plus injections, each element's k-th harmonic less its gain times its
  input's k-th harmonic: at the PI output (through the set point), on the rod (a force), into each
  chamber (a flow).  At a solution the waveforms are consistent to harmonic K whatever the split;
* the **chain with its dynamics**: u → clip ±v_max → coil and armature (the linear model's x_jp/V_com at
  each harmonic) → travel stop, referred back to an equivalent PI output;
* the **receiver flows** are the model's own q1, q2 (momentum receiver law, both jet pipes) evaluated
  along the state waveforms of the loop plus the higher harmonics (> K) of the deflection, two inputs
  and more (deflection, chamber pressure, nozzle pressure) each at its own amplitude and phase; the
  chamber mean pressures are unknowns too, set by zero mean flow into each chamber over a period (at
  5 V the mean chamber pressure rises by ≈ 1 MPa);
* the balance is an Anderson-accelerated fixed point on these descriptors (Powell's hybrid method as
  the fallback), the frequencies taken from the highest down, each started from the converged
  descriptors of its higher neighbour (frequency continuation) and from the fundamental-only balance
  where that fails.  At 5 V, 12 Hz it gives k_s = 0.245∠17.5°, as measured in the sine sweep's own
  signals (0.255∠18.2°); the fundamental-only balance had 0.266∠0°.

Not described: the end stops, the bulk modulus and the seal friction level at the shifted mean chamber
pressure (linear at the centred point); the even harmonics (the waveforms are taken half-wave
symmetric).  Where the balance has several solutions (a jump resonance) the one reached from the
small-signal start is returned and ``converged`` says whether the iteration settled.  Verified against
the nonlinear sine sweep at 0.02, 0.2 and 5 V (tests/integration/test_regimes.py; docs/linearisation.md
§8).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ehsa_sym import actuator
from ehsa_sym.controller import set_gain
from ehsa_sym.parameters import ParameterSet

from .linearise import jacobians, operating_point
from .simulation import Conditions

__all__ = ["saturation_df", "jet_pipe_chain_df", "coulomb_df", "lugre_df", "lugre_force_half_period", "static_df",
           "describing_response", "describing_margins", "LOOPS", "HARMONICS", "ONSET_FRACTION"]

LOOPS = ("closed", "open")
#: default highest odd harmonic of the balance where the PI output saturates (describing_response)
HARMONICS = 7
#: the odd-harmonic balance runs where the fundamental-only balance has the PI output amplitude above this
#: fraction of the nearer limit (the ±v_max clip or the voltage x_lim/h0 that reaches the travel stop)
ONSET_FRACTION = 0.5
#: a harmonic balance starts from the converged descriptors of a higher frequency at most this factor above it
WARM_START_RATIO = 2.0
_OUTPUTS = ("x", "v_com", "x_jp", "x_volt", "v_fb", "v_err")


# ------------------------------------------------------------------------------------------------
# describing functions of the elements
# ------------------------------------------------------------------------------------------------

def saturation_df(amplitude, limit):
    """DF of an ideal saturation ±limit for an input amplitude (real, 0 < N ≤ 1).

    N(a) = (2/π)·[asin(1/a) + (1/a)·√(1 − 1/a²)] for a = amplitude/limit > 1, else 1
    (e.g. Gelb & Vander Velde, Multiple-Input Describing Functions, 1968).
    """
    a = np.asarray(amplitude, float) / float(limit)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(a > 1, 1.0 / np.maximum(a, 1.0), 1.0)
        n = np.where(a > 1, 2 / math.pi * (np.arcsin(r) + r * np.sqrt(np.clip(1 - r * r, 0, None))), 1.0)
    return float(n) if n.ndim == 0 else n


def jet_pipe_chain_df(amplitude, v_max, h0, k_net, x_lim, k_stop, n=4000):
    """DF of the quasi-static chain PI output u → clip ±v_max → jet-pipe deflection with its travel stop,
    relative to the linear chain x_jp = h0·u (real, 0 < N ≤ 1).

    Below the coil and armature corners (1.5 kHz, 6.8 kHz) the armature follows the coil voltage
    statically: the free deflection is x_f = h0·sat(u) and, beyond the stop ±x_lim, the stop spring k_stop
    works against the net armature stiffness k_net: |x_jp| = x_lim + k_net·(|x_f| − x_lim)/(k_net + k_stop).
    The DF is the fundamental of x_jp(θ) for u = U·cos θ over h0·U.  Describing the two in series as one
    static element matters: a saturated u makes x_f a square wave whose flat top (h0·v_max) may stay
    below the stop while the fundamental (4/π of it) would exceed it.
    """
    U = float(amplitude)
    if not U > 0:
        raise ValueError(f"amplitude = {amplitude!r} must be positive")
    th = (np.arange(n) + 0.5) * (0.5 * math.pi / n)          # quarter wave (odd, half-wave symmetric)
    c = np.cos(th)
    xf = h0 * np.clip(U * c, -v_max, v_max)
    a = np.abs(xf)
    xj = np.where(a > x_lim, x_lim + k_net * (a - x_lim) / (k_net + k_stop), a) * np.sign(xf)
    return float(2.0 / n * np.sum(xj * c) / (h0 * U))


def coulomb_df(level, velocity_amplitude):
    """Equivalent viscous damping of a Coulomb friction ``level`` [N] at velocity amplitude V [m/s]:
    c = 4·F/(π·V) [N·s/m] (same dissipation per cycle)."""
    V = float(velocity_amplitude)
    if V <= 0:
        raise ValueError(f"velocity amplitude = {V!r} must be positive")
    return 4 * float(level) / (math.pi * V)


def static_df(force, X, n=4000):
    """DF (real) of a static, odd, single-valued force law F(x) for x = X·cos θ: (1/(πX))∫F(X cos θ) cos θ dθ.

    ``force`` is a vectorised callable of x [m], evaluated on ``n`` midpoints of the quarter wave (the law
    is odd, so the integrand is half-wave symmetric).  The midpoint rule is spectrally accurate for a
    smooth integrand; a corner narrower than the grid (the cage contact, 1e-8 m) costs O(h²).
    """
    X = float(X)
    if not X > 0:
        raise ValueError(f"static_df needs X > 0 (got X = {X!r})")
    th = (np.arange(n) + 0.5) * (0.5 * math.pi / n)        # quarter wave (odd law: half-wave symmetric)
    c = np.cos(th)
    return float(np.sum(np.asarray(force(X * c), float) * c) * (2 / n) / X)


def _spring_law(P, arrangement):
    """Centring-spring force F(x) [N] of the model (:func:`ehsa_sym.actuator.spring_force`), tabulated once
    (odd law: x ≥ 0) densely across the cage clearance and its contact corner, coarsely on the straight
    spring branch beyond, and interpolated linearly; and its slope at x = 0."""
    import casadi as ca
    xs = ca.SX.sym("x")
    law = actuator.spring_force(P, xs, arrangement)
    fn = ca.Function("spring", [xs], [law])
    dfn = ca.Function("spring_slope", [xs], [ca.jacobian(law, xs)])
    corner = P["c_cage"] + P["F_spring0"] / P["K_cage"] + 20 * P["w_cage"]
    if arrangement == "opposed":
        corner = P["F_spring0"] / P["K_spring"] + 20 * P["w_spring"]
    grid = np.unique(np.concatenate([np.linspace(0.0, 2 * corner, 4001), np.geomspace(2 * corner, 1.0, 400)]))
    table = np.array(fn(ca.DM(grid.reshape(1, -1)))).ravel()

    def force(x):
        x = np.asarray(x, float)
        return np.sign(x) * np.interp(np.abs(x), grid, table)
    return force, float(dfn(0.0))


def _friction_constants(P, p1, p2):
    """(F_st [N], σ₀, σ₁, v_σ1, σ₂, a, v_s) at the chamber pressures p1, p2."""
    f_st = float(actuator.seal_friction_level(P, p1, p2))
    return (f_st, P["sigma0"], P["sigma1"], P["v_sigma1"], P["b_visc"], P["a_stribeck"], P["v_stribeck"])


def lugre_force_half_period(xp, h, omega, f_st, sigma0, sigma1, v_sigma1, sigma2, a_stribeck, v_stribeck):
    """LuGre seal force [N] of the periodic, half-wave-symmetric solution for a rod motion given by its slope.

    ``xp`` is dx/dθ at the ``n`` midpoints of equal intervals ``h`` covering the half period θ ∈ [0, π)
    of an odd-harmonic motion (x(θ + π) = −x(θ), so z(θ + π) = −z(θ)); θ = ωt.  The bristle equation
    dz/dθ = x' − σ₀|x'|·z/g(v) is linear in z: over the half period z(π) = Φ·z(0) + ψ, hence
    z(0) = −ψ/(1 + Φ), integrated with the exact exponential step of each frozen-coefficient interval
    (§2.4 friction law).  Returns F = σ₀z + σ₁e^{−(v/v_d)²}·ż + σ₂v at the midpoints.
    """
    xp = np.asarray(xp, float)
    n = xp.size
    w = float(omega)
    v = w * xp
    g = f_st * (1 + a_stribeck * np.exp(-(v / v_stribeck) ** 2))
    b = sigma0 * np.abs(xp) / g                   # dz/dθ = xp − b·z
    e = np.exp(-b * h)
    # z_{k+1} = e_k z_k + q_k with q_k = xp/b·(1 − e) (→ xp·h where b → 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(b * h > 1e-12, xp / b * (1 - e), xp * h)
    # affine propagation: z_k = P_k z0 + S_k
    logP = np.concatenate([[0.0], np.cumsum(-b * h)])
    Pk = np.exp(logP)
    # S_{k+1} = e_k S_k + q_k  ⇒  S_k = P_k Σ_{i<k} q_i / P_{i+1}; evaluated stably in chunks
    S = np.empty(n + 1)
    S[0] = 0.0
    s = 0.0
    for k0 in range(0, n, 512):
        k1 = min(k0 + 512, n)
        # within a chunk, relative to its start
        lp = logP[k0:k1 + 1] - logP[k0]
        qq = q[k0:k1] * np.exp(-lp[1:])
        S[k0 + 1:k1 + 1] = np.exp(lp[1:]) * (s + np.cumsum(qq))
        s = S[k1]
    z0 = -S[-1] / (1 + Pk[-1])
    z = Pk * z0 + S
    zm = 0.5 * (z[:-1] + z[1:])
    zdot = w * (xp - b * zm)                      # dz/dt at the midpoints
    return sigma0 * zm + sigma1 * np.exp(-(v / v_sigma1) ** 2) * zdot + sigma2 * v


def _lugre_points(amplitude_slope, f_st, sigma0):
    """Half-period grid size of :func:`lugre_force_half_period`: ≤ 0.05 of bristle decay per interval."""
    bmax = sigma0 * amplitude_slope / f_st        # largest rate of the bristle decay per radian
    return int(min(max(2000, math.pi * bmax / 0.05), 20000))


def lugre_df(X, omega, f_st, sigma0, sigma1, v_sigma1, sigma2, a_stribeck, v_stribeck, n=None):
    """Complex DF N = F̂/X̂ of the LuGre seal friction for a rod displacement x = X·cos ωt [N/m].

    The periodic, odd-symmetric bristle solution of :func:`lugre_force_half_period` for x' = −X sin θ,
    and N = (1/(πX))∫F e^{−jθ}dθ.

    Returns
    -------
    complex
        Re N is the equivalent stiffness [N/m], Im N / ω the equivalent damping [N·s/m].
    """
    X = float(X)
    w = float(omega)
    if not (X > 0 and w > 0):
        raise ValueError(f"lugre_df needs X > 0 and omega > 0 (got X = {X!r}, omega = {w!r})")
    if n is None:
        n = _lugre_points(X, f_st, sigma0)
    h = math.pi / n
    tm = (np.arange(n) + 0.5) * h                 # interval midpoints (frozen coefficients)
    F = lugre_force_half_period(-X * np.sin(tm), h, w, f_st, sigma0, sigma1, v_sigma1, sigma2, a_stribeck,
                                v_stribeck)
    # half-wave symmetry: the fundamental over [0, 2π) is twice that over [0, π)
    Fh = 2.0 / math.pi * np.sum(F * np.exp(-1j * tm)) * h
    return complex(Fh / X)


# ------------------------------------------------------------------------------------------------
# harmonic balance of the loop
# ------------------------------------------------------------------------------------------------

@dataclasses.dataclass
class _Loop:
    """The rest-regime closed loop at the centred point, ready for parameter-substituted frequency responses."""
    op: object
    names: list
    base: np.ndarray
    f_const: tuple
    v_max: float
    x_lim: float
    k_stop: float
    gain_set: float
    spring: object
    spring_slope0: float
    h0: float = 0.0          # static x_jp per volt of V_com [m/V]
    k_net: float = 0.0       # net static armature stiffness per metre of nozzle travel [N·m/m]

    _mats: tuple = ()        # reduced (A, B, C, D) at the base point and their parameter derivatives

    _SUBST = ("sigma0", "sigma1", "K_p", "K_i", "K_f")

    def _reduced(self, p):
        op = dataclasses.replace(self.op, pvec=p)
        J = jacobians(op, _OUTPUTS)
        fx, fz, fu, gx, gz, gu, hx, hz, hu = (J[k] for k in ("f_x", "f_z", "f_u", "g_x", "g_z", "g_u",
                                                             "h_x", "h_z", "h_u"))
        iu = op.model.input_names.index("x_set_c0")
        Kx, Ku = np.linalg.solve(gz, gx), np.linalg.solve(gz, gu[:, [iu]])
        return (fx - fz @ Kx, fu[:, [iu]] - fz @ Ku, hx - hz @ Kx, hu[:, [iu]] - hz @ Ku)

    def prepare(self):
        """Reduced linear model and its (exact, affine) dependence on the substituted parameters.

        At the centred point each of σ₀, σ₁, K_p, K_i, K_f enters the Jacobians linearly and no algebraic
        equation, so the reduced (A, B, C, D) are affine in them: one Jacobian per parameter gives them
        all.  The affinity is checked on a combined step (a ValueError if a model change breaks it).
        """
        ix = self.names.index
        base = self._reduced(self.base)
        derivs = []
        for name in self._SUBST:
            p = self.base.copy()
            step = max(abs(p[ix(name)]), 1.0)
            p[ix(name)] += step
            derivs.append(tuple((m1 - m0) / step for m1, m0 in zip(self._reduced(p), base)))
        self._mats = (base, derivs)
        # affinity check on a combined step
        p = self.base.copy()
        d = np.array([0.7 * max(abs(self.base[ix(n)]), 1.0) for n in self._SUBST])
        for n, dv in zip(self._SUBST, d):
            p[ix(n)] += dv
        exact = self._reduced(p)
        pred = self._matrices(d)
        for m_e, m_p in zip(exact, pred):
            scale = max(float(np.max(np.abs(m_e))), 1e-300)
            if float(np.max(np.abs(m_e - m_p))) > 1e-8 * scale:
                raise ValueError("the substituted parameters do not enter the linear model affinely at this "
                                 "point; the describing-function loop cannot be built")

    def _matrices(self, delta):
        base, derivs = self._mats
        return tuple(m0 + sum(dv * dm[k] for dv, dm in zip(delta, derivs)) for k, m0 in enumerate(base))

    def response(self, w, sigma0, sigma1, ks, k_f_add=0.0):
        """Closed-loop phasors of _OUTPUTS per volt of V_set at ω for the given substitutions."""
        ix = self.names.index
        b = self.base
        delta = (sigma0 - b[ix("sigma0")], sigma1 - b[ix("sigma1")], (ks - 1) * b[ix("K_p")],
                 (ks - 1) * b[ix("K_i")], k_f_add)
        A, B, C, D = self._matrices(delta)
        Xs = np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B)
        Y = (C @ Xs + D).ravel() / self.gain_set           # per volt of V_set (x_set = V_set/G)
        return dict(zip(_OUTPUTS, Y))


def _loop(conditions, params, model_options):
    opts = dict(model_options or {})
    law = opts.get("friction_law", "lugre")
    if law != "lugre":
        raise ValueError(f"describing_response needs the LuGre friction (friction_law 'lugre'), got '{law}'")
    op = operating_point(conditions, params, drive="closed", model_options=opts)
    P = op.params
    names = list(op.model.param_names)
    fc = _friction_constants(P, op.signals["p1"], op.signals["p2"])
    spring, slope0 = _spring_law(P, op.model.springs)
    lp = _Loop(op=op, names=names, base=np.asarray(op.pvec, float).copy(), f_const=fc, v_max=P["v_max"],
               x_lim=P["k_jp_sat"] * P["x_jp_max"], k_stop=P["K_stop_jp"], gain_set=float(set_gain(P)),
               spring=spring, spring_slope0=slope0)
    lp.prepare()
    # static jet-pipe gain and net armature stiffness from the linear model itself: x_jp/V_com at 0.01 Hz
    # with the flexure as is and stiffened by dK (h0 = c/k_net, h0' = c/(k_net + dK))
    w0 = 2 * math.pi * 0.01
    s0, s1 = fc[1], fc[2]
    y = lp.response(w0, s0, s1, 1.0)
    dk = 0.1 * P["K_f"]
    y2 = lp.response(w0, s0, s1, 1.0, dk)
    lp.h0 = float((y["x_jp"] / y["v_com"]).real)
    lp.k_net = float(dk / (lp.h0 / (y2["x_jp"] / y2["v_com"]).real - 1.0))
    return lp


def _balance(lp: _Loop, w, A, tol=1e-5, max_iter=60):
    """Harmonic balance at ω for set amplitude A [V]: (phasors, DF values, amplitudes, iterations, converged).

    Unknowns: the rod amplitude X and the unsaturated PI-output amplitude U.  A damped fixed-point
    iteration in log amplitude from the small-signal loop; if it has not settled after ``max_iter`` steps
    (near the onset of saturation it can cycle), Powell's hybrid method on the same log residual.
    """
    from scipy.optimize import root
    f_st, s0, s1, vd, s2, a_st, v_st = lp.f_const

    def subst(amps):
        X, U = amps
        N = lugre_df(X, w, f_st, s0, s1, vd, s2, a_st, v_st)
        # the spring cage acts on the same rod displacement as the bristles: its DF (less the rest
        # slope already in the linear model) adds to the substituted σ₀
        kc = static_df(lp.spring, X) - lp.spring_slope0
        ks = jet_pipe_chain_df(U, lp.v_max, lp.h0, lp.k_net, lp.x_lim, lp.k_stop)
        return N.real + kc, N.imag / w - s2, ks, kc

    def amplitudes(sub):
        Y = lp.response(w, sub[0], sub[1], sub[2])
        return Y, np.maximum(np.array([abs(Y["x"]) * A, abs(Y["v_com"]) * A / sub[2]]), 1e-300)

    _, amps = amplitudes((s0, s1, 1.0, 0.0))          # start: the small-signal (rest) loop
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        _, new = amplitudes(subst(amps))
        if float(np.max(np.abs(np.log(new / amps)))) < tol:
            converged, amps = True, new
            break
        amps = np.exp(0.5 * np.log(amps) + 0.5 * np.log(new))
    if not converged:
        def resid(y):
            return np.log(amplitudes(subst(np.exp(y)))[1]) - y
        sol = root(resid, np.log(amps), method="hybr", options={"xtol": tol * 1e-2})
        it += int(sol.nfev)
        if np.all(np.isfinite(sol.x)) and float(np.max(np.abs(resid(sol.x)))) < tol:
            converged, amps = True, np.exp(sol.x)
    sub = subst(amps)
    Y, _ = amplitudes(sub)
    sig0, sig1, ks, kc = sub
    df = {"friction_stiffness_n_per_m": sig0 - kc, "friction_damping_ns_per_m": sig1 + s2,
          "spring_stiffness_n_per_m": kc, "saturation_gain": saturation_df(amps[1], lp.v_max), "chain_gain": ks}
    am = {"x_m": float(amps[0]), "u_v": float(amps[1]), "x_jp_m": abs(Y["x_jp"]) * A, "error_v": abs(Y["v_err"]) * A}
    return Y, df, am, it, converged


# ------------------------------------------------------------------------------------------------
# two-harmonic balance with the receiver-flow describing function (the onset of saturation)
# ------------------------------------------------------------------------------------------------

#: samples of the half period (chain, spring) and of the full period (receiver flows) for the waveforms
_HALF_POINTS = 2000
_FLOW_POINTS = 256
_CHAIN_POINTS = 512          # a multiple of _FLOW_POINTS


@dataclasses.dataclass
class _Ports:
    """What the two-harmonic balance adds to :class:`_Loop`: injection ports and the receiver-flow law.

    All in the model's scaled states (as :meth:`_Loop._reduced`).  ``Cq`` are the rows of the linear
    net chamber flows q1, q2 (algebraic variables eliminated), ``bq`` the columns of a flow injected
    into chamber 1 / 2 (∂ṗ_i/∂q_i = β_i/(V_i·scale), read from the x_jp1 column, through which the jet
    pipe reaches ṗ_i only via q_i), ``bf`` the column of a force on the rod (the model input f_ext).
    """
    Cq: np.ndarray
    bq: np.ndarray
    bf: np.ndarray
    df_out: np.ndarray       # output rows' feedthrough of f_ext (zero for the outputs used)
    ip: tuple                # indices of p1, p2 in the state vector
    x0: np.ndarray
    z0: np.ndarray
    u0: np.ndarray
    pvec: np.ndarray
    Kx: np.ndarray           # z − z0 = −Kx·(x − x0): the algebraic variables on the linear manifold
    flows: object            # CasADi map of the model's q1, q2 signals over _FLOW_POINTS samples
    rows: list               # the state rows the flows depend on
    constants: tuple = ()    # (x0, z0, u0, p) as CasADi DM, converted once


def _flow_map(model, rows):
    """The model's net chamber flows q1, q2 over _FLOW_POINTS samples: F(dX, x0, z, u, p) with dX the
    deviations of the state ``rows`` the flows depend on (the other states at x0).  One CasADi call,
    compiled once per model and machine (:func:`analysis.compiled.cached_function`; interpreted where no
    compiler is found): it is most of the cost of a balance evaluation, and passing only the few rows
    that vary keeps the numpy → CasADi conversion small."""
    import hashlib

    import casadi as ca

    from . import compiled
    f = model.signal_function(["q1", "q2"])
    n = _FLOW_POINTS
    nx = model.x.shape[0]
    rows = [int(r) for r in rows]
    parts = {"what": "describing receiver flows", "points": n, "rows": rows,
             "function": hashlib.sha256(f.serialize().encode()).hexdigest()}

    def build(extra):
        dX = ca.MX.sym("dX", len(rows), n)
        x0 = ca.MX.sym("x0", nx)
        z = ca.MX.sym("z", model.z.shape[0])
        u = ca.MX.sym("u", model.u.shape[0])
        p = ca.MX.sym("p", model.p.shape[0])
        E = ca.DM.zeros(nx, len(rows))
        for j, r in enumerate(rows):
            E[r, j] = 1.0
        X = ca.repmat(x0, 1, n) + ca.mtimes(E, dX)
        q = f.map(n)(X, ca.repmat(z, 1, n), ca.repmat(u, 1, n), p, 0.0)
        return ca.Function("ehsa_df_flows", [dX, x0, z, u, p], [ca.vertcat(*q)], extra)
    return compiled.cached_function(parts, build, name="df_flows")[0]


def _ports(lp: _Loop) -> _Ports:
    import casadi as ca
    op = lp.op
    m = op.model
    J = jacobians(op, ("q1", "q2") + _OUTPUTS)
    gz = J["g_z"]
    Kx = np.linalg.solve(gz, J["g_x"])
    fxr = J["f_x"] - J["f_z"] @ Kx
    C = J["h_x"] - J["h_z"] @ Kx
    Cq = C[:2]
    names = list(m.state_names)
    ip = (names.index("p1"), names.index("p2"))
    bq = np.zeros((fxr.shape[0], 2))
    for i in range(2):
        col = [names.index(n) for n in names if n.startswith("x_jp")]
        c = [fxr[ip[i], k] / Cq[i, k] for k in col if abs(Cq[i, k]) > 0]
        if not c or max(abs(ci - c[0]) for ci in c) > 1e-6 * abs(c[0]):
            raise ValueError("the chamber pressure rates do not take the receiver flows as the model was "
                             "assumed to; the receiver-flow describing function cannot be built")
        bq[ip[i], i] = c[0]
    iu = m.input_names.index("f_ext")
    Ku = np.linalg.solve(gz, J["g_u"][:, [iu]])
    bf = (J["f_u"][:, [iu]] - J["f_z"] @ Ku).ravel()
    dfo = (J["h_u"][:, [iu]] - J["h_z"] @ Ku).ravel()[2:]
    if np.any(J["h_z"][:2] != 0):
        raise ValueError("the receiver flows depend on the algebraic variables in this model; the "
                         "receiver-flow describing function cannot be built")
    rows = [int(k) for k in np.flatnonzero(np.any(J["h_x"][:2] != 0, axis=0))]
    flows = _flow_map(m, rows)
    return _Ports(Cq=Cq, bq=bq, bf=bf, df_out=dfo, ip=ip, x0=np.asarray(op.x0, float).ravel(),
                  z0=np.asarray(op.z0, float).ravel(), u0=np.asarray(op.u0, float).ravel(),
                  pvec=np.asarray(op.pvec, float).ravel(), Kx=Kx, flows=flows, rows=rows,
                  constants=tuple(ca.DM(np.asarray(a, float).ravel()) for a in (op.x0, op.z0, op.u0, op.pvec)))


def _half_harmonics(y, tm, h):
    """(H1, H3) of an odd-harmonic signal sampled at the half-period midpoints: y ≈ Re(Σ H_k e^{jkθ})."""
    return (2.0 / math.pi * h * np.sum(y * np.exp(-1j * tm)), 2.0 / math.pi * h * np.sum(y * np.exp(-3j * tm)))


class _MultiHarmonic:
    """Harmonic balance of the loop with the fundamental and the odd harmonics 3 … K (module docstring).

    Descriptors (the unknowns): the quasi-linear element gains at the fundamental — friction + spring
    (σ₀', σ₁' substituted), the chain gain k_s (complex: K_p, K_i → k_s·K_p, k_s·K_i) and the receiver
    flow gains N_q1, N_q2 (complex factors on the linear flow rows) — and, at each harmonic k ≥ 3, the
    injections: each element's k-th harmonic less its quasi-linear gain times its input's k-th
    harmonic.  At kω the loop carries the same quasi-linear gains plus these injections (at the PI
    output, on the rod as a force, into each chamber as a flow).  The balance is exact for waveforms
    made of these harmonics, whatever the split between gain and injection (the split only conditions
    the iteration).
    """

    def __init__(self, lp: _Loop, ports: _Ports, w, A, harmonics):
        self.lp, self.pt, self.w, self.A = lp, ports, float(w), float(A)
        self.ks_h = tuple(range(1, int(harmonics) + 1, 2))
        n = _HALF_POINTS
        self.h = math.pi / n
        self.tm = (np.arange(n) + 0.5) * self.h
        nf = _FLOW_POINTS
        self.tf = np.arange(nf) * (2 * math.pi / nf)
        # the receiver-flow gains N_q act on the jet-pipe deflection's part of the linear net flow (columns
        # x_jp of Cq): the net flow itself vanishes in the quasi-static limit (A·jωX → 0 while its deflection
        # and pressure parts cancel), so a gain on it is ill-conditioned there (at −40 °C, 5 V it ran to
        # |N_q| ≈ 1e7 below 0.03 Hz and the balance did not converge)
        self.jp = [i for i, nm in enumerate(lp.op.model.state_names) if nm.startswith("x_jp")]
        self.Cjp = np.zeros_like(ports.Cq)
        self.Cjp[:, self.jp] = ports.Cq[:, self.jp]
        self.dAq = [np.outer(ports.bq[:, i], self.Cjp[i]) for i in range(2)]
        P = lp.op.params
        self.kp, self.ki = P["K_p"], P["K_i"]
        self.evaluations = 0
        self.d_mean = np.zeros(2)                      # chamber mean-pressure shifts (scaled), warm start
        self._ep = {k: np.exp(1j * k * self.tm) for k in self.ks_h}        # e^{jkθ} on the half period
        self._em = {k: np.conj(e) for k, e in self._ep.items()}
        self._ef = [np.exp(1j * k * self.tf) for k in self.ks_h]          # on the full period (flows)
        self._fwd = None                               # coil + armature x_jp/V_com at k·ω over h0
        self.tc = np.arange(_CHAIN_POINTS) * (2 * math.pi / _CHAIN_POINTS)  # full period (chain)
        self._chain_memo = None

    @property
    def size(self):
        return 5 + 4 * (len(self.ks_h) - 1)

    def _harm(self, y, theta, h, k):
        """k-th harmonic of an odd-harmonic signal on the half-period midpoints."""
        if theta is self.tm:
            return 2.0 / math.pi * h * (y @ self._em[k])
        return 2.0 / math.pi * h * np.sum(y * np.exp(-1j * k * theta))

    # linear loop -------------------------------------------------------------------------------
    def matrices(self, v):
        lp = self.lp
        s0, s1, ks, nq1, nq2 = v[:5]
        ix = lp.names.index
        b = lp.base
        delta = (s0 - b[ix("sigma0")], s1 - b[ix("sigma1")], (ks - 1) * b[ix("K_p")], (ks - 1) * b[ix("K_i")], 0.0)
        Am, B, C, D = lp._matrices(delta)
        return Am + (nq1 - 1) * self.dAq[0] + (nq2 - 1) * self.dAq[1], B, C, D

    def solve(self, k, v, mats):
        """State phasors and outputs at k·ω (absolute amplitudes, V_set = A at the fundamental)."""
        lp, pt = self.lp, self.pt
        Am, B, C, D = mats
        ks = v[2]
        wk = k * self.w
        if k == 1:
            xs, rv, rf, rq1, rq2 = self.A / lp.gain_set, 0.0, 0.0, 0.0, 0.0
        else:
            j = 5 + 4 * (self.ks_h.index(k) - 1)
            rv, rf, rq1, rq2 = v[j:j + 4]
            # the chain's k-th harmonic enters at the PI output, through the set point (e = G·x_set − V_F/B):
            # δx_set = r_v / (k_s·(K_p + K_i/(jkω))·G)
            xs = rv / (ks * (self.kp + self.ki / (1j * wk)) * lp.gain_set)
        rhs = B.ravel() * xs - pt.bf * rf + pt.bq[:, 0] * rq1 + pt.bq[:, 1] * rq2
        X = np.linalg.solve(1j * wk * np.eye(Am.shape[0]) - Am, rhs)
        Y = C @ X + D.ravel() * xs - pt.df_out * rf
        out = dict(zip(_OUTPUTS, Y))
        out["u"] = (out["v_com"] - rv) / ks          # unsaturated PI output u = K_p·e + I
        return X, out

    # elements ----------------------------------------------------------------------------------
    def wave(self, H, theta):
        if theta is self.tm:
            return sum(Hk * self._ep[k] for k, Hk in zip(self.ks_h, H)).real
        if theta is self.tf:
            return sum(Hk * e for Hk, e in zip(H, self._ef)).real
        return sum(Hk * np.exp(1j * k * theta) for k, Hk in zip(self.ks_h, H)).real

    def stop(self, x_free):
        """Jet-pipe deflection [m] for the free deflection ``x_free`` [m]: the travel stop (static balance of
        the stop spring against the net armature stiffness)."""
        lp = self.lp
        a = np.abs(x_free)
        over = lp.x_lim + lp.k_net * (a - lp.x_lim) / (lp.k_net + lp.k_stop)
        return np.where(a > lp.x_lim, over, a) * np.sign(x_free)

    def chain_wave(self, U, theta):
        """Quasi-static jet-pipe deflection [m] of the chain for u = Re Σ U_k·e^{jkθ} (the low-frequency
        limit of :meth:`chain_deflection`)."""
        lp = self.lp
        return self.stop(lp.h0 * np.clip(self.wave(U, theta), -lp.v_max, lp.v_max))

    def chain_deflection(self, U):
        """Jet-pipe deflection [m] over one period (``_CHAIN_POINTS`` samples) and its spectrum (numpy rfft):
        u → clip ±v_max → coil and armature (the linear model's x_jp/V_com at each harmonic k·ω) → stop.

        The clip acts on the PI output and the stop on the deflection, with the coil (1.5 kHz corner)
        between them: at a few hundred Hz it rounds the clipped square wave before it reaches the stop
        (quasi-static, the chain gain at 0.2 V, 444 Hz came out 0.819 against the 0.833 of the sine
        sweep).  Memoised for the last U (the chain and the flows of one evaluation share it)."""
        key = tuple(complex(u) for u in U)
        if self._chain_memo is not None and self._chain_memo[0] == key:
            return self._chain_memo[1]
        lp = self.lp
        c = np.clip(self.wave(U, self.tc), -lp.v_max, lp.v_max)
        xj = self.stop(lp.h0 * np.fft.irfft(np.fft.rfft(c) * self.forward_ratio(), self.tc.size))
        out = (xj, np.fft.rfft(xj))
        self._chain_memo = (key, out)
        return out

    def chain(self, U):
        """(k_s, injections r_v,k): the chain's deflection referred back to an equivalent PI output
        (each harmonic divided by the linear x_jp/V_com at k·ω), against u."""
        _, S = self.chain_deflection(U)
        R = self.forward_ratio()
        nc = self.tc.size
        ve = [2.0 * S[k] / nc / (self.lp.h0 * R[k]) for k in self.ks_h]
        ks = ve[0] / U[0]
        return ks, [vk - ks * Uk for vk, Uk in zip(ve[1:], U[1:])]

    def forces(self, Xr, f_st):
        """(σ₀', σ₁', injections r_F,k) of the seal friction + spring cage for x = Re Σ X_k·e^{jkθ}."""
        lp = self.lp
        _, s0, s1, vd, s2, a_st, v_st = lp.f_const

        def slope(theta):
            return self.wave([1j * k * Xk for k, Xk in zip(self.ks_h, Xr)], theta)
        xp = slope(self.tm)
        n = _lugre_points(float(np.max(np.abs(xp))), f_st, s0)
        tm, h = self.tm, self.h
        if n > tm.size:                               # a finer grid for the bristle equation
            h = math.pi / n
            tm = (np.arange(n) + 0.5) * h
            xp = slope(tm)
        Ff = lugre_force_half_period(xp, h, self.w, f_st, s0, s1, vd, s2, a_st, v_st)
        Fs = lp.spring(self.wave(Xr, self.tm))
        H = [self._harm(Ff, tm, h, k) + self._harm(Fs, self.tm, self.h, k) for k in self.ks_h]
        lam = H[0] / Xr[0]                            # stiffness + jω·damping at the fundamental
        sig0 = lam.real - lp.spring_slope0
        sig1 = lam.imag / self.w - s2
        return sig0, sig1, [Hk - (lam.real + 1j * k * lam.imag) * Xk
                            for k, Hk, Xk in zip(self.ks_h[1:], H[1:], Xr[1:])]

    def flow(self, Xs, U):
        """Receiver flows along the state waveforms, with the chamber mean pressures that give zero mean
        flow into each chamber: (N_q1, N_q2, injections [(r_q1,k, r_q2,k)], mean pressure shifts [Pa]).

        The states carry their harmonics from the loop; the jet-pipe deflections also carry the higher
        harmonics (beyond K) of the quasi-static chain waveform, which a saturated, nearly square
        deflection has (truncated to two harmonics, the flow gain at 50 Hz, 5 V came out 0.908
        instead of the 0.947 of the full waveform of the sine sweep).
        """
        pt = self.pt
        E = self._ef
        dx = sum(np.outer(Xk, Ek) for Xk, Ek in zip(Xs, E)).real
        nf = self.tf.size
        # harmonics > K of the deflection [m] (the chain's, on its finer grid, sampled on the flow grid)
        spec = self.chain_deflection(U)[1].copy()
        spec[:self.ks_h[-1] + 1] = 0.0
        high = np.fft.irfft(spec, self.tc.size)[::self.tc.size // nf]
        scale = np.array(self.lp.op.model.state_scale).ravel()
        for i in self.jp:
            dx[i] += high / scale[i]
        ip = [pt.rows.index(i) for i in pt.ip]
        dXr = dx[pt.rows]
        slope = np.array([pt.Cq[0, pt.ip[0]], pt.Cq[1, pt.ip[1]]])     # ∂q_i/∂p_i (scaled p)
        d = self.d_mean.copy()                         # warm start: the last balance evaluation's shifts
        for _ in range(8):                             # Newton on the mean chamber pressures
            Xd = dXr.copy()
            Xd[ip[0]] += d[0]
            Xd[ip[1]] += d[1]
            q = np.asarray(pt.flows(Xd, *pt.constants))
            step = -q.mean(axis=1) / slope
            d = d + step
            if np.all(np.abs(step) < 1e-8 * (1 + np.abs(d))):
                break
        self.d_mean = d
        Q = [2.0 / nf * q @ np.conj(Ek) for Ek in E]
        L = [pt.Cq @ Xk for Xk in Xs]
        Lj = [self.Cjp @ Xk for Xk in Xs]
        # loop flow at harmonic k: L_k + (N_q − 1)·Lj_k + r_k, with Q_1 = L_1 + (N_q − 1)·Lj_1 at the fundamental
        nq = 1.0 + (Q[0] - L[0]) / Lj[0]
        return nq[0], nq[1], [tuple(Qk[i] - Lk[i] - (nq[i] - 1.0) * Ljk[i] for i in range(2))
                              for Qk, Lk, Ljk in zip(Q[1:], L[1:], Lj[1:])], d * scale[list(pt.ip)]

    def forward_ratio(self):
        """x_jp/V_com of the linear model at k·ω (k = 0 … _CHAIN_POINTS/2) over its static value h0
        (the rest loop; one batched solve for all harmonics)."""
        if self._fwd is None:
            lp = self.lp
            Am, B, C, D = lp._matrices((0.0,) * len(lp._SUBST))
            n = self.tc.size // 2 + 1
            wk = self.w * np.arange(1, n)
            M = 1j * wk[:, None, None] * np.eye(Am.shape[0])[None] - Am[None]
            X = np.linalg.solve(M, np.broadcast_to(B, (wk.size,) + B.shape))[..., 0]
            Y = X @ C.T + D.ravel()[None]
            i_jp, i_com = _OUTPUTS.index("x_jp"), _OUTPUTS.index("v_com")
            self._fwd = np.concatenate([[1.0], Y[:, i_jp] / Y[:, i_com] / lp.h0])
        return self._fwd

    # balance -----------------------------------------------------------------------------------
    def phi(self, v):
        """New descriptors from the loop at every harmonic with descriptors v, and the harmonics."""
        self.evaluations += 1
        mats = self.matrices(v)
        sol = [self.solve(k, v, mats) for k in self.ks_h]
        Xs = [s[0] for s in sol]
        Ys = [s[1] for s in sol]
        U = [Y["u"] for Y in Ys]
        ks, rv = self.chain(U)
        nq1, nq2, rq, dp = self.flow(Xs, U)
        sig0, sig1, rf = self.forces([Y["x"] for Y in Ys], self.lp.f_const[0])
        new = [sig0, sig1, ks, nq1, nq2]
        for j in range(len(self.ks_h) - 1):
            new += [rv[j], rf[j], rq[j][0], rq[j][1]]
        return np.array(new, complex), dict(Y=Ys, dp=dp)


def _pack(v, scale):
    return np.concatenate([v.real, v.imag]) / np.concatenate([scale, scale])


def _unpack(y, scale):
    n = scale.size
    return (y[:n] + 1j * y[n:]) * scale


def _anderson(g, y0, tol, max_iter, depth=6, beta=0.5):
    """Anderson-accelerated damped fixed-point iteration y ← y + β·g(y) (type II, the last ``depth``
    differences, least squares): (y, converged with max |g(y)| < tol).  Near the onset of saturation the
    plain damped iteration needs 100–130 evaluations of the balance; this one needed 11–37."""
    Ys, Gs = [], []
    y = np.array(y0, float)
    for _ in range(max_iter):
        gy = g(y)
        if not np.all(np.isfinite(gy)):
            return y, False
        if float(np.max(np.abs(gy))) < tol:
            return y, True
        Ys.append(y.copy())
        Gs.append(gy)
        if len(Ys) > depth + 1:
            Ys.pop(0)
            Gs.pop(0)
        if len(Ys) > 1:
            dG = np.diff(np.array(Gs), axis=0).T
            dY = np.diff(np.array(Ys), axis=0).T
            gam = np.linalg.lstsq(dG, gy, rcond=None)[0]
            y = y + beta * gy - (dY + beta * dG) @ gam
        else:
            y = y + beta * gy
    return y, False


def _balance_harmonics(lp, ports, w, A, start, harmonics, tol=1e-6, max_iter=80, warm=None):
    """Multi-harmonic balance at ω from the fundamental-only balance ``start`` (its σ₀', σ₁', k_s).

    An Anderson-accelerated fixed-point iteration on the descriptors (:class:`_MultiHarmonic`), then
    Powell's hybrid method on their scaled residual if it has not settled.  ``warm``: the converged
    descriptors of a neighbouring frequency, tried first (frequency continuation); the start from the
    fundamental-only balance is the fallback.  Returns (outputs at ω, info, evaluations, converged);
    ``info["start"]`` says which start converged ("neighbour", "fundamental" or None).
    """
    mh = _MultiHarmonic(lp, ports, w, A, harmonics)
    v = np.zeros(mh.size, complex)
    v[:5] = [start[0], start[1], start[2], 1, 1]
    new, info = mh.phi(v)
    # scales: σ's by the rest values, gains by 1 (k_s by its start), injections by their element's fundamental
    Y1 = info["Y"][0]
    X1 = mh.solve(1, v, mh.matrices(v))[0]
    sc = [lp.f_const[1], lp.f_const[2], max(abs(start[2]), 1e-3), 1, 1]
    for _ in mh.ks_h[1:]:
        sc += [abs(start[2] * Y1["u"]), abs((new[0] + lp.spring_slope0) * Y1["x"]) + 1e-12,
               abs(mh.Cjp[0] @ X1) + 1e-30, abs(mh.Cjp[1] @ X1) + 1e-30]
    scale = np.array(sc, float)

    def resid(y):
        vv = _unpack(y, scale)
        return _pack(mh.phi(vv)[0] - vv, scale)
    how = None
    if warm is not None and np.shape(warm) == v.shape and np.all(np.isfinite(warm)):
        y, converged = _solve_balance(resid, _pack(np.asarray(warm, complex), scale), tol, max_iter)
        how = "neighbour" if converged else None
    if how is None:
        y, converged = _solve_balance(resid, _pack(v, scale), tol, max_iter)
        how = "fundamental" if converged else None
    v = _unpack(y, scale)
    _, info = mh.phi(v)
    info.update(descriptors=v, evaluations=mh.evaluations, start=how)
    return info["Y"][0], info, mh.evaluations, converged


def _solve_balance(resid, y0, tol, max_iter):
    """Anderson's fixed point from ``y0``, then Powell's hybrid method if it has not settled: (y, converged
    with max |resid(y)| < tol)."""
    from scipy.optimize import root
    y, converged = _anderson(resid, y0, tol, max_iter)
    if not converged:
        sol = root(resid, y, method="hybr", options={"xtol": tol * 1e-2})
        if np.all(np.isfinite(sol.x)) and float(np.max(np.abs(resid(sol.x)))) < tol:
            converged, y = True, sol.x
    return y, converged


def _check_amplitude(amplitude_v, v_max=10.0):
    a = float(amplitude_v)
    if not (math.isfinite(a) and 0 < a <= v_max):
        raise ValueError(f"amplitude_v = {amplitude_v!r} V is outside the valid range (0, {v_max:g}] V")
    return a


def describing_response(f_hz, amplitude_v, conditions: Conditions | None = None, params: ParameterSet | None = None,
                        loop: str = "closed", model_options: dict | None = None, harmonics: int = HARMONICS) -> dict:
    """Describing-function frequency response at set amplitude ``amplitude_v`` (see module docstring).

    Parameters
    ----------
    f_hz : array_like
        Frequencies [Hz] (> 0).
    amplitude_v : float
        Set-point amplitude V_set [V] (0 < A ≤ v_max), as in the thesis's sine tests (5 V base case).
    conditions : Conditions, optional
        Fluid, temperature [K], supply / return pressure [Pa].
    params : ParameterSet, optional
    loop : {"closed", "open"}
        ``"closed"``: x_volt/V_set; ``"open"``: the in-loop open loop V_F/B / err (thesis's OL).
    model_options : dict, optional
        Structural options (the friction law must be the default LuGre law).
    harmonics : int
        Highest odd harmonic K of the balance near and past the saturation of the PI output (1: the
        fundamental only, the earlier describing function; default 7).  Where the fundamental balance
        keeps the PI output below ``ONSET_FRACTION`` of its nearer limit (clip or stop), the
        fundamental-only balance is kept.

    Returns
    -------
    dict
        ``f_hz``, ``mag_db``, ``phase_deg`` (unwrapped) and ``response`` (complex) of the chosen loop;
        ``cl`` and ``ol`` (complex, both loops); ``amplitudes`` (per frequency: rod x_m, unsaturated PI
        output u_v, jet pipe x_jp_m, error_v), ``df`` (per frequency: friction stiffness/damping, spring
        stiffness, saturation_gain of u alone, chain_gain and chain_phase_deg of saturation and stop,
        flow_gain and flow_phase_deg of the receiver flows, chamber_mean_shift_pa, harmonics used),
        ``iterations``, ``converged``, ``amplitude_v``, ``loop``.
    """
    if loop not in LOOPS:
        raise ValueError(f"loop '{loop}' is unknown; valid: {', '.join(LOOPS)}")
    _check_harmonics(harmonics)
    f = np.atleast_1d(np.asarray(f_hz, float))
    if f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0) or np.any(f > 1e5):
        raise ValueError(f"f_hz = {f_hz!r} must be frequencies in (0, 1e5] Hz")
    lp, A = _setup(amplitude_v, conditions, params, model_options, harmonics)
    return _response(lp, f, A, harmonics, loop)[0]


def _check_harmonics(harmonics):
    if not (isinstance(harmonics, (int, np.integer)) and harmonics % 2 == 1 and 1 <= harmonics <= 15):
        raise ValueError(f"harmonics = {harmonics!r} is outside the valid range: an odd integer 1..15")


def _setup(amplitude_v, conditions, params, model_options, harmonics):
    """(loop, amplitude) after the checks of :func:`describing_response` (ValueError naming the input)."""
    _check_harmonics(harmonics)
    lp = _loop(conditions, params, model_options)
    A = _check_amplitude(amplitude_v, lp.v_max)
    if harmonics > 1 and lp.op.model.receiver_model != "momentum":
        raise ValueError(f"harmonics = {harmonics} needs the momentum receiver model (receiver_model "
                         f"'{lp.op.model.receiver_model}' has algebraic receiver pressures, which the "
                         f"receiver-flow describing function does not follow); use harmonics = 1 with it")
    return lp, A


def _response(lp, f, A, harmonics, loop, warm=None, ports=None):
    """:func:`describing_response` on a built loop: (result dict, warm, ports) with ``warm`` = (frequency,
    descriptors) of the lowest converged harmonic balance (to continue below ``f``) and ``ports`` to reuse."""
    n = f.size
    cl, ol = np.zeros(n, complex), np.zeros(n, complex)
    amps, dfs, its, conv = [None] * n, [None] * n, [0] * n, [False] * n
    # highest frequency first: where the harmonic balance runs, each frequency starts from the converged
    # descriptors of its higher neighbour (frequency continuation, like the campaign's descending chains);
    # from a cold start the balance did not converge below ≈ 0.6 Hz at −40 °C, 5 V (docs/linearisation.md §8)
    for i in np.argsort(-f, kind="stable"):
        fk = f[i]
        w = 2 * math.pi * fk
        Y, df, am, it, ok = _balance(lp, w, A)
        df.update(chain_phase_deg=0.0, flow_gain=1.0, flow_phase_deg=0.0, chamber_mean_shift_pa=0.0, harmonics=1)
        if harmonics > 1 and am["u_v"] > ONSET_FRACTION * min(lp.v_max, lp.x_lim / lp.h0):
            # near or past the clip or the stop: balance the odd harmonics up to K with the receiver-flow DF
            # (the harmonics of the error raise the peak of u above its fundamental: at 5 V the sweep
            # saturates from 8.8 Hz, the fundamental-only balance from 9.2 Hz)
            ports = _ports(lp) if ports is None else ports
            start = (df["friction_stiffness_n_per_m"] + df["spring_stiffness_n_per_m"],
                     df["friction_damping_ns_per_m"] - lp.f_const[4], df["chain_gain"])
            near = warm is not None and warm[0] / fk <= WARM_START_RATIO
            Yh, info, ev, okh = _balance_harmonics(lp, ports, w, A, start, harmonics,
                                                   warm=warm[1] if near else None)
            v = info["descriptors"]
            warm = (fk, v) if okh else warm
            Y = {k: val / A for k, val in Yh.items()}
            it, ok = it + ev, okh
            kc = df["spring_stiffness_n_per_m"]
            df.update(friction_stiffness_n_per_m=float(v[0].real) - kc, friction_damping_ns_per_m=float(v[1].real)
                      + lp.f_const[4], chain_gain=float(abs(v[2])), chain_phase_deg=float(np.degrees(np.angle(v[2]))),
                      flow_gain=float(abs(v[3])), flow_phase_deg=float(np.degrees(np.angle(v[3]))),
                      chamber_mean_shift_pa=float(info["dp"][0]), harmonics=int(harmonics),
                      saturation_gain=saturation_df(abs(Yh["u"]), lp.v_max))
            am = {"x_m": float(abs(Yh["x"])), "u_v": float(abs(Yh["u"])), "x_jp_m": float(abs(Yh["x_jp"])),
                  "error_v": float(abs(Yh["v_err"])), "u3_v": float(abs(info["Y"][1]["u"]))}
        df["start"] = info["start"] if df["harmonics"] > 1 else "small-signal"
        cl[i] = Y["x_volt"]
        ol[i] = Y["v_fb"] / Y["v_err"]
        amps[i], dfs[i], its[i], conv[i] = am, df, it, bool(ok)
    G = cl if loop == "closed" else ol
    return {"f_hz": f, "mag_db": 20 * np.log10(np.abs(G)), "phase_deg": np.degrees(np.unwrap(np.angle(G))),
            "response": G, "cl": cl, "ol": ol, "amplitudes": amps, "df": dfs, "iterations": its,
            "converged": conv, "amplitude_v": A, "loop": loop}, warm, ports


#: log-spaced frequencies of :func:`describing_margins` (and of ``ehsa bode --regime describing``)
DF_POINTS = 120
#: lowest frequency [Hz] the bandwidth search extends to when the DF closed loop is below −3 dB at ``f_min``
DF_BANDWIDTH_F_FLOOR = 1e-3
#: frequencies a decade of the grid that :func:`describing_margins` adds below ``f_min`` (a balance's
#: neighbour is then 0.08 decade away, close enough for the frequency continuation to start from it)
DF_POINTS_PER_DECADE_BELOW = 12
#: the search below ``f_min`` stops after this many harmonic balances in a row that did not converge (below
#: ≈ 0.03 Hz at −40 °C, 0.5–5 V the chain gain of the integrating PI runs to zero: the anti-windup, not
#: described, acts there, docs/linearisation.md §8)
DF_BELOW_MAX_FAILED = 3


def describing_margins(amplitude_v, conditions: Conditions | None = None, params: ParameterSet | None = None,
                       model_options: dict | None = None, f_min: float = 1.0, f_max: float = 2000.0,
                       points: int = DF_POINTS, harmonics: int = HARMONICS, return_response: bool = False,
                       bandwidth: bool = True) -> dict:
    """Gain / phase margin, bandwidth and resonance peak of the DF response at one set amplitude.

    The margins come from the in-loop DF open loop (each frequency with its own balanced amplitudes),
    sampled on ``points`` log-spaced frequencies and interpolated (:func:`analysis.frequency.sampled_margins`).
    Bandwidth and peak are defined as in the rest and sliding regimes (``analysis.margins``: relative to the
    closed loop's DC gain), here the unit gain that the PI's integral action gives a slow enough sine: the
    bandwidth is the last −3 dB crossing of |T_DF| (absolute), the peak the maximum of |T_DF| in dB on the
    ``points`` grid.

    **Below** ``f_min``: the in-loop open loop has the PI's integrator, so |L| grows without bound as the
    frequency falls; where it is below 0 dB at ``f_min`` (a gain crossover lies below) or the closed loop is
    already below −3 dB there (the actuator cannot follow that amplitude, e.g. MIL-PRF-83282 at −40 °C), the
    grid is extended downward a decade at a time (``DF_POINTS_PER_DECADE_BELOW`` frequencies a decade, each
    harmonic balance started from its converged higher neighbour) to ``DF_BANDWIDTH_F_FLOOR``, until neither
    holds at the lowest converged frequency; margins and bandwidth are taken on the whole grid.  If the
    closed loop never reaches −3 dB, ``bandwidth_hz`` is the floor, flagged as an upper bound
    (``bandwidth_upper_bound``).

    With ``bandwidth=False`` only the margins are wanted (the sizing's verification, ``design.verify``): the
    grid is extended below ``f_min`` only while a gain crossover lies below it (|L| < 1 at the lowest
    converged frequency), not for the closed loop's −3 dB crossing, and ``bandwidth_hz``,
    ``bandwidth_upper_bound``, ``bandwidth_f_min_hz`` and ``bandwidth_rel_f_min_hz`` are None
    (``margin_f_min_hz`` is the lowest frequency searched).  The margins equal those of the full search
    unless a phase crossover lies among the frequencies only the bandwidth search adds (below the lowest
    gain crossover, where |L| > 1).

    **Convergence**: a frequency whose harmonic balance did not converge is not used for any figure (left
    out of the interpolation) and is listed in ``not_converged_hz``.  A DF margin is the margin of the loop
    *at that amplitude*: the gain that would make the balanced loop oscillate, not a small-signal margin.

    Returns
    -------
    dict
        gain_margin_db, phase_margin_deg, gain_crossover_hz, phase_crossover_hz, bandwidth_hz,
        bandwidth_upper_bound, bandwidth_f_min_hz (lowest frequency of the grid), margin_f_min_hz (the
        same: the crossovers are searched down to it), bandwidth_rel_f_min_hz (relative to the level at
        ``f_min``: the nonlinear campaign's definition), resonance_peak_db, resonance_hz, amplitude_v,
        all_converged, not_converged_hz (sorted), n_frequencies (all grids), search_stopped_hz (the
        frequency where the search below ``f_min`` stopped after ``DF_BELOW_MAX_FAILED`` balances in a row
        did not converge with a crossover or the bandwidth still below it, else None), pi_corner_hz
        (K_i/(2π·K_p)) and crossover_below_pi_corner (the gain crossover lies below it, where the
        anti-windup, which the DF does not describe, acts: the margin is outside the DF's validity); with
        ``return_response`` also
        ``response`` (the :func:`describing_response` dict on the ``points`` grid) and ``response_below``
        (the same on the frequencies added below ``f_min``, or None).
    """
    from .frequency import sampled_bandwidth, sampled_margins
    if not (0 < f_min < f_max <= 1e5):
        raise ValueError(f"frequency range [{f_min!r}, {f_max!r}] Hz is invalid; valid: 0 < f_min < f_max <= 1e5")
    if not (isinstance(points, (int, np.integer)) and 8 <= points <= 5000):
        raise ValueError(f"points = {points!r} is outside the valid range 8..5000")
    lp, A = _setup(amplitude_v, conditions, params, model_options, harmonics)
    f = np.logspace(math.log10(f_min), math.log10(f_max), int(points))
    r, warm, ports = _response(lp, f, A, harmonics, "closed")
    half = 1.0 / math.sqrt(2.0)
    F, CL, OL, conv = f, np.asarray(r["cl"]), np.asarray(r["ol"]), np.asarray(r["converged"], bool)
    below = []

    def needs_lower():
        ok = np.flatnonzero(conv)
        if ok.size == 0:
            return True
        i0 = ok[0]
        return abs(OL[i0]) < 1.0 or (bandwidth and abs(CL[i0]) < half)
    step = 10 ** (-1.0 / DF_POINTS_PER_DECADE_BELOW)
    failed_in_row = 0
    while needs_lower() and F[0] > DF_BANDWIDTH_F_FLOOR * (1 + 1e-9) and failed_in_row < DF_BELOW_MAX_FAILED:
        fe = np.array([max(F[0] * step, DF_BANDWIDTH_F_FLOOR)])
        re_, warm, ports = _response(lp, fe, A, harmonics, "closed", warm=warm, ports=ports)
        below.append(re_)
        F = np.concatenate([fe, F])
        CL, OL = np.concatenate([re_["cl"], CL]), np.concatenate([re_["ol"], OL])
        conv = np.concatenate([np.asarray(re_["converged"], bool), conv])
        failed_in_row = 0 if conv[0] else failed_in_row + 1
    # only converged balances give figures; the others are reported
    out = sampled_margins(F[conv], OL[conv])
    Fc, CLc = F[conv], CL[conv]
    upper = not (CLc.size and abs(CLc[0]) >= half)
    # an upper bound: the closed loop is below −3 dB down to the lowest converged frequency
    out["bandwidth_hz"] = (float(Fc[0]) if Fc.size else None) if upper else sampled_bandwidth(Fc, CLc, ref=1.0)
    out["bandwidth_upper_bound"] = bool(upper)
    out["bandwidth_f_min_hz"] = float(Fc[0]) if Fc.size else float(F[0])
    out["margin_f_min_hz"] = float(Fc[0]) if Fc.size else float(F[0])
    # the search stopped where the balance stopped converging (DF_BELOW_MAX_FAILED in a row) with a
    # crossover or the bandwidth still below: the figure is then not established there
    out["search_stopped_hz"] = float(F[0]) if (failed_in_row >= DF_BELOW_MAX_FAILED and needs_lower()) else None
    # the nonlinear campaign's definition (thesis §3.2.2: relative to the lowest test frequency), for comparisons
    # with `ehsa sweep`; equal to ``bandwidth_hz`` where the closed loop follows the command at f_min
    ok_main = np.asarray(r["converged"], bool)
    out["bandwidth_rel_f_min_hz"] = sampled_bandwidth(f[ok_main], np.asarray(r["cl"])[ok_main])
    if not bandwidth:       # margins only: no closed-loop figure from a grid that was not searched for it
        for key in ("bandwidth_hz", "bandwidth_upper_bound", "bandwidth_f_min_hz", "bandwidth_rel_f_min_hz"):
            out[key] = None
    mag = np.where(ok_main, 20 * np.log10(np.abs(r["cl"])), np.nan)
    if np.any(ok_main):
        k = int(np.nanargmax(mag))
        out["resonance_peak_db"], out["resonance_hz"] = float(mag[k]), float(f[k])
    else:
        out["resonance_peak_db"] = out["resonance_hz"] = None
    # the conditional integration of the anti-windup is not described: its effect on the fundamental is small
    # above the PI corner K_i/(2π·K_p) (0.006 Hz for the thesis design), not below it
    P = lp.op.params
    out["pi_corner_hz"] = float(P["K_i"] / (2 * math.pi * P["K_p"])) if P["K_p"] > 0 else None
    out["crossover_below_pi_corner"] = bool(out["pi_corner_hz"] is not None and out["gain_crossover_hz"] is not None
                                            and out["gain_crossover_hz"] < out["pi_corner_hz"])
    out["amplitude_v"] = r["amplitude_v"]
    out["all_converged"] = bool(np.all(conv))
    out["not_converged_hz"] = [float(x) for x in np.sort(F[~conv])]
    out["n_frequencies"] = int(F.size)
    if return_response:
        out["response"] = r
        out["response_below"] = _join(below[::-1]) if below else None
    return out


def _join(parts):
    """One :func:`describing_response` dict from consecutive ones (ascending frequency blocks)."""
    out = dict(parts[0])
    for key in ("f_hz", "mag_db", "response", "cl", "ol"):
        out[key] = np.concatenate([p[key] for p in parts])
    for key in ("amplitudes", "df", "iterations", "converged"):
        out[key] = [x for p in parts for x in p[key]]
    G = out["response"]
    out["phase_deg"] = np.degrees(np.unwrap(np.angle(G)))
    return out
