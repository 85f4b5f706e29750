"""Nonlinear check of the *sliding* small-signal regime in its own regime (issue 11, item 1).

The sliding linearisation (``analysis.linearise``, ``regime="sliding"``: the ``friction_law="viscous"``
model, seal friction γ·v only) describes a rod that slides in one direction at a speed well above the
Stribeck velocity v_s, where the Coulomb/Stribeck level g(v) is a constant force and only its slope
acts on a small signal (§2.4).  A plain sine sweep (the thesis's method, §3.2 and §4.2.1) reverses the
rod twice a period, so it does not test that regime.  This module drives the full nonlinear model
(``analysis.simulation.simulate``, LuGre friction by default) in the regime itself:

* **the ramp**: the set point ramps at ``rate`` (default 50 mm/s = 2.5·v_s) from ``x_start`` (past
  the spring cage's clearance, the preload seated) towards the end of the stroke, ``x_set(t) =
  x_start + rate·t``; the run starts from the equilibrium at ``x_start`` and the rod settles to the
  ramp speed within ≈ 5 ms;
* **the small signal**: the same ramp with a superposed set-point sine of amplitude A [V] (A/G metres,
  G the set-point gain) at frequency f, from the same initial state, ``x_set = x_start + rate·t +
  (A/G)·sin(2πft)``.  The sine's velocity amplitude must stay below the ramp speed: the rod never
  reverses (the minimum rod velocity in the fit window is reported, ``v_min > 0``);
* **superposition**: the ramp alone is subtracted from the ramp with the sine (every signal), which
  removes the ramp's own transient, the 7 Hz load mode it excites (the load mass lags the rod by
  ≈ 1 mm at the end of the ramp) and the slow drift of the spring force and pressures along the
  stroke — everything the sine does not cause.  The fundamental of the difference is fitted over the
  whole periods that end at the end of the run and start after ``t_skip``
  (y ≈ Re(Y·e^{jωt}) + c₀ + c₁·t + c₂·t², least squares): the closed loop T = δx_volt/δV_set and the
  in-loop open loop L = δV_F/B/δerr from the same run, as in the thesis's sine test;
* **the linear model at the same operating condition**: the Jacobian of the sliding (viscous-law)
  model at the ramp's state in the middle of the fit window (:func:`analysis.linearise.trajectory_point`):
  the rod off centre on the spring (preload plus K·x), moving at the ramp speed, the jet pipe deflected
  to carry the flow, the PI holding the error the ramp needs.  It is compared with the nonlinear
  ratio, and so is the *centred* sliding linearisation (rod centred, jet pipe at null).  The margin
  report and `ehsa bode --regime sliding` use the moving point (:func:`sliding_loops`).

The window is short: the stroke (±3.35 mm) holds only ≈ 60 ms of sliding at 50 mm/s on one side of the
cage (crossing the centre would drag the rod through the cage's ±20 µm clearance and the 200 N preload
jump), so the lowest frequency with one whole period in the window is ≈ 20 Hz.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ehsa_sym.controller import set_gain
from ehsa_sym.parameters import ParameterSet

from .linearise import closed_loop, linearise, open_loop, trajectory_point
from .margins import analyse, frequency_response
from .signals import Segment, _Signal
from .simulation import Conditions, simulate

__all__ = ["SlidingRamp", "RampWithSine", "RampNotFollowed", "fit_fundamental", "fit_window", "reference_run",
           "sliding_response_point", "moving_point_loops", "sliding_check", "sliding_margins", "sliding_loops"]


#: The ramp alone must hold the rod at the ramp speed within this fraction after ``t_skip``.
RAMP_FOLLOW_TOL = 0.05


@dataclass(frozen=True)
class SlidingRamp:
    """The set-point ramp the rod slides along, and the run settings.

    Attributes
    ----------
    rate : float
        Ramp speed [m/s] (default 0.05 m/s = 2.5·v_stribeck; ≤ 0.09 m/s, below the no-load speed
        limit of the jet pipe at full deflection, ≈ 0.095 m/s).
    x_start, x_end : float
        Set point at the start and at the end of the run [m], 0 < x_start < x_end ≤ L_la (the rod
        slides in +x, on one side of the spring cage).
    t_skip : float
        Earliest start of the fit window [s] (the rod reaches the ramp speed within ≈ 5 ms).
    dt_out : float
        Output spacing [s] (2e-5 s: ≥ 100 points a period up to 500 Hz).
    rtol, atol : float
        IDAS tolerances of both runs: tight, since the small signal (≥ 1 µm of rod) is the difference
        of two runs each mm long.
    """
    rate: float = 0.05
    x_start: float = 0.15e-3
    x_end: float = 3.2e-3
    t_skip: float = 0.01
    dt_out: float = 2e-5
    rtol: float = 1e-7
    atol: float = 1e-8

    def validate(self, params: ParameterSet) -> None:
        """Raise ValueError naming the setting, its value and the valid range."""
        half = float(params["L_la"])
        if not (math.isfinite(self.rate) and 0 < self.rate <= 0.09):
            raise ValueError(f"rate = {self.rate:g} m/s is outside the valid range (0, 0.09] m/s")
        if not (math.isfinite(self.x_start) and 0 < self.x_start < half):
            raise ValueError(f"x_start = {self.x_start:g} m is outside the valid range (0, {half:g}) m")
        if not (math.isfinite(self.x_end) and self.x_start < self.x_end <= half):
            raise ValueError(f"x_end = {self.x_end:g} m is outside the valid range ({self.x_start:g}, {half:g}] m")
        if not (math.isfinite(self.t_skip) and 0 <= self.t_skip < self.duration):
            raise ValueError(f"t_skip = {self.t_skip:g} s is outside the valid range [0, {self.duration:g}) s")
        if not (math.isfinite(self.dt_out) and 0 < self.dt_out <= 1e-4):
            raise ValueError(f"dt_out = {self.dt_out:g} s is outside the valid range (0, 1e-4] s")

    @property
    def duration(self) -> float:
        """Length of the run [s]: (x_end − x_start)/rate."""
        return (self.x_end - self.x_start) / self.rate


class RampWithSine(_Signal):
    """Set point x_set(t) = x_start + rate·t + amplitude·sin(2π·frequency·t) [m] (from t = 0)."""
    kind = "ramp+sine"

    def __init__(self, x_start: float, rate: float, amplitude: float = 0.0, frequency: float = 0.0):
        self.x_start, self.rate = float(x_start), float(rate)
        self.amplitude, self.frequency = float(amplitude), float(frequency)

    def initial_value(self) -> float:
        return self.x_start

    def segments(self, t_end):
        return [Segment(0.0, math.inf, c0=self.x_start, c1=self.rate, amp=self.amplitude, freq=self.frequency)]


def fit_fundamental(t, y, omega):
    """Complex amplitude Y of y ≈ Re(Y·e^{jωt}) + c₀ + c₁·τ + c₂·τ² (τ = t − mean t), least squares.

    Returns
    -------
    (complex, float)
        Y and the residual RMS relative to the fundamental's RMS |Y|/√2 (harmonics and what the
        quadratic trend does not take).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    tau = t - t.mean()
    M = np.column_stack([np.cos(omega * t), -np.sin(omega * t), np.ones_like(t), tau, tau ** 2])
    coef, *_ = np.linalg.lstsq(M, y, rcond=None)
    Y = complex(coef[0], coef[1])
    rms = float(np.sqrt(np.mean((y - M @ coef) ** 2)))
    return Y, (rms / (abs(Y) / math.sqrt(2)) if abs(Y) > 0 else math.inf)


