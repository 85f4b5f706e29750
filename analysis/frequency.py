"""Nonlinear frequency response by sine testing, like the thesis's ``rf_ana`` (§3.2, script §4.2.1).

At each frequency the *nonlinear* DAE is driven by a sine, the transient is
skipped, and the fundamental of input and output is fitted over an integer
number of periods; their ratio is one point of the Bode diagram.

Modes
-----
``"closed"`` (the thesis's method)
    The closed loop is driven by V_set = A·sin(2πft) [V] (x_set amplitude A/G).
    From the *same* run come the closed loop CL = x_volt/V_set and the open
    loop measured inside the loop, OL = V_F/B / err — exactly the thesis's
    ``OL_in = "err [V]"``, ``OL_out = "V_F/B [V]"``, ``CL_in = "Vset [V]"``,
    ``CL_out = "x volt [V]"``.  This keeps the rod centred and the error
    small, whatever the amplitude.
``"open"``
    The loop is opened at the error: v_err_in = A·sin(2πft) [V] → V_F/B.
    Meaningful only for small A: the PI gain (≈ 32) saturates the ±10 V command
    for errors above ≈ 0.3 V, and the rod then runs into its end stops at low
    frequency.  The run starts from the linear periodic steady state because the
    opened plant has a slow pole (the centring springs against the jet-pipe
    pressure–flow slope, ≈ 0.3 Hz) that would otherwise take seconds to decay.
``"jet-pipe"``
    The current drive: i_in = A·sin(2πft) [A] → x_jp [m] (§3.2.1, Fig. 63).

Transient and fit (our choice, stated)
--------------------------------------
The thesis skips a fixed 0.2 s.  We skip ``max(skip_periods/f, min_skip)``
(default 5 periods and at least 50 ms: the slowest closed-loop modes that
matter have time constants of a few ms; the remaining slow mode, the PI
integrator at ≈ 0.006 Hz, has a residue of ≈ 1 % and is absorbed by the trend
terms of the fit) and then fit over ``max(fit_periods, ceil(min_fit·f))``
whole periods (default 3 periods and at least 20 ms).  The jet-pipe mode, with
no rod and no loop, uses 2 periods / 5 ms for both (:func:`default_fit`).
In the closed mode a shorter skip, ``max(1 period, min_skip)``, is taken where
the response has measurably settled: every single period of that fit window
has the same x_volt/V_set ratio as its first to ``SETTLE_TOL`` = 1e-6
(relative); otherwise the fixed skip is used (``_closed_loop_run``; each point
records which in ``settle``).  On the thesis base case this shortens the
points below ≈ 2.4 Hz (8 → 4 periods) and changes their ratio by ≤ 1e-7.

The fit is a least-squares fit of ``a·cos + b·sin + c + d·t`` on a grid of
``points_per_period`` (default 40, ≥ 20) samples per period, so a slow drift
does not leak into the fundamental.  A piecewise-constant (sample-and-hold)
drive input of the ``"open"``/``"jet-pipe"`` modes is Fourier-integrated
exactly as a staircase, so its half-sample delay is accounted for (and so is
the one-sample advance with which ``simulate`` currently applies such inputs:
:func:`input_advance`).  The output is fitted from its samples, which is exact
for an output that is smooth on the sample scale (V_F/B behind the LVDT
filter); the jet pipe's armature follows each held sample almost at once, so
that mode uses at least 200 samples per period (residual phase error
≤ π/200 rad ≈ 0.9°).  The harmonic distortion (RMS residual of the fit over
the fundamental's RMS) is reported with each point.

Campaign and cache
------------------
:func:`run_campaign` runs many (case, frequency) points in parallel on the executor
layer (:class:`analysis.executor.LocalProcesses`, 2 workers by default, or a Dask cluster), shows a progress bar on
stderr, and caches every point as one JSON file in ``.ehsa_cache/freq/``
(overridable) named by the SHA-256 of every input: all parameter values, the
conditions, the model options, the mode, frequency, amplitude, the fit
settings and a hash of the model and analysis source code.  Each file carries
a checksum of its payload; an unreadable or inconsistent file is recomputed.
A failed point is recorded (``ok: false`` and the error) and the campaign
goes on; failures are not cached.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ehsa_sym.controller import set_gain
from ehsa_sym.parameters import ParameterSet

from .io import atomic_write_json
from .simulation import Conditions, SimulationError, simulate

__all__ = ["FitSettings", "Case", "response_point", "frequency_response", "thesis_cases", "run_campaign",
           "default_frequencies", "default_fit", "sampled_margins", "sampled_bandwidth", "code_version", "assemble",
           "input_advance", "MODES"]

MODES = ("closed", "open", "jet-pipe")
CACHE_FORMAT = 1
JET_PIPE_MIN_POINTS = 200


@dataclass(frozen=True)
class FitSettings:
    """Transient skip and fundamental fit (see module docstring)."""
    skip_periods: float = 5.0
    min_skip: float = 0.05
    fit_periods: int = 3
    min_fit: float = 0.02
    points_per_period: int = 40
    rtol: float = 1e-6
    atol: float = 1e-7

    def __post_init__(self):
        if self.points_per_period < 20:
            raise ValueError(f"points_per_period = {self.points_per_period} is below the valid minimum 20")
        if self.fit_periods < 1 or self.skip_periods < 0 or self.min_skip < 0 or self.min_fit < 0:
            raise ValueError("fit settings must be non-negative (fit_periods >= 1)")

    def windows(self, f):
        skip = max(self.skip_periods / f, self.min_skip)
        n_skip = int(math.ceil(skip * f - 1e-9))
        n_fit = max(int(self.fit_periods), int(math.ceil(self.min_fit * f - 1e-9)))
        return n_skip, n_fit


def default_fit(mode: str = "closed") -> FitSettings:
    """Default fit settings of a mode: the jet pipe alone (no rod, no loop; the armature settles in
    ≈ 1 ms) needs only 2 periods (≥ 5 ms) of skip and 2 periods of fit."""
    if mode == "jet-pipe":
        return FitSettings(skip_periods=2.0, min_skip=0.005, fit_periods=2, min_fit=0.005)
    return FitSettings()


def default_frequencies(n=40, f_min=1.0, f_max=1000.0):
    """The thesis's grid: ``n`` log-spaced frequencies from 1 to 1000 Hz (§4.2.1, npunti = 40)."""
    if not (isinstance(n, (int, np.integer)) and 2 <= n <= 2000):
        raise ValueError(f"number of points {n!r} is outside the valid range 2..2000")
    if not (0 < f_min < f_max <= 1e5):
        raise ValueError(f"frequency range [{f_min:g}, {f_max:g}] Hz is invalid; valid: 0 < f_min < f_max <= 1e5")
    return np.logspace(math.log10(f_min), math.log10(f_max), int(n))


