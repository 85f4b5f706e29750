"""Manufacturing tolerances of registry parameters, read from TOML, and reproducible sampling of units.

File format (SI units, as the registry)::

    [sampling]
    method = "sobol"                 # or "lhs" (Latin hypercube)

    [requirements]                   # optional: limits a Monte Carlo campaign checks besides the sizing ones
    null_bias_ma_max = 0.5           # |null bias| ≤ this [mA]

    [parameters.NSD]
    distribution = "uniform"         # "normal" | "uniform" | "truncnormal"
    low = 0.1524e-3                  # uniform / truncnormal limits (SI)
    high = 0.2032e-3
    per_pipe = true                  # each jet pipe draws its own value (only for ehsa_sym.parameters.PER_PIPE)
    source = "thesis §4.2 data file: NSD_min, NSD_max"

    [parameters.R_coil]
    distribution = "normal"
    sigma_rel = 0.033                # σ as a fraction of the mean, or ``sigma`` in SI
    # mean = 500.0                   # default: the registry value
    per_pipe = true
    source = "..."

Every entry needs a ``source`` (where the tolerance comes from, or why it was assumed).  A normal
distribution must keep mean ± 6σ inside the registry bounds (use ``truncnormal`` otherwise); limits must lie
inside the registry bounds.  Bad files raise one ``ValueError`` naming the file, the parameter, the value and
the valid range.

A unit's draws come from one scrambled Sobol (or Latin hypercube) point per unit in [0, 1)^d -- d = one
dimension per shared tolerance, two per per-pipe one -- mapped through each distribution's inverse CDF.
All points are drawn up front from the seed, so unit i is the same whatever evaluates it.
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ehsa_sym.parameters import PER_PIPE, PIPE_SUFFIX, REGISTRY, ParameterSet

__all__ = ["Tolerance", "ToleranceSet", "load_tolerances", "DEFAULT_FILE", "DISTRIBUTIONS", "METHODS"]

DEFAULT_FILE = Path(__file__).parent / "data" / "tolerances_default.toml"
DISTRIBUTIONS = ("normal", "uniform", "truncnormal")
METHODS = ("sobol", "lhs")
_KEYS = {"distribution", "sigma", "sigma_rel", "mean", "low", "high", "per_pipe", "source"}
_REQ_KEYS = {"null_bias_ma_max": (0.0, 1e3), "bandwidth_hz_min": (0.0, 2000.0), "phase_margin_deg_min": (0.0, 90.0),
             "gain_margin_db_min": (0.0, 60.0), "inlet_flow_lpm_max": (0.0, 100.0), "stall_force_n_min": (0.0, 1e5)}
_SIGMAS_INSIDE = 6.0


@dataclass(frozen=True)
class Tolerance:
    """The distribution of one registry parameter (SI).

    ``mean`` and ``sigma`` are those of the parent normal for ``truncnormal``; ``low``/``high`` the limits
    of ``uniform`` and ``truncnormal``.
    """
    name: str
    distribution: str
    mean: float
    sigma: float = 0.0
    low: float = -math.inf
    high: float = math.inf
    per_pipe: bool = False
    source: str = ""

    def _frozen(self):
        from scipy import stats
        if self.distribution == "normal":
            return stats.norm(self.mean, self.sigma)
        if self.distribution == "uniform":
            return stats.uniform(self.low, self.high - self.low)
        a, b = (self.low - self.mean) / self.sigma, (self.high - self.mean) / self.sigma
        return stats.truncnorm(a, b, loc=self.mean, scale=self.sigma)

    def ppf(self, u):
        """Inverse CDF: draws from uniform points ``u`` in (0, 1)."""
        if self.distribution == "uniform":
            return self.low + (self.high - self.low) * np.asarray(u, float)
        if self.sigma == 0.0:
            return np.full(np.shape(u), self.mean)
        return self._frozen().ppf(u)

    def moments(self) -> tuple[float, float]:
        """(mean, standard deviation) of the distribution."""
        if self.distribution == "uniform":
            return 0.5 * (self.low + self.high), (self.high - self.low) / math.sqrt(12.0)
        if self.distribution == "normal" or self.sigma == 0.0:
            return self.mean, self.sigma
        d = self._frozen()
        return float(d.mean()), float(d.std())

    def label(self) -> str:
        u = REGISTRY[self.name].unit
        if self.distribution == "normal":
            s = f"N({self.mean:.4g}, σ={self.sigma:.3g}) {u}"
        elif self.distribution == "uniform":
            s = f"U[{self.low:.4g}, {self.high:.4g}] {u}"
        else:
            s = f"N({self.mean:.4g}, σ={self.sigma:.3g}) on [{self.low:.4g}, {self.high:.4g}] {u}"
        return s + (" per pipe" if self.per_pipe else "")


@dataclass
class ToleranceSet:
    """Tolerances, the sampling method and extra requirement limits (from one TOML file)."""
    tolerances: list
    method: str = "sobol"
    requirements: dict = field(default_factory=dict)
    path: str = ""

    def columns(self) -> list[tuple[str, int]]:
        """The sampled dimensions: (parameter, pipe) with pipe 0 for a shared draw, 1 and 2 per pipe."""
        cols = []
        for t in self.tolerances:
            cols += [(t.name, 1), (t.name, 2)] if t.per_pipe else [(t.name, 0)]
        return cols

    def column_labels(self) -> list[str]:
        return [n if k == 0 else f"{n}[pipe {k}]" for n, k in self.columns()]

    def digest(self) -> str:
        d = {"method": self.method, "requirements": self.requirements,
             "tolerances": [t.__dict__ for t in self.tolerances]}
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=repr).encode()).hexdigest()[:16]

    def uniform_points(self, n: int, seed: int) -> np.ndarray:
        """n × d points in (0, 1): scrambled Sobol or Latin hypercube, from ``seed``."""
        from scipy.stats import qmc
        d = len(self.columns())
        if d == 0:
            return np.zeros((n, 0))
        if self.method == "sobol":
            eng = qmc.Sobol(d, scramble=True, seed=seed)
            with warnings.catch_warnings():          # n need not be a power of 2 (balance is then approximate)
                warnings.simplefilter("ignore", UserWarning)
                u = eng.random(n)
        else:
            u = qmc.LatinHypercube(d, seed=seed).random(n)
        # keep strictly inside (0, 1): a 0 maps to −∞ through a normal's inverse CDF
        return np.clip(u, 1e-12, 1 - 1e-12)

    def draws(self, u: np.ndarray) -> np.ndarray:
        """Parameter values (n × d, SI) of the points ``u``."""
        out = np.empty_like(u)
        j = 0
        for t in self.tolerances:
            for _ in range(2 if t.per_pipe else 1):
                out[:, j] = t.ppf(u[:, j])
                j += 1
        return out

    def units(self, draws: np.ndarray, base: ParameterSet | None = None) -> list[ParameterSet]:
        """One ParameterSet per row of ``draws``: shared draws set ``X``; per-pipe draws set pipe 1's ``X``
        and pipe 2's deviation ``X_dev2`` = draw₂ − draw₁."""
        base = ParameterSet() if base is None else base
        cols = self.columns()
        out = []
        for r, row in enumerate(draws):
            vals = {}
            for (name, pipe), v in zip(cols, row):
                if pipe == 0:
                    vals[name] = float(v)
                elif pipe == 1:
                    vals[name] = float(v)
                else:
                    vals[name + PIPE_SUFFIX] = float(v) - vals[name]
            try:
                out.append(base.with_values(**vals))
            except ValueError as exc:
                raise ValueError(f"unit {r} of the sample is invalid: {exc}") from None
        return out

    def sample(self, n: int, seed: int, base: ParameterSet | None = None):
        """(units, draws, u) of ``n`` units from ``seed``."""
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"samples = {n!r} must be a positive integer")
        u = self.uniform_points(int(n), int(seed))
        d = self.draws(u)
        return self.units(d, base), d, u