def fit_window(t, f_hz: float, t_skip: float):
    """Indices of the whole periods of ``f_hz`` that end at the last output point and start ≥ ``t_skip``.

    Returns
    -------
    (numpy.ndarray, int)
        Sample indices (one period = round(1/(f·dt)) samples; the end point excluded) and the number
        of periods.

    Raises
    ------
    ValueError
        Not one whole period fits: the frequency is below 1/(t_end − t_skip).
    """
    t = np.asarray(t, dtype=float)
    dt = t[1] - t[0]
    span = t[-1] - t_skip
    n_per = int(math.floor(span * f_hz + 1e-9))
    f_min = 1.0 / span
    if n_per < 1:
        raise ValueError(f"frequency = {f_hz:g} Hz is outside the valid range [{f_min:.3g}, 5e3] Hz "
                         f"(one whole period must fit in the {span * 1e3:.1f} ms of sliding after t_skip)")
    n = int(round(n_per / (f_hz * dt)))
    return np.arange(len(t) - 1 - n, len(t) - 1), n_per


def _check_sine(f_hz, amplitude_v, ramp: SlidingRamp):
    """(f, A) as floats, or ValueError naming the value and its valid range (before any integration)."""
    try:
        f_hz, amplitude_v = float(f_hz), float(amplitude_v)
    except (TypeError, ValueError):
        raise ValueError(f"frequency {f_hz!r} / amplitude {amplitude_v!r} is not a number") from None
    if not (math.isfinite(amplitude_v) and 0 < amplitude_v <= 1.0):
        raise ValueError(f"amplitude = {amplitude_v:g} V is outside the valid range (0, 1] V "
                         "(a larger sine reverses the rod at any frequency in the window)")
    span = ramp.duration - ramp.t_skip
    f_min = 1.0 / span
    if not (math.isfinite(f_hz) and f_min * (1 - 1e-9) <= f_hz <= 5e3):
        raise ValueError(f"frequency = {f_hz:g} Hz is outside the valid range [{f_min:.3g}, 5e3] Hz "
                         f"(one whole period must fit in the {span * 1e3:.1f} ms of sliding after t_skip)")
    return f_hz, amplitude_v