# ------------------------------------------------------------------------------------------------
# fitting
# ------------------------------------------------------------------------------------------------

def _fit_smooth(t, y, w):
    """Complex amplitude Y (y ≈ Re(Y·e^{jωt}) + c + d·t) and the relative residual RMS."""
    tm = t - t.mean()
    M = np.column_stack([np.cos(w * t), -np.sin(w * t), np.ones_like(t), tm])
    coef, *_ = np.linalg.lstsq(M, y, rcond=None)
    Y = complex(coef[0], coef[1])
    resid = y - M @ coef
    fund_rms = abs(Y) / math.sqrt(2)
    dist = float(np.sqrt(np.mean(resid ** 2)) / fund_rms) if fund_rms > 0 else math.inf
    return Y, dist


@functools.lru_cache(maxsize=1)
def input_advance() -> int:
    """How ``simulate`` holds a non-set-point drive input: 0 if the value sampled at t_k acts on
    [t_k, t_k+1) (as its docstring says), 1 if it acts on (t_k−1, t_k] (CasADi's convention for a
    piecewise-constant ``u`` on an output grid: one sample early).  Measured once with a tiny probe
    run, so the exact Fourier integral of the staircase stays right whichever holds."""
    dt = 1e-4
    res = simulate(None, t_end=8 * dt, drive="current", dt_out=dt,
                   drive_value=lambda t: np.where(t >= 4 * dt - 1e-12, 1e-3, 0.0))
    return 1 if abs(res["x_jp"][4]) > 1e-9 else 0


