"""Stability margins, bandwidth and resonance peak over the qualification envelope (``ehsa report margins``).

An actuator is qualified over its whole envelope -- the requirements table of the thesis: −40…135 °C,
17–20 MPa supply, 0.3–0.7 MPa return, three MIL-PRF fluids -- and for every command amplitude.  This
module evaluates, at every *corner* of that envelope and in every small-signal *regime*:

* ``rest``: the exact linearisation at the centred equilibrium with the seal in pre-sliding (LuGre
  bristle spring σ₀ and damper σ₁ + σ₂ on the rod; rod amplitudes below the bristle range);
* ``sliding``: the linearisation with the seal friction acting only through its viscous slope γ
  (``friction_law="viscous"``) at the operating point of a sliding rod: the state of a 50 mm/s
  set-point ramp (:func:`analysis.sliding_check.sliding_loops`, the moving point that the nonlinear
  ramp-and-sine check validates); at the centred point where the rod cannot slide at that speed (cold);
* ``describing``: the quasi-linear frequency response at a given set amplitude, friction, PI saturation
  and jet-pipe stop replaced by their sinusoidal-input describing functions
  (:mod:`analysis.describing`), so one row per amplitude;

the open-loop gain and phase margins (loop err → V_F/B, worst crossing, as in §3.2), the closed-loop
−3 dB bandwidth (V_set → x_volt) and the closed-loop resonance peak; then the worst case of each and
where it occurs.  The §3.2 targets (PM > 60°, GM > 8 dB, the stricter end of "7–8 dB") are checked at
the worst case, not the nominal.

Everything is SI inside; the corner labels and the report are in °C and MPa.
"""
from __future__ import annotations

import base64
import html
import itertools
import math
import time
from dataclasses import dataclass, asdict
from pathlib import Path

from ehsa_sym import fluid as fluid_mod
from ehsa_sym.parameters import ParameterSet

from .simulation import Conditions

PM_TARGET_DEG = 60.0        # thesis §3.2 "typical values for servo systems"
GM_TARGET_DB = 8.0          # thesis §3.2 says 7–8 dB; the stricter end is used for pass

#: requirement table temperatures (−40, 135 °C) and the thesis's intermediate test temperatures (§3.2.2)
TEMPERATURES_C = (-40.0, -10.0, 5.0, 20.0, 50.0, 80.0, 130.0, 135.0)
SUPPLY_MPA = (17.0, 20.0)
RETURN_MPA = (0.3, 0.7)
REGIMES = ("rest", "sliding", "describing")
#: small (inside the bristle range at low frequency), intermediate, and the thesis's 5 V set amplitude
AMPLITUDES_V = (0.05, 0.5, 5.0)
NOMINAL = {"fluid": fluid_mod.DEFAULT_FLUID, "temperature_c": 20.0, "supply_mpa": 17.0, "return_mpa": 0.3}

METRICS = {   # name: (worse direction, unit, label)
    "phase_margin_deg": ("min", "°", "phase margin"),
    "gain_margin_db": ("min", "dB", "gain margin"),
    "bandwidth_hz": ("min", "Hz", "bandwidth (−3 dB)"),
    "resonance_peak_db": ("max", "dB", "closed-loop resonance peak"),
}


@dataclass(frozen=True)
class Corner:
    """One operating condition of the envelope (fluid, temperature [°C], supply and return pressure [MPa])."""

    fluid: str
    temperature_c: float
    supply_mpa: float
    return_mpa: float

    @property
    def label(self) -> str:
        return f"{self.fluid}, {self.temperature_c:g} °C, {self.supply_mpa:g}/{self.return_mpa:g} MPa"

    def conditions(self) -> Conditions:
        return Conditions(fluid=self.fluid, temperature=self.temperature_c + fluid_mod.T_ZERO_C,
                          supply_pressure=self.supply_mpa * 1e6, return_pressure=self.return_mpa * 1e6)