def _prepare(conditions, params, ramp):
    conditions = Conditions() if conditions is None else conditions
    params = ParameterSet() if params is None else params
    ramp = SlidingRamp() if ramp is None else ramp
    ramp.validate(conditions.apply(params))
    return conditions, params, ramp


class RampNotFollowed(ValueError):
    """The rod does not follow the set-point ramp within ``RAMP_FOLLOW_TOL``: it is not sliding at the ramp speed."""


def reference_run(conditions: Conditions | None = None, params: ParameterSet | None = None,
                  ramp: SlidingRamp | None = None, model_options: dict | None = None):
    """The ramp alone (no sine): the trajectory the small signal is measured against.

    ``model_options``: structural options of the simulated model (as for ``simulate``).

    Returns
    -------
    analysis.simulation.SimulationResult

    Raises
    ------
    RampNotFollowed
        (a ValueError) the rod does not follow the ramp within ``RAMP_FOLLOW_TOL`` after ``t_skip``.
    """
    conditions, params, ramp = _prepare(conditions, params, ramp)
    res = simulate(RampWithSine(ramp.x_start, ramp.rate), t_end=ramp.duration, conditions=conditions,
                   params=params, dt_out=ramp.dt_out, rtol=ramp.rtol, atol=ramp.atol, scenario="sliding ramp",
                   model_options=model_options)
    v = res["v"][res.t >= ramp.t_skip]
    if np.max(np.abs(v - ramp.rate)) > RAMP_FOLLOW_TOL * ramp.rate:
        raise RampNotFollowed(f"rate = {ramp.rate:g} m/s is more than the rod follows at {conditions.temperature - 273.15:.4g} °C, "
                         f"{conditions.supply_pressure / 1e6:g}/{conditions.return_pressure / 1e6:g} MPa: after t_skip it "
                         f"slides at {np.min(v):.3g}–{np.max(v):.3g} m/s (jet pipe up to "
                         f"{np.max(res['x_jp']) * 1e6:.0f} µm); valid: a rate the rod follows within "
                         f"{RAMP_FOLLOW_TOL:.0%} after t_skip")
    return res


