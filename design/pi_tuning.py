"""PI tuning on the model (issue 7, item 4): Ziegler–Nichols reproduced automatically (thesis §2.6) and an
optimised PI (maximum closed-loop bandwidth under phase- and gain-margin constraints, Ipopt with exact
derivatives), compared on the nonlinear 1.5 mm step.

Model variant: the structural options of the sizing problem's default requirements (``include_load`` of
``design/requirements_default.toml``, read by :func:`default_model_options`; today ``include_load = true``, the
external load of §2.4.1 with its damping estimated at ζ = 0.1 — the printed 1e-5 N·s/m is an undamped 7 Hz
mode); ``model_options`` overrides it (e.g. ``{"include_load": False}``).

Ziegler–Nichols, closed-loop method (§2.6)
-----------------------------------------
With K_i = 0 the loop gain is exactly K_p times a K_p-independent transfer function: the PI output clip is
exactly linear at the centred point (slope 1 − O(e^{−v_max/w_sat})) and the centred equilibrium has e = 0, so
it does not move with K_p.  Hence the critical gain can be had two ways, and both are computed:

* the ZN experiment on the linearised closed loop: Brent's method on the largest real part of the closed-loop
  poles (the structurally connected ones, :func:`analysis.margins.structural_states`, which excludes the
  decoupled integrator state at K_i = 0 and the solenoid valve) as a function of K_p; T_0 = 2π/ω of the
  critical pair;
* the gain margin of the open loop: K_p0 = K_p·10^(GM/20), T_0 = 1/f_180.

Then K_p = 0.45·K_p0, T_i = T_0/1.2 and K_i = K_p/T_i (the controller is u = K_p·e + K_i·∫e).  The thesis
writes "K_i = T_0/1.2", which is the integral *time* T_i, not the gain.

A second, *nonlinear* ZN experiment (:func:`critical_gain_nonlinear`) repeats the thesis's procedure on the
full model: K_i = 0, a set-point step, K_p bisected until the oscillation is sustained.  It gives a very
different K_p0 for a 1.5 mm step: the Coulomb-friction tanh is a strong viscous damper for small velocities
(slope F·(1 + a)/v_coulomb) but not for the large-velocity oscillation a 1.5 mm step excites, so the
large-signal loop is much closer to instability than the small-signal one.  Its bracket is centred on the
"large-amplitude" linearisation (v_coulomb at the registry's upper bound, i.e. the friction damper removed).

Optimised PI
------------
Maximise the closed-loop −3 dB bandwidth (x_set → x) with K_p, K_i as the only variables, subject to
PM ≥ 60° and GM ≥ 8 dB on the open loop, in the frequency-domain formulation of
:class:`design.problem.SizingProblem` (same linearisation ``_lin_fn`` and real-arithmetic ``freq_response``):
the crossover frequencies are NLP variables with |L(jω_c)|² = 1, Im L(jω_c) ≤ 0, Re L(jω_c) ≥ −cos PM,
Im L(jω_180) = 0, −10^(−GM/20) ≤ Re L(jω_180) < 0, ω_180 ≥ 1.05·ω_c, and the bandwidth a variable with
|T(j s_k ω_b)|²/|T(0)|² ≥ ½ on a grid s_k ∈ (0, 1].  Bandwidth rather than ITAE on the 1.5 mm step: that step
saturates the PI output (|K_p·e| ≫ v_max for any useful K_p) and is limited by the jet-pipe flow, so its ITAE
says little about the gains (and a simulation inside the NLP would cost two orders of magnitude more), whereas
the small-signal bandwidth is the figure the requirements table sets.  ``robust=True`` imposes the same margins
on the large-amplitude linearisation as well.  The equilibrium does not depend on the gains (e = 0 at the
centred point), so it is solved once and the NLP has 2 + 2·(scenarios) + 1 variables (plus the eigenpair of
the pole-margin constraint when it is needed, see :class:`OptimalPI`).  After Ipopt every candidate is re-checked
by the analysis code (``analysis.linearise`` + ``analysis.margins``), including every closed-loop pole.

Units: K_p [V/V], K_i [1/s], T_0/T_i [s], frequencies [Hz] in the results; the step is 1.5 mm, 0.2 s.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.optimize

from analysis import margins
from analysis.linearise import closed_loop, open_loop
from analysis.simulation import Conditions, equilibrium, get_model, simulate
from ehsa_sym.parameters import REGISTRY, ParameterSet

from .problem import BW_GRID, SizingProblem, freq_response, linear_state_names

__all__ = ["default_model_options", "GainSet", "with_gains", "ZieglerNichols", "ziegler_nichols", "critical_gain_nonlinear",
           "OptimalPI", "evaluate_pi", "step_response", "tune_pi", "PITuningResult", "closed_loop_max_real_part"]



def default_model_options() -> dict:
    """Structural model options of the default sizing requirements (``include_load``)."""
    from .requirements import load_requirements
    return dict(include_load=bool(load_requirements().include_load))

PRINTED = (32.474, 1.27)          # thesis data file: Ka, Ki
STEP_AMPLITUDE = 1.5e-3
STEP_T_END = 0.2
_KP_S, _KI_S = 100.0, 1000.0      # NLP scaling of K_p [V/V] and K_i [1/s]
_W_UNIT = 2 * math.pi * 100.0     # NLP scaling of the frequencies
LOW_GRID = (1e-3, 1e-2, 3e-2)     # extra bandwidth grid points below BW_GRID (the integrator region)


class GainSet(ParameterSet):
    """A ParameterSet whose K_p and K_i ranges are widened to [0, 1e4] V/V and [0, 1e6] 1/s.

    The registry caps K_i at 1e4 1/s, below the Ziegler–Nichols gain of the small-signal loop
    (≈ 7.7e4 1/s); every other parameter is validated by the registry as usual.
    """
    WIDE = {"K_p": (0.0, 1e4), "K_i": (0.0, 1e6)}

    @staticmethod
    def _check(name, value):
        if name in GainSet.WIDE:
            lo, hi = GainSet.WIDE[name]
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"parameter '{name}' = {value!r} is not a number") from None
            if not math.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"parameter '{name}' = {v:g} is outside the valid range [{lo:g}, {hi:g}]")
            return v
        return ParameterSet._check(name, value)

    def with_values(self, **kw) -> "GainSet":
        d = dict(self._values)
        d.update(kw)
        return GainSet(d)


def with_gains(params: ParameterSet, kp: float, ki: float) -> ParameterSet:
    """``params`` with K_p, K_i replaced (a :class:`GainSet` when a gain leaves the registry range)."""
    inside = all(REGISTRY[n].bounds[0] <= v <= REGISTRY[n].bounds[1] for n, v in (("K_p", kp), ("K_i", ki)))
    if inside and type(params) is ParameterSet:
        return params.with_values(K_p=float(kp), K_i=float(ki))
    return GainSet(params.to_dict()).with_values(K_p=float(kp), K_i=float(ki))


def _large_amplitude(params: ParameterSet) -> ParameterSet:
    """The seal friction as a sliding rod sees it: no stiffness or damper at rest.

    LuGre law (the default): bristle stiffness σ₀ at its registry lower bound and micro-damping σ₁ = 0, so
    friction acts only through its viscous slope σ₂ (the sliding regime of large signals); tanh law:
    v_coulomb at its registry upper bound (slope F(1+a)/v_c 50× smaller).  Both are set, so either law
    gets its large-amplitude variant.
    """
    return params.with_values(v_coulomb=REGISTRY["v_coulomb"].bounds[1], sigma0=REGISTRY["sigma0"].bounds[0],
                              sigma1=0.0)


# ------------------------------------------------------------------------------------------------
# linear figures of one PI
# ------------------------------------------------------------------------------------------------

def closed_loop_max_real_part(conditions, params, model_options=None):
    """(max real part, that pole) of the structurally connected closed-loop poles V_set → x_volt."""
    cl = closed_loop(conditions, params, model_options=(default_model_options() if model_options is None else dict(model_options)))
    S = margins.structural_states(cl)
    A = np.asarray(cl.A, float)[np.ix_(S, S)]
    ev = np.linalg.eigvals(A)
    k = int(np.argmax(ev.real))
    return float(ev[k].real), complex(ev[k])


def evaluate_pi(kp, ki, conditions=None, params=None, model_options=None, large_amplitude=True) -> dict:
    """Margins (open loop), bandwidth and poles (closed loop) of one PI by the analysis code."""
    conditions = Conditions() if conditions is None else conditions
    opts = (default_model_options() if model_options is None else dict(model_options))
    base = conditions.apply(ParameterSet() if params is None else params)
    out = {"K_p": float(kp), "K_i": float(ki), "T_i_s": (float(kp / ki) if ki > 0 else None)}
    scen = [("", base)] + ([("large_amplitude_", _large_amplitude(base))] if large_amplitude else [])
    for prefix, ps0 in scen:
        ps = with_gains(ps0, kp, ki)
        mo = margins.analyse(open_loop(conditions, ps, model_options=opts), loop=True)
        cl = closed_loop(conditions, ps, model_options=opts)
        mc = margins.analyse(cl, loop=False)
        allp = np.linalg.eigvals(np.asarray(cl.A, float))
        out.update({
            f"{prefix}phase_margin_deg": mo.phase_margin_deg, f"{prefix}gain_margin_db": mo.gain_margin_db,
            f"{prefix}gain_crossover_hz": mo.gain_crossover_hz, f"{prefix}phase_crossover_hz": mo.phase_crossover_hz,
            f"{prefix}bandwidth_hz": mc.bandwidth_hz, f"{prefix}resonance_peak_db": mc.resonance_peak_db,
            f"{prefix}max_pole_real": float(np.max(allp.real)),
            f"{prefix}stable": bool(np.all(allp.real < 0)),
        })
        if not prefix:
            slow = min(allp, key=lambda p: abs(p.real))
            out["slowest_pole"] = {"re": float(slow.real), "im": float(slow.imag)}
    return out


# ------------------------------------------------------------------------------------------------
# Ziegler–Nichols
# ------------------------------------------------------------------------------------------------

@dataclass
class ZieglerNichols:
    """Critical gain and period and the ZN PI gains (u = K_p·e + K_i·∫e)."""
    kp0: float
    f0_hz: float
    t0_s: float
    kp: float
    ti_s: float
    ki: float
    method: str
    kp0_from_gain_margin: float | None = None
    f180_hz_from_gain_margin: float | None = None
    max_real_part: dict = field(default_factory=dict)     # "0.98", "1.00", "1.02" → max Re at that K_p/K_p0
    thesis_literal_ki: float | None = None                 # "K_i = T_0/1.2" read literally
    notes: list = field(default_factory=list)
    nonlinear_runs: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"kp0": self.kp0, "f0_hz": self.f0_hz, "t0_s": self.t0_s, "kp": self.kp, "ti_s": self.ti_s,
                "ki": self.ki, "method": self.method, "kp0_from_gain_margin": self.kp0_from_gain_margin,
                "f180_hz_from_gain_margin": self.f180_hz_from_gain_margin,
                "max_real_part": dict(self.max_real_part), "thesis_literal_ki": self.thesis_literal_ki,
                "ki_inside_registry": bool(REGISTRY["K_i"].bounds[0] <= self.ki <= REGISTRY["K_i"].bounds[1]),
                "notes": list(self.notes), "nonlinear_runs": list(self.nonlinear_runs)}


def _zn_gains(kp0, t0):
    kp = 0.45 * kp0
    ti = t0 / 1.2
    return kp, ti, kp / ti


def ziegler_nichols(conditions=None, params=None, model_options=None, large_amplitude=False) -> ZieglerNichols:
    """ZN critical gain K_p0 and period T_0 of the linearised loop (K_i = 0), and the ZN PI.

    ``large_amplitude=True`` does it on the linearisation with the friction damper removed (v_coulomb at
    its upper bound), the describing-function limit of an oscillation much faster than v_coulomb.
    """
    conditions = Conditions() if conditions is None else conditions
    opts = (default_model_options() if model_options is None else dict(model_options))
    base = conditions.apply(ParameterSet() if params is None else params)
    if large_amplitude:
        base = _large_amplitude(base)
    # (1) gain margin at K_p = 1, K_i = 0: the loop is K_p times this one
    m1 = margins.analyse(open_loop(conditions, with_gains(base, 1.0, 0.0), model_options=opts), loop=True)
    if m1.gain_margin_db is None:
        raise ValueError("the open loop has no phase crossover: no finite critical gain")
    kp0_gm = 10 ** (m1.gain_margin_db / 20.0)

    def g(kp):
        return closed_loop_max_real_part(conditions, with_gains(base, kp, 0.0), opts)[0]

    # (2) the ZN experiment on the linear closed loop: max Re(pole) = 0
    a, b = 0.9 * kp0_gm, 1.1 * kp0_gm
    ga, gb = g(a), g(b)
    for _ in range(20):
        if ga < 0 < gb:
            break
        if ga >= 0:
            a, ga = a / 1.5, g(a / 1.5)
        if gb <= 0:
            b, gb = b * 1.5, g(b * 1.5)
    else:
        raise ValueError("no sign change of the closed-loop pole real part: no critical gain found")
    kp0 = scipy.optimize.brentq(g, a, b, xtol=1e-10 * kp0_gm, rtol=1e-12)
    re0, pole0 = closed_loop_max_real_part(conditions, with_gains(base, kp0, 0.0), opts)
    w0 = abs(pole0.imag)
    t0 = 2 * math.pi / w0
    kp, ti, ki = _zn_gains(kp0, t0)
    zn = ZieglerNichols(kp0=kp0, f0_hz=w0 / (2 * math.pi), t0_s=t0, kp=kp, ti_s=ti, ki=ki,
                        method="linear (large-amplitude: friction damper removed)" if large_amplitude else "linear",
                        kp0_from_gain_margin=kp0_gm, f180_hz_from_gain_margin=m1.phase_crossover_hz,
                        max_real_part={"0.98": g(0.98 * kp0), "1.00": re0, "1.02": g(1.02 * kp0)},
                        thesis_literal_ki=t0 / 1.2)
    rel = abs(kp0 - kp0_gm) / kp0
    zn.notes.append(f"K_p0 by the pole real part {kp0:.6g} vs K_p·10^(GM/20) {kp0_gm:.6g} (rel. diff {rel:.1e}): "
                    "the loop gain scales with K_p alone")
    if not REGISTRY["K_i"].bounds[0] <= ki <= REGISTRY["K_i"].bounds[1]:
        zn.notes.append(f"ZN K_i = {ki:.4g} 1/s is outside the registry range {REGISTRY['K_i'].bounds} of K_i")
    return zn


def _oscillation(res, amplitude, n_windows=8):
    """Half peak-to-peak of x per window, growth ratio of the last two windows, dominant frequency."""
    t, x = res.t, res["x"]
    edges = np.linspace(t[0], t[-1], n_windows + 1)
    amps = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = x[(t >= a) & (t <= b)]
        amps.append(0.5 * float(seg.max() - seg.min()))
    tail = x[t >= 0.5 * t[-1]]
    tail = tail - np.polyval(np.polyfit(np.arange(tail.size), tail, 1), np.arange(tail.size))
    f = np.fft.rfftfreq(tail.size, t[1] - t[0])
    F = np.abs(np.fft.rfft(tail))
    f_dom = float(f[1 + int(np.argmax(F[1:]))]) if tail.size > 4 else float("nan")
    growth = amps[-1] / amps[-2] if amps[-2] > 0 else float("inf")
    sustained = bool(growth >= 0.97 and amps[-1] > 1e-4 * abs(amplitude))
    return {"window_amplitudes_m": amps, "growth": growth, "sustained": sustained, "frequency_hz": f_dom,
            "amplitude_m": amps[-1]}


def critical_gain_nonlinear(amplitude=STEP_AMPLITUDE, conditions=None, params=None, model_options=None,
                            t_end=0.08, kp_lo=None, kp_hi=None, iterations=6) -> ZieglerNichols:
    """The thesis's ZN experiment on the nonlinear model: K_i = 0, a set-point step of ``amplitude`` [m],
    K_p bisected (geometrically) until the oscillation is sustained (last-window amplitude ≥ 0.97 × the
    previous one and above 1e-4 of the step).  Bracket default: 0.8–1.25 × the large-amplitude linear K_p0
    (widened if it does not bracket)."""
    conditions = Conditions() if conditions is None else conditions
    opts = (default_model_options() if model_options is None else dict(model_options))
    base = conditions.apply(ParameterSet() if params is None else params)
    if kp_lo is None or kp_hi is None:
        est = ziegler_nichols(conditions, base, opts, large_amplitude=True).kp0
        kp_lo = 0.8 * est if kp_lo is None else kp_lo
        kp_hi = 1.25 * est if kp_hi is None else kp_hi
    if not 0 < kp_lo < kp_hi:
        raise ValueError(f"bracket [{kp_lo:g}, {kp_hi:g}] for K_p0 is invalid")
    runs = []

    def run(kp):
        res = simulate(_step(amplitude), t_end=t_end, conditions=conditions, params=with_gains(base, kp, 0.0),
                       dt_out=1e-5, model_options=opts, scenario=f"ZN K_p = {kp:.4g}")
        o = _oscillation(res, amplitude)
        runs.append({"kp": float(kp), "sustained": o["sustained"], "growth": o["growth"],
                     "amplitude_m": o["amplitude_m"], "frequency_hz": o["frequency_hz"]})
        return o

    lo, hi = run(kp_lo), run(kp_hi)
    for _ in range(4):
        if not lo["sustained"] and hi["sustained"]:
            break
        if lo["sustained"]:
            kp_lo /= 1.5
            lo = run(kp_lo)
        if not hi["sustained"]:
            kp_hi *= 1.5
            hi = run(kp_hi)
    else:
        raise ValueError(f"no sustained oscillation bracketed for the {amplitude * 1e3:g} mm step")
    for _ in range(iterations):
        mid = math.sqrt(kp_lo * kp_hi)
        o = run(mid)
        if o["sustained"]:
            kp_hi, hi = mid, o
        else:
            kp_lo, lo = mid, o
    kp0 = math.sqrt(kp_lo * kp_hi)
    f0 = hi["frequency_hz"]
    t0 = 1.0 / f0
    kp, ti, ki = _zn_gains(kp0, t0)
    zn = ZieglerNichols(kp0=kp0, f0_hz=f0, t0_s=t0, kp=kp, ti_s=ti, ki=ki,
                        method=f"nonlinear simulation, {amplitude * 1e3:g} mm step", thesis_literal_ki=t0 / 1.2,
                        nonlinear_runs=runs)
    zn.notes.append(f"K_p0 bracketed in [{kp_lo:.4g}, {kp_hi:.4g}] (geometric mean taken); T_0 from the dominant "
                    f"frequency of the sustained run at K_p = {kp_hi:.4g}")
    return zn


def _step(amplitude):
    from analysis.signals import Step
    return Step(amplitude)


# ------------------------------------------------------------------------------------------------
# optimised PI
# ------------------------------------------------------------------------------------------------

def _margins(pm, gm, pole):
    """Defaults of the phase margin [deg], gain margin [dB] and pole margin [1/s]: the shipped requirements."""
    if pm is None or gm is None or pole is None:
        from .requirements import load_requirements
        req = load_requirements()
        pm = req.phase_margin_deg if pm is None else pm
        gm = req.gain_margin_db if gm is None else gm
        pole = req.pole_margin if pole is None else pole
    return float(pm), float(gm), float(pole)


class OptimalPI:
    """max f_bw over (K_p, K_i) s.t. PM ≥ pm, GM ≥ gm (on the nominal loop, and with ``robust`` on the
    large-amplitude loop too) and every closed-loop pole left of −pole_margin.  Build once; ``solve`` from any
    start.

    The pole margin: the margins and the magnitude grid do not stop the PI integrator pole from creeping to
    the origin (for the bandwidth objective K_i only costs phase, so without it K_i runs to its lower bound and
    the integrator time constant becomes hours).  It is imposed as an eigenpair constraint on the slowest real
    closed-loop pole, A·v = λ·v with v_I = 1 and λ ≤ −pole_margin — but only when the optimum without it
    violates the margin (checked on every eigenvalue of the closed loop), because a real eigenpair cannot
    follow the integrator pole once it merges with another real pole into a complex pair, which would cut the
    feasible set needlessly.
    """

    def __init__(self, conditions=None, params=None, model_options=None, phase_margin_deg=None,
                 gain_margin_db=None, robust=False, kp_bounds=(1.0, 1000.0), ki_bounds=(0.01, 1e4),
                 pole_margin=None, bw_grid=LOW_GRID + BW_GRID, hessian="exact", corners=None, regimes=None,
                 bandwidth_regimes=None):
        phase_margin_deg, gain_margin_db, pole_margin = _margins(phase_margin_deg, gain_margin_db, pole_margin)
        if not (math.isfinite(phase_margin_deg) and 0 <= phase_margin_deg < 90):
            raise ValueError(f"phase margin {phase_margin_deg:g}° is outside the valid range [0, 90)")
        if not (math.isfinite(gain_margin_db) and 0 <= gain_margin_db <= 60):
            raise ValueError(f"gain margin {gain_margin_db:g} dB is outside the valid range [0, 60]")
        for (lo, hi), n in ((kp_bounds, "K_p"), (ki_bounds, "K_i")):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"bounds for {n} [{lo:g}, {hi:g}] are invalid (need 0 < lower < upper)")
        if not (math.isfinite(pole_margin) and pole_margin >= 0):
            raise ValueError(f"pole margin {pole_margin!r} 1/s is invalid (need ≥ 0)")
        self.conditions = Conditions() if conditions is None else conditions
        self.opts = (default_model_options() if model_options is None else dict(model_options))
        self.base = self.conditions.apply(ParameterSet() if params is None else params)
        self.pm, self.gm, self.robust = float(phase_margin_deg), float(gain_margin_db), bool(robust)
        self.pole_margin = float(pole_margin)
        self.kp_bounds, self.ki_bounds = tuple(kp_bounds), tuple(ki_bounds)
        self.bw_grid = tuple(bw_grid)
        self.hessian = hessian
        fl = self.conditions.fluid
        mc = get_model(drive="closed", fluid=fl, **self.opts)
        mo = get_model(drive="open", fluid=fl, **self.opts)
        self.mc = mc
        self.lin_c = SizingProblem._lin_fn(mc, "x_set_c0", "x")
        self.lin_o = SizingProblem._lin_fn(mo, "v_err_in", "v_fb")
        # scenarios: (name, parameters, closed-loop model, open-loop model, bandwidth imposed there)
        self.scenarios = [("nominal", self.base, mc, mo, True)]
        if robust:
            self.scenarios.append(("large_amplitude", _large_amplitude(self.base), mc, mo, False))
        # the envelope (issue 11): margins and bandwidth at every corner and regime, so the bandwidth maximised
        # is the worst corner's and regime's; the pole-margin eigenpair stays on the nominal scenario (the
        # other scenarios' poles are re-checked after the solve, :meth:`solve` reports them)
        self.corners = list(corners or [])
        self.regimes = list(regimes or (["rest"] if not corners else ["rest", "sliding"]))
        for rg in self.regimes:
            if rg not in ("rest", "sliding"):
                raise ValueError(f"regime {rg!r} is unknown; valid: rest, sliding")
        for c in self.corners:
            for rg in self.regimes:
                o = dict(self.opts, **({"friction_law": "viscous"} if rg == "sliding" else {}))
                mcs = get_model(drive="closed", fluid=c.fluid, **o)
                mos = get_model(drive="open", fluid=c.fluid, **o)
                lab = f"{c.fluid.replace('MIL-PRF-', '')} {c.temperature - 273.15:+.0f} °C " \
                      f"{c.supply_pressure / 1e6:g}/{c.return_pressure / 1e6:g} MPa {rg}"
                bw_here = bandwidth_regimes is None or rg in bandwidth_regimes
                self.scenarios.append((lab, c.apply(ParameterSet() if params is None else params), mcs, mos, bw_here))
        if "sliding" in self.regimes and not self.corners:
            o = dict(self.opts, friction_law="viscous")
            self.scenarios.append(("nominal sliding", self.base, get_model(drive="closed", fluid=fl, **o),
                                   get_model(drive="open", fluid=fl, **o), True))
        self.ns = len(self.scenarios)
        lin_states = linear_state_names(mc)
        self.n = len(lin_states)
        self.i_I = lin_states.index("I_pi")
        self.i_va = lin_states.index("s_va")
        # equilibria: independent of K_p, K_i (e = 0 at the centred point), solved once
        self.w = []
        for _, ps, mcs, _, _ in self.scenarios:
            x0, z0 = equilibrium(mcs, ps, mcs.input_vector())
            self.w.append(np.concatenate([x0, z0]))
        k = ca.MX.sym("k", 2)
        self._p = []
        for _, ps, mcs, _, _ in self.scenarios:
            ip, ii = mcs.param_names.index("K_p"), mcs.param_names.index("K_i")
            pv = [ca.MX(v) for v in mcs.parameter_vector(ps)]
            pv[ip], pv[ii] = k[0] * _KP_S, k[1] * _KI_S
            self._p.append(ca.vertcat(*pv))
        self._k = k
        self.p_fn = ca.Function("p_of_k", [k], [self._p[0]])
        self._solvers = {}

    # -------------------------------------------------------------------------------------------
    def _build(self, with_pole: bool):
        if with_pole in self._solvers:
            return self._solvers[with_pole]
        k, ns, n = self._k, self.ns, self.n
        wc = ca.MX.sym("wc", ns)
        w180 = ca.MX.sym("w180", ns)
        fbw = ca.MX.sym("fbw")
        g, lbg, ubg, names = [], [], [], []

        def add(e, lo, hi, name):
            g.append(e)
            lbg.append(lo)
            ubg.append(hi)
            names.append(name)

        extra = []
        for s, (sname, _, mcs, mos, bw_here) in enumerate(self.scenarios):
            p, w = self._p[s], ca.DM(self.w[s])
            Ao, Bo, Co, Do = SizingProblem._lin_fn(mos, "v_err_in", "v_fb")(w, p)
            re_c, im_c = freq_response(Ao, Bo, Co, Do, wc[s] * _W_UNIT)
            add(re_c * re_c + im_c * im_c, 1.0, 1.0, f"{sname}:gain_crossover")
            add(im_c, -ca.inf, 0.0, f"{sname}:crossover_phase_quadrant")
            add(re_c, -math.cos(math.radians(self.pm)), ca.inf, f"{sname}:phase_margin")
            re_p, im_p = freq_response(Ao, Bo, Co, Do, w180[s] * _W_UNIT)
            add(im_p, 0.0, 0.0, f"{sname}:phase_crossover")
            add(re_p, -10 ** (-self.gm / 20), -1e-6, f"{sname}:gain_margin")
            add(w180[s] - 1.05 * wc[s], 0.0, ca.inf, f"{sname}:crossover_order")
            if bw_here:
                Ac, Bc, Cc, Dc = SizingProblem._lin_fn(mcs, "x_set_c0", "x")(w, p)
                T0 = Dc - ca.mtimes(Cc, ca.solve(Ac, Bc, "lapacklu", {}))
                for sk in self.bw_grid:
                    re, im = freq_response(Ac, Bc, Cc, Dc, _W_UNIT * fbw * sk)
                    add((re * re + im * im) / (T0 * T0), 0.5, ca.inf, f"{sname}:bandwidth_{sk:g}")
            if s == 0:
                if with_pole:
                    lam = ca.MX.sym("lam")
                    vec = ca.MX.sym("vec", n)
                    extra = [lam, vec]
                    A_ref = np.array(ca.DM(self.lin_c(ca.DM(self.w[0]),
                                                      self.p_fn(np.array([PRINTED[0] / _KP_S, PRINTED[1] / _KI_S])))[0]))
                    rs = 1.0 / np.maximum(np.max(np.abs(A_ref), axis=1), 1.0)
                    res = ca.mtimes(ca.diag(ca.DM(rs)), ca.mtimes(Ac, vec) - lam * vec)
                    for r in range(n):
                        add(res[r], 0.0, 0.0, "integrator_eigenpair")
        xv = ca.vertcat(k, wc, w180, fbw, *extra)
        o = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 300,
             "ipopt.tol": 1e-9, "ipopt.acceptable_tol": 1e-7, "ipopt.mu_strategy": "adaptive"}
        if self.hessian != "exact":
            o["ipopt.hessian_approximation"] = "limited-memory"
        solver = ca.nlpsol("pi_tuning" + ("_pole" if with_pole else ""), "ipopt", {"x": xv, "f": -fbw,
                                                                                    "g": ca.vertcat(*g)}, o)
        out = (solver, names, np.array(lbg, float), np.array(ubg, float))
        self._solvers[with_pole] = out
        return out

    def _x0(self, kp, ki, with_pole):
        fc, f180 = [], []
        for _, ps, mcs, mos, _ in self.scenarios:
            A, B, C, D = (np.array(ca.DM(M)) for M in SizingProblem._lin_fn(mos, "v_err_in", "v_fb")(
                ca.DM(self.w[len(fc)]), mos.parameter_vector(with_gains(ps, kp, ki))))
            from .problem import _crossovers
            f_c, f_180 = _crossovers(A, B, C, D)
            m = type("M", (), {"gain_crossover_hz": f_c, "phase_crossover_hz": f_180})
            fc.append((m.gain_crossover_hz or 30.0) / 100.0)
            f180.append((m.phase_crossover_hz or 300.0) / 100.0)
        mc = margins.analyse(closed_loop(self.conditions, with_gains(self.base, kp, ki), model_options=self.opts),
                             loop=False)
        x0 = [kp / _KP_S, ki / _KI_S, *fc, *f180, (mc.bandwidth_hz or 30.0) / 100.0]
        if with_pole:
            lam, vec = self._integrator_pole(kp, ki)
            x0 += [lam, *vec]
        return np.array(x0)

    def _closed_A(self, kp, ki):
        return np.array(ca.DM(self.lin_c(ca.DM(self.w[0]), self.p_fn(np.array([kp / _KP_S, ki / _KI_S])))[0]))

    def _integrator_pole(self, kp, ki):
        """The slowest real closed-loop pole other than the (fixed) solenoid-valve pole, with its eigenvector
        normalised to I_pi = 1 (scaled states)."""
        ev, V = np.linalg.eig(self._closed_A(kp, ki))
        best = None
        for j in range(ev.size):
            v = V[:, j]
            vmax = np.max(np.abs(v))
            if abs(ev[j].imag) > 1e-9 * max(1.0, abs(ev[j])) or abs(v[self.i_I]) < 1e-6 * vmax:
                continue
            if abs(v[self.i_va]) > 0.5 * vmax:
                continue
            if best is None or ev[j].real > ev[best].real:
                best = j
        if best is None:
            raise ValueError("no real integrator pole found at the starting gains")
        return float(ev[best].real), np.real(V[:, best] / V[self.i_I, best])

    def _solve_once(self, kp0, ki0, with_pole):
        solver, names, lbg, ubg = self._build(with_pole)
        ns, n = self.ns, self.n
        lbx = [self.kp_bounds[0] / _KP_S, self.ki_bounds[0] / _KI_S, *[0.001] * ns, *[0.001] * ns, 0.01]
        ubx = [self.kp_bounds[1] / _KP_S, self.ki_bounds[1] / _KI_S, *[100.0] * ns, *[100.0] * ns, 50.0]
        if with_pole:
            lbx += [-1e6] + [-np.inf] * n
            ubx += [-self.pole_margin] + [np.inf] * n
            lbx[-n + self.i_I] = ubx[-n + self.i_I] = 1.0
        lbx, ubx = np.array(lbx, float), np.array(ubx, float)
        x0 = np.clip(self._x0(kp0, ki0, with_pole), lbx, ubx)
        t0 = time.perf_counter()
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        dt = time.perf_counter() - t0
        st = solver.stats()
        x = np.array(sol["x"]).ravel()
        gv = np.array(sol["g"]).ravel()
        lam_g = np.array(sol["lam_g"]).ravel()
        lam_x = np.array(sol["lam_x"]).ravel()
        active = []
        for nm, v, lo, hi, mu in zip(names, gv, lbg, ubg, lam_g):
            if lo == hi:
                continue
            if (np.isfinite(lo) and abs(v - lo) <= 1e-6 * max(1, abs(lo))) or \
               (np.isfinite(hi) and abs(v - hi) <= 1e-6 * max(1, abs(hi))):
                active.append({"name": nm, "value": float(v), "multiplier": float(mu)})
        ipole = 3 + 2 * ns
        if with_pole and abs(x[ipole] + self.pole_margin) <= 1e-6 * max(1.0, self.pole_margin):
            active.append({"name": "pole_margin", "value": float(x[ipole]), "multiplier": float(lam_x[ipole])})
        for i, (nm, lo, hi) in enumerate((("K_p", *self.kp_bounds), ("K_i", *self.ki_bounds))):
            s = _KP_S if i == 0 else _KI_S
            if abs(x[i] * s - lo) <= 1e-6 * lo or abs(x[i] * s - hi) <= 1e-6 * hi:
                active.append({"name": f"bound:{nm}", "value": float(x[i] * s), "multiplier": float(lam_x[i])})
        return {"status": st.get("return_status", "unknown"), "success": bool(st.get("success", False)),
                "iterations": int(st.get("iter_count", -1)), "solve_time_s": dt,
                "K_p": float(x[0] * _KP_S), "K_i": float(x[1] * _KI_S),
                "bandwidth_hz_nlp": float(x[2 + 2 * ns] * 100.0),
                "gain_crossover_hz_nlp": [float(v * 100) for v in x[2:2 + ns]],
                "phase_crossover_hz_nlp": [float(v * 100) for v in x[2 + ns:2 + 2 * ns]],
                "integrator_pole_nlp": float(x[ipole]) if with_pole else None,
                "pole_constraint": bool(with_pole), "active_constraints": active}

    def solve(self, kp0=PRINTED[0], ki0=PRINTED[1]) -> dict:
        """Solve from (kp0, ki0); adds the pole-margin eigenpair constraint if the first optimum needs it."""
        first = self._solve_once(kp0, ki0, with_pole=False)
        stages = [first]
        max_re = float(np.max(np.linalg.eigvals(self._closed_A(first["K_p"], first["K_i"])).real))
        first["max_pole_real"] = max_re
        res = first
        if max_re > -self.pole_margin * (1 - 1e-6):
            res = self._solve_once(first["K_p"], first["K_i"], with_pole=True)
            res["max_pole_real"] = float(np.max(np.linalg.eigvals(self._closed_A(res["K_p"], res["K_i"])).real))
            stages.append(res)
        out = dict(res)
        out.update({"iterations": sum(s["iterations"] for s in stages),
                    "solve_time_s": sum(s["solve_time_s"] for s in stages),
                    "stages": [{k: s[k] for k in ("status", "iterations", "K_p", "K_i", "bandwidth_hz_nlp",
                                                  "max_pole_real", "pole_constraint")} for s in stages],
                    "robust": self.robust,
                    "constraints": {"phase_margin_deg": self.pm, "gain_margin_db": self.gm,
                                    "pole_margin_per_s": self.pole_margin}})
        out["success"] = all(s["success"] for s in stages)
        kp, ki = out["K_p"], out["K_i"]
        out["scenarios"] = []
        for (name, ps, mcs, mos, _), w in zip(self.scenarios, self.w):
            A = np.array(ca.DM(SizingProblem._lin_fn(mcs, "x_set_c0", "x")(
                ca.DM(w), mcs.parameter_vector(with_gains(ps, kp, ki)))[0]))
            names = linear_state_names(mcs)
            keep = [i for i, n in enumerate(names) if n != "s_va"]
            out["scenarios"].append({"name": name, "max_pole_real": float(np.max(np.linalg.eigvals(
                A[np.ix_(keep, keep)]).real))})
        return out


# ------------------------------------------------------------------------------------------------
# step responses and the whole comparison
# ------------------------------------------------------------------------------------------------

def step_response(kp, ki, conditions=None, params=None, model_options=None, amplitude=STEP_AMPLITUDE,
                  t_end=STEP_T_END, dt_out=2e-5):
    """Nonlinear step of ``amplitude`` [m]: (SimulationResult, metrics dict)."""
    from analysis.metrics import step_metrics
    conditions = Conditions() if conditions is None else conditions
    opts = (default_model_options() if model_options is None else dict(model_options))
    base = conditions.apply(ParameterSet() if params is None else params)
    res = simulate(_step(amplitude), t_end=t_end, conditions=conditions, params=with_gains(base, kp, ki),
                   dt_out=dt_out, model_options=opts, scenario=f"PI step K_p={kp:.4g} K_i={ki:.4g}")
    m = step_metrics(res.t, res["x"], amplitude)
    t, x = res.t, res["x"]
    tail = x[t >= 0.8 * t_end]
    err = np.abs(x - amplitude)
    itae = float(np.sum(t[1:] * 0.5 * (err[1:] + err[:-1]) * np.diff(t)))
    out = {"overshoot_pct": m["overshoot_pct"], "rise_time_s": _nan_none(m["rise_time"]),
           "settling_time_s": _nan_none(m["settling_time"]), "final_m": m["final"],
           "steady_state_error_m": m["steady_state_error"], "itae_m_s2": itae,
           "residual_oscillation_m": 0.5 * float(tail.max() - tail.min()),
           "peak_v_com_v": float(np.max(np.abs(res["v_com"])))}
    return res, out


def _nan_none(v):
    return None if v is None or not math.isfinite(v) else float(v)


@dataclass
class PITuningResult:
    zn: ZieglerNichols
    zn_nonlinear: ZieglerNichols | None
    zn_large_amplitude: ZieglerNichols | None
    optimisation: dict
    optimisation_robust: dict | None
    candidates: list                 # dicts: name, K_p, K_i, linear figures, step metrics
    conditions: dict
    model_options: dict
    files: list = field(default_factory=list)
    wall_time_s: float = 0.0

    def to_dict(self) -> dict:
        return {"ziegler_nichols": self.zn.to_dict(),
                "ziegler_nichols_nonlinear": None if self.zn_nonlinear is None else self.zn_nonlinear.to_dict(),
                "ziegler_nichols_large_amplitude": (None if self.zn_large_amplitude is None
                                                    else self.zn_large_amplitude.to_dict()),
                "optimisation": self.optimisation, "optimisation_robust": self.optimisation_robust,
                "optimisation_envelope": getattr(self, "optimisation_envelope", None),
                "candidates": self.candidates, "conditions": self.conditions, "model_options": self.model_options,
                "files": list(self.files), "wall_time_s": self.wall_time_s}


def tune_pi(conditions=None, params=None, model_options=None, nonlinear_zn=True, robust=True, steps=True,
            out_dir=None, phase_margin_deg=None, gain_margin_db=None, pole_margin=None, envelope=None,
            regimes=None, bandwidth_regimes=None) -> PITuningResult:
    """The whole item: ZN (linear; optionally nonlinear), optimised PI (and a robust variant), the
    analysis-code figures of every candidate, nonlinear 1.5 mm steps and (with ``out_dir``) one plot.
    Margins default to the shipped requirements (``design/requirements_default.toml``)."""
    t_start = time.perf_counter()
    phase_margin_deg, gain_margin_db, pole_margin = _margins(phase_margin_deg, gain_margin_db, pole_margin)
    conditions = Conditions() if conditions is None else conditions
    opts = (default_model_options() if model_options is None else dict(model_options))
    base = conditions.apply(ParameterSet() if params is None else params)
    zn = ziegler_nichols(conditions, base, opts)
    zn_la = ziegler_nichols(conditions, base, opts, large_amplitude=True) if (robust or nonlinear_zn) else None
    zn_nl = critical_gain_nonlinear(STEP_AMPLITUDE, conditions, base, opts) if nonlinear_zn else None
    kp_print, ki_print = base["K_p"], base["K_i"]
    opt = OptimalPI(conditions, base, opts, phase_margin_deg, gain_margin_db,
                    pole_margin=pole_margin).solve(kp_print, ki_print)
    opt_r = None
    if robust:
        opt_r = OptimalPI(conditions, base, opts, phase_margin_deg, gain_margin_db, robust=True,
                          pole_margin=pole_margin).solve(kp_print, ki_print)
    opt_env = None
    if envelope:
        # issue 11: the max-bandwidth PI against the worst corner and regime of the envelope (margins and
        # bandwidth at every corner × regime; the bandwidth maximised is the smallest of them)
        opt_env = OptimalPI(conditions, params, opts, phase_margin_deg, gain_margin_db, pole_margin=pole_margin,
                            corners=[c.conditions() for c in envelope], regimes=regimes,
                            bandwidth_regimes=bandwidth_regimes).solve(kp_print, ki_print)
    cands = [("printed (thesis)", kp_print, ki_print), ("Ziegler–Nichols (linear)", zn.kp, zn.ki)]
    if zn_nl is not None:
        cands.append((f"Ziegler–Nichols (nonlinear {STEP_AMPLITUDE * 1e3:g} mm step)", zn_nl.kp, zn_nl.ki))
    cands.append(("optimised (max bandwidth)", opt["K_p"], opt["K_i"]))
    if opt_r is not None:
        cands.append(("optimised robust (margins also at large amplitude)", opt_r["K_p"], opt_r["K_i"]))
    if opt_env is not None:
        cands.append(("optimised over the envelope (worst corner and regime)", opt_env["K_p"], opt_env["K_i"]))
    rows, sims = [], []
    for name, kp, ki in cands:
        row = {"name": name, **evaluate_pi(kp, ki, conditions, base, opts, large_amplitude=True)}
        row["meets_margins"] = bool(row["phase_margin_deg"] is not None and row["gain_margin_db"] is not None
                                    and row["phase_margin_deg"] >= phase_margin_deg - 0.1
                                    and row["gain_margin_db"] >= gain_margin_db - 0.05 and row["stable"])
        row["meets_pole_margin"] = bool(row["max_pole_real"] < -pole_margin * (1 - 1e-6))
        if steps:
            try:
                res, m = step_response(kp, ki, conditions, base, opts)
                row["step"] = m
                sims.append((name, res))
            except Exception as exc:  # a failed run is reported, not hidden
                row["step"] = {"error": str(exc).splitlines()[0]}
        if name.startswith("optimised over the envelope") and steps:
            # the nonlinear large-step check at the envelope's extreme corners (most and least viscous)
            from ehsa_sym.fluid import kinematic_viscosity
            nu = [float(kinematic_viscosity(c.fluid, c.temperature)) for c in envelope]
            ends = sorted({int(np.argmax(nu)), int(np.argmin(nu))})
            row["envelope_steps"] = []
            for j in ends:
                c = envelope[j]
                try:
                    _, m = step_response(kp, ki, c.conditions(), params, opts)
                except Exception as exc:
                    m = {"error": str(exc).splitlines()[0]}
                row["envelope_steps"].append({"corner": c.label, **m})
        rows.append(row)
    files = []
    if out_dir is not None and sims:
        files = _plot(sims, rows, out_dir, ", ".join(f"{k}={v}" for k, v in opts.items()))
    cond = {"fluid": conditions.fluid, "temperature_k": base["T"], "supply_pressure_pa": base["p_s"],
            "return_pressure_pa": base["p_r"]}
    res = PITuningResult(zn=zn, zn_nonlinear=zn_nl, zn_large_amplitude=zn_la, optimisation=opt,
                         optimisation_robust=opt_r, candidates=rows, conditions=cond, model_options=opts,
                         files=files, wall_time_s=time.perf_counter() - t_start)
    res.optimisation_envelope = opt_env
    return res


def _plot(sims, rows, out_dir, title=""):
    from pathlib import Path

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from analysis.io import atomic_savefig
    out = Path(out_dir)
    fig, (ax, axz, ax2) = plt.subplots(3, 1, figsize=(9, 9.5), gridspec_kw={"height_ratios": [2, 1.4, 1]})
    by = {r["name"]: r for r in rows}
    for name, res in sims:
        r = by[name]
        s = r.get("step", {})
        lab = (f"{name}: K_p={r['K_p']:.4g}, K_i={r['K_i']:.4g} 1/s; PM {r['phase_margin_deg']:.1f}°, "
               f"GM {r['gain_margin_db']:.1f} dB, OS {s.get('overshoot_pct', float('nan')):.1f} %")
        ax.plot(res.t * 1e3, res["x"] * 1e3, lw=1.1, label=lab)
        axz.plot(res.t * 1e3, (res["x"] - STEP_AMPLITUDE) * 1e6, lw=0.9)
        ax2.plot(res.t * 1e3, res["v_com"], lw=0.8)
    axz.set_xlim(10, 100)
    axz.set_ylim(-120, 250)
    axz.axhline(0, color="k", lw=0.6, ls=":")
    axz.set_ylabel("x − x_set [µm] (zoom)")
    axz.grid(alpha=0.3)
    ax.axhline(STEP_AMPLITUDE * 1e3, color="k", lw=0.6, ls=":")
    ax.set_ylabel("rod position x [mm]")
    ax.set_title(f"{STEP_AMPLITUDE * 1e3:g} mm step, nonlinear model ({title})")
    ax.legend(fontsize=6.5, loc="lower right")
    ax.grid(alpha=0.3)
    ax2.set_ylabel("PI output V_com [V]")
    ax2.set_xlabel("t [ms]")
    ax.set_xlabel("t [ms]")
    axz.set_xlabel("t [ms]")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "pi_step_responses.png"
    atomic_savefig(fig, path, dpi=130)
    plt.close(fig)
    return [str(path)]
