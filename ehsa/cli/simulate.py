"""``ehsa simulate``: one time-domain run, CSV + dashboard PNG + summary.

The dashboard is drawn by a second Python process started as the command starts (``ehsa.cli.main``
calls :func:`start_dashboard_process` before it builds the parser): it imports matplotlib and builds
the empty figure while this process imports CasADi and simulates, receives the display-decimated traces,
and draws while this one formats the CSV, so the two overlap on two cores.  Both files are written
together at the end (:func:`analysis.io.atomic_write_files`): a failed run, a failed plot (one line,
exit 2) or a Ctrl-C leaves no new file and no temporary one.  This module imports only the standard
library at load time.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path


EXAMPLES = ['ehsa simulate --input step --amplitude 1.5 --t-end 1', 'ehsa simulate --input ramp --amplitude 2 --rate 50',
            'ehsa simulate --input sine --amplitude 0.5 --frequency 50 --temperature -20 --json',
            'ehsa simulate --input step --amplitude 0 --load-force 500 --load-start 0.1 --t-end 0.5']   # shown by --help


def add_parser(sub):
    from .common import add_condition_args, finite, quantity
    p = sub.add_parser("simulate", help="simulate a set-point input; write timeseries.csv and dashboard.png")
    p.add_argument("--input", choices=["step", "ramp", "trapezoid", "sine"], default="step")
    p.add_argument("--amplitude", type=quantity("length"), default=1.5e-3, metavar="A",
                   help="set-point amplitude; bare number in mm, or with unit m/mm/um (default 1.5)")
    p.add_argument("--frequency", type=finite, default=50.0, metavar="F", help="sine frequency [Hz] (default 50)")
    p.add_argument("--rate", type=quantity("velocity"), default=0.05, metavar="R",
                   help="ramp / trapezoid rate; bare number in mm/s, or with unit m/s, mm/s, um/s (default 50)")
    p.add_argument("--t-end", type=finite, default=1.0, metavar="T", help="simulated time [s] (default 1)")
    p.add_argument("--scas", choices=["on", "off"], default="on",
                   help="solenoid valves: on, or off (shut at t = 0; the springs recentre the rod)")
    p.add_argument("--load-force", type=quantity("force"), default=0.0, metavar="F",
                   help="external force on the rod, + pushes toward +x (§2.4.1); bare number in N, or kN (default 0)")
    p.add_argument("--load-start", type=finite, default=0.0, metavar="T",
                   help="time [s] at which the load force is applied (default 0: from the start, at equilibrium)")
    add_condition_args(p)
    p.add_argument("--out", default="out/simulate", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    return p


def make_signal(args):
    from analysis.signals import Ramp, Sine, Step, Trapezoid
    a = args.amplitude
    if args.input == "step":
        return Step(a)
    if args.input == "ramp":
        return Ramp(a, args.rate)
    if args.input == "trapezoid":
        t_ramp = abs(a) / args.rate if args.rate > 0 else -1.0
        return Trapezoid(a, t_ramp, max(0.0, 0.25 * args.t_end), t0=0.01 * args.t_end)
    if args.frequency <= 0:
        raise ValueError(f"frequency = {args.frequency:g} Hz is outside the valid range (0, 1e5] Hz")
    return Sine(a, args.frequency)


#: units of the CSV columns (SI), as suffixes of the header names like flow_pressure.csv's ``p_load_pa``
_CSV_UNITS = {"t": "s", "x": "m", "x_set": "m", "x_jp": "m", "x_load": "m", "z_fr": "m", "v": "m_s", "v_jp": "m_s",
              "v_set": "v", "v_fb": "v", "v_err": "v", "v_com": "v", "x_volt": "v", "i_sv": "a", "torque": "nm",
              "s_va": "frac", "V1": "m3", "V2": "m3", "a_dx": "m2", "a_sx": "m2", "beta1": "pa", "beta2": "pa"}


def csv_column_name(signal: str) -> str:
    """The timeseries.csv header of a signal: its name with its SI unit as a suffix, as flow_pressure.csv's
    ``p_load_pa`` (``t_s``, ``x_m``, ``v_m_s``, ``p1_pa``, ``q_supply_m3s``, ``v_com_v``, ``i_sv_a``, ``torque_nm``,
    ``f_spring_n``; ``s_va_frac`` is the solenoid valves' opening, 0…1).  Names and units as docs/glossary.md."""
    for name in (signal, signal.rstrip("0123456789")):          # x_jp1, i_sv2, p_jp1: per jet pipe
        if name in _CSV_UNITS:
            return f"{signal}_{_CSV_UNITS[name]}"
    if signal.startswith("p"):
        return f"{signal}_pa"
    if signal.startswith("q"):
        return f"{signal}_m3s"
    if signal.startswith("f_"):
        return f"{signal}_n"
    return signal


def _fundamental_over_periods(t, y, freq, t_from):
    """(amplitude, phase) of y's fundamental at ``freq`` over the whole periods after ``t_from``, or None."""
    import math
    import numpy as np
    from analysis.metrics import fundamental
    n_per = int((t[-1] - t_from) * freq)
    if n_per < 1:
        return None
    m = t >= t[-1] - n_per / freq - 1e-12
    a, ph, _ = fundamental(t[m], y[m], freq)
    return a, ph if math.isfinite(ph) else None


def summary(res, signal, scas_on=True) -> dict:
    """The figures of a run that mean something for its input (SI; ``None`` for one that is not defined).

    Steps and ramps with SCAS on: overshoot, rise time, settling time (2 % band; ``None``: not settled in
    the run) and the steady-state error.  A sine: the amplitude ratio and phase lag of the fundamental over
    the whole periods of the run's second half (a steady-state error means nothing for a moving set
    point).  SCAS off (the solenoids shut, the springs recentre the rod, the set point is not tracked): the
    peak position and the recentring time (the rod within 2 % of its peak excursion of where it stops).
    """
    import math
    import numpy as np
    from analysis.metrics import step_metrics
    target = float(res["x_set"][-1])
    x = np.asarray(res["x"], float)
    out = {"input": signal.kind, "scas": "on" if scas_on else "off", "final_position_m": float(x[-1]),
           "peak_current_a": float(np.max(np.abs(res["i_sv"]))),
           "peak_inlet_flow_m3s": float(np.max(res["q_supply"])),
           "peak_inlet_flow_lpm": float(np.max(res["q_supply"]) * 6e4)}
    if not scas_on:
        k_peak = int(np.argmax(np.abs(x)))
        band = 0.02 * abs(x[k_peak])
        outside = np.nonzero(np.abs(x - x[-1]) > band)[0]
        t_rec = (None if len(outside) and outside[-1] == len(x) - 1 else
                 float(res.t[outside[-1] + 1]) if len(outside) else float(res.t[0]))
        out.update({"peak_position_m": float(x[k_peak]), "recentring_time_s": t_rec})
        return out
    if signal.kind == "sine":
        f = float(signal.frequency)
        t = np.asarray(res.t, float)
        fx = _fundamental_over_periods(t, x, f, 0.5 * t[-1]) if f > 0 else None
        fs = _fundamental_over_periods(t, np.asarray(res["x_set"], float), f, 0.5 * t[-1]) if f > 0 else None
        if fx is not None and fs is not None and fs[0] > 0:
            lag = math.degrees((fs[1] - fx[1]) % (2 * math.pi))
            out.update({"amplitude_ratio": fx[0] / fs[0], "phase_lag_deg": lag})
        else:
            out.update({"amplitude_ratio": None, "phase_lag_deg": None})
        return out
    if signal.kind in ("step", "ramp", "trapezoid") and abs(target - signal.initial_value()) > 0 or signal.kind == "step":
        ref = target if signal.kind != "trapezoid" else float(getattr(signal, "amplitude"))
        if abs(ref) > 0:
            m = step_metrics(res.t, x, ref)
            out.update({"overshoot_pct": m["overshoot_pct"], "rise_time_s": m["rise_time"],
                        "settling_time_s": m["settling_time"], "steady_state_error_m": float(x[-1] - target)})
    if "steady_state_error_m" not in out:
        out["steady_state_error_m"] = float(x[-1] - target)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


#: the console lines of the summary: key, label, scale, unit, text when the figure is not defined
_LINES = (("peak_position_m", "peak position", 1e3, "mm", "—"),
          ("recentring_time_s", "recentring time", 1e3, "ms", "— (still moving at the end of the run)"),
          ("overshoot_pct", "overshoot", 1, "%", "—"), ("rise_time_s", "rise time", 1e3, "ms", "—"),
          ("settling_time_s", "settling time (2 %)", 1e3, "ms", "— (not settled in the run)"),
          ("steady_state_error_m", "steady-state error", 1e6, "µm", "—"),
          ("amplitude_ratio", "amplitude ratio", 1, "", "— (less than one period in the second half)"),
          ("phase_lag_deg", "phase lag", 1, "°", "—"))


# ------------------------------------------------------------------------------------------------
# the dashboard process
# ------------------------------------------------------------------------------------------------

# Run with ``python -S`` (no site: ≈ 50 ms less start-up) and this process's sys.path; loads analysis/io.py
# and analysis/plots.py as the modules of a stand-in package (their relative imports resolve inside it,
# and analysis/__init__.py, which imports CasADi, is not run).
_DASHBOARD_CODE = """\
import json, sys, types, importlib
answer, sys.stdout = sys.stdout.buffer, sys.stderr      # stray prints cannot corrupt the answer
sys.path[:] = json.loads(sys.argv[2])
pkg = types.ModuleType("ehsa_dashboard_process")
pkg.__path__ = [sys.argv[1]]
sys.modules[pkg.__name__] = pkg
try:
    plots = importlib.import_module(pkg.__name__ + ".plots")
    status = plots.serve_dashboard(sys.stdin.buffer, answer)
except KeyboardInterrupt:
    status = 130
sys.exit(status)
"""


class DashboardError(RuntimeError):
    """The dashboard process failed (the message is one line)."""


class DashboardProcess:
    """A running dashboard process: :meth:`request` the PNG of some traces, then :meth:`png`.

    Started at once (``subprocess.Popen``); :meth:`close` ends it (killed if still running).
    """

    def __init__(self):
        import importlib.util
        spec = importlib.util.find_spec("analysis")          # finds the package without running it
        directory = list(spec.submodule_search_locations)[0]
        env = dict(os.environ, MPLBACKEND="Agg")
        self._thread = None
        self._answer = None
        try:
            self.proc = subprocess.Popen([sys.executable, "-S", "-c", _DASHBOARD_CODE, directory, json.dumps(sys.path)],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                         env=env)
        except OSError as exc:
            self.proc = None
            self._answer = exc

    def request(self, traces, title):
        """Send the traces (:func:`analysis.plots.dashboard_traces`) and the title; returns at once."""
        import pickle
        if self.proc is None or self._thread is not None:
            return
        payload = pickle.dumps({"traces": traces, "title": title}, protocol=pickle.HIGHEST_PROTOCOL)

        def talk():                     # in a thread: the pipe takes 64 kB before the process reads it
            try:
                self._answer = self.proc.communicate(payload)
            except BaseException as exc:     # noqa: BLE001 - reported by png()
                self._answer = exc
        self._thread = threading.Thread(target=talk, name="ehsa-dashboard", daemon=True)
        self._thread.start()

    def png(self) -> bytes:
        """Wait for the dashboard and return its PNG bytes; :class:`DashboardError` (one line) if it failed."""
        import pickle
        if self._thread is not None:
            self._thread.join()
        ans = self._answer
        if isinstance(ans, BaseException):
            raise DashboardError(f"the dashboard process could not run: {ans}")
        if ans is None:
            raise DashboardError("the dashboard process was given nothing to draw")
        out, err = ans
        try:
            kind, value = pickle.loads(out) if out else ("error", "")
        except Exception:                        # noqa: BLE001 - a garbled answer is a failure
            kind, value = "error", "unreadable answer"
        if kind == "ok" and self.proc.returncode == 0 and isinstance(value, bytes):
            return value
        if not value:
            lines = [ln for ln in err.decode(errors="replace").splitlines() if ln.strip()]
            value = lines[-1].strip() if lines else f"exit status {self.proc.returncode}"
        raise DashboardError(f"the dashboard could not be drawn: {value}")

    def close(self):
        """End the process (killed if still running) and release its pipes."""
        p = self.proc
        if p is None:
            return
        if p.poll() is None:
            p.kill()
        if self._thread is not None:
            self._thread.join()
        else:
            for f in (p.stdin, p.stdout, p.stderr):
                try:
                    f.close()
                except OSError:
                    pass
        p.wait()
        self.proc = None


_STARTED = None          # the process of start_dashboard_process(), taken by the next run()


def start_dashboard_process():
    """Start the dashboard process now, for the next :func:`run` (``ehsa.cli.main`` calls this first)."""
    global _STARTED
    stop_dashboard_process()
    _STARTED = DashboardProcess()
    return _STARTED


def stop_dashboard_process():
    """End a started dashboard process that no run took (bad arguments, ``--help``); harmless otherwise."""
    global _STARTED
    if _STARTED is not None:
        _STARTED.close()
        _STARTED = None


def _take_dashboard_process():
    global _STARTED
    proc, _STARTED = _STARTED, None
    return proc if proc is not None else DashboardProcess()


def run(args) -> int:
    import numpy as np
    from analysis.io import atomic_write_files, csv_g9
    from analysis.plots import dashboard_traces
    from analysis.simulation import F_EXT_MAX, simulate
    from .common import conditions_from, params_from
    cond = conditions_from(args)
    params = params_from(args)
    if not 0.0 < args.t_end <= 1e4:         # before the options whose range it sets (--load-start)
        raise ValueError(f"t_end = {args.t_end:g} s is outside the valid range (0, 1e4] s")
    signal = make_signal(args)
    if not 0.0 <= args.load_start <= args.t_end:
        raise ValueError(f"load-start = {args.load_start:g} s is outside the valid range [0, t_end = {args.t_end:g}] s")
    f_load, t_load = args.load_force, args.load_start
    if abs(f_load) > F_EXT_MAX:
        raise ValueError(f"load-force = {f_load:g} N is outside the valid range [-{F_EXT_MAX:g}, {F_EXT_MAX:g}] N")
    f_ext = f_load if t_load == 0.0 else (lambda t: np.where(np.asarray(t) >= t_load, f_load, 0.0))
    out = Path(args.out)
    files = [out / "timeseries.csv", out / "dashboard.png"]
    plotter = _take_dashboard_process()
    try:
        res = simulate(signal, t_end=args.t_end, conditions=cond, params=params, scas=(args.scas == "on"), f_ext=f_ext,
                       dt_out=min(1e-4, args.t_end / 200), scenario=f"simulate {signal.kind}")
        names = res.names
        if hasattr(res.signals, "evaluate"):
            res.signals.evaluate(names)             # every output signal in one pass (the CSV needs them all)
        plotter.request(dashboard_traces(res), f"{signal.kind}{', SCAS off' if args.scas == 'off' else ''}, "
                                               f"{cond.fluid}, {args.temperature:g} °C, "
                                               f"Ps {cond.supply_pressure / 1e6:g} MPa")
        csv = csv_g9([csv_column_name(n) for n in ["t"] + names], [res.t] + [res[n] for n in names])   # while drawn
        try:
            png = plotter.png()
        except DashboardError as exc:
            print(f"ehsa: error: {exc}", file=sys.stderr)
            return 2
    finally:
        plotter.close()
    atomic_write_files({files[0]: csv, files[1]: png})
    s = summary(res, signal, scas_on=(args.scas == "on"))
    s["load_force_n"] = float(args.load_force)
    s["load_start_s"] = float(args.load_start)
    s["files"] = [str(f) for f in files]
    if args.json:
        from .jsonout import dumps
        print(dumps(s))
    else:
        if args.scas == "off":
            print("SCAS off: the solenoids shut at t = 0 and the springs recentre the rod (the set point is not tracked)")
        print(f"final position      {s['final_position_m'] * 1e3:.4f} mm")
        for key, label, scale, unit, undefined in _LINES:
            if key in s:
                text = undefined if s[key] is None else f"{s[key] * scale:.4g} {unit}".rstrip()
                print(f"{label:<20}{text}")
        print(f"peak coil current   {s['peak_current_a'] * 1e3:.3f} mA")
        print(f"peak inlet flow     {s['peak_inlet_flow_lpm']:.3f} l/min")
        print(f"wrote {', '.join(s['files'])}", file=sys.stderr)
    return 0
