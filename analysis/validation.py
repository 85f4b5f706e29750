"""Validation scenarios: one function per published test of the thesis (chapter 3 and the requirements table).

Each scenario runs the model through the public API and returns
:class:`Check` rows (thesis value · model value · tolerance · pass/fail) and,
when given an output folder, its figures.  ``run_all`` drives them for
``ehsa validate``.  Tolerances are stated per check (see docs/validation.md
for why each was chosen); none is tuned to make a check pass.

Reading of the inputs (the thesis's figures are not all consistent):

* §3.1.1 applies the voltage at the coil amplifier: i = k_amp·V/R,
  8 mA at 5 V and 16 mA at 10 V.
* §3.1.2 and the table of §3.2.1 drive the jet pipe with the current scaled to
  the full-scale current: i = (V / V_rif,max)·imax_sv = 1 mA/V, so 10 V ↔ 10 mA
  ↔ x_jp,max = 0.104 mm and 1 V ↔ 1.04e-5 m.
* Fig. 63's caption ties 8 mA to 0.12 mm; with 10 mA ↔ 0.104 mm this cannot
  hold (8 mA gives 0.083 mm): reported as a *contradiction* (status
  ``"contradiction"``, both figures and their sections), not as a model
  failure; it does not count toward the exit code unless ``--strict``.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ehsa_sym import ParameterSet
from ehsa_sym.actuator import piston_area, seal_friction_level, spring_force

from . import metrics
from .signals import Sine, Step, Table, Trapezoid
from .simulation import Conditions, ScasSchedule, simulate
from .static import blocked_load_pressure, load_flow

THESIS = Conditions()            # §3.1.4: 17 MPa, 0.3 MPa, 20 °C, MIL-PRF-83282
TRAPEZOID_RATE = 0.05            # m/s: chosen ramp rate (not printed), 40 ms ramps for −2 mm
V_PER_MA = 1e-3                  # A per V in the current-driven jet-pipe tests (reading of §3.1.2)


MODEL_OPTIONS: dict = {}         # structural model options for every scenario (set by run_all)


def _simulate(*args, **kw):
    return simulate(*args, model_options=dict(MODEL_OPTIONS), **kw)


@dataclass(frozen=True)
class Contradiction:
    """Two published figures of the thesis that no model can meet together.

    ``figure``/``section`` is the figure the check compares the model with;
    ``other_figure``/``other_section`` the published figure it contradicts.
    """
    figure: str
    section: str
    other_figure: str
    other_section: str

    def __str__(self):
        return f"{self.figure} ({self.section}) contradicts {self.other_figure} ({self.other_section})"


STATUSES = ("pass", "fail", "contradiction")


@dataclass
class Check:
    """One row of the validation table.

    ``passed`` is whether the model meets the thesis value within the
    tolerance.  ``status`` is the verdict: ``"pass"``, ``"fail"``, or
    ``"contradiction"`` when ``contradiction`` names another published figure
    that this one contradicts (then ``passed`` says nothing about the model and
    the JSON reports ``"passed": null``).
    """
    id: str
    description: str
    thesis: object
    model: object
    unit: str
    tolerance: str
    passed: bool
    note: str = ""
    contradiction: Contradiction | None = None

    @property
    def status(self) -> str:
        if self.contradiction is not None:
            return "contradiction"
        return "pass" if self.passed else "fail"

    def to_dict(self):
        d = asdict(self)
        for k in ("thesis", "model"):
            v = d[k]
            if isinstance(v, (np.floating, np.integer)):
                d[k] = float(v)
            if isinstance(d[k], float) and not math.isfinite(d[k]):
                d[k] = None
        d["status"] = self.status
        d["passed"] = None if self.contradiction is not None else bool(d["passed"])
        return d


@dataclass
class ScenarioResult:
    name: str
    title: str
    checks: list
    figures: list = field(default_factory=list)
    seconds: float = 0.0


def _rel(model, thesis, rel):
    return bool(np.isfinite(model) and abs(model - thesis) <= rel * abs(thesis))


def _fig():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _response_figures(r, out, stem, titles, zoom_ms):
    """Position, zoomed position and dashboard PNGs of a time-domain scenario (Figs. 54–62 layout)."""
    from .plots import dashboard, position_plot
    names = [f"{stem}.png", f"{stem}_zoom.png", f"{stem}_dashboard.png"]
    position_plot(r, Path(out) / names[0], titles[0])
    position_plot(r, Path(out) / names[1], titles[1], xlim_ms=zoom_ms)
    dashboard(r, Path(out) / names[2], titles[2])
    return names


def _save(fig, out, name):
    from .io import atomic_savefig
    path = Path(out) / name
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=85)
    _fig().close(fig)
    return name


# ---------------------------------------------------------------------------------------------
def rated_current(out=None, params=None) -> ScenarioResult:
    """§3.1.1, Fig. 47: coil current for coil voltages 0…10 V (staircase of 1 V, 5 ms each)."""
    params = ParameterSet() if params is None else params
    levels = np.arange(0, 11)
    hold = 5e-3

    def v_of_t(t):
        return np.minimum(np.floor(np.asarray(t) / hold), 10.0)

    r = _simulate(t_end=hold * 11 - 1e-9, params=params, drive="coil_voltage", drive_value=v_of_t, dt_out=2e-5,
                 scenario="rated current")
    i_end = {int(v): float(np.interp((v + 1) * hold - 2e-4, r.t, r["i_sv"])) for v in levels}
    checks = [
        Check("current_5V", "coil current at 5 V (rated current, requirements table)", 8.0, i_end[5] * 1e3, "mA",
              "±2 %", _rel(i_end[5], 8e-3, 0.02)),
        Check("current_10V", "coil current at 10 V (maximum voltage)", 16.0, i_end[10] * 1e3, "mA", "±2 %",
              _rel(i_end[10], 16e-3, 0.02),
              "§3.1.2 calls 10 mA the maximum current: with the §3.1.1 coil 10 V gives 16 mA; the jet pipe "
              "then rests on its 1.15·x_max stop"),
    ]
    figs = []
    if out:
        plt = _fig()
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(r.t * 1e3, r["v_com"], label="V_com [V]")
        ax.plot(r.t * 1e3, r["i_sv"] * 1e3, "r", label="i_sv [mA]")
        ax.set_xlabel("time [ms]")
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title("Rated current (Fig. 47)")
        figs.append(_save(fig, out, "rated_current.png"))
    return ScenarioResult("rated_current", "Rated current (§3.1.1, Fig. 47)", checks, figs)


def _current_run(i_of_t, t_end, params, dt=2e-6, name=""):
    return _simulate(t_end=t_end, params=params, drive="current", drive_value=i_of_t, dt_out=dt, scenario=name)


def jet_pipe(out=None, params=None) -> ScenarioResult:
    """§3.1.2 (Figs. 48–50) and the voltage table of §3.2.1: torque and jet-pipe stroke."""
    params = ParameterSet() if params is None else params
    checks, figs = [], []
    # full-scale current (10 V ↔ 10 mA)
    r10 = _current_run(10 * V_PER_MA, 3e-3, params, name="jet pipe 10 mA")
    x10, t10 = float(r10["x_jp"][-1]), float(r10["torque"][-1])
    checks.append(Check("xjp_max", "jet-pipe stroke at maximum current 10 mA", 0.104, x10 * 1e3, "mm", "±2 %",
                        _rel(x10, 1.04e-4, 0.02)))
    checks.append(Check("torque_max", "torque-motor torque at 10 mA (steady)", 8.0, t10, "N·m", "±10 %",
                        _rel(t10, 8.0, 0.10), "steady torque = k_a·K_f·x_jp,max; 'about 8 N·m' in §3.1.2"))
    # 1 V step
    r1 = _current_run(1 * V_PER_MA, 3e-3, params, name="jet pipe 1 V step")
    x1 = float(r1["x_jp"][-1])
    checks.append(Check("xjp_step_1V", "jet-pipe displacement, 1 V step, steady state (Fig. 49)", 0.0104, x1 * 1e3,
                        "mm", "±2 %", _rel(x1, 1.04e-5, 0.02)))
    # voltage table of §3.2.1
    table = {2: 0.02, 4: 0.041, 6: 0.062, 8: 0.083}
    xs = {}
    for v, x_mm in table.items():
        rv = _current_run(v * V_PER_MA, 3e-3, params, name=f"jet pipe {v} V")
        xs[v] = float(rv["x_jp"][-1])
        checks.append(Check(f"xjp_{v}V", f"jet-pipe displacement at {v} V (table of §3.2.1)", x_mm, xs[v] * 1e3,
                            "mm", "±5 %", _rel(xs[v] * 1e3, x_mm, 0.05)))
    # 1 V, 400 Hz sine (Fig. 50): moderate attenuation
    f = 400.0
    rs = _current_run(lambda t: V_PER_MA * np.sin(2 * math.pi * f * t), 12 / f, params, dt=1 / f / 200,
                      name="jet pipe 400 Hz")
    m = rs.t >= 4 / f
    amp, _, _ = metrics.fundamental(rs.t[m], rs["x_jp"][m], f)
    ratio = amp / x1
    checks.append(Check("xjp_400Hz", "jet-pipe amplitude ratio, 1 V sine at 400 Hz (Fig. 50, 'moderate attenuation')",
                        "> 0.708 (−3 dB)", ratio, "-", "≥ 0.708", bool(ratio >= 10 ** (-3 / 20))))
    # Fig. 63 caption: 8 mA ↔ 0.12 mm
    r8 = _current_run(8e-3, 3e-3, params, name="jet pipe 8 mA")
    x8 = float(r8["x_jp"][-1])
    checks.append(Check("xjp_8mA_fig63", "jet-pipe displacement at the rated 8 mA (Fig. 63 caption)", 0.12, x8 * 1e3,
                        "mm", "±5 %", _rel(x8 * 1e3, 0.12, 0.05),
                        "contradiction in the thesis: 10 mA ↔ 0.104 mm (§3.1.2) and a linear torque motor give "
                        "0.083 mm at 8 mA (the §3.2.1 table's 8 V); 0.12 mm is the 1.15·x_max travel limit",
                        contradiction=Contradiction("8 mA ↔ 0.12 mm", "Fig. 63 caption",
                                                    "10 mA ↔ 0.104 mm (maximum current ↔ x_jp,max)", "§3.1.2")))
    if out:
        plt = _fig()
        fig, ax = plt.subplots(3, 1, figsize=(8, 8))
        ax[0].plot(r10.t * 1e3, r10["torque"], "r", label="torque [N·m]")
        ax[0].plot(r10.t * 1e3, r10["x_jp"] * 1e5, "b", label="x_jp [1e-5 m]")
        ax[0].set_title("10 mA step: torque and jet-pipe displacement (Fig. 48)")
        ax[1].plot(r1.t * 1e3, r1["x_jp"], label="x_jp [m]")
        ax[1].axhline(1.04e-5, color="k", ls="--", label="1.04e-5 m")
        ax[1].set_title("1 V (1 mA) step (Fig. 49)")
        ax[2].plot(rs.t * 1e3, rs["x_jp"], label="x_jp [m]")
        ax[2].plot(rs.t * 1e3, rs["i_sv"] * x1 / V_PER_MA, "k--", label="i scaled to static x_jp")
        ax[2].set_title("1 V (1 mA) sine at 400 Hz (Fig. 50)")
        for a in ax:
            a.grid(alpha=0.3)
            a.legend(fontsize=8)
            a.set_xlabel("time [ms]")
        figs.append(_save(fig, out, "jet_pipe.png"))
    return ScenarioResult("jet_pipe", "Torque motor and jet pipe (§3.1.2, Figs. 48–50; table of §3.2.1)", checks, figs)


def jet_pipe_frequency_response(out=None, params=None, freqs=None) -> ScenarioResult:
    """§3.2.1, Fig. 63 and the requirements table: x_jp over the input current, sine at the rated 8 mA amplitude."""
    params = ParameterSet() if params is None else params
    freqs = np.array([10, 50, 100, 200, 300, 400, 600, 1000.0]) if freqs is None else np.asarray(freqs, float)
    amp_i = 8e-3 * 0.5   # half the rated current: keeps the jet pipe off its travel stop at every frequency
    r0 = _current_run(amp_i, 3e-3, params, name="jet pipe static")
    static = float(r0["x_jp"][-1]) / amp_i
    mags, phases = [], []
    for f in freqs:
        n_per = 12
        r = _current_run(lambda t: amp_i * np.sin(2 * math.pi * f * t), n_per / f, params, dt=1 / f / 100,
                         name=f"jet pipe FR {f:g} Hz")
        m = r.t >= 4 / f
        a, phx, _ = metrics.fundamental(r.t[m], r["x_jp"][m], f)
        _, phi, _ = metrics.fundamental(r.t[m], r["i_sv"][m], f)
        mags.append(20 * math.log10(a / amp_i / static))
        phases.append(math.degrees((phx - phi + math.pi) % (2 * math.pi) - math.pi))
    mags, phases = np.array(mags), np.array(phases)
    below = freqs < 400.0 + 1e-9
    worst_mag = float(np.min(mags[below]))
    worst_phase = float(np.min(phases[below]))
    checks = [
        Check("jp_fr_gain", "x_jp/i amplitude ratio, worst below 400 Hz (requirements table)", "> −3", worst_mag,
              "dB", "> −3 dB", bool(worst_mag > -3.0)),
        Check("jp_fr_phase", "x_jp/i phase lag, worst below 400 Hz (requirements table)", "< 90", -worst_phase,
              "deg", "< 90°", bool(-worst_phase < 90.0)),
    ]
    figs = []
    if out:
        plt = _fig()
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        ax[0].semilogx(freqs, mags, "o-")
        ax[0].axhline(-3, color="r", ls="--")
        ax[0].set_ylabel("|x_jp/i| [dB]")
        ax[1].semilogx(freqs, phases, "o-")
        ax[1].axhline(-90, color="r", ls="--")
        ax[1].set_ylabel("phase [deg]")
        ax[1].set_xlabel("frequency [Hz]")
        for a in ax:
            a.axvline(400, color="k", ls=":")
            a.grid(alpha=0.3, which="both")
        ax[0].set_title("Jet-pipe frequency response, nonlinear sine sweep at 4 mA (Fig. 63)")
        figs.append(_save(fig, out, "jet_pipe_bode.png"))
    return ScenarioResult("jet_pipe_fr", "Jet-pipe frequency response (§3.2.1, Fig. 63)", checks, figs)


def receiver_areas(out=None, params=None) -> ScenarioResult:
    """Fig. 51: receiver areas equal at x_jp = 0, one rising, one falling over the stroke."""
    from ehsa_sym import jet_pipe as jp
    params = ParameterSet() if params is None else params
    lim = params["k_jp_sat"] * params["x_jp_max"]
    xs = np.linspace(-lim, lim, 401)
    a = np.array([[float(v) for v in jp.receiver_areas(params, x)] for x in xs])
    eq = abs(a[200, 0] - a[200, 1]) / a[200, 0]
    mono = bool(np.all(np.diff(a[:, 0]) > 0) and np.all(np.diff(a[:, 1]) < 0))
    checks = [Check("areas_equal_null", "A_dx = A_sx at x_jp = 0 (Fig. 51)", 0.0, eq, "relative", "< 1e-9",
                    bool(eq < 1e-9)),
              Check("areas_monotone", "A_dx rises and A_sx falls over the whole stroke (Fig. 51)", True, mono, "-",
                    "strict", mono)]
    figs = []
    if out:
        plt = _fig()
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(xs * 1e3, a[:, 0] * 1e6, label="A_dx")
        ax.plot(xs * 1e3, a[:, 1] * 1e6, label="A_sx")
        ax.plot(xs * 1e3, a[:, 2] * 1e6, "--", label="A_dx,R")
        ax.plot(xs * 1e3, a[:, 3] * 1e6, "--", label="A_sx,R")
        ax.set_xlabel("x_jp [mm]")
        ax.set_ylabel("area [mm²]")
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title("Receiver areas (Fig. 51)")
        figs.append(_save(fig, out, "receiver_areas.png"))
    return ScenarioResult("receiver_areas", "Receiver areas (Fig. 51)", checks, figs)


def flow(out=None, params=None) -> ScenarioResult:
    """§3.1.3, Figs. 14, 52, 53 and the requirements table: inlet flow and flow–pressure characteristic."""
    from .simulation import equilibrium, get_model
    params = ParameterSet() if params is None else params
    m = get_model(**MODEL_OPTIONS)
    ps = THESIS.apply(params)
    x0, z0 = equilibrium(m, ps, m.input_vector())
    q = float(m.signal_function(["q_supply"])(x0, z0, m.input_vector(), m.parameter_vector(ps), 0)) / m.n_jet_pipes
    checks = [Check("inlet_flow", "inlet flow per jet pipe at 17 MPa, 20 °C, null (requirements table)", 0.45,
                    q * 6e4, "l/min", "±10 %", _rel(q * 6e4, 0.45, 0.10))]
    # flow–pressure characteristic at −10 °C, Ps 17 MPa, full deflection (Fig. 52)
    cold = Conditions(temperature=263.15)
    x_full = params["x_jp_max"]
    p_bl = blocked_load_pressure(x_full, cold, params, model_options=dict(MODEL_OPTIONS))
    # up to just past the blocked load, where the flow reverses; further on, at −10 °C the reversed flow
    # empties the low-pressure chamber faster than its receiver refills it (p₂ → 0: the steady curve ends)
    grid = np.linspace(0.0, 1.05 * p_bl if np.isfinite(p_bl) else cold.supply_pressure, 25)
    fp = load_flow(x_full, grid, cold, params, model_options=dict(MODEL_OPTIONS))
    ok = fp["converged"]
    qlf = fp["q_load"]
    falls = bool(np.all(ok) and np.all(np.diff(qlf) < 0))
    zero_at_block = bool(np.isfinite(p_bl) and p_bl > 0)
    checks.append(Check("flow_pressure_shape", "load flow falls as load pressure rises (Figs. 14, 52; −10 °C, 17 MPa)",
                        True, falls, "-", "strictly decreasing to 1.05·p_blocked", falls))
    checks.append(Check("flow_pressure_blocked", "zero load flow at the blocked-load pressure (Fig. 52)", "> 0",
                        p_bl / 1e6, "MPa", "exists", zero_at_block,
                        "the measured curve of Fig. 14 is not in the text: only its shape can be checked"))
    # flow vs temperature at constant Δp (Fig. 53)
    temps = np.array([-40, -20, -10, 0, 20, 50, 80, 110, 135.0])
    qs = []
    for tc in temps:
        c = Conditions(temperature=tc + 273.15)
        pc = c.apply(params)
        x0, z0 = equilibrium(m, pc, m.input_vector())
        qs.append(float(m.signal_function(["q_supply"])(x0, z0, m.input_vector(), m.parameter_vector(pc), 0))
                  / m.n_jet_pipes)
    qs = np.array(qs)
    rising = bool(np.all(np.diff(qs) > 0))
    checks.append(Check("flow_vs_temperature", "inlet flow rises with temperature at constant Δp (Fig. 53)", True,
                        rising, "-", "strictly increasing −40…135 °C", rising))
    figs = []
    if out:
        plt = _fig()
        fig, ax = plt.subplots(1, 2, figsize=(11, 4))
        ax[0].plot(fp["p_load"] / 1e6, fp["q_load"] * 6e4, "o-")
        ax[0].axhline(0, color="k", lw=0.5)
        ax[0].set_xlabel("load pressure P1 − P2 [MPa]")
        ax[0].set_ylabel("load flow [l/min]")
        ax[0].set_title("Flow–pressure, x_jp,max, 17 MPa, −10 °C (Fig. 52)")
        ax[1].plot(temps, qs * 6e4, "o-")
        ax[1].set_xlabel("temperature [°C]")
        ax[1].set_ylabel("inlet flow per jet pipe [l/min]")
        ax[1].set_title("Inlet flow vs temperature (Fig. 53)")
        for a in ax:
            a.grid(alpha=0.3)
        figs.append(_save(fig, out, "flow.png"))
    return ScenarioResult("flow", "Flow rate (§3.1.3, Figs. 14, 52, 53)", checks, figs)


SETTLED_WINDOW = 0.2     # the last fraction of a run (of the hold, for the trapezoid) a steady-state check looks at
PERIODIC_TOL = 0.01      # a sine response repeats with the input's period to 1 % of the set-point amplitude


def settled_error(t, x, x_set, t_from, t_to=None):
    """The steady-state error over a settled window, not at one sample.

    Parameters
    ----------
    t, x, x_set : arrays
        Time [s], rod position and set point [m].
    t_from, t_to : float
        The window [s] (``t_to`` default: the end of the run).

    Returns
    -------
    error : float
        The signed error x − x_set [m] of the largest magnitude in the window: a rod that oscillates about
        the set point, or creeps toward it, is judged by its worst sample there.
    peak_to_peak : float
        max x − min x over the window [m] (the size of an oscillation, or of the creep).
    """
    t = np.asarray(t, float)
    m = (t >= t_from) & (t <= (t[-1] if t_to is None else t_to))
    xm = np.asarray(x, float)[m]
    e = xm - np.asarray(x_set, float)[m]
    k = int(np.argmax(np.abs(e)))
    return float(e[k]), float(np.max(xm) - np.min(xm))


def period_mismatch(t, x, freq, t_from):
    """Largest |x(t) − x(t − 1/freq)| [m] for t ≥ t_from + 1/freq: zero for a response that repeats with the
    input's period; an oscillation at a frequency of its own (a limit cycle) makes it about its peak-to-peak."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    period = 1.0 / freq
    m = t >= t_from + period
    return float(np.max(np.abs(x[m] - np.interp(t[m] - period, t, x))))


