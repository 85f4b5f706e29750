"""Operating-envelope sweep: every fluid, temperature, supply and return pressure and input (issue 6).

The thesis requirements (§2) put the SCAS actuator between a −40 °C cold soak
and 135 °C fluid, with supply 17–20 MPa and return 0.3–0.7 MPa.  This module
simulates the closed loop over the whole grid and checks each run against
physical invariants, so that the model can be trusted not to hand back a
plausible-looking wrong answer anywhere in the envelope::

    from analysis.envelope import envelope_cases, run_envelope
    report = run_envelope(envelope_cases(), processes=2)
    report["summary"]["passed"]

Grid: 3 fluids × 8 temperatures × 2 supply × 2 return pressures × 13 inputs
(steps to 0, ±50, ±100, ±120 % of the half stroke L_la; four sines 0.1–0.5 mm
at 1–200 Hz; two SCAS OFF→ON re-engagements via :class:`ScasSchedule`).

Checks per case (all must hold for ``passed``):

``completed``   the run returns (no :class:`SimulationError`, no exception).
``finite``      every signal, state and algebraic variable is finite.
``end stop``    max |x| ≤ LeM + (p_s − p_r)·A/K_es: the rod passes the end stop
                LeM = k_LeM·L_la by no more than the stop's compression under
                the stall force.
``pressure``    CAVITATION_FLOOR < p₁, p₂ ≤ (1 + PRESSURE_MARGIN)·p_s.
                The floor is 0 Pa abs, the vapour-pressure limit of a
                cavitating chamber: the fluid module's entrained-air law makes
                β_e → 0 as p → 0 (β_e ≈ 0.36 GPa at 0.5 MPa, ≈ 12 kPa at
                1 kPa with 0.5 % air), so a chamber that cavitates approaches
                0 Pa abs but cannot cross it; a negative absolute pressure
                would be a numerical failure.  The margin to air release
                (dissolved air comes out below ≈ p_atm in a fluid saturated at
                ambient) is reported as ``p_min_over_patm``.
``mass``        chamber continuity in integral form, for both chambers:
                |∫(q₁ − q_l − A·v) dt − ∫V₁/β₁ dp₁| ≤ tol (and the mirror for
                chamber 2), with the tolerance derived from the integrator's.
                IDAS keeps the weighted RMS norm of each step's local error
                ≤ 1, with weights w_j = rtol·|y_j| + atol (scaled variables),
                so one variable's error may reach √n·w_j (n = nx + nz ≈ 26).
                Three parts::

                  tol = K·√N·max(V/β)·(rtol·max|p| + atol·p_scale)      storage
                      + √n·∫ Σ_j |∂net/∂y_j|·w_j dt                      flows
                      + 3·e_quad                                         quadrature

                *storage*: a pressure error δp is a stored-volume error
                V/β·δp; over N steps of random sign the local errors add up
                like √N; K = 10 covers √n and the asymptotic BDF error
                estimate.  *flows*: the state and algebraic errors, held at
                their weights, change the net flow by Σ|∂net/∂y_j|·w_j
                (evaluated along the run from the model's Jacobian); this
                persistent error integrates over the run and dominates for a
                quasi-static chamber behind a nearly laminar, nearly open
                orifice (the spill at Δp ≈ 0 with hot oil while the SCAS is
                off: ∂q/∂p ≈ 5e-9 m³/(s·Pa), so 1 Pa is 5e-9 m³/s).
                *quadrature*: the check's own trapezoid error on the output
                grid, estimated by halving the grid (Richardson), because the
                20 µs grid resolves the armature mode (≈ 10 kHz) coarsely.

A failing case is recorded with its reason and the sweep goes on; each case
runs in a worker process with a wall-clock limit (a stuck integrator is
killed and reported, not waited for).
"""
from __future__ import annotations

import functools
import math
import sys
import time
import traceback
from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from ehsa_sym import fluid as fluid_mod
from ehsa_sym.actuator import end_stop_position, piston_area
from ehsa_sym.parameters import REGISTRY