def _fit_staircase(t_k, u_k, dt, w, n_periods):
    """Exact complex fundamental of a staircase u(t) = u_k on [t_k, t_k + dt) over whole periods."""
    T = 2 * math.pi / w * n_periods
    kern = (1 - np.exp(-1j * w * dt)) / (1j * w)
    return complex(2 / T * np.sum(u_k * np.exp(-1j * w * t_k)) * kern)


# ------------------------------------------------------------------------------------------------
# one point
# ------------------------------------------------------------------------------------------------

def _linear_start(op, input_name, amplitude, w):
    """(x0, z0) scaled: the linear periodic steady state for u = A·sin(ωt) at t = 0."""
    from .linearise import jacobians
    J = jacobians(op)
    fx, fz, fu, gx, gz, gu = (J[k] for k in ("f_x", "f_z", "f_u", "g_x", "g_z", "g_u"))
    iu = op.model.input_names.index(input_name)
    if gz.size:
        A = fx - fz @ np.linalg.solve(gz, gx)
        B = (fu - fz @ np.linalg.solve(gz, gu))[:, iu]
    else:
        A, B = fx, fu[:, iu]
    # u = A·sin(ωt) = Re(−j·A·e^{jωt})
    U = -1j * amplitude
    X = np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B * U)
    dx = X.real
    dz = -np.linalg.solve(gz, gx @ dx) if gz.size else np.zeros(0)
    return op.x0 + dx, op.z0 + dz


#: Settle detection of the closed-mode sine test (see :func:`_closed_loop_run`): the fundamental ratio of
#: every single period of a candidate fit window must agree with that of its first period to this
#: relative tolerance for the shortened skip to be taken.
SETTLE_TOL = 1e-6
#: Periods at least skipped before a settled window may start (and never less than ``min_skip``).
SETTLE_MIN_PERIODS = 1


class _Joined:
    """Signals of two consecutive runs joined on one time axis (the second starts where the first ended)."""

    def __init__(self, first, second, t_shift):
        self._a, self._b = first, second
        self.t = np.concatenate([first.t, second.t[1:] + t_shift])
        self._cache = {}

    def __getitem__(self, name):
        if name not in self._cache:
            self._cache[name] = np.concatenate([self._a[name], self._b[name][1:]])
        return self._cache[name]


def _period_ratios(t, y_in, y_out, w, N, periods):
    """Fundamental ratio Y_out/Y_in of each single period ``j`` in ``periods`` (N samples a period)."""
    out = []
    for j in periods:
        sl = slice(j * N, (j + 1) * N)
        Yi, _ = _fit_smooth(t[sl], y_in[sl], w)
        Yo, _ = _fit_smooth(t[sl], y_out[sl], w)
        out.append(Yo / Yi)
    return np.array(out)


def _closed_loop_run(run, initial, w, N, n_skip, n_fit, fit, f):
    """The closed-mode sine run with settle detection; returns (result, periods skipped, settle record).

    The fixed criterion skips ``n_skip`` periods (``FitSettings.windows``: max(5 periods, 50 ms)) before
    the fit window of ``n_fit`` periods.  Where that skip is long against the loop's own transients (a
    few ms to ≈ 0.2 s: at low frequency 5 periods are seconds), the run first goes only to
    ``k = max(SETTLE_MIN_PERIODS, ceil(min_skip·f))`` periods plus the fit window, and takes the window
    [k, k + n_fit) if it is already periodic: the x_volt/V_set ratio of each of its single periods
    equals that of its first period within ``SETTLE_TOL`` (relative).  Otherwise the run continues (from
    its last state) to the fixed skip, and the window is the fixed one — the result of the fixed
    criterion.  The detection can only shorten the skip where the response has measurably settled.
    """
    k = max(int(SETTLE_MIN_PERIODS), int(math.ceil(fit.min_skip * f - 1e-9)))
    if n_fit < 2 or k >= n_skip:
        return run(n_skip + n_fit, initial), n_skip, {"criterion": "fixed", "periods_skipped": n_skip}
    first = run(k + n_fit, initial)
    R = _period_ratios(first.t, first["v_set"], first["x_volt"], w, N, range(k, k + n_fit))
    spread = float(np.max(np.abs(R - R[0])) / abs(R[0]))
    if spread <= SETTLE_TOL:
        return first, k, {"criterion": "settled", "periods_skipped": k, "period_spread": spread}
    rest = run(n_skip - k, first.final_state())
    joined = _Joined(first, rest, first.t[-1])
    return joined, n_skip, {"criterion": "fixed (not settled)", "periods_skipped": n_skip,
                            "period_spread_at_short_skip": spread}