def _springs_in_use():
    return MODEL_OPTIONS.get("springs", "caged")


def spring_hold_note(pc, x_hold, springs, area):
    """Why a held position needs a load pressure: the centring springs' force at ``x_hold`` (§2.4) in words."""
    f = abs(float(spring_force(pc, x_hold, springs)))
    other = "opposed" if springs == "caged" else "caged"
    f_other = abs(float(spring_force(pc, x_hold, other)))
    law = "F_spring0 + K·x" if springs == "caged" else "2K·x (no net preload)"
    return (f"the {springs} springs need {law} ≈ {f:.0f} N at {x_hold * 1e3:g} mm: a {f / area / 1e6:.2f} MPa hold "
            f"(with {other} springs {f_other:.0f} N)")


def step(out=None, params=None) -> ScenarioResult:
    """§3.1.4, Figs. 54–56: 1.5 mm step, 1 s.

    The steady-state error is the worst over the last ``SETTLED_WINDOW`` of the run, and the step counts as
    settled only when it stays in the 2 % band over that whole window: a rod that oscillates about the set
    point fails both.
    """
    params = ParameterSet() if params is None else params
    t_end, target = 1.0, 1.5e-3
    r = _simulate(Step(target), t_end=t_end, conditions=THESIS, params=params, dt_out=2e-5, scenario="step 1.5 mm")
    sm = metrics.step_metrics(r.t, r["x"], target)
    t_win = t_end * (1 - SETTLED_WINDOW)
    ess, pp = settled_error(r.t, r["x"], r["x_set"], t_win)
    ts = sm["settling_time"]
    settled = bool(math.isfinite(ts) and ts <= t_win)
    pc = THESIS.apply(params)
    ok_ss = bool(abs(ess) <= 0.005 * target)
    win = f"the last {t_end * SETTLED_WINDOW:g} s"
    if not settled:
        ss_note = (f"not settled: the rod moves {pp * 1e6:.3g} µm peak-to-peak over {win} (worst error there "
                   f"{ess * 1e6:.4g} µm, {float(r['x'][-1] - target) * 1e6:.4g} µm at {t_end:g} s)")
    else:
        ss_note = (f"worst error over {win} ({float(r['x'][-1] - target) * 1e6:.4g} µm at {t_end:g} s); "
                   + spring_hold_note(pc, target, _springs_in_use(), float(piston_area(pc)))
                   + f"; the PI's integral time constant K_p/K_i ≈ {pc['K_p'] / pc['K_i']:.3g} s (K_i = "
                   f"{pc['K_i']:.4g} s⁻¹) removes the proportional error this hold leaves"
                   + (" far slower than the run" if pc["K_p"] / pc["K_i"] > t_end else ""))
    os_pct = sm["overshoot_pct"]
    os_ok = bool(0 < os_pct < 10)
    os_note = "" if os_ok else (
        f"{'no overshoot' if os_pct == 0 else f'{os_pct:.3g} % overshoot'}: the rod's peak is "
        f"{float(np.max(r['x'])) * 1e3:.4g} mm for the 1.5 mm set point; Fig. 55 shows a slight overshoot")
    if not settled:
        ts_note = (f"not settled: the rod is outside the 2 % band at {ts * 1e3:.4g} ms, within {win}"
                   if math.isfinite(ts) else f"not settled: the rod is outside the 2 % band at the end of the run")
    else:
        ts_note = ""
    checks = [
        Check("step_overshoot", "step 1.5 mm: slight overshoot (Fig. 55)", "0 < OS < 10", os_pct, "%",
              "0 < OS < 10 %", os_ok, os_note),
        Check("step_ss_error", "step 1.5 mm: zero steady-state error, worst over the last 0.2 s (Fig. 55)", 0.0,
              ess * 1e6, "µm", "|e| ≤ 0.5 % of the step (7.5 µm) over the last 0.2 s", ok_ss and settled, ss_note),
        Check("step_rise_time", "step 1.5 mm: rise time 10–90 % (reported)", None, sm["rise_time"] * 1e3, "ms",
              "reported", True),
        Check("step_settling_time", "step 1.5 mm: settling time, 2 % band (reported; must settle)", None,
              ts * 1e3 if settled else None, "ms", "reported; in the band over the last 0.2 s", settled, ts_note),
        Check("max_voltage", "controller output stays within the 10 V maximum voltage (requirements table)", 10.0,
              float(np.max(np.abs(r["v_com"]))), "V", "≤ 10 V", bool(np.max(np.abs(r["v_com"])) <= 10.0 + 1e-9)),
    ]
    figs = _response_figures(r, out, "step", ("Step 1.5 mm (Fig. 54)", "Step 1.5 mm, first 50 ms (Fig. 55)",
                                              "SCAS dashboard, step (Fig. 56)"), (0, 50)) if out else []
    return ScenarioResult("step", "Step 1.5 mm (§3.1.4, Figs. 54–56)", checks, figs)


