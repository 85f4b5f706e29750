"""Figures: the SCAS dashboard of Figs. 56/59/62 and helpers (files written atomically).

Drawn with ``matplotlib.figure.Figure`` on the Agg canvas (no pyplot, no GUI backend), imported when a
figure is made, so importing this module costs nothing.  Long traces are decimated for display by
:func:`envelope_decimate` (the minimum and maximum of every bin are kept, so peaks, overshoots and the
ringing's envelope are drawn exactly; a 10 001-point run needs no more than ≈ 2 000 points per line at
the dashboard's ≈ 500 px panel width), and the margins are fixed instead of ``tight_layout`` (which
draws the figure once more to measure it).

The dashboard is split for ``ehsa simulate``, which draws it in a second process while the first one
simulates and writes the CSV: :func:`dashboard_traces` (the display-decimated lines, small plain arrays)
→ :func:`dashboard_png` (the figure as PNG bytes), and :func:`serve_dashboard`, the loop of that second
process.  This module and :mod:`analysis.io` import only numpy and the standard library, so that process
loads the two (as a stand-in package, see ``ehsa/cli/simulate.py``) without the ``analysis`` package's
CasADi.
"""
from __future__ import annotations

import numpy as np

from .io import atomic_savefig, atomic_write_bytes, figure_png

#: Bins per line for display: each bin contributes its minimum and maximum (≤ 2·DISPLAY_BINS points).
DISPLAY_BINS = 1000


def envelope_decimate(t, y, bins=DISPLAY_BINS):
    """Thin a trace for display, keeping its min/max envelope.

    Parameters
    ----------
    t, y : array_like
        Sample times and values (same length, t increasing).
    bins : int
        Number of bins; each keeps its minimum and maximum sample, in time order.

    Returns
    -------
    (t_d, y_d) : tuple of ndarray
        The retained samples (the first and last sample always kept); the input itself when it has no
        more than 2·bins samples.  Every extremum of y over a bin is a sample of the result, so the
        drawn line reaches the same peaks as the full trace.
    """
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    n = y.size
    if bins < 1:
        raise ValueError(f"bins = {bins} is outside the valid range [1, ∞)")
    if n <= 2 * bins:
        return t, y
    edges = np.linspace(0, n, bins + 1).astype(int)
    k = int(np.max(np.diff(edges)))
    # pad each bin to k samples with its own first sample, then arg-min/max per row
    idx = edges[:-1, None] + np.arange(k)[None, :]
    idx = np.where(idx < edges[1:, None], idx, edges[:-1, None])
    rows = y[idx]
    i_min = idx[np.arange(bins), np.argmin(rows, axis=1)]
    i_max = idx[np.arange(bins), np.argmax(rows, axis=1)]
    keep = np.unique(np.concatenate([i_min, i_max, [0, n - 1]]))
    return t[keep], y[keep]


def _figure(figsize):
    import matplotlib
    matplotlib.use("Agg")          # as before: callers' pyplot figures (analysis.validation) stay headless
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


#: The dashboard's eight panels (row-major in a 4 × 2 grid): y label and lines
#: (signal name, display scale from SI, matplotlib format or "", legend label or None).
DASHBOARD_PANELS = (
    ("rod position [mm]", (("x_set", 1e3, "k--", "x_set"), ("x", 1e3, "", "x"))),
    ("voltage [V]", (("v_set", 1.0, "k--", "V_set"), ("v_fb", 1.0, "", "V_f/b"), ("v_err", 1.0, "r", "error"),
                     ("v_com", 1.0, "", "V_com"))),
    ("coil current [mA]", (("i_sv", 1e3, "", None),)),
    ("jet-pipe x_jp [mm]", (("x_jp", 1e3, "", None),)),
    ("pressure [MPa]", (("p1", 1e-6, "", "P1"), ("p2", 1e-6, "", "P2"), ("p_jp", 1e-6, "", "P_jp"))),
    ("flow [l/min]", (("q_supply", 6e4, "", "inlet (total)"), ("q1", 6e4, "", "Q1"), ("q2", 6e4, "", "Q2"))),
    ("force [N]", (("f_friction", 1.0, "", "friction"), ("f_spring", 1.0, "", "springs"),
                   ("f_endstop", 1.0, "", "end stop"))),
    ("rod velocity [mm/s]", (("v", 1e3, "", None),)),
)
DASHBOARD_SIGNALS = tuple(name for _, lines in DASHBOARD_PANELS for name, *_ in lines)
DASHBOARD_SIZE_IN = (12, 11)
DASHBOARD_DPI = 90
#: Major ticks per axis at most (matplotlib's default allows ≈ 9 on these panels; each tick is a set
#: of artists, the largest single cost of drawing the figure).
DASHBOARD_YBINS = 5