def response_point(f_hz, amplitude, conditions: Conditions | None = None, params: ParameterSet | None = None,
                   mode: str = "closed", model_options: dict | None = None, fit: FitSettings | None = None,
                   start: str | None = None) -> dict:
    """One sine test of the nonlinear model.

    Parameters
    ----------
    f_hz : float
        Frequency [Hz].
    amplitude : float
        Closed mode: V_set amplitude [V]; open mode: error amplitude [V]; jet-pipe: current amplitude [A].
    mode : {"closed", "open", "jet-pipe"}
    fit : FitSettings, optional
        Skip / fit / sampling; default :func:`default_fit` of the mode.
    start : {"equilibrium", "linear"} or None
        Initial state: the equilibrium (thesis), or the linear periodic steady state.
        Default: "equilibrium" for closed (as the thesis), "linear" for open and jet-pipe.

    Returns
    -------
    dict with ``f_hz``, ``ok``, and per measured transfer (``cl``, ``ol`` or ``jp``) the complex
    ratio as ``[re, im]``, plus ``distortion`` (output residual), ``peak_error_v``, ``saturated``,
    ``t_sim`` [s] and ``wall_s``.
    """
    if mode not in MODES:
        raise ValueError(f"mode '{mode}' is unknown; valid: {', '.join(MODES)}")
    f = float(f_hz)
    if not (math.isfinite(f) and 0 < f <= 1e5):
        raise ValueError(f"frequency = {f_hz!r} Hz is outside the valid range (0, 1e5] Hz")
    a = float(amplitude)
    if not (math.isfinite(a) and a > 0):
        raise ValueError(f"amplitude = {amplitude!r} must be a finite positive number")
    fit = default_fit(mode) if fit is None else fit
    conditions = Conditions() if conditions is None else conditions
    params_c = conditions.apply(ParameterSet() if params is None else params)
    w = 2 * math.pi * f
    n_skip, n_fit = fit.windows(f)
    N = int(fit.points_per_period)
    if mode == "jet-pipe":
        # the armature (≈ 4 kHz) follows each held input sample within the sample, so its sampled output
        # would miss up to half a sample of the hold's delay (π/N rad): sample it finely
        N = max(N, JET_PIPE_MIN_POINTS)
    dt = 1.0 / (f * N)
    t_end = (n_skip + n_fit) / f
    start = start or ("equilibrium" if mode == "closed" else "linear")
    t0 = time.perf_counter()
    out = {"f_hz": f, "amplitude": a, "mode": mode, "t_sim": t_end, "ok": True}
    from .signals import Sine
    from .linearise import operating_point
    if mode == "closed":
        G = float(set_gain(params_c))
        initial = None
        if start == "linear":
            op = operating_point(conditions, params, drive="closed", model_options=model_options)
            initial = _linear_start(op, "x_set_c0", a / G, w)   # ∂f/∂c0 = ∂f/∂x_set
        res, n_skip, settle = _closed_loop_run(
            lambda periods, init: simulate(Sine(a / G, f), t_end=periods / f, conditions=conditions, params=params,
                                           dt_out=dt, rtol=fit.rtol, atol=fit.atol, model_options=model_options,
                                           initial=init, scenario=f"sine {f:g} Hz"),
            initial, w, N, n_skip, n_fit, fit, f)
        out["settle"] = settle
        out["t_sim"] = t_end = (n_skip + n_fit) / f
    else:
        drive = "open" if mode == "open" else "current"
        op = operating_point(conditions, params, drive=drive, model_options=model_options)
        name = op.model.input_names[0]
        base = float(op.u0[0])

        def run(st):
            initial = (op.x0, op.z0) if st == "equilibrium" else _linear_start(op, name, a, w)
            return simulate(None, t_end=t_end, conditions=conditions, params=params, drive=drive,
                            drive_value=lambda t: base + a * np.sin(w * t), dt_out=dt, rtol=fit.rtol,
                            atol=fit.atol, model_options=model_options, initial=initial,
                            scenario=f"sine {f:g} Hz")
        try:
            res = run(start)
        except SimulationError:
            if start != "equilibrium":
                raise
            res = run("linear")          # IDAS can fail to start exactly at rest with tight tolerances
            start = "linear (fallback)"
    out["start"] = start
    t = res.t
    k0 = n_skip * N
    k1 = k0 + n_fit * N          # half-open window [k0, k1): whole periods
    tw = t[k0:k1]

    def fund(name):
        return _fit_smooth(tw, res[name][k0:k1], w)

    if mode == "closed":
        Vs, _ = fund("v_set")
        Xv, d_cl = fund("x_volt")
        E, _ = fund("v_err")
        Fb, d_ol = fund("v_fb")
        out["cl"] = [(Xv / Vs).real, (Xv / Vs).imag]
        out["ol"] = [(Fb / E).real, (Fb / E).imag]
        out["distortion"] = {"x_volt": d_cl, "v_fb": d_ol}
        out["peak_error_v"] = float(np.max(np.abs(res["v_err"][k0:k1])))
        out["saturated"] = bool(np.max(np.abs(res["v_com"][k0:k1])) > 0.98 * params_c["v_max"])
        out["x_amplitude_m"] = abs(Xv) / (params_c["v_fb_max"] / params_c["L_la"])
    else:
        # the values actually held on [t_k, t_k + dt): sampled at t_k, or at t_k+1 if simulate applies
        # each sample one interval early (see input_advance)
        uk = base + a * np.sin(w * (tw + input_advance() * dt))
        U = _fit_staircase(tw, uk - base, dt, w, n_fit)
        out_name = "v_fb" if mode == "open" else "x_jp"
        Y, dist = fund(out_name)
        key = "ol" if mode == "open" else "jp"
        out[key] = [(Y / U).real, (Y / U).imag]
        out["distortion"] = {out_name: dist}
        if mode == "open":
            out["saturated"] = bool(np.max(np.abs(res["v_com"][k0:k1])) > 0.98 * params_c["v_max"])
            out["x_amplitude_m"] = float(0.5 * np.ptp(res["x"][k0:k1]))
    out["wall_s"] = time.perf_counter() - t0
    return out