from .signals import Sine, Step, Table
from .simulation import Conditions, ScasSchedule, get_model, simulate

__all__ = ["Case", "envelope_cases", "quick_cases", "run_case", "check_result", "run_envelope", "to_markdown",
           "write_report", "TEMPERATURES_C", "SUPPLY_MPA", "RETURN_MPA", "PRESSURE_MARGIN", "CAVITATION_FLOOR"]

TEMPERATURES_C = (-40.0, -20.0, 0.0, 20.0, 50.0, 80.0, 110.0, 135.0)
SUPPLY_MPA = (17.0, 20.0)
RETURN_MPA = (0.3, 0.7)
STEP_FRACTIONS = (0.0, 0.5, -0.5, 1.0, -1.0, 1.2, -1.2)          # of the half stroke L_la
SINES = ((0.5e-3, 1.0), (0.5e-3, 50.0), (0.1e-3, 200.0), (0.5e-3, 200.0))   # (amplitude m, Hz)
PRESSURE_MARGIN = 0.05            # chamber pressure may exceed p_s by 5 % in a transient
CAVITATION_FLOOR = 0.0           # Pa abs: a cavitating chamber approaches it, never crosses it (see above)
MASS_K = 10.0                     # safety factor of the continuity tolerance (module docstring)
T_STEP = 0.1                      # s, simulated time of a step / sine case
T_SLOW_SINE = 0.2                 # s, for the 1 Hz sine
T_SCAS = 0.3                      # s, SCAS OFF at 0.01 s, ON again at 0.2 s: the solenoid valves (τ_va = 35 ms)
SCAS_OFF, SCAS_ON = 0.01, 0.2     # are shut to 0.4 % before the re-engagement, the springs have moved the rod
# output spacing: the continuity check integrates the outputs, so they must resolve the fastest transient a
# case excites -- the rod landing on its steel end stop or on a cage seat (≈ 14–30 kHz on the 12.5 g rod)
DT_OUT = 1e-5
RTOL, ATOL = 1e-6, 1e-7
CASE_TIMEOUT = 300.0              # s of wall clock per case


@dataclass(frozen=True)
class Case:
    """One envelope run (CLI units: °C, MPa, mm).

    ``kind`` is ``step`` (to ``fraction``·L_la), ``sine`` (``amplitude_mm`` at
    ``frequency_hz`` about ``fraction``·L_la) or ``scas`` (SCAS OFF at
    ``scas_off_s`` and ON again at ``scas_on_s``, with the set point held at
    ``fraction``·L_la, plus a sine when ``amplitude_mm`` > 0).
    """
    fluid: str
    temperature_c: float
    supply_mpa: float
    return_mpa: float
    kind: str
    fraction: float = 0.0
    amplitude_mm: float = 0.0
    frequency_hz: float = 0.0
    scas_off_s: float | None = None
    scas_on_s: float | None = None
    t_end: float = T_STEP

    @property
    def input_label(self) -> str:
        if self.kind == "step":
            return f"step {self.fraction * 100:+.0f} %"
        if self.kind == "sine":
            return f"sine {self.amplitude_mm:g} mm {self.frequency_hz:g} Hz"
        extra = f" + sine {self.amplitude_mm:g} mm {self.frequency_hz:g} Hz" if self.amplitude_mm else ""
        return f"SCAS off/on at {self.fraction * 100:+.0f} %{extra}"

    @property
    def label(self) -> str:
        return (f"{self.fluid} {self.temperature_c:+4.0f} °C Ps {self.supply_mpa:g} Pr {self.return_mpa:g} MPa "
                f"{self.input_label}")

    def conditions(self) -> Conditions:
        return Conditions(fluid=self.fluid, temperature=self.temperature_c + 273.15,
                          supply_pressure=self.supply_mpa * 1e6, return_pressure=self.return_mpa * 1e6)

    def setpoint(self):
        L = REGISTRY["L_la"].value
        off = self.fraction * L
        if self.kind == "step":
            return Step(off)
        if self.amplitude_mm or self.kind == "sine":
            return Sine(self.amplitude_mm * 1e-3, self.frequency_hz, offset=off)
        return Table((0.0,), (off,))

    def scas(self):
        if self.kind != "scas":
            return True
        return ScasSchedule(((self.scas_off_s, False), (self.scas_on_s, True)))