def trapezoid(out=None, params=None) -> ScenarioResult:
    """Figs. 57–59: −2 mm trapezoid, ramps at 0.05 m/s (rate not printed; chosen within the flow limit)."""
    params = ParameterSet() if params is None else params
    amp, hold = -2e-3, 0.3
    t_ramp = abs(amp) / TRAPEZOID_RATE
    sig = Trapezoid(amp, t_ramp, hold, t0=0.01)
    r = _simulate(sig, t_end=1.0, conditions=THESIS, params=params, dt_out=1e-5, scenario="trapezoid -2 mm")
    t0, t1 = 0.01, 0.01 + t_ramp
    lag_up = metrics.ramp_lag(r.t, r["x"], r["x_set"], t0 + 0.3 * t_ramp, t1 - 0.05 * t_ramp)
    t2 = t1 + hold
    lag_down = metrics.ramp_lag(r.t, r["x"], r["x_set"], t2 + 0.3 * t_ramp, t2 + 0.95 * t_ramp)
    lag = 0.5 * (lag_up + lag_down)
    # the worst error over the last SETTLED_WINDOW of the hold (not one sample at its end)
    e_hold, pp_hold = settled_error(r.t, r["x"], r["x_set"], t2 - SETTLED_WINDOW * hold, t2 - 1e-4)
    a = float(piston_area(params))
    pc_t = THESIS.apply(params)
    v_max = float(np.max(np.abs(r["v"])))
    checks = [
        Check("trap_lag", "trapezoid −2 mm: lag between set and position on the ramps (Fig. 58)", 0.8, lag * 1e3, "ms",
              "±25 %", _rel(lag, 0.8e-3, 0.25), f"ramp rate {TRAPEZOID_RATE} m/s (not printed; chosen); "
              f"ramp-up {lag_up * 1e3:.3f} ms, ramp-down {lag_down * 1e3:.3f} ms"
              + ("" if _rel(lag, 0.8e-3, 0.25) else
                 f"; their mean {lag * 1e3:.3f} ms is outside 0.6–1.0 ms")),
        Check("trap_ss_error", "trapezoid −2 mm: zero steady-state error, worst over the end of the hold (Fig. 57)",
              0.0, e_hold * 1e6, "µm", f"|e| ≤ 0.5 % of 2 mm (10 µm) over the last {SETTLED_WINDOW * hold * 1e3:g} ms "
              "of the hold", bool(abs(e_hold) <= 0.005 * 2e-3),
              "" if abs(e_hold) <= 0.005 * 2e-3 else
              (f"the rod moves {pp_hold * 1e6:.3g} µm peak-to-peak over the last {SETTLED_WINDOW * hold * 1e3:g} ms "
               "of the hold; " + spring_hold_note(pc_t, amp, _springs_in_use(), a))),
        Check("trap_flow_limit", "ramp rate within the actuator's flow limit", "< 1",
              TRAPEZOID_RATE * a / (a * v_max) if v_max > 0 else math.nan, "-", "required/peak reached flow ≤ 1",
              bool(v_max >= TRAPEZOID_RATE * 0.999),
              "" if v_max >= TRAPEZOID_RATE * 0.999 else
              f"the rod's peak speed {v_max * 1e3:.3g} mm/s is below the ramp rate {TRAPEZOID_RATE * 1e3:g} mm/s"),
    ]
    figs = _response_figures(r, out, "trapezoid", ("Trapezoid −2 mm (Fig. 57)", "Trapezoid, ramp zoom (Fig. 58)",
                                                   "SCAS dashboard, trapezoid (Fig. 59)"),
                             ((t0 + 0.4 * t_ramp) * 1e3, (t0 + 0.5 * t_ramp) * 1e3)) if out else []
    return ScenarioResult("trapezoid", "Trapezoid −2 mm (Figs. 57–59)", checks, figs)