def moving_point_loops(reference, t: float, friction_law: str = "viscous"):
    """(closed loop V_set → x_volt, open loop err → V_F/B) linearised at the ramp's state at ``t``.

    ``friction_law="viscous"`` is the sliding regime's model (:func:`analysis.linearise.trajectory_point`).
    """
    cl = linearise(trajectory_point(reference, t, "closed", friction_law), "v_set", "x_volt", name="closed_loop")
    ol = linearise(trajectory_point(reference, t, "open", friction_law), "v_err_in", "v_fb", name="open_loop")
    return cl, ol


def sliding_response_point(f_hz: float, amplitude_v: float, conditions: Conditions | None = None,
                           params: ParameterSet | None = None, ramp: SlidingRamp | None = None,
                           reference=None) -> dict:
    """One small-signal sine test on the sliding rod, by superposition on the ramp.

    Parameters
    ----------
    f_hz : float
        Sine frequency [Hz]; at least one whole period must fit after ``ramp.t_skip``.
    amplitude_v : float
        Set-point sine amplitude [V] (rod amplitude ≈ amplitude_v/G, G = v_fb_max/L_la ≈ 2985 V/m).
    conditions, params : optional
        Operating condition and parameter overrides (as for ``simulate``).
    ramp : SlidingRamp, optional
    reference : SimulationResult, optional
        The ramp alone (:func:`reference_run` with the same conditions, params and ramp), to share
        between frequencies.

    Returns
    -------
    dict
        ``f_hz``, ``amplitude_v``; ``closed``: T = δx_volt/δV_set and ``open``: L = δV_F/B/δerr (complex
        fundamentals of the differences); ``v_ramp`` (mean rod speed of the ramp in the window),
        ``v_min``, ``v_max`` (rod velocity of the run with the sine in the window) [m/s],
        ``sine_velocity`` (fundamental amplitude of δv) [m/s], ``reverses`` (v_min ≤ 0),
        ``v_min_over_v_stribeck``; ``x_jp_peak`` [m] and ``v_com_peak`` [V]: the largest jet-pipe
        deflection and PI output in the window (against the stop k_jp_sat·x_jp_max and the ±v_max
        clip); ``distortion`` (residual RMS of the δx_volt fit relative to its fundamental);
        ``periods``, ``t_window`` (start, end) and ``t_mid`` [s].
    """
    conditions, params, ramp = _prepare(conditions, params, ramp)
    f_hz, amplitude_v = _check_sine(f_hz, amplitude_v, ramp)
    P = conditions.apply(params)
    if reference is None:
        reference = reference_run(conditions, params, ramp)
    idx, n_per = fit_window(reference.t, f_hz, ramp.t_skip)
    G = float(set_gain(P))
    run = simulate(RampWithSine(ramp.x_start, ramp.rate, amplitude_v / G, f_hz), t_end=ramp.duration,
                   conditions=conditions, params=params, dt_out=ramp.dt_out, rtol=ramp.rtol, atol=ramp.atol,
                   scenario=f"sliding ramp + {amplitude_v:g} V sine at {f_hz:g} Hz")
    if len(run.t) != len(reference.t):
        raise ValueError("the reference run does not have this ramp's output grid")
    w = 2 * math.pi * f_hz
    t = reference.t[idx]

    def fund(name):
        return fit_fundamental(t, run[name][idx] - reference[name][idx], w)

    Y_set, _ = fund("v_set")
    Y_x, dist = fund("x_volt")
    Y_err, _ = fund("v_err")
    Y_fb, _ = fund("v_fb")
    Y_v, _ = fund("v")
    v = run["v"][idx]
    v_min = float(np.min(v))
    return {"f_hz": f_hz, "amplitude_v": amplitude_v, "closed": Y_x / Y_set, "open": Y_fb / Y_err,
            "v_ramp": float(np.mean(reference["v"][idx])), "v_min": v_min, "v_max": float(np.max(v)),
            "sine_velocity": abs(Y_v), "reverses": bool(v_min <= 0.0),
            "v_min_over_v_stribeck": v_min / float(P["v_stribeck"]), "distortion": dist, "periods": n_per,
            "x_jp_peak": float(np.max(np.abs(run["x_jp"][idx]))), "v_com_peak": float(np.max(np.abs(run["v_com"][idx]))),
            "t_window": (float(t[0]), float(reference.t[idx[-1] + 1])),
            "t_mid": 0.5 * (float(t[0]) + float(reference.t[idx[-1] + 1]))}


