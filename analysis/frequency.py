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
The thesis skips a fixed 0.2 s.  The *fixed criterion* skips
``max(skip_periods/f, min_skip)`` (default 5 periods and at least 50 ms: the
closed-loop modes that matter have time constants of a few ms to ≈ 0.2 s; the
slowest, the PI integrator at ≈ 0.006 Hz, has a residue of ≈ 1 % and is
a slow drift over the window, which the fit removes) and then fits over
``max(fit_periods, ceil(min_fit·f))`` whole periods (default 3 periods and at
least 20 ms).  The jet-pipe mode, with no rod and no loop, uses 2 periods /
5 ms for both (:func:`default_fit`); the open and jet-pipe modes use the fixed
criterion.

Steady state of the closed mode (the campaign's criterion)
-----------------------------------------------------------
A closed-mode test is simulated in pieces (``_steady_state_run``): first the
settled fit window's W periods, then ``SETTLE_PIECE`` = 5 ms (at least one
period) at a time, each piece continuing from the last state.  After each
piece the x_volt/V_set ratio R_j of every new single period is taken (a DFT of
the period: exact for a periodic signal whatever its harmonics), and the first
window [m, m + W) whose estimated transient (:func:`transient_estimate`) is
≤ ``SETTLE_TOL`` = 1e-5 of |R| is taken: a geometric decay
R_j = R_∞ + C·q^j is measured from the last three ratios ΔR_j/ΔR_{j−1}
(agreeing to 25 %), and the decay still to come bounded by
max|ΔR|/(1 − |q|); where the decay is not geometric (the period-to-period
scatter, ≈ 5e-6 at −40 °C and high frequency) q = 0.5 is assumed.  The settled
window has W = max(2 periods, ⌈5 ms·f⌉) (:func:`settled_window`): the closed
mode's fit (below) is exact over any number of whole periods of a periodic
response, so it need not be the fixed criterion's window; 2 periods average the
start of the window with the period after it, and at high frequency ⌈5 ms·f⌉
periods (5 at 1 kHz) average the integrator's period-to-period scatter.  If no
window has settled by the fixed criterion's length, the fixed window
[n_skip, n_skip + n_fit) is taken.  Each point records its ``settle``
(criterion, periods skipped and simulated, the estimate, IDAS steps).

The tolerance is tied to what is delivered against a tight reference (IDAS
rtol 1e-8, skip max(10 periods, 0.15 s) from the equilibrium, the fixed
criterion's window, the same DFT fit; bench ``campaign_accuracy``, all 40
thesis frequencies, 5 V at 20, −40 and 130 °C): the campaign's errors
|CL/CL_ref − 1| are 3.5e-6, 5.1e-6 and 3.8e-6 in the median and 5.0e-5,
1.9e-4 and 6.3e-5 at the worst point (84 Hz, 7 Hz, 119 Hz; at 5–150 Hz the
tests run to the fixed criterion's length, the response still changing by
1e-5…1e-4 a period, and at −40 °C, 5–30 Hz, the reference itself is not
settled), against 5.7e-6, 5.0e-6, 4.8e-6 and 6.3e-4, 1.5e-4, 6.9e-4 for the
fixed criterion from the equilibrium.  The previous fit (least squares with a
trend term, module "Fit" below) is off the DFT reference by 2.7e-4, 2.5e-3
and 3.4e-4 in the median (3.1e-3, 1.2e-2, 3.1e-3 at worst): its leak of the
harmonics, not a transient; the previous campaign against a reference of its
own fit was 1.8e-6, 4.5e-6, 2.4e-6 (median) and 4.8e-5, 1.7e-4, 3.7e-5 (worst)
— its own bias cancelled, as the same window length was used.  A 3-period
settled window instead of 2 gave the same errors at 20 °C (median 3.52e-6,
max 5.0e-5) with 9 % more IDAS steps.  IDAS runs at ``FitSettings.rtol``
1e-6 / atol 1e-7: rtol 1e-5 (with continuation chains) gave a median error
of 1.9e-5 at −40 °C, 4× worse.

