"""Set-point signals x_set(t) for the simulation API (thesis §3.1.4).

Each signal is piecewise of the form x_set = c0 + c1·t + amp·sin(2π·f·t + φ)
(global time t), which the DAE evaluates symbolically, so the integrator
sees the exact set point (no interpolation, no Python in the loop).  A
user function or a table is sampled into piecewise-linear segments.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

__all__ = ["Step", "Ramp", "Trapezoid", "Sine", "Table", "FunctionSignal", "Segment", "as_signal"]


@dataclass(frozen=True)
class Segment:
    """x_set = c0 + c1·t + amp·sin(2π·freq·t + phase) for t in [t_start, t_stop)."""
    t_start: float
    t_stop: float
    c0: float = 0.0
    c1: float = 0.0
    amp: float = 0.0
    freq: float = 0.0
    phase: float = 0.0

    def value(self, t):
        return self.c0 + self.c1 * t + self.amp * np.sin(2 * math.pi * self.freq * t + self.phase)


def _finite(name, value, lo=-math.inf, hi=math.inf, unit=""):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise ValueError(f"{name} = {v:g} {unit} is outside the valid range [{lo:g}, {hi:g}] {unit}".rstrip())
    return v


class _Signal:
    kind = "signal"

    def segments(self, t_end: float) -> list[Segment]:
        raise NotImplementedError

    def initial_value(self) -> float:
        """x_set just before t = 0 (the equilibrium the run starts from)."""
        return 0.0

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        segs = self.segments(float(np.max(t)) + 1.0)
        for s in segs:
            m = (t >= s.t_start) & (t < s.t_stop)
            out[m] = s.value(t[m])
        return out

    def breakpoints(self, t_end):
        return sorted({s.t_start for s in self.segments(t_end)} | {t_end})

    def peak(self, t_end: float) -> tuple[str, float]:
        """(name, value [m]) of the set point's largest excursion |x_set| over [0, ``t_end``], named as the
        signal's own field (``amplitude`` of a step, ramp or trapezoid; ``offset + amplitude`` of a sine;
        ``value`` of a table or any other signal, sampled): what :func:`analysis.simulation.simulate` holds
        within the end stops."""
        t = np.union1d(np.linspace(0.0, t_end, 4001), [b for b in self.breakpoints(t_end) if b <= t_end])
        return "value", float(np.max(np.abs(self(t))))


@dataclass(frozen=True)
class Step(_Signal):
    """Step of ``amplitude`` [m] at ``t0`` [s]."""
    amplitude: float
    t0: float = 0.0
    kind = "step"

    def peak(self, t_end=None):
        return "amplitude", abs(self.amplitude)

    def __post_init__(self):
        _finite("amplitude", self.amplitude, -0.1, 0.1, "m")
        _finite("t0", self.t0, 0.0, 1e4, "s")

    def segments(self, t_end):
        if self.t0 <= 0:
            return [Segment(0.0, math.inf, c0=self.amplitude)]
        return [Segment(0.0, self.t0), Segment(self.t0, math.inf, c0=self.amplitude)]


@dataclass(frozen=True)
class Ramp(_Signal):
    """Ramp at ``rate`` [m/s] from ``t0`` up to ``amplitude`` [m], then hold."""
    amplitude: float
    rate: float
    t0: float = 0.0
    kind = "ramp"

    def peak(self, t_end=None):
        return "amplitude", abs(self.amplitude)

    def __post_init__(self):
        _finite("amplitude", self.amplitude, -0.1, 0.1, "m")
        _finite("rate", self.rate, 1e-9, 1e3, "m/s")
        _finite("t0", self.t0, 0.0, 1e4, "s")

    def segments(self, t_end):
        dur = abs(self.amplitude) / self.rate
        r = math.copysign(self.rate, self.amplitude)
        segs = [Segment(0.0, self.t0)] if self.t0 > 0 else []
        segs.append(Segment(self.t0, self.t0 + dur, c0=-r * self.t0, c1=r))
        segs.append(Segment(self.t0 + dur, math.inf, c0=self.amplitude))
        return segs


@dataclass(frozen=True)
class Trapezoid(_Signal):
    """0 → ``amplitude`` in ``t_ramp``, hold ``t_hold``, back to 0 in ``t_ramp``; starting at ``t0``."""
    amplitude: float
    t_ramp: float
    t_hold: float
    t0: float = 0.0
    kind = "trapezoid"

    def peak(self, t_end=None):
        return "amplitude", abs(self.amplitude)

    def __post_init__(self):
        _finite("amplitude", self.amplitude, -0.1, 0.1, "m")
        _finite("t_ramp", self.t_ramp, 1e-7, 1e4, "s")
        _finite("t_hold", self.t_hold, 0.0, 1e4, "s")
        _finite("t0", self.t0, 0.0, 1e4, "s")

    @property
    def rate(self):
        return abs(self.amplitude) / self.t_ramp

    def segments(self, t_end):
        a, tr, th, t0 = self.amplitude, self.t_ramp, self.t_hold, self.t0
        r = a / tr
        t1, t2, t3 = t0 + tr, t0 + tr + th, t0 + 2 * tr + th
        segs = [Segment(0.0, t0)] if t0 > 0 else []
        segs += [Segment(t0, t1, c0=-r * t0, c1=r), Segment(t1, t2, c0=a),
                 Segment(t2, t3, c0=a + r * t2, c1=-r), Segment(t3, math.inf)]
        return segs


@dataclass(frozen=True)
class Sine(_Signal):
    """``offset`` + ``amplitude``·sin(2π·``frequency``·t) [m]."""
    amplitude: float
    frequency: float
    offset: float = 0.0
    kind = "sine"

    def __post_init__(self):
        _finite("amplitude", self.amplitude, -0.1, 0.1, "m")
        _finite("frequency", self.frequency, 0.0, 1e5, "Hz")
        _finite("offset", self.offset, -0.1, 0.1, "m")

    def initial_value(self):
        return self.offset

    def peak(self, t_end=None):
        if self.offset == 0:
            return "amplitude", abs(self.amplitude)
        return "offset + amplitude", abs(self.offset) + abs(self.amplitude)

    def segments(self, t_end):
        return [Segment(0.0, math.inf, c0=self.offset, amp=self.amplitude, freq=self.frequency)]


@dataclass(frozen=True)
class Table(_Signal):
    """Piecewise-linear x_set through (times [s], values [m]); held after the last point."""
    times: tuple
    values: tuple
    kind = "table"

    def __init__(self, times: Sequence[float], values: Sequence[float]):
        t = np.asarray(times, dtype=float)
        v = np.asarray(values, dtype=float)
        if t.ndim != 1 or t.shape != v.shape or t.size < 1:
            raise ValueError("table: times and values must be 1-D of equal, non-zero length")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("table: times and values must be finite")
        if np.any(np.diff(t) <= 0) or t[0] < 0:
            raise ValueError("table: times must start at >= 0 and increase strictly")
        if np.any(np.abs(v) > 0.1):
            raise ValueError("table: values (x_set) must lie within [-0.1, 0.1] m")
        object.__setattr__(self, "times", tuple(t))
        object.__setattr__(self, "values", tuple(v))

    def initial_value(self):
        return self.values[0]

    def peak(self, t_end=None):
        return "value", float(np.max(np.abs(self.values)))

    def segments(self, t_end):
        t, v = self.times, self.values
        segs = [Segment(0.0, t[0], c0=v[0])] if t[0] > 0 else []
        for k in range(len(t) - 1):
            r = (v[k + 1] - v[k]) / (t[k + 1] - t[k])
            segs.append(Segment(t[k], t[k + 1], c0=v[k] - r * t[k], c1=r))
        segs.append(Segment(t[-1], math.inf, c0=v[-1]))
        return segs


class FunctionSignal(Table):
    """A user function x_set = f(t) [m], sampled every ``dt`` [s] into a table."""
    kind = "function"

    def __init__(self, func: Callable[[float], float], t_end: float, dt: float = 1e-4):
        ts = np.arange(0.0, t_end + dt / 2, dt)
        vals = np.array([float(func(tt)) for tt in ts])
        super().__init__(ts, vals)


def as_signal(obj) -> _Signal:
    if isinstance(obj, _Signal):
        return obj
    if callable(obj):
        raise ValueError("pass a user function as FunctionSignal(func, t_end)")
    if isinstance(obj, (int, float)):
        return Step(float(obj))
    raise ValueError(f"set point {obj!r} is not a signal")