def _inputs():
    out = [dict(kind="step", fraction=f) for f in STEP_FRACTIONS]
    out += [dict(kind="sine", amplitude_mm=a * 1e3, frequency_hz=f, t_end=T_SLOW_SINE if f < 10 else T_STEP)
            for a, f in SINES]
    out += [dict(kind="scas", fraction=1.0, scas_off_s=SCAS_OFF, scas_on_s=SCAS_ON, t_end=T_SCAS),
            dict(kind="scas", fraction=-0.5, amplitude_mm=0.5, frequency_hz=50.0, scas_off_s=SCAS_OFF,
                 scas_on_s=SCAS_ON, t_end=T_SCAS)]
    return out


def envelope_cases(fluids=None, temperatures_c=TEMPERATURES_C, supply_mpa=SUPPLY_MPA,
                   return_mpa=RETURN_MPA) -> list[Case]:
    """The full grid (1248 cases with the defaults)."""
    fluids = fluid_mod.FLUID_NAMES if fluids is None else fluids
    return [Case(fl, float(t), float(ps), float(pr), **inp)
            for fl in fluids for t in temperatures_c for ps in supply_mpa for pr in return_mpa for inp in _inputs()]


def quick_cases() -> list[Case]:
    """A representative subset (8 cases): both temperature ends, every fluid, 120 % steps, 200 Hz, SCAS off/on."""
    a, b, c = fluid_mod.FLUID_NAMES
    inp = {(d["kind"], d.get("fraction", 0.0), d.get("frequency_hz", 0.0), d.get("amplitude_mm", 0.0)): d
           for d in _inputs()}
    pick = lambda kind, fr=0.0, f=0.0, amp=0.0: inp[(kind, fr, f, amp)]
    return [
        Case(a, -40.0, 17.0, 0.3, **pick("step", 1.2)),
        Case(c, 135.0, 20.0, 0.7, **pick("step", -1.2)),
        Case(b, -40.0, 20.0, 0.3, **pick("sine", 0.0, 200.0, 0.5)),
        Case(c, 135.0, 17.0, 0.3, **pick("sine", 0.0, 200.0, 0.5)),
        Case(a, 135.0, 20.0, 0.3, **pick("scas", 1.0)),
        Case(b, -40.0, 17.0, 0.7, **pick("scas", -0.5, 50.0, 0.5)),
        Case(c, -40.0, 17.0, 0.3, **pick("step", 1.0)),
        Case(a, 20.0, 17.0, 0.3, **pick("step", 0.0)),
    ]


# ------------------------------------------------------------------------------------------------
# checks
# ------------------------------------------------------------------------------------------------

def _trap(f, t):
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def _stieltjes(c, p):
    return float(np.sum(0.5 * (c[1:] + c[:-1]) * np.diff(p)))


def _halving(fn, *arrays):
    """fn on the full grid minus fn on every other point (over the longest odd-length prefix)."""
    m = (len(arrays[0]) - 1) // 2 * 2 + 1
    if m < 3:
        return 0.0
    return fn(*[a[:m] for a in arrays]) - fn(*[a[:m:2] for a in arrays])