def sine(out=None, params=None) -> ScenarioResult:
    """Figs. 60–62: 0.5 mm sine at 50 Hz; attenuation read as peak amplitude (as off a plot), delay by correlation."""
    params = ParameterSet() if params is None else params
    f, amp = 50.0, 0.5e-3
    r = _simulate(Sine(amp, f), t_end=1.0, conditions=THESIS, params=params, dt_out=1e-5, scenario="sine 50 Hz")
    m = r.t >= 0.5
    pk = metrics.peak_amplitude(r["x"][m])
    att = (1 - pk / amp) * 100
    delay = metrics.delay_by_xcorr(r.t[m], r["x_set"][m], r["x"][m], 1 / f / 2)
    a1, ph1, _ = metrics.fundamental(r.t[m], r["x"][m], f)
    a0, ph0, _ = metrics.fundamental(r.t[m], r["x_set"][m], f)
    # an attenuation or a delay means something only for a response that repeats with the input: a rod that
    # oscillates at a frequency of its own (a limit cycle) fails both checks
    mismatch = period_mismatch(r.t, r["x"], f, 0.5)
    periodic = bool(mismatch <= PERIODIC_TOL * amp)
    per = (f"; the response repeats with the {1e3 / f:g} ms period to {mismatch * 1e6:.2g} µm" if periodic else
           f"; NOT periodic: x(t) and x(t − {1e3 / f:g} ms) differ by up to {mismatch * 1e6:.3g} µm (> "
           f"{PERIODIC_TOL * amp * 1e6:g} µm): the rod oscillates at a frequency of its own")
    ok_att = bool(abs(att - 10.0) <= 5.0)
    ok_del = _rel(delay, 2e-3, 0.25)
    checks = [
        Check("sine_attenuation", "sine 0.5 mm, 50 Hz: attenuation of the peak amplitude (Fig. 61)", 10.0, att, "%",
              "±5 points; periodic", ok_att and periodic, f"fundamental amplitude {a1 * 1e3:.3f} mm "
              f"({(1 - a1 / a0) * 100:.1f} % attenuation); the response is rate-limited by the jet-pipe flow" + per
              + ("" if ok_att else f"; {att:.3g} % is outside 5–15 %")),
        Check("sine_delay", "sine 0.5 mm, 50 Hz: time delay (Fig. 61)", 2.0, delay * 1e3, "ms", "±25 %; periodic",
              ok_del and periodic, f"phase of the fundamental: {math.degrees(ph0 - ph1):.1f}°" + per
              + ("" if ok_del else f"; {delay * 1e3:.3g} ms is outside 1.5–2.5 ms")),
    ]
    figs = _response_figures(r, out, "sine", ("Sine 0.5 mm, 50 Hz (Fig. 60)", "Sine, zoom (Fig. 61)",
                                              "SCAS dashboard, sine (Fig. 62)"), (900, 960)) if out else []
    return ScenarioResult("sine", "Sine 0.5 mm at 50 Hz (Figs. 60–62)", checks, figs)