def frequency_response(freqs_hz, amplitude, conditions=None, params=None, mode="closed", model_options=None,
                       fit=None, start=None, on_error="record") -> dict:
    """Sine tests at every frequency (serial).  Returns ``{"points": [...], "f_hz": [...]}`` and
    complex arrays ``cl``/``ol``/``jp`` (NaN where a point failed)."""
    pts = []
    for f in np.atleast_1d(freqs_hz):
        try:
            pts.append(response_point(f, amplitude, conditions, params, mode, model_options, fit, start))
        except (SimulationError, RuntimeError, np.linalg.LinAlgError) as exc:
            if on_error != "record":
                raise
            pts.append({"f_hz": float(f), "ok": False, "error": str(exc).splitlines()[0][:300]})
    return assemble(pts)


def assemble(points) -> dict:
    """Sort points by frequency and add complex arrays for each measured transfer."""
    pts = sorted(points, key=lambda p: p["f_hz"])
    out = {"points": pts, "f_hz": np.array([p["f_hz"] for p in pts])}
    for key in ("cl", "ol", "jp"):
        if any(key in p for p in pts):
            out[key] = np.array([complex(*p[key]) if p.get("ok") and key in p else complex(np.nan, np.nan)
                                 for p in pts])
    return out


def sampled_margins(f_hz, L) -> dict:
    """Gain/phase margins from sampled open-loop data (interpolation in log f; unwrapped phase).

    Returns dict gain_margin_db, phase_margin_deg, gain_crossover_hz, phase_crossover_hz (None if not crossed
    within the samples).
    """
    f = np.asarray(f_hz, float)
    L = np.asarray(L, complex)
    ok = np.isfinite(L)
    f, L = f[ok], L[ok]
    out = {"gain_margin_db": None, "phase_margin_deg": None, "gain_crossover_hz": None, "phase_crossover_hz": None}
    if f.size < 2:
        return out
    lf = np.log10(f)
    db = 20 * np.log10(np.abs(L))
    ph = np.degrees(np.unwrap(np.angle(L)))
    pms, gms = [], []
    for i in range(f.size - 1):
        if db[i] * db[i + 1] < 0 or db[i] == 0:
            s = db[i] / (db[i] - db[i + 1]) if db[i] != db[i + 1] else 0.0
            fc = 10 ** (lf[i] + s * (lf[i + 1] - lf[i]))
            pc = ph[i] + s * (ph[i + 1] - ph[i])
            pms.append((float(np.remainder(pc, 360.0) - 180.0), float(fc)))
        for k in range(-5, 6):
            lvl = -180.0 + 360.0 * k
            a, b = ph[i] - lvl, ph[i + 1] - lvl
            if a * b < 0 or a == 0:
                s = a / (a - b) if a != b else 0.0
                fp = 10 ** (lf[i] + s * (lf[i + 1] - lf[i]))
                gms.append((float(-(db[i] + s * (db[i + 1] - db[i]))), float(fp)))
    if pms:
        pm, fc = min(pms, key=lambda x: abs(x[0]))
        out["phase_margin_deg"], out["gain_crossover_hz"] = pm, fc
    if gms:
        gm, fp = min(gms, key=lambda x: abs(x[0]))
        out["gain_margin_db"], out["phase_crossover_hz"] = gm, fp
    return out