Continuation in frequency (:func:`run_campaign`)
------------------------------------------------
A campaign runs each closed-mode case as ``chains_per_case`` (default 2)
chains of neighbouring frequencies (:func:`continuation_chains`, of equal
estimated cost), each from its highest frequency down: the first point of a
chain starts from the equilibrium, every next one from the final state of the
one before (``response_point(initial_state=...)``).  Every test ends after
whole periods, at the sine's phase 0, where the next sine starts, so the start
is phase-aligned; the orbits of neighbouring log-spaced frequencies are close,
so the transient left to decay is small (at 1 kHz ≈ 1e-2 of the ratio in the
first period instead of 0.2).  Going down rather than up matters at the 1e-5
level: the mean rod, load and feedback positions of an orbit keep a history
(friction and the slow integrator mode), and the descending chain, whose
earlier orbits move the rod less, stays closer to a start from rest
(ascending, −40 °C lost accuracy at 170–350 Hz: 2e-5 against 6e-6).

Fit.  The closed mode's fundamentals (V_set, x_volt, err, V_F/B) are taken by
:func:`fundamental_dft`: a plain DFT over the window's whole periods of
``points_per_period`` (default 40, ≥ 20) samples each, after removing the
straight line through the window's first and last samples — exact for a
periodic response plus a constant and a linear drift (the slow integrator
mode), whatever its harmonics and the window's length.  Until issue 14 (round 3)
the closed mode used the least-squares fit of ``a·cos + b·sin + c + d·t``; its
trend column is not orthogonal to the harmonics' sine terms over whole periods,
so a distorted output's harmonics leak into the fundamental by an amount that
falls as the window's length squared (measured: 2.4e-3 at 41 Hz over the
3-period window of the tight reference); each closed-mode point still records
that fit's ratio as ``cl_trend_fit`` for comparison.  The open and jet-pipe
modes (fixed windows) keep the least-squares fit.  A piecewise-constant (sample-and-hold)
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
settings, the steady-state criterion's constants, a hash of the model and
analysis source code and, for a point of a continuation chain, the chain's
frequencies up to it (its start is their final state).  A chain is taken from
the cache only whole, otherwise it is run again.  Each file carries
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
CACHE_FORMAT = 3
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


def fundamental_dft(t, y, w, k0, k1):
    """Complex fundamental Y of y over the whole periods of samples [k0, k1) by a plain DFT, the straight
    line through y[k0] and y[k1] removed first; returns (Y, relative residual RMS).

    For y = p(t) + c + d·t with p periodic (any harmonics below half the sampling rate) the line's
    slope (y[k1] − y[k0])/(t[k1] − t[k0]) is exactly d, so Y is exactly the fundamental of p whatever
    the number of periods (y ≈ Re(Y·e^{jωt}), the convention of :func:`_fit_smooth`).  A least-squares
    trend column is not orthogonal to the harmonics' sine terms over whole periods, so with it a
    distorted output's harmonics leak into the fundamental by an amount falling as the window's length
    squared (module docstring, "Fit").  Needs the sample at k1 (the end of the last period).
    """
    k0, k1 = int(k0), int(k1)
    if k1 >= len(t) or k1 <= k0:
        raise ValueError(f"DFT window [{k0}, {k1}] needs samples up to {k1}; there are {len(t)}")
    tt = np.asarray(t[k0:k1], float)
    slope = (float(y[k1]) - float(y[k0])) / (float(t[k1]) - float(t[k0]))
    yy = np.asarray(y[k0:k1], float) - slope * (tt - float(t[k0]))
    e = np.exp(-1j * w * tt)
    Y = complex(2.0 / yy.size * np.dot(yy, e))
    resid = yy - np.mean(yy) - np.real(Y * np.conj(e))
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


