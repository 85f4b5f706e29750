"""Atomic file output: every file is written to a temporary name and renamed."""
from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

import numpy as np


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _umask()        # read once, at import (os.umask can only be read by setting it)


def _write_temp(path, write):
    """Write through ``write(fh)`` into a new temporary file beside ``path`` (fsynced, ``path``'s mode).

    Returns the temporary file's path; on any exception (or Ctrl-C) the temporary file is removed and
    the exception propagates.  The new file gets the old file's permissions, or the usual
    ``0o666 & ~umask`` (``mkstemp`` alone would make it owner-only).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = path.stat().st_mode & 0o7777
    except OSError:
        mode = 0o666 & ~_UMASK
    tmp = None
    try:
        # the temporary name is known before the file exists, so a Ctrl-C at any point
        # (even inside the open call) is followed by its removal
        while True:
            tmp = path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp"
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o600)
                break
            except FileExistsError:
                tmp = None
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
            try:
                os.fchmod(fh.fileno(), mode)
            except (AttributeError, OSError):
                pass
    except BaseException:
        _remove_temp(tmp)
        raise
    return tmp


def _remove_temp(tmp) -> None:
    """Remove a temporary file of an interrupted write (None or already gone: nothing to do)."""
    if tmp is not None:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass


def _fsync_dir(directory):
    try:                                   # make a rename durable (best effort)
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def _atomic(path, write):
    """Write through ``write(fh)`` into a temporary file beside ``path``, then rename it over ``path``.

    An interruption (Ctrl-C, an exception, a full disk) before the rename
    leaves the old file untouched and removes the temporary file; after it,
    the new file is complete.  (A hard kill can leave a ``.NAME.*.tmp`` file
    behind, never a partial ``NAME``.)  The new file gets the old file's
    permissions, or the usual ``0o666 & ~umask``.
    """
    path = Path(path)
    tmp = _write_temp(path, write)
    try:
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_bytes(path, data: bytes):
    return _atomic(path, lambda fh: fh.write(data))


def atomic_write_text(path, text: str):
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj):
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def atomic_savefig(fig, path, **kw):
    """Save a matplotlib figure atomically (PNG unless the suffix says otherwise)."""
    import io
    buf = io.BytesIO()
    fmt = Path(path).suffix.lstrip(".") or "png"
    fig.savefig(buf, format=fmt, **kw)
    return atomic_write_bytes(path, buf.getvalue())


def figure_png(fig, **kw) -> bytes:
    """A matplotlib figure as PNG bytes in memory (to embed in HTML, or to write with atomic_write_bytes)."""
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png", **kw)
    return buf.getvalue()


def atomic_write_files(contents):
    """Write several files together: every one whole under a temporary name first, then all renamed.

    Parameters
    ----------
    contents : Mapping
        ``{path: bytes}``.

    Returns
    -------
    list of Path

    Notes
    -----
    If any of them cannot be written (an exception, a Ctrl-C, a full disk), none of the files is
    replaced and every temporary file is removed.  The renames follow one another: an interruption
    between two of them leaves each file whole, old or new.  Each file is fsynced before the renames and
    gets the permissions of the file it replaces (as :func:`atomic_write_bytes`).
    """
    items = [(Path(p), data) for p, data in contents.items()]
    tmps = []
    done = 0
    try:
        for path, data in items:
            tmps.append(None)
            tmps[-1] = _write_temp(path, lambda fh, data=data: fh.write(data))
        for (path, _), tmp in zip(items, tmps):
            os.replace(tmp, path)
            done += 1
    except BaseException:
        for tmp in tmps[done:]:
            _remove_temp(tmp)
        raise
    for d in {path.parent for path, _ in items}:
        _fsync_dir(d)
    return [path for path, _ in items]


# ------------------------------------------------------------------------------------------------
# CSV text of floats, the same characters as "%.9g" (numpy.savetxt(fmt="%.9g")), vectorised
# ------------------------------------------------------------------------------------------------
# Each value becomes a 36-byte slot of nine 32-bit words that holds every character it could need,
#   byte  2 '-' | 3 '0' | 4–12 digits d0…d8 (integer part, or the leading digit) | 13 '.' | 14–16 '000' |
#         20–28 d0…d8 again (the fraction's digits) | 29 'e' | 30 sign | 31–33 exponent digits | 34 ',' or '\n'
# and a mask chosen by the value's form (fixed or exponent notation, decimal exponent, significant
# digits, sign) keeps the characters of its "%.9g" text; the kept bytes in order are the CSV.  The nine
# significant digits are round(|v|·10^(8−e)) with e = ⌊log10|v|⌋: the product carries a relative error
# ≤ 2.3e-16 (≤ 2.3e-7 on a 9-digit integer), so wherever its fraction is further than _CSV_TIE from ½
# it rounds as the exact binary value does; values nearer a tie, nan, ±inf and tiny ones (< 1e-290,
# where 10^(8−e) leaves the normal range) are formatted by Python itself; ±0 is "0" / "-0".

def _words(strings):
    return np.frombuffer(b"".join(strings), dtype=np.uint8).reshape(len(strings), 4).copy().view(np.uint32).ravel()


def _trailing_zeros(width):
    return np.array([width] + [len(f"{i:0{width}d}") - len(f"{i:0{width}d}".rstrip("0"))
                               for i in range(1, 10 ** width)], np.int64)


def _csv_masks():
    rows = []
    for neg in (0, 1):
        # form 0–116: fixed, (e + 4)·9 + nd − 1; 117–134: exponent notation, 117 + (nd − 1)·2 + (|e| ≥ 100)
        for form in range(135):
            k = np.zeros(36, bool)
            k[2], k[34] = bool(neg), True
            if form < 117:
                e, nd = form // 9 - 4, form % 9 + 1
                if e >= 0:                  # d0…de [. d(e+1)…d(nd−1)]
                    k[4:5 + e] = True
                    if nd > e + 1:
                        k[13] = True
                        k[21 + e:20 + nd] = True
                else:                       # 0.[000]d0…d(nd−1)
                    k[3] = k[13] = True
                    k[14:13 - e] = True
                    k[20:20 + nd] = True
            else:                           # d0[.d1…d(nd−1)]e±[d]dd
                nd, hundreds = (form - 117) // 2 + 1, (form - 117) % 2
                k[4] = True
                if nd > 1:
                    k[13] = True
                    k[21:20 + nd] = True
                k[29] = k[30] = k[32] = k[33] = True
                k[31] = bool(hundreds)
            rows.append(k)
    return np.array(rows)


_CSV_TIE = 1e-5
_CSV_TABLES = None


def _csv_tables():
    global _CSV_TABLES
    if _CSV_TABLES is None:
        _CSV_TABLES = {
            "p10": np.array([float(f"1e{k}") for k in range(-310, 311)]),      # correctly rounded powers
            "d4": _words([f"{i:04d}".encode() for i in range(10000)]),
            "tz4": _trailing_zeros(4),
            "w3": _words([f"{d}.00".encode() for d in range(10)]),
            "w7": _words([f"{d}e{s}{h}".encode() for d in range(10) for s in "+-" for h in range(4)]),
            "w8": _words([f"{x:02d}{c}_".encode() for x in range(100) for c in ",\n"]),
            "w0": _words([b"__-0"])[0], "w4": _words([b"0___"])[0], "masks": _csv_masks()}
    return _CSV_TABLES


def _g9_block(v, newline, T):
    a = np.abs(v)
    zero = a == 0
    normal = np.isfinite(a) & (a >= 1e-290)
    aa = np.where(normal, a, 1.0)
    e = np.floor(np.log10(aa)).astype(np.int64)
    m = aa * T["p10"][318 - e]
    e += (m >= 1e9).astype(np.int64) - (m < 1e8).astype(np.int64)     # log10 is off by one near 10^k
    m = aa * T["p10"][318 - e]
    whole = np.floor(m)
    frac = m - whole
    python = (normal & (np.abs(frac - 0.5) < _CSV_TIE)) | ~(normal | zero)
    r = (whole + (frac >= 0.5)).astype(np.int64)
    carry = r >= 1_000_000_000                                        # 9.999999996 → 10.0000000
    r[carry] = 100_000_000
    e[carry] += 1
    r[~normal] = 0
    e[~normal] = 0
    hi = r // 100_000                                                 # d0…d3
    lo = r - hi * 100_000
    mid = lo // 10                                                    # d4…d7
    d8 = lo - mid * 10
    nz = np.where(d8 != 0, 0, np.where(mid != 0, 1 + T["tz4"][mid], 5 + T["tz4"][hi]))
    nd = np.clip(9 - nz, 1, 9)
    ae = np.abs(e)
    fixed = (e >= -4) & (e <= 8)                                      # "%g": exponent notation unless −4 ≤ e < 9
    form = np.where(fixed, (e + 4) * 9 + nd - 1, 117 + (nd - 1) * 2 + (ae >= 100)) + 135 * np.signbit(v)
    buf = np.empty((v.size, 9), np.uint32)
    buf[:, 0] = T["w0"]
    buf[:, 1] = buf[:, 5] = T["d4"][hi]
    buf[:, 2] = buf[:, 6] = T["d4"][mid]
    buf[:, 3] = T["w3"][d8]
    buf[:, 4] = T["w4"]
    buf[:, 7] = T["w7"][d8 * 8 + (e < 0) * 4 + np.minimum(ae // 100, 3)]
    buf[:, 8] = T["w8"][(ae % 100) * 2 + newline]
    keep = T["masks"][form]
    idx = np.flatnonzero(python)
    if idx.size:
        b8 = buf.view(np.uint8)
        keep[idx, :34] = False
        for i in idx.tolist():
            s = ("%.9g" % v[i]).encode()
            b8[i, :len(s)] = np.frombuffer(s, np.uint8)
            keep[i, :len(s)] = True
    return np.compress(keep.ravel(), buf.view(np.uint8).ravel()).tobytes()


def csv_rows_g9(cols, block_rows=256) -> bytes:
    """Rows of a 2-D float array as CSV text: each value as ``"%.9g"``, ``,`` between, ``\\n`` after each row.

    Parameters
    ----------
    cols : array_like, shape (n_rows, n_cols)
        The values (converted to float64).
    block_rows : int
        Rows formatted per vectorised pass (bounds the memory: ≈ 80 bytes per value).

    Returns
    -------
    bytes
        ASCII, the same characters as ``"\\n".join(",".join("%.9g" % x for x in row) for row in cols) + "\\n"``
        (and as ``numpy.savetxt(fmt="%.9g", delimiter=",")``), ≈ 2× faster than that Python loop
        (48 columns × 10 001 rows: 0.07 s against 0.14–0.16 s CPU).
    """
    cols = np.asarray(cols, dtype=float)
    if cols.ndim != 2:
        raise ValueError(f"cols has {cols.ndim} dimensions; the valid value is 2 (rows × columns)")
    n_rows, n_cols = cols.shape
    if n_rows == 0 or n_cols == 0:
        return b""
    cols = np.ascontiguousarray(cols)
    T = _csv_tables()
    newline = np.tile(np.arange(n_cols) == n_cols - 1, max(1, min(block_rows, n_rows))).astype(np.int64)
    parts = []
    for r0 in range(0, n_rows, block_rows):
        blk = cols[r0:r0 + block_rows].ravel()
        parts.append(_g9_block(blk, newline[:blk.size], T))
    return b"".join(parts)


def csv_g9(names, columns) -> bytes:
    """A CSV file's bytes: the header ``names`` and the equal-length ``columns`` as ``"%.9g"`` rows."""
    names = list(names)
    if len(names) != len(columns):
        raise ValueError(f"names has {len(names)} entries and columns {len(columns)}; they must match")
    return (",".join(names) + "\n").encode() + csv_rows_g9(np.column_stack(columns))