def sampled_bandwidth(f_hz, T, ref=None):
    """Last downward crossing of −3.01 dB (relative to ``ref``, default |T| at the lowest frequency) [Hz]."""
    f = np.asarray(f_hz, float)
    T = np.asarray(T, complex)
    ok = np.isfinite(T)
    f, T = f[ok], T[ok]
    if f.size < 2:
        return None
    ref = abs(T[0]) if ref is None else ref
    lvl = 20 * np.log10(np.abs(T) / ref) + 10 * math.log10(2)
    if lvl[-1] >= 0:
        return None
    idx = [i for i in range(f.size - 1) if lvl[i] >= 0 > lvl[i + 1]]
    if not idx:
        return float(f[0])
    i = idx[-1]
    s = lvl[i] / (lvl[i] - lvl[i + 1])
    return float(10 ** (math.log10(f[i]) + s * (math.log10(f[i + 1]) - math.log10(f[i]))))


# ------------------------------------------------------------------------------------------------
# campaign
# ------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One campaign case: amplitude [V] (closed/open) or [A] (jet-pipe), temperature [°C], supply pressure [MPa]."""
    amplitude: float = 5.0
    temperature_c: float = 20.0
    supply_pressure_mpa: float = 17.0
    return_pressure_mpa: float = 0.3
    fluid: str = "MIL-PRF-83282"
    mode: str = "closed"

    def conditions(self) -> Conditions:
        return Conditions(fluid=self.fluid, temperature=self.temperature_c + 273.15,
                          supply_pressure=self.supply_pressure_mpa * 1e6,
                          return_pressure=self.return_pressure_mpa * 1e6)

    @property
    def label(self):
        u = "A" if self.mode == "jet-pipe" else "V"
        return (f"{self.mode} {self.amplitude:g} {u}, {self.temperature_c:g} °C, {self.supply_pressure_mpa:g} MPa")