def envelope_corners(fluids=None, temperatures_c=TEMPERATURES_C, supply_mpa=SUPPLY_MPA,
                     return_mpa=RETURN_MPA) -> list[Corner]:
    """Every combination of the given factors (default: the full envelope, 3 × 8 × 2 × 2 = 96 corners).

    Raises
    ------
    ValueError
        A factor outside its valid range (fluid unknown, temperature outside the fluid's data range,
        supply not above return, pressures outside (0, 40] MPa), before anything is computed.
    """
    fluids = list(fluid_mod.FLUID_NAMES if fluids is None else fluids)
    temps, sup, ret = list(temperatures_c), list(supply_mpa), list(return_mpa)
    for name, vals in (("fluids", fluids), ("temperatures_c", temps), ("supply_mpa", sup), ("return_mpa", ret)):
        if not vals:
            raise ValueError(f"{name} is empty; give at least one value")
    fluids = [fluid_mod.get_fluid(f).name for f in fluids]     # raises ValueError naming the valid fluids
    for t in temps:
        if not math.isfinite(t):
            raise ValueError(f"temperature {t!r} °C is not finite")
        for f in fluids:
            fluid_mod.check_temperature(f, t + fluid_mod.T_ZERO_C)
    for name, vals, lo, hi in (("supply pressure", sup, 0.5, 40.0), ("return pressure", ret, 0.0, 5.0)):
        for v in vals:
            if not (math.isfinite(v) and lo < v <= hi) and not (name == "return pressure" and v == 0.0):
                raise ValueError(f"{name} {v!r} MPa is outside the valid range ({lo:g}, {hi:g}] MPa")
    if min(sup) <= max(ret):
        raise ValueError(f"supply pressure {min(sup):g} MPa must exceed the return pressure {max(ret):g} MPa")
    return [Corner(f, float(t), float(s), float(r)) for f, t, s, r in itertools.product(fluids, temps, sup, ret)]


def quick_corners() -> list[Corner]:
    """The eight extreme corners of the default fluid (−40/135 °C × 17/20 MPa × 0.3/0.7 MPa) and the nominal."""
    corners = envelope_corners([fluid_mod.DEFAULT_FLUID], (-40.0, 135.0), SUPPLY_MPA, RETURN_MPA)
    return corners + [Corner(**NOMINAL)]


def _linear_row(corner: Corner, regime: str, params, model_options) -> dict:
    from .linearise import closed_loop, open_loop, operating_point, regime_options
    from .margins import analyse
    cond = corner.conditions()
    extra = {}
    if regime == "sliding":
        # the sliding rod's operating point (the validated moving-point linearisation on the 50 mm/s ramp);
        # centred where the rod cannot slide at that speed (analysis.sliding_check.sliding_loops)
        from .sliding_check import sliding_loops
        s = sliding_loops(cond, params, model_options)
        m_ol, m_cl = analyse(s["open"]), analyse(s["closed"], loop=False)
        extra = {"sliding_point": s["point"], "sliding_note": s["note"],
                 "sliding_speed_m_per_s": s["rate"] if s["point"] == "moving" else None}
    else:
        opts = regime_options(regime, model_options)
        m_ol = analyse(open_loop(op=operating_point(cond, params, drive="open", model_options=opts)))
        m_cl = analyse(closed_loop(op=operating_point(cond, params, drive="closed", model_options=opts)), loop=False)
    return {"phase_margin_deg": m_ol.phase_margin_deg, "gain_margin_db": m_ol.gain_margin_db,
            "gain_crossover_hz": m_ol.gain_crossover_hz, "phase_crossover_hz": m_ol.phase_crossover_hz,
            "main_phase_margin_deg": m_ol.main_phase_margin_deg,
            "bandwidth_hz": m_cl.bandwidth_hz, "resonance_peak_db": m_cl.resonance_peak_db,
            "resonance_hz": m_cl.resonance_hz, "closed_loop_stable": bool(m_cl.stable_poles), **extra}