#: Steady-state criterion of the closed-mode sine test (module docstring, "Steady state"; :func:`transient_estimate`):
#: the bound on the estimated transient left in the settled window's x_volt/V_set ratio (relative).
SETTLE_TOL = 1e-5
#: Periods at least simulated before a settled window may start.
SETTLE_MIN_PERIODS = 0
#: Per-period decay factor assumed for a transient whose geometric decay could not be measured.
SETTLE_Q_DEFAULT = 0.5
#: Relative agreement of the last three ratios ΔR_j/ΔR_{j−1} for the decay to count as geometric.
SETTLE_GEOMETRIC_AGREEMENT = 0.25
#: Each continuation of an unsettled run adds this much simulated time [s] (at least one period).
SETTLE_PIECE = 0.005
#: The settled fit window: max(SETTLE_FIT_PERIODS, ceil(SETTLE_MIN_FIT·f)) whole periods (the DFT fit is
#: exact over any number of whole periods of a periodic response; more periods average the integrator's
#: period-to-period scatter at high frequency).
SETTLE_FIT_PERIODS = 2
SETTLE_MIN_FIT = 0.005
#: The closed mode's fundamental: "dft" (:func:`fundamental_dft`), or "trend" (the least-squares
#: a·cos + b·sin + c + d·t of :func:`_fit_smooth`, the fit before issue 14 round 3, for comparisons).
CLOSED_FIT = "dft"
#: How a continuation chain starts its next test (:func:`predicted_start`): "previous" (the last test's
#: final state) or "secant" (extrapolated through the last two where both settled; measured on three
#: cases: 3–4 % fewer IDAS steps, the accuracy mixed — bench ``campaign_accuracy`` — so not the default).
CHAIN_PREDICTOR = "previous"


def settled_window(f, n_fit=None) -> int:
    """Periods in the settled fit window at ``f`` [Hz]: max(SETTLE_FIT_PERIODS, ceil(SETTLE_MIN_FIT·f)).

    ``SETTLE_FIT_PERIODS = None`` (the criterion before issue 14 round 3, for comparisons) keeps the
    fixed criterion's window ``n_fit``."""
    if SETTLE_FIT_PERIODS is None:
        if n_fit is None:
            raise ValueError("settled_window: SETTLE_FIT_PERIODS is None, so n_fit (the fixed window) is needed")
        return int(n_fit)
    return max(int(SETTLE_FIT_PERIODS), int(math.ceil(SETTLE_MIN_FIT * float(f) - 1e-9)))


def criterion_settings() -> dict:
    """The constants of the steady-state criterion (part of every cache key)."""
    return {"tol": SETTLE_TOL, "min_periods": SETTLE_MIN_PERIODS,
            "q_default": SETTLE_Q_DEFAULT, "geometric_agreement": SETTLE_GEOMETRIC_AGREEMENT,
            "piece_s": SETTLE_PIECE, "fit_periods": SETTLE_FIT_PERIODS, "min_fit_s": SETTLE_MIN_FIT,
            "closed_fit": CLOSED_FIT, "chain_predictor": CHAIN_PREDICTOR}


class _Joined:
    """Signals of consecutive runs joined on one time axis (each starts where the previous one ended)."""

    def __init__(self, *runs):
        self._runs = runs
        ts, shift = [runs[0].t], runs[0].t[-1]
        for r in runs[1:]:
            ts.append(r.t[1:] + shift)
            shift = shift + r.t[-1]
        self.t = np.concatenate(ts)
        self._cache = {}

    def __getitem__(self, name):
        if name not in self._cache:
            parts = [self._runs[0][name]] + [r[name][1:] for r in self._runs[1:]]
            self._cache[name] = np.concatenate(parts)
        return self._cache[name]

    def final_state(self):
        return self._runs[-1].final_state()


def _period_ratios(t, y_in, y_out, w, N, periods):
    """Fundamental ratio Y_out/Y_in of each single period ``j`` in ``periods`` (N samples a period).

    A plain DFT of the period's N samples (no trend terms): exact for a periodic signal whatever its
    harmonics (below N/2), so the sequence changes only while the response does.  (A fit with a trend
    over a single period lets a distorted output's harmonics leak into the fundamental — a bias that
    is the same every period but depends on the window's length.)
    """
    out = []
    for j in periods:
        sl = slice(j * N, (j + 1) * N)
        e = np.exp(-1j * w * t[sl])
        out.append(complex(np.dot(y_out[sl], e) / np.dot(y_in[sl], e)))
    return np.array(out)