def thesis_cases(amplitudes=(2.0, 5.0, 6.0, 8.0), temperatures_c=(-40.0, -10.0, 5.0, 20.0, 50.0, 80.0, 130.0),
                 pressures_mpa=(17.0, 20.0), base=(5.0, 20.0, 17.0), design="thesis", fluid="MIL-PRF-83282",
                 return_pressure_mpa=0.3, mode="closed"):
    """The cases of §3.2.2: one factor at a time around the base (5 V, 20 °C, 17 MPa) — the families of
    Figs. 66–72 — or the full factorial (``design="full"``).  Duplicates removed, order kept.

    A base value missing from a restricted list is replaced by that list's first value.
    """
    amps, temps, press = (list(map(float, v)) for v in (amplitudes, temperatures_c, pressures_mpa))
    if not amps or not temps or not press:
        raise ValueError("the amplitude, temperature and pressure lists must not be empty")
    a0 = base[0] if base[0] in amps else amps[0]
    t0 = base[1] if base[1] in temps else temps[0]
    p0 = base[2] if base[2] in press else press[0]
    if design == "full":
        combos = [(a, t, p) for p in press for t in temps for a in amps]
    elif design == "thesis":
        combos = ([(a, t0, p0) for a in amps] + [(a0, t, p0) for t in temps] + [(a0, t0, p) for p in press])
    else:
        raise ValueError(f"design '{design}' is unknown; valid: thesis, full")
    seen, out = set(), []
    for a, t, p in combos:
        c = Case(a, t, p, return_pressure_mpa, fluid, mode)
        if c not in seen:
            seen.add(c)
            out.append(c)
    return out


_CODE_VERSION = None