def dashboard_traces(res) -> list:
    """The dashboard's lines, display-decimated, in display units (time in ms).

    Parameters
    ----------
    res : SimulationResult or Mapping
        A run: ``res.t`` (or ``res["t"]``) and every name of :data:`DASHBOARD_SIGNALS` (SI).

    Returns
    -------
    list
        One list per panel of :data:`DASHBOARD_PANELS`, one ``(t_ms, y)`` pair of float arrays per
        line (min/max envelope of :func:`envelope_decimate`): plain arrays, cheap to hand to another
        process.
    """
    t = (res.t if hasattr(res, "t") else np.asarray(res["t"])) * 1e3
    return [[envelope_decimate(t, np.asarray(res[name]) * scale) for name, scale, _, _ in lines]
            for _, lines in DASHBOARD_PANELS]


class _DashboardFigure:
    """The dashboard's figure, axes and fixed text, built before its data exist (then :meth:`png`).

    The panels share the time axis without ``sharex``: the upper six carry no x ticks (each tick is a
    set of artists, the largest single cost of drawing this figure) and get their vertical grid lines
    at the bottom panels' tick times as one line collection each, the same lines as ``grid`` draws.
    """

    def __init__(self):
        from matplotlib.ticker import MaxNLocator
        fig = self.fig = _figure(DASHBOARD_SIZE_IN)
        self.axes = fig.subplots(4, 2).ravel()
        for axx, (ylabel, _) in zip(self.axes, DASHBOARD_PANELS):
            axx.set_ylabel(ylabel)
            axx.grid(True, alpha=0.3)
            axx.yaxis.set_major_locator(MaxNLocator(nbins=DASHBOARD_YBINS))
        self.axes[6].set_xlabel("time [ms]")
        self.axes[7].set_xlabel("time [ms]")
        fig.subplots_adjust(left=0.07, right=0.985, bottom=0.05, top=0.95, wspace=0.22, hspace=0.12)

    def make_ticks(self, y_ticks=DASHBOARD_YBINS, x_ticks=6):
        """Create tick artists the drawing will use anyway (it creates them on demand and reuses these).

        Called by :func:`serve_dashboard` while it waits for the traces; the PNG is the same with or
        without it (a test).  A panel's y axis (≤ 5 bins) usually needs 6–7 tick artists and the time
        axis 7–8, so these are rarely made in vain (≈ 1 ms each).
        """
        for axx in self.axes:
            axx.yaxis.get_major_ticks(y_ticks)
        for axx in self.axes[-2:]:
            axx.xaxis.get_major_ticks(x_ticks)

    def _time_grid(self):
        import matplotlib as mpl
        from matplotlib.collections import LineCollection
        from matplotlib.ticker import NullLocator
        bottom = self.axes[-1]
        lo, hi = bottom.get_xlim()
        for axx in self.axes[:-1]:
            lo, hi = min(lo, axx.get_xlim()[0]), max(hi, axx.get_xlim()[1])
        for axx in self.axes:
            axx.set_xlim(lo, hi)
        ticks = [x for x in bottom.xaxis.get_major_locator()() if lo <= x <= hi]
        rc = mpl.rcParams
        for axx in self.axes[:-2]:
            axx.xaxis.set_major_locator(NullLocator())
            axx.add_collection(LineCollection([[(x, 0.0), (x, 1.0)] for x in ticks], transform=axx.get_xaxis_transform(),
                                              colors=rc["grid.color"], linewidths=rc["grid.linewidth"],
                                              linestyles=rc["grid.linestyle"], alpha=0.3, zorder=1.5),
                               autolim=False)

    def png(self, traces, title="", dpi=DASHBOARD_DPI) -> bytes:
        """Draw ``traces`` (of :func:`dashboard_traces`) and return the PNG; the figure is used once."""
        if len(traces) != len(DASHBOARD_PANELS):
            raise ValueError(f"traces has {len(traces)} panels; the dashboard has {len(DASHBOARD_PANELS)}")
        for axx, (_, lines), panel in zip(self.axes, DASHBOARD_PANELS, traces):
            for (name, _, fmt, label), (t, y) in zip(lines, panel):
                axx.plot(t, y, *([fmt] if fmt else []), label=label)
            if any(label for *_, label in lines):
                axx.legend(fontsize=8, loc="best")
        self._time_grid()
        self.fig.suptitle(title or "SCAS dashboard")
        return figure_png(self.fig, dpi=dpi)


