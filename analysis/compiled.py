"""Compiled CasADi functions with an on-disk cache (a speed layer under ``simulate``).

The DAE functions that IDAS evaluates inside its integration (the residual and its Jacobian) run
≈ 2–3× faster compiled to machine code than in CasADi's SX virtual machine.  CasADi compiles them
itself (``jit`` with the system C compiler through its ``shell`` back end); the compiled integrator
is saved with its binary embedded (``jit_serialize="embed"``), so a later process reloads it in
≈ 10 ms without calling the compiler at all.

Cache
-----
One file per integrator, ``<cache dir>/<key>.casadi``, where ``key`` is a SHA-256 of everything that
changes the compiled code or its behaviour: the serialised DAE (so any change of the model's equations
or structural options gives a new key), the integrator options (tolerances, output grid), the CasADi
version and the compiler with its flags.  Files are written atomically (temporary name + rename), so
two processes filling the cache at once cannot leave a half-written file; a file that fails to load
is rebuilt.

Environment
-----------
``EHSA_COMPILE``
    ``0`` (or ``off``/``false``/``no``): never compile; every function runs interpreted (the SX
    virtual machine) and the cache is neither read nor written.  Default: compile when a C compiler
    is found.
``EHSA_CACHE_DIR``
    Cache directory; default ``$XDG_CACHE_HOME/ehsa/compiled`` (``~/.cache/ehsa/compiled``).
``CC``
    The C compiler (default: the first of ``cc``, ``gcc``, ``clang`` on ``PATH``).

Without a compiler (or with ``EHSA_COMPILE=0``) everything falls back to the interpreted path, which
gives the same results (a test checks both paths agree).
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["compile_enabled", "compiler", "cache_dir", "cached_function", "COMPILE_FLAGS"]

COMPILE_FLAGS = ("-O2",)
_OFF = {"0", "off", "false", "no"}
_STATS = {"loaded": 0, "compiled": 0, "interpreted": 0, "load_failed": 0, "compile_failed": 0}


def compiler() -> str | None:
    """Path of the C compiler used for JIT compilation, or None when there is none."""
    cc = os.environ.get("CC")
    candidates = ([cc] if cc else []) + ["cc", "gcc", "clang"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    return None


def compile_enabled() -> bool:
    """True unless ``EHSA_COMPILE=0`` (the cache can then be read even without a compiler)."""
    return os.environ.get("EHSA_COMPILE", "1").strip().lower() not in _OFF


def cache_dir() -> Path:
    """Directory of the compiled-function cache (``EHSA_CACHE_DIR`` or the XDG cache)."""
    env = os.environ.get("EHSA_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ehsa" / "compiled"


def _jit_options(cc: str) -> dict:
    return {"jit": True, "compiler": "shell", "jit_serialize": "embed", "jit_cleanup": True,
            "jit_options": {"compiler": cc, "flags": list(COMPILE_FLAGS), "verbose": False}}


@contextlib.contextmanager
def _scratch_dir():
    """Run the block with a scratch directory as the current directory.

    CasADi's shell compiler writes its object and shared library, and a reloaded function its scratch
    source, into the *current* directory, and removes them itself when the function is freed; this keeps
    them out of the user's working directory.  The directory (``<tmp>/ehsa-jit-<uid>``) is shared by all
    processes (CasADi's file names are unique) and left in place.  (``os.chdir`` is process-wide: do not
    build compiled functions from several threads at once.)
    """
    old = os.getcwd()
    uid = os.getuid() if hasattr(os, "getuid") else 0
    tmp = Path(tempfile.gettempdir()) / f"ehsa-jit-{uid}"
    tmp.mkdir(mode=0o700, exist_ok=True)
    os.chdir(tmp)
    try:
        yield tmp
    finally:
        os.chdir(old)


def cache_key(parts: dict) -> str:
    """SHA-256 (hex, 32 characters) of ``parts`` plus the CasADi version and the compiler flags."""
    payload = {"parts": parts, "casadi": ca.__version__, "flags": list(COMPILE_FLAGS)}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=repr).encode()).hexdigest()[:32]


def stats() -> dict:
    """Counts of this process: functions loaded from the cache, compiled, run interpreted, failures."""
    return dict(_STATS)


def _store(f, path: Path) -> None:
    """Save ``f`` to ``path`` atomically (temporary name + rename); a read-only cache is skipped."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.parent / f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp"
        try:
            f.save(str(tmp))
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
    except OSError:
        pass            # the function still works, it is only not kept


def cached_function(parts: dict, build, name: str = "f"):
    """A compiled CasADi Function from the on-disk cache, compiled and stored on a miss.

    Parameters
    ----------
    parts : dict
        Everything that identifies the function (JSON-serialisable; e.g. the hash of the serialised DAE,
        the integrator options); the CasADi version and compiler flags are added to the key.
    build : callable
        ``build(extra_options: dict) -> casadi.Function``; called with the JIT options to compile, or with
        ``{}`` for the interpreted function.
    name : str
        Prefix of the cache file name (readability only).

    Returns
    -------
    (casadi.Function, str)
        The function and how it was obtained: ``"loaded"`` (from the cache), ``"compiled"`` (compiled now
        and stored), ``"interpreted"`` (compilation disabled or impossible).
    """
    if not compile_enabled():
        _STATS["interpreted"] += 1
        return build({}), "interpreted"
    path = (cache_dir() / f"{name}-{cache_key(parts)}.casadi").absolute()
    if path.exists():
        try:
            with _scratch_dir():
                f = ca.Function.load(str(path))
            _STATS["loaded"] += 1
            return f, "loaded"
        except Exception:  # noqa: BLE001 - a stale or damaged file: rebuild it
            _STATS["load_failed"] += 1
    cc = compiler()
    if cc is None:
        _STATS["interpreted"] += 1
        return build({}), "interpreted"
    try:
        with _scratch_dir():
            f = build(_jit_options(cc))
            _store(f, path)            # inside: the embedded binary is read from the scratch directory
    except Exception:  # noqa: BLE001 - the compiler failed (missing headers, …): run interpreted
        _STATS["compile_failed"] += 1
        _STATS["interpreted"] += 1
        return build({}), "interpreted"
    _STATS["compiled"] += 1
    return f, "compiled"
