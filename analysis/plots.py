"""Figures: the SCAS dashboard of Figs. 56/59/62 and helpers (files written atomically).

Drawn with ``matplotlib.figure.Figure`` on the Agg canvas (no pyplot, no GUI backend), imported when a
figure is made, so importing this module costs nothing.  Long traces are decimated for display by
:func:`envelope_decimate` (the minimum and maximum of every bin are kept, so peaks, overshoots and the
ringing's envelope are drawn exactly; a 10 001-point run needs no more than ≈ 2 000 points per line at
the dashboard's ≈ 500 px panel width), and the margins are fixed instead of ``tight_layout`` (which
draws the figure once more to measure it).
"""
from __future__ import annotations

import numpy as np

from .io import atomic_savefig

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


def dashboard(res, path, title=""):
    """Multi-panel dashboard: position, voltages, current, jet pipe, pressures, flows, forces."""
    t = res.t * 1e3
    fig = _figure((12, 11))
    ax = fig.subplots(4, 2, sharex=True)
    a = ax.ravel()

    def line(axx, y, *fmt, **kw):
        axx.plot(*envelope_decimate(t, y), *fmt, **kw)

    line(a[0], res["x_set"] * 1e3, "k--", label="x_set")
    line(a[0], res["x"] * 1e3, label="x")
    a[0].set_ylabel("rod position [mm]")
    line(a[1], res["v_set"], "k--", label="V_set")
    line(a[1], res["v_fb"], label="V_f/b")
    line(a[1], res["v_err"], "r", label="error")
    line(a[1], res["v_com"], label="V_com")
    a[1].set_ylabel("voltage [V]")
    line(a[2], res["i_sv"] * 1e3)
    a[2].set_ylabel("coil current [mA]")
    line(a[3], res["x_jp"] * 1e3)
    a[3].set_ylabel("jet-pipe x_jp [mm]")
    line(a[4], res["p1"] / 1e6, label="P1")
    line(a[4], res["p2"] / 1e6, label="P2")
    line(a[4], res["p_jp"] / 1e6, label="P_jp")
    a[4].set_ylabel("pressure [MPa]")
    line(a[5], res["q_supply"] * 6e4, label="inlet (total)")
    line(a[5], res["q1"] * 6e4, label="Q1")
    line(a[5], res["q2"] * 6e4, label="Q2")
    a[5].set_ylabel("flow [l/min]")
    line(a[6], res["f_friction"], label="friction")
    line(a[6], res["f_spring"], label="springs")
    line(a[6], res["f_endstop"], label="end stop")
    a[6].set_ylabel("force [N]")
    line(a[7], res["v"] * 1e3)
    a[7].set_ylabel("rod velocity [mm/s]")
    for axx in a:
        axx.grid(True, alpha=0.3)
        if axx.get_legend_handles_labels()[0]:
            axx.legend(fontsize=8, loc="best")
    a[6].set_xlabel("time [ms]")
    a[7].set_xlabel("time [ms]")
    fig.suptitle(title or "SCAS dashboard")
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.05, top=0.95, wspace=0.22, hspace=0.12)
    atomic_savefig(fig, path, dpi=90)
    return path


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