def _scas_off_note(pc, f_run, x_end, mono):
    """Where and why the rod stops after SCAS OFF, in the words of the spring arrangement in use (§2.4)."""
    springs = _springs_in_use()
    if springs == "caged":
        why = (f"caged springs: the preload F_spring0 = {pc['F_spring0']:.4g} N against the unpressurised seal "
               f"friction ({f_run:.1f} N running); inside the cage clearance (±{pc['c_cage'] * 1e3:.3f} mm) no "
               "spring acts, and stiction holds the rod where it stops")
    else:
        why = (f"opposed springs: their net force 2K·x (K = {pc['K_spring']:.4g} N/m, no net preload) falls toward "
               f"zero at the centre, where the unpressurised seal friction ({f_run:.1f} N running) can stop the rod "
               "short of it")
    end = f"x(1 s) = {x_end * 1e3:.4g} mm"
    if not mono:
        end += "; the return is not monotone"
    return f"{end}; {why}"


def scas_off(out=None, params=None) -> ScenarioResult:
    """SCAS OFF: from the 1.5 mm SCAS-on equilibrium, the solenoids close and the springs recentre the rod."""
    params = ParameterSet() if params is None else params
    r = _simulate(Table((0.0,), (1.5e-3,)), t_end=1.0, conditions=THESIS, params=params,
                 scas=ScasSchedule(((0.0, False),)), dt_out=1e-4, scenario="SCAS off")
    x_end = float(r["x"][-1])
    pc = THESIS.apply(params)
    f_run = float(seal_friction_level(pc, pc["p_r"], pc["p_r"]))
    give = (1 + pc["a_stribeck"]) * f_run / pc["sigma0"]          # the bristles' elastic range
    # monotone return: the only rebound allowed is the seal bristles' elastic one (≤ F_brk/σ0) when the rod stops
    mono = bool(np.all(np.diff(r["x"][r.t > 0.05]) <= give))
    checks = [Check("scas_off_recentre", "SCAS OFF: the springs bring the rod back to centre (within 1 s)",
                    "→ 0", x_end * 1e3, "mm", "monotone, |x(1 s)| < 15 % of 1.5 mm",
                    bool(mono and abs(x_end) < 0.15 * 1.5e-3), _scas_off_note(pc, f_run, x_end, mono))]
    figs = []
    if out:
        from .plots import position_plot
        position_plot(r, Path(out) / "scas_off.png", "SCAS OFF from 1.5 mm")
        figs.append("scas_off.png")
    return ScenarioResult("scas_off", "SCAS OFF", checks, figs)