def transient_estimate(R, m, window, q_default=None, agreement=None):
    """Estimated transient left in the window [m, m + window) of a sequence of per-period ratios.

    Parameters
    ----------
    R : array of complex
        The fundamental ratio of each single period (0, 1, 2, …) of one sine test.
    m : int
        First period of the window (periods m … m + window − 1 must be in ``R``, and m − 1 for a
        one-period window).
    window : int
        Periods in the window (the fit window's ``n_fit``).
    q_default, agreement : float, default ``SETTLE_Q_DEFAULT``, ``SETTLE_GEOMETRIC_AGREEMENT``

    Returns
    -------
    (estimate, q) : float, complex or None
        ``estimate`` bounds |R_m − R_∞|/|R|, the transient left in the window's first period (the fit
        over the window averages smaller ones), for a transient that decays geometrically by a factor
        q a period, R_j = R_∞ + C·q^j: with d the largest relative change |R_j − R_{j−1}|/|R| between the
        window's periods (from the one before it for a one-period window), the decay still to come sums
        to at most d/(1 − |q|) (exact for a real positive q).  q is measured as ΔR_j/ΔR_{j−1} when the
        last three such ratios (ending with the window) agree to ``agreement`` — the geometric
        assumption checked; a measured |q| ≥ 1 is a growing response (estimate ∞).  Where they
        disagree (the scatter of the single-period ratios — ≈ 5e-6 from period to period at −40 °C
        and high frequency —, or a mix of modes) or the sequence is too short, q = ``q_default`` is
        assumed (d × 2 for 0.5).  ``q`` is the measured factor, or None.
    """
    window = int(window)
    q_default = SETTLE_Q_DEFAULT if q_default is None else float(q_default)
    agreement = SETTLE_GEOMETRIC_AGREEMENT if agreement is None else float(agreement)
    R = np.asarray(R, complex)
    end = m + window                      # exclusive
    first = m if window >= 2 else m - 1   # the changes within the window (a one-period window: from the one before)
    if first < 0 or end > R.size:
        raise ValueError(f"window [{m}, {end}) needs periods {first}..{end - 1}; the sequence has {R.size}")
    ref = abs(R[end - 1])
    dR = np.diff(R[first:end])
    d = float(np.max(np.abs(dR))) / ref
    q = None
    hist = np.diff(R[max(0, end - 5):end])          # the last 4 changes → 3 ratios
    if hist.size >= 4 and np.all(hist != 0):
        rho = hist[1:] / hist[:-1]
        rbar = complex(np.mean(rho))
        if abs(rbar) > 0 and np.all(np.abs(rho - rbar) <= agreement * abs(rbar)):
            q = rbar
    if q is not None:
        if abs(q) >= 1:
            return math.inf, q
        return d / (1 - abs(q)), q
    return d / (1 - q_default), None


def _steps(res) -> int:
    """IDAS steps of one simulate() result (0 for a stand-in without stats)."""
    return int((getattr(res, "stats", None) or {}).get("nsteps", 0))