def _gap(G_model, G_nl):
    """(dB, degrees) of G_nl/G_model, phase wrapped to (−180°, 180°]."""
    r = np.asarray(G_nl) / np.asarray(G_model)
    return 20 * np.log10(np.abs(r)), np.degrees(np.angle(r))


def sliding_check(freqs_hz, amplitudes_v, conditions: Conditions | None = None, params: ParameterSet | None = None,
                  ramp: SlidingRamp | None = None) -> dict:
    """The sliding regime's small-signal response, nonlinear against linear, on the ramp.

    For each amplitude and frequency: the nonlinear ratio (:func:`sliding_response_point`), the
    sliding (viscous-law) linearisation at the ramp's state in the middle of that fit window
    (``moving``), and the centred sliding linearisation (``centred``; the margin report's fallback where
    the rod cannot slide); gaps are nonlinear/model in dB and degrees.

    Returns
    -------
    dict
        ``points``: a list of dicts (the keys of :func:`sliding_response_point` plus ``moving_closed``,
        ``moving_open``, ``centred_closed``, ``centred_open`` (complex) and ``gap_<model>_<loop>`` =
        (dB, deg)); ``max_gap``: per model and loop the largest |dB| and |deg|; ``v_min``: the smallest
        rod velocity of all runs [m/s]; ``reference``: the ramp alone.
    """
    conditions, params, ramp = _prepare(conditions, params, ramp)
    for a in amplitudes_v:
        for f in freqs_hz:
            _check_sine(f, a, ramp)
    reference = reference_run(conditions, params, ramp)
    CLc = closed_loop(conditions, params, regime="sliding")
    OLc = open_loop(conditions, params, regime="sliding")
    points = []
    for a in amplitudes_v:
        for f in freqs_hz:
            p = sliding_response_point(f, a, conditions, params, ramp, reference)
            w = np.array([2 * math.pi * p["f_hz"]])
            cl, ol = moving_point_loops(reference, p["t_mid"])
            p["moving_closed"] = complex(frequency_response(cl, w)[0])
            p["moving_open"] = complex(frequency_response(ol, w)[0])
            p["centred_closed"] = complex(frequency_response(CLc, w)[0])
            p["centred_open"] = complex(frequency_response(OLc, w)[0])
            for model in ("moving", "centred"):
                for loop in ("closed", "open"):
                    db, deg = _gap(p[f"{model}_{loop}"], p[loop])
                    p[f"gap_{model}_{loop}"] = (float(db), float(deg))
            points.append(p)
    max_gap = {}
    for model in ("moving", "centred"):
        for loop in ("closed", "open"):
            g = np.array([p[f"gap_{model}_{loop}"] for p in points])
            max_gap[f"{model}_{loop}"] = (float(np.max(np.abs(g[:, 0]))), float(np.max(np.abs(g[:, 1]))))
    return {"points": points, "max_gap": max_gap, "v_min": min(p["v_min"] for p in points), "reference": reference}


def sliding_margins(conditions: Conditions | None = None, params: ParameterSet | None = None,
                    ramp: SlidingRamp | None = None, at: float = 0.5) -> dict:
    """Open-loop margins of the rest, centred sliding and moving-point sliding linearisations.

    Parameters
    ----------
    at : float
        Where along the ramp's sliding part the moving point is taken, as a fraction of the time
        from ``ramp.t_skip`` to the end of the run (0.5: the middle).

    Returns
    -------
    dict
        ``rest``, ``sliding`` (centred) and ``moving`` (sliding at the ramp's state): each the
        ``Margins.to_dict()`` of the open loop; ``moving_point``: x [m], v [m/s], x_jp [m], v_err [V],
        f_spring [N], p1, p2 [Pa] and t [s] of the moving point.
    """
    conditions, params, ramp = _prepare(conditions, params, ramp)
    if not (math.isfinite(at) and 0 <= at <= 1):
        raise ValueError(f"at = {at!r} is outside the valid range [0, 1]")
    reference = reference_run(conditions, params, ramp)
    t = ramp.t_skip + at * (ramp.duration - ramp.t_skip)
    _, ol = moving_point_loops(reference, t)
    op = trajectory_point(reference, t, "closed", reference.model_options["friction_law"])   # the run's own law
    keys = ("x", "v", "x_jp", "v_err", "v_com", "f_spring", "f_friction", "p1", "p2", "t")
    return {"rest": analyse(open_loop(conditions, params)).to_dict(),
            "sliding": analyse(open_loop(conditions, params, regime="sliding")).to_dict(),
            "moving": analyse(ol).to_dict(),
            "moving_point": {k: op.signals[k] for k in keys}}


