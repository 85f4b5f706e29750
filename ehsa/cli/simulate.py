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


EXAMPLES = ['ehsa simulate --input step --amplitude 1.5 --t-end 1', 'ehsa simulate --input sine --amplitude 0.5 --frequency 50 --temperature -20 --json',
            'ehsa simulate --input step --amplitude 0 --load-force 500 --load-start 0.1 --t-end 0.5']   # shown by --help


def add_parser(sub):
    from .common import add_condition_args, finite, quantity
    p = sub.add_parser("simulate", help="simulate a set-point input; write timeseries.csv and dashboard.png")
    p.add_argument("--input", choices=["step", "ramp", "trapezoid", "sine"], default="step")
    p.add_argument("--amplitude", type=quantity("length"), default=1.5e-3, metavar="A",
                   help="set-point amplitude; bare number in mm, or with unit m/mm/um (default 1.5)")
    p.add_argument("--frequency", type=finite, default=50.0, metavar="F", help="sine frequency [Hz] (default 50)")
    p.add_argument("--rate", type=finite, default=0.05, metavar="R",
                   help="ramp / trapezoid rate [m/s] (default 0.05)")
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


def summary(res, signal) -> dict:
    import numpy as np
    from analysis.metrics import step_metrics
    target = float(res["x_set"][-1])
    out = {"input": signal.kind, "final_position_m": float(res["x"][-1]),
           "peak_current_a": float(np.max(np.abs(res["i_sv"]))),
           "peak_inlet_flow_m3s": float(np.max(res["q_supply"])),
           "peak_inlet_flow_lpm": float(np.max(res["q_supply"]) * 6e4)}
    if signal.kind in ("step", "ramp", "trapezoid") and abs(target - signal.initial_value()) > 0 or signal.kind == "step":
        ref = target if signal.kind != "trapezoid" else float(getattr(signal, "amplitude"))
        if abs(ref) > 0:
            m = step_metrics(res.t, res["x"], ref)
            out.update({"overshoot_pct": m["overshoot_pct"], "rise_time_s": m["rise_time"],
                        "settling_time_s": m["settling_time"], "steady_state_error_m": float(res["x"][-1] - target)})
    if "steady_state_error_m" not in out:
        out["steady_state_error_m"] = float(res["x"][-1] - target)
    return out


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
    signal = make_signal(args)
    if not 0.0 <= args.load_start <= args.t_end:
        raise ValueError(f"load-start = {args.load_start:g} s is outside the valid range [0, t_end = {args.t_end:g}] s")
    f_load, t_load = args.load_force, args.load_start
    if abs(f_load) > F_EXT_MAX:
        raise ValueError(f"load-force = {f_load:g} N is outside the valid range [−{F_EXT_MAX:g}, {F_EXT_MAX:g}] N")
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
        plotter.request(dashboard_traces(res), f"{signal.kind}, {cond.fluid}, {args.temperature:g} °C, "
                                               f"Ps {cond.supply_pressure / 1e6:g} MPa")
        csv = csv_g9(["t"] + names, [res.t] + [res[n] for n in names])    # while the dashboard is drawn
        try:
            png = plotter.png()
        except DashboardError as exc:
            print(f"ehsa: error: {exc}", file=sys.stderr)
            return 2
    finally:
        plotter.close()
    atomic_write_files({files[0]: csv, files[1]: png})
    s = summary(res, signal)
    s["load_force_n"] = float(args.load_force)
    s["load_start_s"] = float(args.load_start)
    s["files"] = [str(f) for f in files]
    if args.json:
        print(json.dumps(s))
    else:
        print(f"final position      {s['final_position_m'] * 1e3:.4f} mm")
        for key, label, scale, unit in (("overshoot_pct", "overshoot", 1, "%"), ("rise_time_s", "rise time", 1e3, "ms"),
                                        ("settling_time_s", "settling time (2 %)", 1e3, "ms"),
                                        ("steady_state_error_m", "steady-state error", 1e6, "µm")):
            if key in s:
                print(f"{label:<20}{s[key] * scale:.4g} {unit}")
        print(f"peak coil current   {s['peak_current_a'] * 1e3:.3f} mA")
        print(f"peak inlet flow     {s['peak_inlet_flow_lpm']:.3f} l/min")
        print(f"wrote {', '.join(s['files'])}", file=sys.stderr)
    return 0