def _steady_state_run(run, initial, w, N, n_skip, n_fit, f, tol=None, window=None):
    """The closed-mode sine run to its steady state; returns (result, first period, periods, record).

    The run is simulated in pieces (each continuing from the last state): first
    ``SETTLE_MIN_PERIODS + window`` periods, then pieces of ``SETTLE_PIECE`` (at least one period).
    After each piece the x_volt/V_set ratio of every new single period is taken (:func:`_period_ratios`),
    and the first fit window [m, m + window) whose :func:`transient_estimate` is ≤ ``tol`` (default
    ``SETTLE_TOL``) is taken; ``window`` defaults to :func:`settled_window` (the DFT fit is exact over
    any number of whole periods, so the settled window need not be the fixed criterion's).  If none
    has settled by ``n_skip + n_fit`` periods — the fixed criterion's length — the fixed window
    [n_skip, n_skip + n_fit) is taken (the fixed criterion's result).  A negative ``tol`` turns the
    detection off (fixed criterion only).
    """
    tol = SETTLE_TOL if tol is None else tol
    W = settled_window(f, n_fit) if window is None else int(window)
    cap = n_skip + n_fit
    m_min = max(0 if W >= 2 else 1, int(SETTLE_MIN_PERIODS))     # a one-period window needs the period before
    if tol < 0 or m_min + W >= cap:
        res = run(cap, initial)
        return res, n_skip, n_fit, {"criterion": "fixed", "periods_skipped": n_skip, "periods_simulated": cap,
                                    "idas_steps": _steps(res)}
    runs, R = [], []
    done, state = 0, initial
    target = m_min + W
    last = None
    while True:
        r = run(target - done, state)
        runs.append(r)
        R.extend(_period_ratios(r.t, r["v_set"], r["x_volt"], w, N, range(target - done)))
        prev, done, state = done, target, r.final_state()
        for m in range(max(m_min, prev - W + 1), done - W + 1):     # the windows completed by this piece
            est, q = transient_estimate(R, m, W)
            last = (m, est, q)
            if est <= tol:
                joined = runs[0] if len(runs) == 1 else _Joined(*runs)
                rec = {"criterion": "settled", "periods_skipped": m, "periods_simulated": done,
                       "transient_estimate": est, "idas_steps": sum(_steps(x) for x in runs)}
                if q is not None:
                    rec["decay_per_period"] = abs(q)
                return joined, m, W, rec
        if done >= cap:
            joined = runs[0] if len(runs) == 1 else _Joined(*runs)
            return joined, n_skip, n_fit, {"criterion": "fixed (not settled)", "periods_skipped": n_skip,
                                           "periods_simulated": done,
                                           "transient_estimate_at_end": last[1] if last else None,
                                           "idas_steps": sum(_steps(x) for x in runs)}
        target = min(cap, done + max(1, int(math.ceil(SETTLE_PIECE * f - 1e-9))))