def _num(path, name, key, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ValueError(f"tolerance file '{path}': parameter '{name}': {key} = {v!r} is not a finite number")
    return float(v)


def _tolerance(path, name, d) -> Tolerance:
    if name not in REGISTRY:
        if name.endswith(PIPE_SUFFIX) and name[:-len(PIPE_SUFFIX)] in PER_PIPE:
            raise ValueError(f"tolerance file '{path}': parameter '{name}' is a pipe deviation; give "
                             f"'{name[:-len(PIPE_SUFFIX)]}' with per_pipe = true instead")
        raise ValueError(f"tolerance file '{path}': parameter '{name}' is unknown; see `ehsa params` for the valid names")
    if name.endswith(PIPE_SUFFIX):
        raise ValueError(f"tolerance file '{path}': parameter '{name}' is a pipe deviation; give "
                         f"'{name[:-len(PIPE_SUFFIX)]}' with per_pipe = true instead")
    if not isinstance(d, dict):
        raise ValueError(f"tolerance file '{path}': parameter '{name}' must be a table")
    extra = set(d) - _KEYS
    if extra:
        raise ValueError(f"tolerance file '{path}': parameter '{name}': unknown key '{sorted(extra)[0]}'; "
                         f"valid: {', '.join(sorted(_KEYS))}")
    p = REGISTRY[name]
    lo, hi = p.bounds
    rng = f"[{lo:g}, {hi:g}] {p.unit}"
    dist = d.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise ValueError(f"tolerance file '{path}': parameter '{name}': distribution = {dist!r} is unknown; "
                         f"valid: {', '.join(DISTRIBUTIONS)}")
    src = d.get("source", "")
    if not isinstance(src, str) or not src.strip():
        raise ValueError(f"tolerance file '{path}': parameter '{name}' needs a source (where the tolerance "
                         "comes from, or why it was assumed)")
    per_pipe = d.get("per_pipe", False)
    if not isinstance(per_pipe, bool):
        raise ValueError(f"tolerance file '{path}': parameter '{name}': per_pipe = {per_pipe!r} must be true or false")
    if per_pipe and name not in PER_PIPE:
        raise ValueError(f"tolerance file '{path}': parameter '{name}' is shared by both jet pipes (per_pipe = true "
                         f"is valid for {', '.join(PER_PIPE)})")
    mean = _num(path, name, "mean", d["mean"]) if "mean" in d else p.value
    if not lo <= mean <= hi:
        raise ValueError(f"tolerance file '{path}': parameter '{name}': mean = {mean:g} is outside the registry "
                         f"range {rng}")
    sigma = 0.0
    if dist in ("normal", "truncnormal"):
        if ("sigma" in d) == ("sigma_rel" in d):
            raise ValueError(f"tolerance file '{path}': parameter '{name}': give one of sigma, sigma_rel")
        if "sigma" in d:
            sigma = _num(path, name, "sigma", d["sigma"])
            if sigma < 0:
                raise ValueError(f"tolerance file '{path}': parameter '{name}': sigma = {sigma:g} is negative; "
                                 "valid range [0, ∞)")
        else:
            rel = _num(path, name, "sigma_rel", d["sigma_rel"])
            if rel < 0:
                raise ValueError(f"tolerance file '{path}': parameter '{name}': sigma_rel = {rel:g} is negative; "
                                 "valid range [0, ∞)")
            sigma = rel * abs(mean)
    elif "sigma" in d or "sigma_rel" in d:
        raise ValueError(f"tolerance file '{path}': parameter '{name}': a uniform distribution takes low and high, "
                         "not sigma")
    low, high = -math.inf, math.inf
    if dist in ("uniform", "truncnormal"):
        if "low" not in d or "high" not in d:
            raise ValueError(f"tolerance file '{path}': parameter '{name}': {dist} needs low and high")
        low, high = _num(path, name, "low", d["low"]), _num(path, name, "high", d["high"])
        for key, v in (("low", low), ("high", high)):
            if not lo <= v <= hi:
                raise ValueError(f"tolerance file '{path}': parameter '{name}': {key} = {v:g} is outside the "
                                 f"registry range {rng}")
        if not low < high:
            raise ValueError(f"tolerance file '{path}': parameter '{name}': low = {low:g} must be below "
                             f"high = {high:g}")
        if dist == "truncnormal" and not low <= mean <= high:
            raise ValueError(f"tolerance file '{path}': parameter '{name}': mean = {mean:g} is outside "
                             f"[low, high] = [{low:g}, {high:g}]")
    elif "low" in d or "high" in d:
        raise ValueError(f"tolerance file '{path}': parameter '{name}': a normal distribution takes no limits "
                         "(use truncnormal)")
    if dist == "normal" and not (lo <= mean - _SIGMAS_INSIDE * sigma and mean + _SIGMAS_INSIDE * sigma <= hi):
        raise ValueError(f"tolerance file '{path}': parameter '{name}': mean ± 6σ = [{mean - 6 * sigma:g}, "
                         f"{mean + 6 * sigma:g}] leaves the registry range {rng} (use truncnormal with limits)")
    return Tolerance(name, dist, mean, sigma, low, high, per_pipe, src.strip())


def load_tolerances(path=None) -> ToleranceSet:
    """Read and validate a tolerance file (the shipped thesis defaults when ``path`` is None)."""
    path = DEFAULT_FILE if path is None else Path(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"tolerance file '{path}' does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"tolerance file '{path}' is not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"tolerance file '{path}' cannot be read: {exc}") from None
    extra = set(data) - {"sampling", "requirements", "parameters"}
    if extra:
        raise ValueError(f"tolerance file '{path}': unknown table '{sorted(extra)[0]}'; valid: sampling, "
                         "requirements, parameters")
    method = data.get("sampling", {}).get("method", "sobol")
    if method not in METHODS:
        raise ValueError(f"tolerance file '{path}': sampling method = {method!r} is unknown; valid: {', '.join(METHODS)}")
    req = {}
    for k, v in data.get("requirements", {}).items():
        if k not in _REQ_KEYS:
            raise ValueError(f"tolerance file '{path}': requirement '{k}' is unknown; valid: {', '.join(_REQ_KEYS)}")
        val = _num(path, "requirements", k, v)
        lo, hi = _REQ_KEYS[k]
        if not lo <= val <= hi:
            raise ValueError(f"tolerance file '{path}': requirement '{k}' = {val:g} is outside the valid range "
                             f"[{lo:g}, {hi:g}]")
        req[k] = val
    params = data.get("parameters", {})
    if not isinstance(params, dict):
        raise ValueError(f"tolerance file '{path}': [parameters] must be a table of tables")
    tols = [_tolerance(path, name, d) for name, d in params.items()]
    return ToleranceSet(tols, method, req, str(path))