@functools.lru_cache(maxsize=16)
def _flow_error_function(model):
    """F(x, z, u, p, t, A, rtol, atol) → the flow error [m³/s] into each chamber implied by state errors.

    Σ_j |∂net/∂y_j|·(rtol·|y_j| + atol) over every differential and algebraic
    variable y (scaled, as IDAS weighs them), with net₁ = q₁ − q_l − A·v and
    net₂ = q₂ + q_l + A·v.
    """
    S = model.signals
    A, rt, at = ca.SX.sym("A"), ca.SX.sym("rtol"), ca.SX.sym("atol")
    net = ca.vertcat(S["q1"] - S["q_leak"] - A * S["v"], S["q2"] + S["q_leak"] + A * S["v"])
    dq = (ca.mtimes(ca.fabs(ca.jacobian(net, model.x)), rt * ca.fabs(model.x) + at)
          + ca.mtimes(ca.fabs(ca.jacobian(net, model.z)), rt * ca.fabs(model.z) + at))
    return ca.Function("flow_error", [model.x, model.z, model.u, model.p, model.t, A, rt, at], [dq])


def _flow_error(res, rtol, atol, every=5):
    """(2, n) flow errors along the run, on every ``every``-th output point, their times, and √(nx + nz).

    IDAS's error test bounds the weighted RMS norm of the local error by 1,
    so a single variable's error may reach √(nx + nz) times its weight.
    """
    opts = res.model_options
    model = get_model(drive=opts["drive"], fluid=opts["fluid"], n_jet_pipes=opts["n_jet_pipes"],
                      torque_law=opts["torque_law"], include_load=opts["include_load"],
                      cylinder_compliance=opts["cylinder_compliance"])
    idx = np.unique(np.r_[np.arange(0, res.t.size, every), res.t.size - 1])
    X = res.states[:, idx] / model.state_scale[:, None]
    Z = res.alg[:, idx] / model.alg_scale[:, None]
    U = np.tile(model.input_vector()[:, None], (1, idx.size))
    F = _flow_error_function(model).map(idx.size)
    dq = np.array(F(X, Z, U, model.parameter_vector(res.params), res.t[idx][None, :],
                    float(piston_area(res.params)), rtol, atol))
    return dq, res.t[idx], math.sqrt(model.x.numel() + model.z.numel())


def mass_balance(res, rtol=RTOL, atol=ATOL) -> list[dict]:
    """Integral chamber continuity for both chambers: error, tolerance (see module docstring), throughput [m³]."""
    A = float(piston_area(res.params))
    t = res.t
    n_steps = max(1, int(res.stats.get("nsteps", 1)))
    p_scale = 1e7                                   # state scale of p1, p2 (ehsa_sym.model)
    dq, t_dq, k_rms = _flow_error(res, rtol, atol)
    out = []
    for k, net in ((1, res["q1"] - res["q_leak"] - A * res["v"]), (2, res["q2"] + res["q_leak"] + A * res["v"])):
        p = res[f"p{k}"]
        c = res[f"V{k}"] / res[f"beta{k}"]
        err = abs(_trap(net, t) - _stieltjes(c, p))
        e_quad = (abs(_halving(_trap, net, t)) + abs(_halving(_stieltjes, c, p))) / 3.0
        throughput = _trap(np.abs(net), t)
        e_store = MASS_K * math.sqrt(n_steps) * float(np.max(c)) * (rtol * float(np.max(np.abs(p))) + atol * p_scale)
        e_flow = k_rms * _trap(dq[k - 1], t_dq)
        tol = e_store + e_flow + 3.0 * e_quad
        out.append({"chamber": k, "error_m3": err, "tol_m3": tol, "throughput_m3": throughput,
                    "tol_storage_m3": e_store, "tol_flow_m3": e_flow, "tol_quadrature_m3": 3.0 * e_quad})
    return out