SCENARIOS: dict[str, Callable] = {
    "rated_current": rated_current, "jet_pipe": jet_pipe, "jet_pipe_fr": jet_pipe_frequency_response,
    "receiver_areas": receiver_areas, "flow": flow, "step": step, "trapezoid": trapezoid, "sine": sine,
    "scas_off": scas_off,
}


def run_all(out=None, params=None, only=None, progress=True, model_options=None) -> list:
    """Run every scenario (or those in ``only``); a scenario that raises is reported as a failing row.

    ``model_options`` (e.g. ``{"torque_law": "simplified"}``) applies to every scenario.  ``progress``:
    ``True`` prints a line per scenario on stderr, ``False`` nothing; a callable is called as
    ``progress(k, n, name, result)`` before (``result=None``) and after each scenario.
    """
    MODEL_OPTIONS.clear()
    MODEL_OPTIONS.update(model_options or {})
    results = []
    names = list(SCENARIOS) if not only else list(only)
    for k, name in enumerate(names, 1):
        fn = SCENARIOS[name]
        t0 = time.perf_counter()
        if callable(progress):
            progress(k, len(names), name, None)
        elif progress:
            print(f"[{k}/{len(names)}] {name} ...", file=sys.stderr, flush=True)
        try:
            res = fn(out=out, params=params)
        except Exception as exc:   # recorded, the others go on
            res = ScenarioResult(name, name, [Check(f"{name}_ran", f"scenario {name} ran", True, False, "-", "runs",
                                                    False, f"{type(exc).__name__}: {exc}")])
        res.seconds = time.perf_counter() - t0
        if callable(progress):
            progress(k, len(names), name, res)
        elif progress:
            n_fail = sum(c.status == "fail" for c in res.checks)
            print(f"[{k}/{len(names)}] {name}: {len(res.checks) - n_fail}/{len(res.checks)} passed "
                  f"({res.seconds:.1f} s)", file=sys.stderr, flush=True)
        results.append(res)
    return results