def dashboard_png(traces, title="", dpi=DASHBOARD_DPI) -> bytes:
    """The dashboard of :func:`dashboard_traces`'s ``traces`` as PNG bytes (nothing written)."""
    return _DashboardFigure().png(traces, title, dpi)


def dashboard(res, path, title=""):
    """Multi-panel dashboard: position, voltages, current, jet pipe, pressures, flows, forces.

    Eight panels (:data:`DASHBOARD_PANELS`) against time in ms, written atomically to ``path`` (PNG).
    """
    atomic_write_bytes(path, dashboard_png(dashboard_traces(res), title))
    return path


def serve_dashboard(stdin, stdout):
    """The loop of the dashboard process of ``ehsa simulate``: import, wait, draw, answer.

    Imports matplotlib and builds the empty figure and its ticks at once (while the caller simulates),
    then reads one pickled request ``{"traces": ..., "title": ...}`` from ``stdin`` and writes one
    pickled answer, ``("ok", png_bytes)`` or ``("error", message)``, to ``stdout``.  An empty
    ``stdin`` (the caller gave up) ends it quietly.

    Parameters
    ----------
    stdin, stdout : binary file objects
        The pipes to the calling process.

    Returns
    -------
    int
        The process exit status: 0 (answered or nothing asked), 1 (the request could not be drawn).
    """
    import pickle
    try:
        fig = _DashboardFigure()
        fig.make_ticks()            # while the caller is still simulating (most runs)
        data = stdin.read()
        if not data:
            return 0
        req = pickle.loads(data)
        answer = ("ok", fig.png(req["traces"], req.get("title", ""), req.get("dpi", DASHBOARD_DPI)))
    except Exception as exc:       # noqa: BLE001 - reported to the caller as one line
        answer = ("error", f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    stdout.write(pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))
    stdout.flush()
    return 0 if answer[0] == "ok" else 1


def position_plot(res, path, title="", xlim_ms=None):
    """x and x_set against time (Figs. 54/57/60)."""
    fig = _figure((8, 4))
    ax = fig.subplots()
    t = res.t * 1e3
    sel = slice(None)
    if xlim_ms:           # decimate the shown window only (a zoom keeps its full detail)
        k = np.nonzero((t >= min(xlim_ms)) & (t <= max(xlim_ms)))[0]
        if k.size:
            sel = slice(max(k[0] - 1, 0), k[-1] + 2)
    ax.plot(*envelope_decimate(t[sel], res["x_set"][sel] * 1e3), "k--", label="x_set")
    ax.plot(*envelope_decimate(t[sel], res["x"][sel] * 1e3), label="x")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("position [mm]")
    if xlim_ms:
        ax.set_xlim(*xlim_ms)
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=90)
    return path