def _describing_row(corner: Corner, amplitude_v: float, params, model_options) -> dict:
    from . import describing
    d = describing.describing_margins(amplitude_v, conditions=corner.conditions(), params=params,
                                      model_options=model_options)
    keys = ("phase_margin_deg", "gain_margin_db", "gain_crossover_hz", "phase_crossover_hz", "bandwidth_hz",
            "resonance_peak_db", "resonance_hz")
    row = {k: d.get(k) for k in keys}
    row["closed_loop_stable"] = d.get("closed_loop_stable")     # the DF gives no poles: None
    row["df_converged"] = d.get("all_converged")                # the harmonic balance at every frequency
    row["df_not_converged_hz"] = d.get("not_converged_hz")        # left out of the figures, listed
    row["df_f_min_hz"] = d.get("margin_f_min_hz")                 # crossovers searched down to it
    row["df_crossover_below_pi_corner"] = d.get("crossover_below_pi_corner")   # outside the DF's validity
    return row


def corner_margins(corner: Corner, regime: str, amplitude_v: float | None = None, params: ParameterSet | None = None,
                   model_options: dict | None = None) -> dict:
    """Margins, bandwidth and resonance peak at one corner in one regime (one amplitude for ``describing``).

    Returns
    -------
    dict
        The corner's factors, ``regime``, ``amplitude_v`` (None for the linear regimes), the figures
        (``phase_margin_deg``, ``gain_margin_db`` [None: no crossing, infinite margin], ``bandwidth_hz``
        [None: never below −3 dB on the grid], ``resonance_peak_db``, crossover frequencies, stability),
        ``pm_pass`` / ``gm_pass`` and ``runtime_s``; ``error`` instead of figures when the analysis failed.
    """
    if regime not in REGIMES:
        raise ValueError(f"regime '{regime}' is unknown; valid: {', '.join(REGIMES)}")
    if regime == "describing":
        if amplitude_v is None:
            raise ValueError("amplitude_v is required for the describing regime: a set amplitude in (0, 10] V")
        if not (math.isfinite(amplitude_v) and 0 < amplitude_v <= 10):
            raise ValueError(f"amplitude {amplitude_v:g} V is outside the valid range (0, 10] V")
    t0 = time.perf_counter()
    row = {**asdict(corner), "label": corner.label, "regime": regime,
           "amplitude_v": None if regime != "describing" else float(amplitude_v)}
    try:
        if regime == "describing":
            row.update(_describing_row(corner, amplitude_v, params, model_options))
        else:
            row.update(_linear_row(corner, regime, params, model_options))
    except Exception as exc:           # recorded: the report goes on and says which corner failed
        msg = str(exc).splitlines()[0] if str(exc) else ""
        row["error"] = f"{type(exc).__name__}: {msg}"
    else:
        row["pm_pass"] = _passes(row["phase_margin_deg"], PM_TARGET_DEG)
        row["gm_pass"] = _passes(row["gain_margin_db"], GM_TARGET_DB)
    row["runtime_s"] = time.perf_counter() - t0
    return row


def _passes(value, target) -> bool:
    return True if value is None else bool(value > target)    # no crossing: infinite margin


def _tasks(corners, regimes, amplitudes):
    for c in corners:
        for r in regimes:
            if r == "describing":
                for a in amplitudes:
                    yield c, r, float(a)
            else:
                yield c, r, None


def _evaluate(task):
    corner, regime, amp, params, opts = task
    return corner_margins(corner, regime, amp, params, opts)


def worst_cases(rows: list[dict]) -> dict:
    """The worst value of each figure over ``rows`` and where it occurs.

    A missing margin (no crossing) counts as infinite and a missing bandwidth (the response never falls
    3 dB below its DC value on the grid) as infinite: neither can be the worst.
    """
    out = {}
    ok = [r for r in rows if "error" not in r]
    for key, (direction, unit, label) in METRICS.items():
        vals = [(r[key], r) for r in ok if r.get(key) is not None and math.isfinite(r[key])]
        if not vals:
            out[key] = {"value": None, "where": None, "label": label, "unit": unit}
            continue
        v, r = (min if direction == "min" else max)(vals, key=lambda t: t[0])
        out[key] = {"value": v, "label": label, "unit": unit, "where": _where(r)}
    return out


def _where(r) -> dict:
    return {"fluid": r["fluid"], "temperature_c": r["temperature_c"], "supply_mpa": r["supply_mpa"],
            "return_mpa": r["return_mpa"], "regime": r["regime"], "amplitude_v": r["amplitude_v"],
            "label": r["label"] + f", {_regime_label(r)}"}