def check_result(res, case: Case, rtol=RTOL, atol=ATOL) -> dict:
    """Worst figures of one run and the list of violated invariants (``rtol``, ``atol``: of the run)."""
    P = res.params
    failures = []
    finite = (all(bool(np.all(np.isfinite(v))) for v in res.signals.values())
              and bool(np.all(np.isfinite(res.states))) and bool(np.all(np.isfinite(res.alg))))
    if not finite:
        failures.append("non-finite values")
    lem = float(end_stop_position(P))
    compression = (P["p_s"] - P["p_r"]) * float(piston_area(P)) / P["K_es"]
    x_max = float(np.max(np.abs(res["x"])))
    if x_max > lem + compression:
        failures.append(f"rod at {x_max * 1e3:.4f} mm passes the end stop {lem * 1e3:.4f} mm by more than its "
                        f"compression {compression * 1e3:.4f} mm")
    pch = np.concatenate([res["p1"], res["p2"]])
    p_max, p_min = float(np.max(pch)), float(np.min(pch))
    p_lim = (1 + PRESSURE_MARGIN) * P["p_s"]
    if p_max > p_lim:
        failures.append(f"chamber pressure {p_max / 1e6:.3f} MPa above {p_lim / 1e6:.3f} MPa")
    if not p_min > CAVITATION_FLOOR:
        failures.append(f"chamber pressure {p_min / 1e3:.3f} kPa abs not above the cavitation floor "
                        f"{CAVITATION_FLOOR / 1e3:g} kPa abs")
    mb = mass_balance(res, rtol, atol)
    ratio = max(m["error_m3"] / m["tol_m3"] if m["tol_m3"] > 0 else (0.0 if m["error_m3"] == 0 else math.inf)
                for m in mb)
    if not ratio <= 1.0:
        failures.append(f"{CONTINUITY} error {ratio:.3g}× its tolerance")
    worst_mb = max(mb, key=lambda m: m["error_m3"] / m["tol_m3"] if m["tol_m3"] > 0 else math.inf)
    worst = {
        "x_max_mm": x_max * 1e3, "end_stop_mm": lem * 1e3, "overtravel_mm": (x_max - lem) * 1e3,
        "stop_compression_mm": compression * 1e3,
        "p_max_mpa": p_max / 1e6, "p_max_over_ps": p_max / P["p_s"],
        "p_min_kpa": p_min / 1e3, "p_min_over_patm": p_min / P["p_atm"], "beta_min_mpa": float(min(np.min(res["beta1"]), np.min(res["beta2"]))) / 1e6,
        "p_jp_min_kpa": float(np.min(res["p_jp"])) / 1e3,
        "mass_error_mm3": worst_mb["error_m3"] * 1e9, "mass_tol_mm3": worst_mb["tol_m3"] * 1e9,
        "mass_error_over_tol": ratio, "mass_error_rel": worst_mb["error_m3"] / max(worst_mb["throughput_m3"], 1e-300),
        "nsteps": int(res.stats.get("nsteps", 0)), "retries": int(res.stats.get("retries", 0)),
    }
    return {"worst": worst, "failures": failures, "finite": finite}


CONTINUITY = "chamber continuity"


def run_case(case: Case) -> dict:
    """Simulate one case and check it; never raises (a failure is recorded in the result)."""
    t0 = time.perf_counter()
    rec = {**asdict(case), "label": case.label, "input": case.input_label}
    try:
        res = simulate(case.setpoint(), t_end=case.t_end, conditions=case.conditions(), scas=case.scas(),
                       dt_out=DT_OUT, rtol=RTOL, atol=ATOL, scenario=f"envelope: {case.label}",
                       allow_beyond_stops=True)          # the ±1.2·L_la steps drive the rod onto its end stops
        chk = check_result(res, case)
        rec.update(worst=chk["worst"], failures=chk["failures"], passed=not chk["failures"], error=None)
    except Exception as exc:  # recorded; the sweep goes on
        msg = str(exc).splitlines()[0] if str(exc) else ""
        rec.update(worst={}, failures=[f"{type(exc).__name__}: {msg}"], passed=False,
                   error=f"{type(exc).__name__}: {msg}")
        if not isinstance(exc, (RuntimeError, ValueError)):
            rec["traceback"] = traceback.format_exc(limit=5)
    rec["runtime_s"] = time.perf_counter() - t0
    return rec


# ------------------------------------------------------------------------------------------------
# parallel driver (analysis.executor.LocalProcesses: a case that hangs is killed after CASE_TIMEOUT, the sweep goes on)
# ------------------------------------------------------------------------------------------------