def sliding_loops(conditions: Conditions | None = None, params: ParameterSet | None = None,
                  model_options: dict | None = None, ramp: SlidingRamp | None = None, at: float = 0.5) -> dict:
    """The sliding regime's loops as the margin report and ``ehsa bode --regime sliding`` use them.

    The sliding (viscous-law) linearisation at the operating point of a sliding rod: the state of the
    check's set-point ramp (default 50 mm/s = 2.5·v_Stribeck, :class:`SlidingRamp`) at the fraction ``at``
    of its sliding part (:func:`moving_point_loops`) — the model that :func:`sliding_check` validates
    against the nonlinear ramp-and-sine test (within 1 dB / 10° up to the phase crossover at 3–40 mV, 20
    and 135 °C), where the centred one misses the closed loop near its peak by up to 1.3 dB / 11°.  Where
    the rod does not follow the ramp (e.g. −40 °C: the jet pipe reaches its stop below 2 mm/s) there is no
    sliding at that speed, and the centred sliding linearisation (rod centred, jet pipe at null) is
    returned instead, with the reason.

    Returns
    -------
    dict
        ``closed`` (V_set → x_volt), ``open`` (err → V_F/B) StateSpace; ``point``: ``"moving"`` or
        ``"centred"``; ``note``: None or why the centred point was used; ``rate``: the ramp speed [m/s];
        ``moving_point``: x [m], v [m/s], x_jp [m], p1, p2 [Pa], t [s] of the moving point (None if centred);
        ``op_closed``: the closed-loop OperatingPoint.
    """
    from .linearise import operating_point, regime_options
    from .simulation import SimulationError
    conditions, params, ramp = _prepare(conditions, params, ramp)
    if not (math.isfinite(at) and 0 <= at <= 1):
        raise ValueError(f"at = {at!r} is outside the valid range [0, 1]")
    note = None
    try:
        reference = reference_run(conditions, params, ramp, model_options=model_options)
    except RampNotFollowed as exc:
        note = str(exc).split("; valid:")[0]
    except SimulationError as exc:
        note = f"the ramp run failed ({str(exc).splitlines()[0][:160]})"
    if note is None:
        t = ramp.t_skip + at * (ramp.duration - ramp.t_skip)
        op_cl = trajectory_point(reference, t, "closed", "viscous")
        cl = linearise(op_cl, "v_set", "x_volt", name="closed_loop")
        ol = linearise(trajectory_point(reference, t, "open", "viscous"), "v_err_in", "v_fb", name="open_loop")
        keys = ("x", "v", "x_jp", "v_err", "p1", "p2", "t")
        return {"closed": cl, "open": ol, "point": "moving", "note": None, "rate": ramp.rate,
                "moving_point": {k: op_cl.signals[k] for k in keys}, "op_closed": op_cl}
    opts = regime_options("sliding", model_options)
    op_cl = operating_point(conditions, params, drive="closed", model_options=opts)
    cl = closed_loop(op=op_cl, regime="sliding")
    ol = open_loop(op=operating_point(conditions, params, drive="open", model_options=opts), regime="sliding")
    return {"closed": cl, "open": ol, "point": "centred", "note": note, "rate": ramp.rate, "moving_point": None,
            "op_closed": op_cl}