def code_version() -> str:
    """SHA-256 (16 hex) of the model and analysis sources that determine a sine-test result."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        import ehsa_sym
        root = Path(ehsa_sym.__file__).resolve().parent
        here = Path(__file__).resolve().parent
        files = sorted(root.glob("*.py")) + sorted((root / "data").glob("*.json")) + [
            here / "simulation.py", here / "signals.py", here / "frequency.py", here / "linearise.py"]
        h = hashlib.sha256(getattr(ehsa_sym, "__version__", "").encode())
        for p in files:
            if p.exists():
                h.update(p.name.encode())
                h.update(p.read_bytes())
        _CODE_VERSION = h.hexdigest()[:16]
    return _CODE_VERSION


def _point_key(case: Case, f, params: ParameterSet | None, model_options, fit: FitSettings, start) -> tuple[str, dict]:
    cond = case.conditions()
    p = cond.apply(ParameterSet() if params is None else params)
    desc = {"format": CACHE_FORMAT, "code": code_version(), "case": asdict(case), "f_hz": repr(float(f)),
            "params": {k: repr(float(v)) for k, v in sorted(p.to_dict().items())},
            "model_options": {k: model_options[k] for k in sorted(model_options or {})},
            "fit": asdict(default_fit(case.mode) if fit is None else fit), "start": start}
    blob = json.dumps(desc, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest(), desc


def _checksum(payload) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def cache_load(path: Path, key: str):
    """The cached point, or None if missing, unreadable or inconsistent (checksum / key mismatch)."""
    try:
        data = json.loads(Path(path).read_text())
        if data.get("key") != key or data.get("checksum") != _checksum(data["point"]):
            return None
        pt = data["point"]
        return pt if pt.get("ok") else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def cache_store(path: Path, key: str, desc: dict, point: dict):
    atomic_write_json(path, {"key": key, "inputs": desc, "point": point, "checksum": _checksum(point)})


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _worker(task):
    case, f, params, model_options, fit, start = task
    try:
        pt = response_point(f, case.amplitude, case.conditions(), params, case.mode, model_options, fit, start)
    except Exception as exc:  # recorded per point; the campaign goes on
        msg = str(exc).splitlines()[0][:300] if str(exc) else type(exc).__name__
        pt = {"f_hz": float(f), "ok": False, "error": f"{type(exc).__name__}: {msg}"}
    return _json_safe(pt)


def _point_task(shared, task):
    """One point as an executor task (:mod:`analysis.executor`): ``shared`` is unused."""
    return _worker(task)


class _Progress:
    """A dependency-free progress bar on stderr (redrawn in place on a terminal, every 10 % otherwise)."""

    def __init__(self, total, stream=None, enabled=True, width=30):
        self.total, self.done, self.failed, self.cached = total, 0, 0, 0
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled and total > 0
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last_decile = -1
        self.t0 = time.perf_counter()

    def update(self, ok=True, cached=False):
        self.done += 1
        self.failed += 0 if ok else 1
        self.cached += 1 if cached else 0
        if not self.enabled:
            return
        frac = self.done / self.total
        decile = int(frac * 10)
        if not self.tty and decile == self.last_decile and self.done != self.total:
            return
        self.last_decile = decile
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        bar = "#" * int(round(frac * self.width))
        text = (f"[{bar:<{self.width}}] {self.done}/{self.total} points  {self.cached} cached  "
                f"{self.failed} failed  {el:5.0f} s elapsed, eta {eta:4.0f} s")
        self.stream.write(("\r" + text + " ") if self.tty else (text + "\n"))
        if self.tty and self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


def run_campaign(cases, freqs_hz=None, params: ParameterSet | None = None, model_options: dict | None = None,
                 fit: FitSettings | None = None, start: str | None = None, workers: int = 2,
                 cache_dir: str | os.PathLike | None = ".ehsa_cache", progress: bool = True,
                 executor=None) -> list[dict]:
    """Run every (case, frequency) sine test, in parallel, with the on-disk cache.

    Parameters
    ----------
    cases : list of Case
    freqs_hz : array, default :func:`default_frequencies` (40 points, 1–1000 Hz)
    workers : int
        Processes of the local executor when ``executor`` is not given (1: in this process,
        :class:`analysis.executor.InProcess`; more: :class:`analysis.executor.LocalProcesses`).
    cache_dir : path or None
        Cache directory (``None`` disables the cache).
    executor : analysis.executor.Executor, optional
        Run the points on it (e.g. a Dask cluster, ``ehsa sweep --scheduler``) instead of the local
        executor of ``workers`` processes.

    Returns
    -------
    list of dict, one per case: ``case`` (dict), ``label``, ``points`` (sorted by frequency, each with ``ok``),
    ``n_failed``, ``n_cached``.
    """
    freqs = default_frequencies() if freqs_hz is None else np.asarray(freqs_hz, float)
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} must be a positive integer")
    cache = None if cache_dir is None else Path(cache_dir) / "freq"
    results = {c: {} for c in cases}
    cached_count = {c: 0 for c in cases}
    todo = []
    bar = _Progress(len(cases) * len(freqs), enabled=progress)
    keys = {}
    for c in cases:
        for f in freqs:
            try:
                key, desc = _point_key(c, f, params, model_options, fit, start)
            except ValueError as exc:       # invalid case (e.g. temperature outside the fluid's range)
                results[c][float(f)] = {"f_hz": float(f), "ok": False, "error": f"ValueError: {exc}"}
                bar.update(ok=False)
                continue
            keys[(c, float(f))] = (key, desc)
            if cache is not None:
                pt = cache_load(cache / f"{key}.json", key)
                if pt is not None:
                    results[c][float(f)] = pt
                    cached_count[c] += 1
                    bar.update(ok=True, cached=True)
                    continue
            todo.append((c, float(f), params, model_options, fit, start))

    def finish(task, pt):
        c, f = task[0], task[1]
        results[c][f] = pt
        if cache is not None and pt.get("ok"):
            key, desc = keys[(c, f)]
            try:
                cache_store(cache / f"{key}.json", key, desc, pt)
            except OSError as exc:
                print(f"ehsa: warning: could not write the cache ({exc})", file=sys.stderr)
        bar.update(ok=bool(pt.get("ok")))

    if todo:
        # longest first (high frequencies take the most integrator steps) for a balanced pool
        todo.sort(key=lambda tk: -tk[1])
        if executor is None:
            from .executor import InProcess, LocalProcesses
            executor = InProcess() if workers == 1 or len(todo) == 1 else LocalProcesses(min(workers, len(todo)))

        def failed(i, why, runtime):           # a dead worker: record the point and go on
            return {"f_hz": todo[i][1], "ok": False, "error": f"worker failed: {why}"}

        executor.map(_point_task, None, todo, lambda i, pt: finish(todo[i], pt), on_failure=failed)
    out = []
    for c in cases:
        pts = [results[c][float(f)] for f in freqs]
        out.append({"case": asdict(c), "label": c.label, "points": pts,
                    "n_failed": sum(1 for p in pts if not p.get("ok")), "n_cached": cached_count[c]})
    return out