def _progress_line(done, total, rec, stream):
    status = "ok  " if rec["passed"] else "FAIL"
    why = "" if rec["passed"] else "  -- " + "; ".join(rec["failures"])[:200]
    print(f"[{done:{len(str(total))}d}/{total}] {status} {rec['label']} ({rec['runtime_s']:.2f} s){why}",
          file=stream, flush=True)


def _case_task(shared, case):
    """One case as an executor task (:mod:`analysis.executor`): ``shared`` is unused."""
    return run_case(case)


def run_envelope(cases=None, processes: int = 2, progress=True, timeout: float = CASE_TIMEOUT, executor=None) -> dict:
    """Run the cases (default: the full grid) over ``processes`` worker processes.

    The cases run on ``executor`` (an :class:`analysis.executor.Executor`, e.g. a Dask cluster: ``ehsa
    envelope --scheduler``) or, without one, on the local executor: in this process for ``processes=1``,
    else :class:`analysis.executor.LocalProcesses` with the per-case wall-clock ``timeout`` (a case past it,
    or whose worker dies, is reported failed and its worker replaced).  On Dask the timeout is not enforced
    (a task running in a Dask worker thread cannot be interrupted; the scheduler re-runs a dead worker's
    tasks instead).

    Returns ``{"cases": [...], "summary": {...}, "criteria": {...}}``; each case
    carries its inputs, ``worst`` figures, ``failures`` and ``passed``.
    """
    cases = envelope_cases() if cases is None else list(cases)
    if not isinstance(processes, int) or processes < 1:
        raise ValueError(f"processes = {processes!r} must be a positive integer")
    stream = sys.stderr if progress is True else progress
    t0 = time.perf_counter()
    results = [None] * len(cases)
    done = 0

    def finish(idx, rec):
        nonlocal done
        results[idx] = rec
        done += 1
        if stream:
            _progress_line(done, len(cases), rec, stream)

    if executor is None:
        from .executor import InProcess, LocalProcesses
        executor = (InProcess() if processes == 1 or len(cases) <= 1
                    else LocalProcesses(min(processes, len(cases)), timeout=timeout))
    executor.map(_case_task, None, cases, finish, on_failure=lambda i, why, rt: _dead(cases[i], why, rt))
    elapsed = time.perf_counter() - t0
    return _report(results, elapsed, processes)


def _dead(case, why, runtime):
    return {**asdict(case), "label": case.label, "input": case.input_label, "worst": {}, "failures": [why],
            "passed": False, "error": why, "runtime_s": runtime}


_WORST_KEYS = (("overtravel_mm", max), ("p_max_over_ps", max), ("p_min_kpa", min), ("p_min_over_patm", min),
               ("beta_min_mpa", min),
               ("mass_error_over_tol", max), ("retries", max))


def _report(results, elapsed, processes) -> dict:
    n_pass = sum(1 for r in results if r["passed"])
    worst = {}
    for key, pick in _WORST_KEYS:
        vals = [(r["worst"][key], r["label"]) for r in results if key in r.get("worst", {})]
        if vals:
            v, lab = pick(vals, key=lambda x: x[0])
            worst[key] = {"value": v, "case": lab}
    slowest = max(results, key=lambda r: r["runtime_s"]) if results else None
    summary = {"n_cases": len(results), "passed": n_pass, "failed": len(results) - n_pass,
               "all_passed": n_pass == len(results), "runtime_s": elapsed, "processes": processes,
               "case_runtime_s_total": float(sum(r["runtime_s"] for r in results)),
               "slowest_case": {"label": slowest["label"], "runtime_s": slowest["runtime_s"]} if slowest else None,
               "worst": worst}
    criteria = {"pressure_margin": PRESSURE_MARGIN, "cavitation_floor_pa": CAVITATION_FLOOR,
                "end_stop": "max|x| <= k_LeM*L_la + (p_s - p_r)*A/K_es",
                "mass": "per chamber |int(net)dt - int(V/beta)dp| <= K*sqrt(N)*max(V/beta)*(rtol*max|p| + atol*1e7 Pa)"
                        " + sqrt(nx+nz)*int(sum_j |d net/d y_j|*(rtol*|y_j| + atol))dt + 3*e_quad",
                "mass_K": MASS_K, "rtol": RTOL, "atol": ATOL, "dt_out_s": DT_OUT}
    return {"cases": results, "summary": summary, "criteria": criteria}