def margin_envelope(corners=None, regimes=REGIMES, amplitudes_v=AMPLITUDES_V, params: ParameterSet | None = None,
                    model_options: dict | None = None, workers: int = 1, progress=None) -> dict:
    """Margins over the envelope: every corner × regime (× amplitude for ``describing``).

    Parameters
    ----------
    corners : list of Corner
        Default: :func:`envelope_corners` (the full envelope).
    regimes : sequence of {"rest", "sliding", "describing"}
    amplitudes_v : sequence of float
        Set amplitudes [V] of the describing-function regime.
    params : ParameterSet
        The design analysed (e.g. the optimum of ``ehsa size``: ``ParameterSet.from_file(design_params.json)``).
    model_options : dict
        Structural model options (springs, receiver_model, ...); the sliding regime sets friction_law.
    workers : int
        Processes (1 = this process).
    progress : callable(done, total, row) or None

    Returns
    -------
    dict
        ``rows`` (one per evaluation), ``worst`` (overall) and ``worst_by_regime``, ``targets`` with the
        pass/fail of each target at the worst case, ``nominal`` rows, counts and the run time.
    """
    corners = envelope_corners() if corners is None else list(corners)
    regimes = list(regimes)
    for r in regimes:
        if r not in REGIMES:
            raise ValueError(f"regime '{r}' is unknown; valid: {', '.join(REGIMES)}")
    amplitudes_v = [float(a) for a in amplitudes_v]
    if "describing" in regimes:
        if not amplitudes_v:
            raise ValueError("amplitudes_v is empty; the describing regime needs at least one set amplitude")
        for a in amplitudes_v:
            if not (math.isfinite(a) and 0 < a <= 10):
                raise ValueError(f"amplitude {a:g} V is outside the valid range (0, 10] V")
    if int(workers) < 1:
        raise ValueError(f"workers = {workers!r} is outside the valid range [1, ∞)")
    params = ParameterSet() if params is None else params
    tasks = [(c, r, a, params, model_options) for c, r, a in _tasks(corners, regimes, amplitudes_v)]
    t0 = time.perf_counter()
    rows = []
    if int(workers) == 1:
        for k, t in enumerate(tasks):
            rows.append(_evaluate(t))
            if progress:
                progress(k + 1, len(tasks), rows[-1])
    else:
        import concurrent.futures as cf
        import multiprocessing as mp
        with cf.ProcessPoolExecutor(max_workers=int(workers), mp_context=mp.get_context("spawn")) as ex:
            for k, row in enumerate(ex.map(_evaluate, tasks, chunksize=max(1, len(tasks) // (8 * int(workers))))):
                rows.append(row)
                if progress:
                    progress(k + 1, len(tasks), row)
    elapsed = time.perf_counter() - t0
    worst = worst_cases(rows)
    by_regime = {r: worst_cases([w for w in rows if w["regime"] == r]) for r in regimes}
    failed = [r for r in rows if "error" in r]
    pm, gm = worst["phase_margin_deg"], worst["gain_margin_db"]
    targets = {
        "phase_margin_deg": {"target": PM_TARGET_DEG, "worst": pm["value"], "where": pm["where"],
                             "pass": None if failed else _passes(pm["value"], PM_TARGET_DEG)},
        "gain_margin_db": {"target": GM_TARGET_DB, "worst": gm["value"], "where": gm["where"],
                           "pass": None if failed else _passes(gm["value"], GM_TARGET_DB)},
        "note": "thesis §3.2: PM > 60°, GM > 7–8 dB (8 dB used); checked at the worst case over every corner, "
                "regime and amplitude; 'pass' is null when an evaluation failed (not all corners were checked)",
    }
    nominal = [r for r in rows if all(r[k] == v for k, v in NOMINAL.items())]
    return {"rows": rows, "worst": worst, "worst_by_regime": by_regime, "targets": targets, "nominal": nominal,
            "regimes": regimes, "amplitudes_v": amplitudes_v if "describing" in regimes else [],
            "n_corners": len(corners), "n_evaluations": len(rows), "n_failed": len(failed),
            "model_options": dict(model_options or {}), "elapsed_s": elapsed, "workers": int(workers),
            "factors": {"fluids": sorted({c.fluid for c in corners}),
                        "temperatures_c": sorted({c.temperature_c for c in corners}),
                        "supply_mpa": sorted({c.supply_mpa for c in corners}),
                        "return_mpa": sorted({c.return_mpa for c in corners})}}


TREND_TOL = 0.01     # a step against the stated direction smaller than 1 % is interpolation noise


def bandwidth_trend(values, bandwidths_hz, direction, where: str = "") -> dict:
    """Check that the bandwidth moves with a factor in ``direction`` (+1 rises with it, −1 falls).

    Criterion (the trends of §3.2.2): along the sorted factor every step changes the bandwidth in the
    stated direction or by less than TREND_TOL against it, and the overall change is at least TREND_TOL
    in the stated direction.  ``where`` names the cases the trend is taken on (the other factors held at
    their nominal values); it goes into the reason when there are too few of them to check it.
    """
    pairs = [(v, b) for v, b in zip(values, bandwidths_hz) if b is not None and math.isfinite(b)]
    if len(pairs) < 2:
        n_val = len(values)
        found = f"{n_val} case{'s' if n_val != 1 else ''}"
        if n_val != len(pairs):
            found += f", {len(pairs)} with a bandwidth"
        reason = (f"the trend is taken {where}: the corners analysed give {found} there, at least two with a "
                  f"bandwidth are needed" if where else "fewer than two cases with a bandwidth")
        return {"status": "not checked", "reason": reason,
                "values": list(values), "bandwidth_hz": list(bandwidths_hz)}
    pairs.sort()
    v, b = zip(*pairs)
    steps = [(b[i + 1] - b[i]) / b[i] * direction for i in range(len(b) - 1)]
    overall = (b[-1] - b[0]) / b[0] * direction
    ok = all(s > -TREND_TOL for s in steps) and overall >= TREND_TOL
    return {"status": "confirmed" if ok else "not confirmed", "values": list(v), "bandwidth_hz": list(b),
            "overall_change_pct": 100 * overall * direction, "worst_step_pct": 100 * min(steps) * direction}


def envelope_trends(rep: dict) -> dict:
    """§3.2.2 trends: on the rest-regime rows at the nominal fluid and return pressure, bandwidth against
    temperature (at the nominal supply) and against supply pressure (at 20 °C); on the describing rows of
    the nominal corner, bandwidth against set amplitude (falls as the amplitude rises)."""
    rows = [r for r in rep["rows"] if "error" not in r and r["regime"] == "rest"
            and r["fluid"] == NOMINAL["fluid"] and r["return_mpa"] == NOMINAL["return_mpa"]]
    out = {}
    t_rows = sorted([r for r in rows if r["supply_mpa"] == NOMINAL["supply_mpa"]], key=lambda r: r["temperature_c"])
    nom_fr = f"{NOMINAL['fluid']}, return {NOMINAL['return_mpa']:g} MPa"
    out["temperature (rest)"] = bandwidth_trend([r["temperature_c"] for r in t_rows],
                                                [r["bandwidth_hz"] for r in t_rows], +1,
                                                f"at {NOMINAL['supply_mpa']:g} MPa supply ({nom_fr})")
    p_rows = sorted([r for r in rows if r["temperature_c"] == NOMINAL["temperature_c"]], key=lambda r: r["supply_mpa"])
    out["supply pressure (rest)"] = bandwidth_trend([r["supply_mpa"] for r in p_rows],
                                                    [r["bandwidth_hz"] for r in p_rows], +1,
                                                    f"at {NOMINAL['temperature_c']:g} °C ({nom_fr})")
    d_rows = [r for r in rep["rows"] if "error" not in r and r["regime"] == "describing"
              and all(r[k] == v for k, v in NOMINAL.items())]
    if d_rows:   # thesis §3.2.2: "as the amplitude of the SET signal decreases, the bandwidth increases"
        out["set amplitude (describing)"] = bandwidth_trend([r["amplitude_v"] for r in d_rows],
                                                            [r["bandwidth_hz"] for r in d_rows], -1,
                                                            "at the nominal corner")
    return out


# ---------------------------------------------------------------- output

def _fmt(v, spec=".1f"):
    return "—" if v is None else format(v, spec)


def _pf(ok):
    return "n/a" if ok is None else ("PASS" if ok else "**FAIL**")


def _regime_label(r):
    centred = r["regime"] == "sliding" and r.get("sliding_point") == "centred"
    return r["regime"] + (f" {r['amplitude_v']:g} V" if r.get("amplitude_v") else "") + (" (centred)" if centred else "")


def to_markdown(rep: dict, images=()) -> str:
    """The report as Markdown: targets at the worst case, worst case per regime, then every row."""
    t = rep["targets"]
    f = rep["factors"]
    L = ["# Stability margins over the envelope", "",
         f"{rep['n_corners']} corners (fluids {', '.join(f['fluids'])}; temperatures "
         f"{', '.join(f'{v:g}' for v in f['temperatures_c'])} °C; supply {', '.join(f'{v:g}' for v in f['supply_mpa'])} "
         f"MPa; return {', '.join(f'{v:g}' for v in f['return_mpa'])} MPa) × regimes {', '.join(rep['regimes'])}"
         + (f" (describing at {', '.join(f'{a:g}' for a in rep['amplitudes_v'])} V)" if rep["amplitudes_v"] else "")
         + f" = {rep['n_evaluations']} evaluations in {rep['elapsed_s']:.0f} s"
         + (f"; **{rep['n_failed']} failed** (listed below)" if rep["n_failed"] else "") + ".", "",
         "Regimes: *rest* — linearised at the centred equilibrium, seal in pre-sliding (LuGre σ₀, σ₁ + σ₂); "
         "*sliding* — linearised with the seal acting only through its viscous slope γ at the state of a rod "
         "sliding on a 50 mm/s set-point ramp (2.5·v_Stribeck; the moving point the nonlinear ramp-and-sine check "
         "validates), or at the centred point where the rod cannot slide at that speed (marked *(centred)*); "
         "*describing* — friction, PI saturation and jet-pipe stop replaced by their "
         "describing functions at the set amplitude. Margins of the open loop err → V_F/B on its worst "
         "crossing; bandwidth and peak of the closed loop V_set → x_volt.", "",
         "## Targets of §3.2 at the worst case", "",
         "| target | worst | where | result |", "|---|---:|---|:--:|",
         f"| PM > {t['phase_margin_deg']['target']:g}° | {_fmt(t['phase_margin_deg']['worst'])}° | "
         f"{(t['phase_margin_deg']['where'] or {}).get('label', '—')} | {_pf(t['phase_margin_deg']['pass'])} |",
         f"| GM > {t['gain_margin_db']['target']:g} dB | {_fmt(t['gain_margin_db']['worst'])} dB | "
         f"{(t['gain_margin_db']['where'] or {}).get('label', '—')} | {_pf(t['gain_margin_db']['pass'])} |", "",
         "## Worst case of each figure, per regime", "",
         "| regime | figure | worst | where |", "|---|---|---:|---|"]
    for regime, w in rep["worst_by_regime"].items():
        for key, d in w.items():
            where = d["where"]["label"] if d["where"] else "—"
            L.append(f"| {regime} | {d['label']} | {_fmt(d['value'], '.3g')} {d['unit']} | {where} |")
    if rep["nominal"]:
        L += ["", "## Nominal corner (MIL-PRF-83282, 20 °C, 17 MPa / 0.3 MPa)", "", *_table(rep["nominal"])]
    L += ["", "## Every corner", "", *_table(rep["rows"])]
    desc = [r for r in rep["rows"] if "error" not in r and r["regime"] == "describing"]
    if desc:
        nc = [r for r in desc if r.get("df_not_converged_hz")]
        lo = [r["df_f_min_hz"] for r in desc if r.get("df_f_min_hz") is not None]
        L += ["", "## Describing function: convergence", "",
              "Crossovers and bandwidth are searched below 1 Hz where the open loop is below 0 dB or the closed loop "
              "below −3 dB there" + (f" (down to {min(lo):.3g} Hz in this report)" if lo else "") + "; a "
              "frequency whose harmonic balance did not converge is left out of every figure and listed here."]
        if nc:
            L += ["", "| corner | amplitude | not converged at [Hz] |", "|---|---:|---|"]
            L += [f"| {r['label']} | {r['amplitude_v']:g} V | "
                  f"{', '.join(f'{x:.3g}' for x in r['df_not_converged_hz'])} |" for r in nc]
        else:
            L += ["", f"Every harmonic balance converged ({len(desc)} describing rows)."]
        low = [r for r in desc if r.get("df_crossover_below_pi_corner")]
        if low:
            L += ["", "Gain crossover below the PI corner K_i/(2π·K_p), where the anti-windup (not described by the "
                  "DF) acts — these margins are outside the DF's validity:", ""]
            L += [f"* {r['label']}, {r['amplitude_v']:g} V: crossover {r['gain_crossover_hz']:.3g} Hz, "
                  f"PM {_fmt(r['phase_margin_deg'])}°" for r in low]
    failed = [r for r in rep["rows"] if "error" in r]
    if failed:
        L += ["", "## Failed evaluations", "", "| corner | regime | error |", "|---|---|---|"]
        L += [f"| {r['label']} | {_regime_label(r)} | {r['error']} |" for r in failed]
    for name, _ in images:
        L += ["", f"![{name}]({name})"]
    return "\n".join(L) + "\n"


def _table(rows):
    out = ["| corner | regime | PM [°] | at [Hz] | GM [dB] | at [Hz] | bandwidth [Hz] | peak [dB] | at [Hz] | PM | GM |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|:--:|:--:|"]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['label']} | {_regime_label(r)} | failed | | | | | | | | |")
            continue
        out.append(f"| {r['label']} | {_regime_label(r)} | {_fmt(r['phase_margin_deg'])} | "
                   f"{_fmt(r['gain_crossover_hz'], '.0f')} | {_fmt(r['gain_margin_db'])} | "
                   f"{_fmt(r['phase_crossover_hz'], '.0f')} | {_fmt(r['bandwidth_hz'], '.3g')} | "
                   f"{_fmt(r['resonance_peak_db'], '.2f')} | {_fmt(r['resonance_hz'], '.0f')} | "
                   f"{_pf(r['pm_pass'])} | {_pf(r['gm_pass'])} |")
    return out


def figures(rep: dict) -> list[tuple[str, bytes]]:
    """PNG plots: margins and bandwidth against temperature (per regime, the spread over the other factors)
    and, for the describing regime, against set amplitude."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for r in rep["rows"] if "error" not in r]
    out = []
    keys = ["phase_margin_deg", "gain_margin_db", "bandwidth_hz", "resonance_peak_db"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    series = [(reg, None) for reg in rep["regimes"] if reg != "describing"]
    series += [("describing", a) for a in rep["amplitudes_v"]]
    for ax, key in zip(axes.ravel(), keys):
        for reg, amp in series:
            sel = [r for r in rows if r["regime"] == reg and r["amplitude_v"] == amp and r.get(key) is not None]
            temps = sorted({r["temperature_c"] for r in sel})
            if not temps:
                continue
            lo = [min(r[key] for r in sel if r["temperature_c"] == t) for t in temps]
            hi = [max(r[key] for r in sel if r["temperature_c"] == t) for t in temps]
            lab = reg + (f" {amp:g} V" if amp else "")
            line, = ax.plot(temps, lo if METRICS[key][0] == "min" else hi, "o-", label=f"{lab} (worst)")
            ax.fill_between(temps, lo, hi, color=line.get_color(), alpha=0.15)
        _finish_axis(ax, key, "temperature [°C]")
    fig.suptitle("Margins against temperature (band: spread over fluid, supply and return pressure)")
    fig.tight_layout()
    out.append(("margins_vs_temperature.png", _png(fig)))
    plt.close(fig)
    desc = [r for r in rows if r["regime"] == "describing"]
    if desc:
        fig, axes = plt.subplots(2, 2, figsize=(11, 8))
        for ax, key in zip(axes.ravel(), keys):
            for t in sorted({r["temperature_c"] for r in desc}):
                sel = [r for r in desc if r["temperature_c"] == t and r.get(key) is not None]
                amps = sorted({r["amplitude_v"] for r in sel})
                if not amps:
                    continue
                agg = min if METRICS[key][0] == "min" else max
                ax.plot(amps, [agg(r[key] for r in sel if r["amplitude_v"] == a) for a in amps], "o-",
                        label=f"{t:g} °C")
            _finish_axis(ax, key, "set amplitude [V]", log_x=True)
        fig.suptitle("Describing-function regime: worst over fluid and pressures, against set amplitude")
        fig.tight_layout()
        out.append(("margins_vs_amplitude.png", _png(fig)))
        plt.close(fig)
    return out


def _finish_axis(ax, key, xlabel, log_x=False):
    """Target line (PM, GM), log scales, labels, grid and legend of one panel of :func:`figures`."""
    target = {"phase_margin_deg": PM_TARGET_DEG, "gain_margin_db": GM_TARGET_DB}.get(key)
    if target is not None:
        ax.axhline(target, color="r", ls=":", label=f"target {target:g} {METRICS[key][1]}")
    if log_x:
        ax.set_xscale("log")
    if key == "bandwidth_hz":
        ax.set_yscale("log")
    ax.set(xlabel=xlabel, ylabel=f"{METRICS[key][2]} [{METRICS[key][1]}]")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def _png(fig) -> bytes:
    from .io import figure_png
    return figure_png(fig, dpi=100)


def to_html(rep: dict, images=(), markdown: str | None = None) -> str:
    """A self-contained HTML page (plots embedded) of the report (``markdown``: default :func:`to_markdown`)."""
    md = to_markdown(rep) if markdown is None else markdown
    body = []
    in_table = False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= set(":-") for c in cells):
                continue
            tag = "th" if not in_table else "td"
            if not in_table:
                body.append("<table>")
                in_table = True
            body.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in cells) + "</tr>")
            continue
        if in_table:
            body.append("</table>")
            in_table = False
        if line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("!["):
            continue                     # the images are embedded below
        elif line.strip():
            body.append(f"<p>{_inline(line)}</p>")
    if in_table:
        body.append("</table>")
    for name, data in images:
        body.append(f"<h2>{html.escape(name)}</h2><img alt='{html.escape(name)}' "
                    f"src='data:image/png;base64,{base64.b64encode(data).decode()}'>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:auto} table{border-collapse:collapse;font-size:12px}"
             "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right} td:first-child{text-align:left}"
             ".fail{color:#b00;font-weight:bold} img{max-width:100%}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Margins over the envelope</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def _inline(text):
    t = html.escape(text)
    if "**FAIL**" in t:
        t = t.replace("**FAIL**", "<span class='fail'>FAIL</span>")
    return t.replace("**", "")


def write_report(rep: dict, out_dir, extra_markdown: str = "") -> list[Path]:
    """Write margins_envelope.md, .html, .json and the PNGs into ``out_dir`` (each file atomically).

    ``extra_markdown`` (e.g. the nonlinear campaign's sections) is appended to the Markdown and the HTML.
    """
    from .io import atomic_write_bytes, atomic_write_json, atomic_write_text
    out = Path(out_dir)
    images = figures(rep)
    files = [atomic_write_bytes(out / name, data) for name, data in images]
    md = to_markdown(rep, images) + ("\n" + extra_markdown if extra_markdown else "")
    files.append(atomic_write_text(out / "margins_envelope.md", md))
    files.append(atomic_write_text(out / "margins_envelope.html", to_html(rep, images, md)))
    files.append(atomic_write_json(out / "margins_envelope.json", json_safe(rep)))
    return files


def json_safe(obj):
    """NaN/inf → None, tuples → lists, recursively (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        try:
            return json_safe(obj.item())
        except (TypeError, ValueError):
            return obj
    return obj
