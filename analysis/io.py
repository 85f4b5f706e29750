"""Atomic file output: every file is written to a temporary name and renamed."""
from __future__ import annotations

import json
import os
import secrets
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _umask()        # read once, at import (os.umask can only be read by setting it)


def _atomic(path, write):
    """Write through ``write(fh)`` into a temporary file beside ``path``, then rename it over ``path``.

    An interruption (Ctrl-C, an exception, a full disk) before the rename
    leaves the old file untouched and removes the temporary file; after it,
    the new file is complete.  (A hard kill can leave a ``.NAME.*.tmp`` file
    behind, never a partial ``NAME``.)  The new file gets the old file's
    permissions, or the usual ``0o666 & ~umask`` (``mkstemp`` alone would make
    it owner-only).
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
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
        raise
    try:                                   # make the rename itself durable (best effort)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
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