# ------------------------------------------------------------------------------------------------
# report
# ------------------------------------------------------------------------------------------------

def _f(v, fmt):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def to_markdown(report: dict) -> str:
    s, c = report["summary"], report["criteria"]
    lines = ["# Operating-envelope sweep", "",
             f"**{s['passed']} of {s['n_cases']} cases passed** ({s['failed']} failed); wall clock "
             f"{s['runtime_s']:.1f} s on {s['processes']} process(es), {s['case_runtime_s_total']:.1f} s of case time.",
             "", "Checks per case: the run completes; every signal is finite; max |x| ≤ LeM + (p_s − p_r)·A/K_es; "
             f"chamber pressures ≤ (1 + {c['pressure_margin']:g})·p_s and > {c['cavitation_floor_pa']:g} Pa abs "
             "(a cavitating chamber approaches vacuum as the entrained air expands, β_e → 0, but cannot cross it); "
             "chamber continuity "
             "|∫(q − q_l ∓ A·v)dt − ∫V/β dp| ≤ K·√N·max(V/β)·(rtol·max|p| + atol·p_scale) "
             "+ √(nx+nz)·∫Σ_j|∂net/∂y_j|·(rtol·|y_j| + atol)dt + 3·e_quad "
             f"(K = {c['mass_K']:g}, rtol = {c['rtol']:g}, atol = {c['atol']:g}, output every {c['dt_out_s'] * 1e6:g} µs).",
             "", "## Worst figures over the envelope", "", "| figure | value | case |", "|---|---|---|"]
    for key, w in s["worst"].items():
        lines.append(f"| {key} | {w['value']:.4g} | {w['case']} |")
    failed = [r for r in report["cases"] if not r["passed"]]
    if failed:
        lines += ["", "## Failed cases", "", "| case | reason |", "|---|---|"]
        for r in failed:
            lines.append(f"| {r['label']} | {'; '.join(r['failures'])} |")
    lines += ["", "## All cases", "",
              "| fluid | T [°C] | Ps [MPa] | Pr [MPa] | input | max |x| [mm] | overtravel [mm] | allowed [mm] | "
              "p max [MPa] | p min [kPa] | β min [MPa] | mass err/tol | steps | time [s] | passed |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["cases"]:
        w = r.get("worst", {})
        g = lambda k, fmt: _f(w.get(k), fmt)
        lines.append(f"| {r['fluid']} | {r['temperature_c']:g} | {r['supply_mpa']:g} | {r['return_mpa']:g} | "
                     f"{r['input']} | {g('x_max_mm', '.4f')} | {g('overtravel_mm', '.4f')} | "
                     f"{g('stop_compression_mm', '.4f')} | {g('p_max_mpa', '.3f')} | {g('p_min_kpa', '.1f')} | "
                     f"{g('beta_min_mpa', '.0f')} | {g('mass_error_over_tol', '.3f')} | {g('nsteps', 'd')} | "
                     f"{r['runtime_s']:.2f} | {'yes' if r['passed'] else '**no**'} |")
    return "\n".join(lines) + "\n"


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_report(report: dict, out_dir) -> list:
    """envelope.md and envelope.json in ``out_dir`` (atomic writes)."""
    from pathlib import Path

    from .io import atomic_write_json, atomic_write_text
    out = Path(out_dir)
    md = atomic_write_text(out / "envelope.md", to_markdown(report))
    js = atomic_write_json(out / "envelope.json", _json_safe(report))
    return [md, js]