def response_point(f_hz, amplitude, conditions: Conditions | None = None, params: ParameterSet | None = None,
                   mode: str = "closed", model_options: dict | None = None, fit: FitSettings | None = None,
                   start: str | None = None, *, initial_state=None, return_state: bool = False) -> dict:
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
    initial_state : (x0, z0), optional
        Closed mode: start from this scaled state instead (``start`` is then "continued"): the final
        state of a previous test, which ends after whole periods at the sine's phase 0, where this
        test's sine starts — the frequency continuation of :func:`run_campaign`.
    return_state : bool
        Closed mode: add the run's final scaled state as ``"_final_state"`` (x, z) to the point.

    Returns
    -------
    dict with ``f_hz``, ``ok``, and per measured transfer (``cl``, ``ol`` or ``jp``) the complex
    ratio as ``[re, im]``, plus ``distortion`` (output residual), ``peak_error_v``, ``saturated``,
    ``t_sim`` [s] and ``wall_s``; closed mode: ``settle`` (the steady-state criterion's record).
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
        if initial_state is not None:
            initial, start = initial_state, "continued"
        res, n_skip, n_fit, settle = _steady_state_run(
            lambda periods, init: simulate(Sine(a / G, f), t_end=periods / f, conditions=conditions, params=params,
                                           dt_out=dt, rtol=fit.rtol, atol=fit.atol, model_options=model_options,
                                           initial=init, scenario=f"sine {f:g} Hz"),
            initial, w, N, n_skip, n_fit, f)
        out["settle"] = settle
        out["t_sim"] = t_end = settle["periods_simulated"] / f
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
        def dft(name):
            if CLOSED_FIT == "trend":
                return fund(name)
            return fundamental_dft(t, res[name], w, k0, k1)
        Vs, _ = dft("v_set")
        Xv, d_cl = dft("x_volt")
        E, _ = dft("v_err")
        Fb, d_ol = dft("v_fb")
        out["cl"] = [(Xv / Vs).real, (Xv / Vs).imag]
        out["ol"] = [(Fb / E).real, (Fb / E).imag]
        # the previous fit (a·cos + b·sin + c + d·t, least squares) over the same window, for comparison
        cl_trend = fund("x_volt")[0] / fund("v_set")[0]
        out["cl_trend_fit"] = [cl_trend.real, cl_trend.imag]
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
    if return_state and mode == "closed":
        out["_final_state"] = res.final_state()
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


def _point_key(case: Case, f, params: ParameterSet | None, model_options, fit: FitSettings, start,
               chain=None) -> tuple[str, dict]:
    """Cache key of one point: SHA-256 of every input it depends on.  A point of a continuation chain
    (``chain``: the chain's frequencies up to and including ``f``) also depends on every earlier point
    of its chain (its start is their final state), so the chain's frequencies are part of the key."""
    cond = case.conditions()
    p = cond.apply(ParameterSet() if params is None else params)
    desc = {"format": CACHE_FORMAT, "code": code_version(), "case": asdict(case), "f_hz": repr(float(f)),
            "params": {k: repr(float(v)) for k, v in sorted(p.to_dict().items())},
            "model_options": {k: model_options[k] for k in sorted(model_options or {})},
            "fit": asdict(default_fit(case.mode) if fit is None else fit), "start": start}
    if case.mode == "closed":
        desc["criterion"] = criterion_settings()
    if chain is not None:
        desc["chain"] = [repr(float(x)) for x in chain]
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


def _failed_point(f, exc):
    msg = str(exc).splitlines()[0][:300] if str(exc) else type(exc).__name__
    return {"f_hz": float(f), "ok": False, "error": f"{type(exc).__name__}: {msg}"}


def _worker(task):
    case, f, params, model_options, fit, start = task
    try:
        pt = response_point(f, case.amplitude, case.conditions(), params, case.mode, model_options, fit, start)
    except Exception as exc:  # recorded per point; the campaign goes on
        pt = _failed_point(f, exc)
    return _json_safe(pt)


def predicted_start(f, history):
    """The start of a chain's next test at ``f`` [Hz] from the final states of the tests before it.

    ``history`` holds (frequency, final state, settled) of the chain's last tests, most recent last.
    When the last two tests both *settled* (their final states lie on their orbits within the
    criterion), the secant predictor of a continuation method: the orbit's state at the sine's phase 0,
    extrapolated linearly in log f through the last two, s = s₁ + r·(s₁ − s₂), r = ln(f/f₁)/ln(f₁/f₂)
    (the orbit moves smoothly with the frequency, so the error left falls from first to second order
    in the step).  Otherwise the last test's final state: extrapolating through states that still carry
    a transient doubles it (measured, 5 V, 20 °C, 29–143 Hz where the tests run to the fixed
    criterion's length: errors 2e-4…8e-4 against the tight reference with the secant through unsettled
    states).  With no history, None (the equilibrium).  Only with ``CHAIN_PREDICTOR = "secant"``; the
    default "previous" always hands on the last test's final state.
    """
    if not history:
        return None
    f1, s1, settled1 = history[-1]
    if CHAIN_PREDICTOR != "secant" or len(history) < 2 or not (settled1 and history[-2][2]):
        return s1
    f2, s2, _ = history[-2]
    r = math.log(float(f) / f1) / math.log(f1 / f2)
    return tuple(np.asarray(a1, float) + r * (np.asarray(a1, float) - np.asarray(a2, float)) for a1, a2 in zip(s1, s2))


def _chain_worker(task):
    """The points of one continuation chain, in order: the first from ``start`` (the equilibrium), each
    next one from :func:`predicted_start` of the ones before.  If a test from the predicted state fails,
    it is run again from the previous test's final state (recorded as ``"start_retry"``).  After a
    failed point the chain goes on from the equilibrium again; such points are flagged
    ``"continued_after_failure"`` (not cached)."""
    case, freqs, params, model_options, fit, start = task
    out, history, broken = [], [], False
    for f in freqs:
        init = predicted_start(f, history)
        try:
            try:
                pt = response_point(f, case.amplitude, case.conditions(), params, case.mode, model_options, fit,
                                    start, initial_state=init, return_state=True)
            except SimulationError as exc:
                if init is None or init is history[-1][1]:
                    raise
                pt = response_point(f, case.amplitude, case.conditions(), params, case.mode, model_options, fit,
                                    start, initial_state=history[-1][1], return_state=True)
                pt["start_retry"] = f"from the previous state (predicted start failed: {str(exc)[:120]})"
            state = pt.pop("_final_state", None)
        except Exception as exc:  # recorded per point; the chain restarts from the equilibrium
            pt, history, broken = _failed_point(f, exc), [], True
            out.append(_json_safe(pt))
            continue
        settled = (pt.get("settle") or {}).get("criterion") == "settled"
        history = (history + [(float(f), state, settled)])[-2:] if state is not None else []
        if broken:
            pt["continued_after_failure"] = True
        out.append(_json_safe(pt))
    return out


def _point_task(shared, task):
    """One point as an executor task (:mod:`analysis.executor`): ``shared`` is unused."""
    return _worker(task)


def _chain_task(shared, task):
    """One continuation chain as an executor task: a list of points."""
    return _chain_worker(task)


def point_cost(f, fit: FitSettings | None = None) -> float:
    """Rough relative CPU cost of one closed-mode sine test at ``f`` [Hz] for scheduling: the fixed
    criterion's periods times a per-period cost falling as f^−0.3 (IDAS steps a period, measured on the
    thesis base case: ≈ 60 ms at 1 Hz, 25 ms at 100 Hz, 6 ms at 1 kHz)."""
    fit = FitSettings() if fit is None else fit
    n_skip, n_fit = fit.windows(f)
    return (n_skip + n_fit) * float(f) ** -0.3


def continuation_chains(freqs, n_chains=2, fit: FitSettings | None = None, descending: bool = True) -> list:
    """Split a case's frequencies into ``n_chains`` contiguous chains of about equal :func:`point_cost`,
    each in the order it runs (one task; its first point starts from the equilibrium, every next one from
    the final state of the one before).

    ``descending`` (the default) runs each chain from its highest frequency down.  Measured on the
    thesis cases against the tight reference (bench ``campaign_accuracy``): going down, each orbit starts
    from one of smaller rod motion, and the slow offset it carries (the rod, load and feedback
    positions' mean: friction and the integrator keep a history at the 1e-5 level) stays closer to that
    of a start from rest; going up, −40 °C lost accuracy at 170–350 Hz (2e-5 instead of 6e-6).
    """
    freqs = [float(f) for f in sorted(freqs)]
    n = max(1, min(int(n_chains), len(freqs)))
    cost = np.cumsum([point_cost(f, fit) for f in freqs])
    cuts = [0]
    for k in range(1, n):
        j = int(np.searchsorted(cost, cost[-1] * k / n)) + 1
        cuts.append(min(max(j, cuts[-1] + 1), len(freqs) - (n - k)))
    cuts.append(len(freqs))
    chains = [freqs[a:b] for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
    return [c[::-1] for c in chains] if descending else chains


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
                 executor=None, continuation: bool = True, chains_per_case: int = 2) -> list[dict]:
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
    continuation : bool
        Closed-mode cases (with ``start`` None or "equilibrium"): run each case's frequencies as
        ``chains_per_case`` continuation chains (:func:`continuation_chains`, one task each, each
        from its highest frequency down; the first point of a chain starts from the equilibrium,
        every next one from the final state of the one before).  False: every point is its own task
        from ``start``.
    chains_per_case : int
        Chains per case (more chains: better load balance over the workers, more starts from rest).

    Returns
    -------
    list of dict, one per case: ``case`` (dict), ``label``, ``points`` (sorted by frequency, each with ``ok``),
    ``n_failed``, ``n_cached``.

    Notes
    -----
    The cache holds one file per point; the key of a chain point includes the chain's frequencies up to
    it (:func:`_point_key`).  A chain is taken from the cache only whole; if any of its points is missing
    the chain is run again (its points depend on each other) and all of them are stored.  Tasks run
    longest first (estimated by :func:`point_cost`) for a balanced pool.
    """
    freqs = default_frequencies() if freqs_hz is None else np.asarray(freqs_hz, float)
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} must be a positive integer")
    if not isinstance(chains_per_case, (int, np.integer)) or chains_per_case < 1:
        raise ValueError(f"chains_per_case = {chains_per_case!r} must be a positive integer")
    cache = None if cache_dir is None else Path(cache_dir) / "freq"
    results = {c: {} for c in cases}
    cached_count = {c: 0 for c in cases}
    todo = []                      # (kind, task, cost): kind "point" or "chain"
    bar = _Progress(len(cases) * len(freqs), enabled=progress)
    keys = {}
    for c in cases:
        chained = continuation and c.mode == "closed" and start in (None, "equilibrium") and len(freqs) > 1
        groups = continuation_chains(freqs, chains_per_case, fit) if chained else [[float(f)] for f in freqs]
        for group in groups:
            found, ok_keys = {}, True
            for i, f in enumerate(group):
                try:
                    key, desc = _point_key(c, f, params, model_options, fit, start,
                                           chain=group[:i + 1] if chained else None)
                except ValueError as exc:       # invalid case (e.g. temperature outside the fluid's range)
                    ok_keys = False
                    err = f"ValueError: {exc}"
                    break
                keys[(c, float(f))] = (key, desc)
                pt = cache_load(cache / f"{key}.json", key) if cache is not None else None
                if pt is not None:
                    found[float(f)] = pt
            if not ok_keys:
                for f in group:
                    results[c][float(f)] = {"f_hz": float(f), "ok": False, "error": err}
                    bar.update(ok=False)
                continue
            if len(found) == len(group):
                for f in group:
                    results[c][float(f)] = found[float(f)]
                    cached_count[c] += 1
                    bar.update(ok=True, cached=True)
                continue
            cost = sum(point_cost(f, fit) for f in group)
            if chained:
                todo.append(("chain", (c, list(group), params, model_options, fit, start), cost))
            else:
                todo.append(("point", (c, group[0], params, model_options, fit, start), cost))

    def store(c, pt):
        f = float(pt["f_hz"])
        results[c][f] = pt
        if cache is not None and pt.get("ok") and not pt.get("continued_after_failure"):
            key, desc = keys[(c, f)]
            try:
                cache_store(cache / f"{key}.json", key, desc, pt)
            except OSError as exc:
                print(f"ehsa: warning: could not write the cache ({exc})", file=sys.stderr)
        bar.update(ok=bool(pt.get("ok")))

    def finish(i, rec):
        kind, task, _ = todo[i]
        c = task[0]
        if kind == "point":
            store(c, rec)
            return
        if isinstance(rec, dict):             # the whole chain failed (dead worker)
            rec = [dict(rec, f_hz=float(f)) for f in task[1]]
        for pt in rec:
            store(c, pt)

    if todo:
        todo.sort(key=lambda t: -t[2])       # longest first, for a balanced pool
        if executor is None:
            from .executor import InProcess, LocalProcesses
            executor = InProcess() if workers == 1 or len(todo) == 1 else LocalProcesses(min(workers, len(todo)))

        def failed(i, why, runtime):           # a dead worker: record the point(s) and go on
            kind, task, _ = todo[i]
            return {"f_hz": float(task[1][0] if kind == "chain" else task[1]), "ok": False,
                    "error": f"worker failed: {why}"}

        executor.map(_campaign_task, None, [(k, t) for k, t, _ in todo], finish, on_failure=failed)
    out = []
    for c in cases:
        pts = [results[c][float(f)] for f in freqs]
        out.append({"case": asdict(c), "label": c.label, "points": pts,
                    "n_failed": sum(1 for p in pts if not p.get("ok")), "n_cached": cached_count[c]})
    return out


def _campaign_task(shared, item):
    """An executor task of :func:`run_campaign`: ("point", task) → a point, ("chain", task) → a list."""
    kind, task = item
    return _chain_task(shared, task) if kind == "chain" else _point_task(shared, task)