def validate(only=None, params=None, out=None, model_options=None, progress=False) -> list:
    """Run the validation checks against the thesis and return them.

    Parameters
    ----------
    only : list of str, optional
        Scenario names (keys of ``SCENARIOS``); default all.
    params : ParameterSet, optional
        Parameter overrides.
    out : path, optional
        Folder for the figures (none written by default).
    model_options : dict, optional
        Structural model options for every scenario, e.g. ``{"torque_law": "full"}``.
    progress : bool or callable
        As in :func:`run_all` (default quiet).

    Returns
    -------
    list of Check
        Every check; ``check.status`` is ``"pass"``, ``"fail"`` or ``"contradiction"``.

    Examples
    --------
    >>> checks = validate(only=["receiver_areas"])
    >>> sorted({c.status for c in checks})
    ['pass']
    """
    if only is not None:
        only = [only] if isinstance(only, str) else list(only)
        bad = [n for n in only if n not in SCENARIOS]
        if bad:
            raise ValueError(f"unknown scenario(s) {', '.join(bad)}; valid: {', '.join(SCENARIOS)}")
    results = run_all(out=out, params=params, only=only, progress=progress, model_options=model_options)
    return [c for r in results for c in r.checks]


def tally(checks) -> dict:
    """``{"pass": n, "fail": n, "contradiction": n, "consistent": n}`` of a list of checks."""
    t = {k: sum(c.status == k for c in checks) for k in STATUSES}
    t["consistent"] = t["pass"] + t["fail"]
    return t
