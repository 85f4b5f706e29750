"""Sizing requirements, read from TOML (a default reproducing the thesis's requirements table ships here).

Besides the single ``[operating_point]`` of the first sizing tool, a requirements file may carry an
``[envelope]`` section (the corners of the qualification envelope the design must hold at, each one a fluid,
a temperature and a supply and return pressure: the requirements table of chapter 2 spans −40…135 °C,
17–20 MPa supply, 0.3–0.7 MPa return and three fluids) and a ``[regimes]`` section (which small-signal
linearisations carry the bandwidth and the margin/pole constraints: ``rest`` — the seal stuck in its
pre-sliding stiffness — and ``sliding`` — the seal acting only through its viscous slope while the rod moves;
the margins may also be imposed in ``describing``, the describing-function regime at each set amplitude of
``describing_amplitudes_v``, see :mod:`design.describing`).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ehsa_sym.parameters import REGISTRY

DEFAULT_FILE = Path(__file__).with_name("requirements_default.toml")
OPTIONAL_VARIABLES = ("K_p", "K_i", "d_jet", "D_pipe")
REGIMES = ("rest", "sliding")
#: regimes that may carry the margins: the small-signal ones and the describing-function regime (design.describing)
MARGIN_REGIMES = REGIMES + ("describing",)
#: set amplitudes [V] of the describing regime when the file names none
DESCRIBING_AMPLITUDES_V = (0.05, 0.5)
#: valid range of a describing amplitude [V]: (0, v_max] of the registry's PI output limit
DESCRIBING_AMPLITUDE_RANGE = (0.0, 10.0)


@dataclass(frozen=True)
class Corner:
    """One corner of the envelope (SI units: K, Pa)."""
    fluid: str = "MIL-PRF-83282"
    temperature: float = 293.15
    supply_pressure: float = 17e6
    return_pressure: float = 0.3e6

    @property
    def label(self) -> str:
        """Short name, e.g. ``83282 −40 °C 17/0.7 MPa``."""
        fl = self.fluid.replace("MIL-PRF-", "")
        return (f"{fl} {self.temperature - 273.15:+.0f} °C {self.supply_pressure / 1e6:g}/"
                f"{self.return_pressure / 1e6:g} MPa")

    def conditions(self):
        from analysis.simulation import Conditions
        return Conditions(fluid=self.fluid, temperature=self.temperature, supply_pressure=self.supply_pressure,
                          return_pressure=self.return_pressure)

    def to_dict(self) -> dict:
        return {"label": self.label, "fluid": self.fluid, "temperature_c": self.temperature - 273.15,
                "supply_pressure_mpa": self.supply_pressure / 1e6, "return_pressure_mpa": self.return_pressure / 1e6}


@dataclass
class Requirements:
    temperature: float = 293.15          # K
    supply_pressure: float = 17e6        # Pa
    return_pressure: float = 0.3e6       # Pa
    fluid: str = "MIL-PRF-83282"
    bandwidth_hz: float = 60.0
    phase_margin_deg: float = 60.0
    gain_margin_db: float = 8.0
    pole_margin: float = 0.01
    inlet_flow_lpm_max: float = 0.45
    stall_force_min: float = 150.0
    recentring_margin: float = 0.5
    buckling_safety: float = 3.0
    rod_modulus: float = 2.1e11
    stroke_min: float = 3.35e-3
    land_min: float = 2e-3
    wall_stress_allow: float = 150e6
    wall_min: float = 1e-3
    piston_length: float = 7e-3
    gland_length: float = 8e-3
    include_load: bool = True
    step_settling_max_s: float = 0.2     # the 1.5 mm step settles (2 % band) within this at every corner
    integral_time_max_s: float = 0.2    # T_i = K_p/K_i ≤ this when K_p or K_i is a design variable
    large_step_m: float = 1.5e-3         # the large step of the verification (§3.1.4) and of the slew constraint
    slew_margin: float = 0.1             # rod slew speed at full jet-pipe deflection ≥ (1 + margin)·step/settling
    authority_margin: float = 0.5        # stall force ≥ (1 + margin)·(spring force at the stroke end + seal friction)
    limit_cycle_max_m: float = 2e-6      # sustained oscillation after a step: half peak-to-peak of the fundamental
    corners: list = field(default_factory=list)   # list of Corner; empty: the operating point alone
    regimes_bandwidth: list = field(default_factory=lambda: ["sliding"])
    regimes_margins: list = field(default_factory=lambda: ["rest", "sliding"])
    describing_amplitudes_v: list = field(default_factory=lambda: list(DESCRIBING_AMPLITUDES_V))
    # the quasi-linear gains frozen for one NLP of the describing-regime fixed point (design.describing):
    # Corner → amplitude → table; set by design.describing.solve_describing, never read from a file
    describing_gains: dict = field(default_factory=dict, repr=False, compare=False)
    # extra margin the NLP imposes in one regime on top of phase_margin_deg / gain_margin_db (regime →
    # {"phase_margin_deg": Δ°, "gain_margin_db": ΔdB}); set by design.refine when the moving-point sliding rows
    # of the verification miss a target the centred NLP rows meet, never read from a file; the verification
    # judges against the targets themselves
    nlp_margin_raise: dict = field(default_factory=dict, repr=False, compare=False)
    variables: list = field(default_factory=lambda: ["D_piston", "d_rod", "L_la", "K_spring", "F_spring0"])
    bounds: dict = field(default_factory=dict)   # name → (lo, hi) overrides, inside the registry bounds

    def validate(self):
        def pos(name, v, lo=0.0, hi=math.inf, strict=True):
            ok = (v > lo if strict else v >= lo) and v <= hi and math.isfinite(v)
            if not ok:
                raise ValueError(f"requirement '{name}' = {v!r} is outside the valid range "
                                 f"{'(' if strict else '['}{lo:g}, {hi:g}]")
        pos("bandwidth_hz", self.bandwidth_hz, 0.0, 2000.0)
        pos("phase_margin_deg", self.phase_margin_deg, 0.0, 90.0, strict=False)
        pos("gain_margin_db", self.gain_margin_db, 0.0, 60.0, strict=False)
        pos("pole_margin", self.pole_margin, 0.0, 1e4, strict=False)
        pos("inlet_flow_lpm_max", self.inlet_flow_lpm_max, 0.0, 100.0)
        pos("stall_force_min", self.stall_force_min, 0.0, 1e5, strict=False)
        pos("recentring_margin", self.recentring_margin, -1.0, 10.0, strict=False)
        pos("buckling_safety", self.buckling_safety, 0.0, 100.0, strict=False)
        pos("stroke_min", self.stroke_min, 0.0, 0.05)
        pos("land_min", self.land_min, 0.0, 0.02, strict=False)
        pos("wall_stress_allow", self.wall_stress_allow, 1e6, 2e9)
        pos("temperature", self.temperature, 200.0, 450.0)
        pos("integral_time_max_s", self.integral_time_max_s, 0.0, 1e5)
        pos("step_settling_max_s", self.step_settling_max_s, 0.0, 0.5)
        pos("large_step_m", self.large_step_m, 0.0, 0.02)
        pos("slew_margin", self.slew_margin, -0.9, 10.0, strict=False)
        pos("authority_margin", self.authority_margin, -1.0, 10.0, strict=False)
        pos("limit_cycle_max_m", self.limit_cycle_max_m, 0.0, 1e-3)
        for key, regs, valid in (("bandwidth", self.regimes_bandwidth, REGIMES),
                                 ("margins", self.regimes_margins, MARGIN_REGIMES)):
            if not regs:
                raise ValueError(f"regimes.{key} is empty: give at least one of {', '.join(valid)}")
            for rg in regs:
                if rg not in valid:
                    hint = (" (the describing-function regime carries the margins only, in regimes.margins; the "
                            "amplitude-dependent bandwidth is left to the nonlinear verification)"
                            if rg == "describing" else "")
                    raise ValueError(f"regimes.{key}: regime {rg!r} is unknown; valid: {', '.join(valid)}{hint}")
        if not any(r in REGIMES for r in self.regimes_margins):
            # the integrator-pole constraint and the crossover starting values come with a small-signal regime
            raise ValueError(f"regimes.margins = {list(self.regimes_margins)!r} needs at least one of "
                             f"{', '.join(REGIMES)} besides 'describing'")
        check_describing_amplitudes(self.describing_amplitudes_v)
        from ehsa_sym import fluid as fluid_mod
        for k, c in enumerate(self.corners):
            try:
                fl = fluid_mod.get_fluid(c.fluid)
                fluid_mod.check_temperature(fl, c.temperature)
            except ValueError as exc:
                raise ValueError(f"envelope corner {k + 1}: {exc}") from None
            if not (1e6 <= c.supply_pressure <= 40e6):
                raise ValueError(f"envelope corner {k + 1}: supply_pressure_mpa = {c.supply_pressure / 1e6:g} is "
                                 f"outside the valid range [1, 40]")
            if not (0.0 < c.return_pressure < c.supply_pressure):
                raise ValueError(f"envelope corner {k + 1}: return_pressure_mpa = {c.return_pressure / 1e6:g} must "
                                 f"be in (0, supply_pressure_mpa = {c.supply_pressure / 1e6:g})")
        if self.supply_pressure <= self.return_pressure:
            raise ValueError(f"requirement 'supply_pressure_mpa' = {self.supply_pressure / 1e6:g} must exceed "
                             f"return_pressure_mpa = {self.return_pressure / 1e6:g}")
        allowed = set(self.variables_all())
        for v in self.variables:
            if v not in allowed:
                raise ValueError(f"design variable '{v}' is unknown; valid: {', '.join(sorted(allowed))}")
        for name, (lo, hi) in self.bounds.items():
            if name not in REGISTRY:
                raise ValueError(f"bounds: parameter '{name}' is unknown")
            rlo, rhi = REGISTRY[name].bounds
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                raise ValueError(f"bounds for '{name}': lower {lo:g} > upper {hi:g}" if lo > hi
                                 else f"bounds for '{name}' must be finite")
            if lo < rlo or hi > rhi:
                raise ValueError(f"bounds for '{name}' = [{lo:g}, {hi:g}] leave the registry range [{rlo:g}, {rhi:g}]")
        return self

    @staticmethod
    def variables_all():
        return ["D_piston", "d_rod", "L_la", "K_spring", "F_spring0", *OPTIONAL_VARIABLES]

    def bound(self, name):
        return tuple(self.bounds.get(name, REGISTRY[name].bounds))

    def envelope(self) -> list:
        """The corners the design must hold at (the operating point alone when no envelope is given)."""
        if self.corners:
            return list(self.corners)
        return [Corner(self.fluid, self.temperature, self.supply_pressure, self.return_pressure)]

    def regimes(self) -> list:
        """Every regime that carries a constraint, in the order of :data:`REGIMES`."""
        return [r for r in REGIMES if r in self.regimes_bandwidth or r in self.regimes_margins]


def check_describing_amplitudes(amps, key="regimes.describing_amplitudes_v"):
    """A ValueError naming ``key``, the value and the valid range unless ``amps`` is a non-empty list of distinct
    set amplitudes [V] in (0, 10] (the PI output limit v_max of the registry)."""
    lo, hi = DESCRIBING_AMPLITUDE_RANGE
    rng = f"a non-empty list of distinct set amplitudes in ({lo:g}, {hi:g}] V"
    if isinstance(amps, (str, bytes)) or not isinstance(amps, (list, tuple)) or not amps:
        raise ValueError(f"requirement '{key}' = {amps!r} is invalid; valid: {rng}")
    for a in amps:
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not (math.isfinite(a) and lo < a <= hi):
            raise ValueError(f"requirement '{key}' = {list(amps)!r}: {a!r} is outside the valid range "
                             f"({lo:g}, {hi:g}] V")
    if len(set(float(a) for a in amps)) != len(amps):
        raise ValueError(f"requirement '{key}' = {list(amps)!r} repeats an amplitude; valid: {rng}")
    return [float(a) for a in amps]


ENVELOPE_KEYS = ("fluid", "temperature_c", "supply_pressure_mpa", "return_pressure_mpa")
GRID_KEYS = {"fluids": "fluid", "temperatures_c": "temperature_c", "supply_pressures_mpa": "supply_pressure_mpa",
             "return_pressures_mpa": "return_pressure_mpa"}


def _corners(env: dict, path, num, op: Corner) -> list:
    """Corners of an ``[envelope]`` section: an explicit ``corners`` list, or the full-factorial ``grid`` of
    ``fluids × temperatures_c × supply_pressures_mpa × return_pressures_mpa`` (missing axes: the operating point)."""
    unknown = set(env) - {"corners", *GRID_KEYS}
    if unknown:
        raise ValueError(f"requirements file '{path}': unknown key(s) in [envelope]: {', '.join(sorted(unknown))}")
    if "corners" in env and set(env) & set(GRID_KEYS):
        raise ValueError(f"requirements file '{path}': [envelope] takes either 'corners' or the grid keys "
                         f"({', '.join(GRID_KEYS)}), not both")

    def corner(d: dict, where: str) -> Corner:
        if not isinstance(d, dict):
            raise ValueError(f"{where} must be a table {{fluid = ..., temperature_c = ..., ...}}")
        bad = set(d) - set(ENVELOPE_KEYS)
        if bad:
            raise ValueError(f"{where}: unknown key(s) {', '.join(sorted(bad))}; valid: {', '.join(ENVELOPE_KEYS)}")
        fl = d.get("fluid", op.fluid)
        if not isinstance(fl, str):
            raise ValueError(f"{where}: fluid = {fl!r} is not a name")
        t = num(f"{where}.temperature_c", d["temperature_c"]) + 273.15 if "temperature_c" in d else op.temperature
        ps = (num(f"{where}.supply_pressure_mpa", d["supply_pressure_mpa"]) * 1e6 if "supply_pressure_mpa" in d
              else op.supply_pressure)
        pr = (num(f"{where}.return_pressure_mpa", d["return_pressure_mpa"]) * 1e6 if "return_pressure_mpa" in d
              else op.return_pressure)
        return Corner(fl, t, ps, pr)

    if "corners" in env:
        cs = env["corners"]
        if not isinstance(cs, list) or not cs:
            raise ValueError(f"requirements file '{path}': [envelope] corners must be a non-empty list of tables")
        return [corner(d, f"envelope corner {k + 1}") for k, d in enumerate(cs)]
    axes = {}
    for key, single in GRID_KEYS.items():
        if key in env:
            v = env[key]
            if not isinstance(v, list) or not v:
                raise ValueError(f"requirements file '{path}': [envelope] {key} must be a non-empty list")
            axes[single] = v
    if not axes:
        return []
    import itertools
    keys = list(axes)
    return [corner(dict(zip(keys, combo)), "envelope grid point") for combo in itertools.product(*axes.values())]


def load_requirements(path=None) -> Requirements:
    """Read a requirements TOML file (the default when ``path`` is None)."""
    path = DEFAULT_FILE if path is None else Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"requirements file '{path}' does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"requirements file '{path}' is not valid TOML: {exc}") from None
    sections = ("operating_point", "dynamics", "flow", "force", "geometry", "variables", "bounds", "envelope",
                "regimes")
    for key, value in data.items():
        if key not in sections:
            raise ValueError(f"requirements file '{path}': unknown section [{key}]; valid: {', '.join(sections)}")
        if not isinstance(value, dict):
            raise ValueError(f"requirements file '{path}': [{key}] must be a section (a table)")
    r = Requirements()
    op = data.get("operating_point", {})
    sec = {k: v for s in ("dynamics", "flow", "force", "geometry") for k, v in data.get(s, {}).items()}

    def num(key, value):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"requirement '{key}' = {value!r} is not a number")
        return float(value)

    if "temperature_c" in op:
        r.temperature = num("temperature_c", op["temperature_c"]) + 273.15
    if "supply_pressure_mpa" in op:
        r.supply_pressure = num("supply_pressure_mpa", op["supply_pressure_mpa"]) * 1e6
    if "return_pressure_mpa" in op:
        r.return_pressure = num("return_pressure_mpa", op["return_pressure_mpa"]) * 1e6
    if "fluid" in op:
        r.fluid = str(op["fluid"])
    if "include_load" in op:
        r.include_load = bool(op["include_load"])
    for key, value in sec.items():
        if not hasattr(r, key) or key in ("variables", "bounds", "fluid", "corners", "regimes_bandwidth",
                                          "regimes_margins", "include_load"):
            raise ValueError(f"requirements file '{path}': unknown key '{key}'")
        setattr(r, key, num(key, value))
    var = data.get("variables", {})
    if "names" in var or "optional" in var:
        r.variables = list(var.get("names", r.variables)) + list(var.get("optional", []))
    op_corner = Corner(r.fluid, r.temperature, r.supply_pressure, r.return_pressure)
    r.corners = _corners(data.get("envelope", {}), path, num, op_corner)
    reg = data.get("regimes", {})
    bad = set(reg) - {"bandwidth", "margins", "describing_amplitudes_v"}
    if bad:
        raise ValueError(f"requirements file '{path}': unknown key(s) in [regimes]: {', '.join(sorted(bad))}; "
                         f"valid: bandwidth, margins, describing_amplitudes_v")
    for key in ("bandwidth", "margins"):
        if key in reg:
            v = reg[key]
            if isinstance(v, str):
                v = [v]
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise ValueError(f"requirements file '{path}': regimes.{key} must be a list of regime names")
            setattr(r, f"regimes_{key}", list(v))
    if "describing_amplitudes_v" in reg:
        if "describing" not in r.regimes_margins:
            raise ValueError(f"requirements file '{path}': regimes.describing_amplitudes_v is given but "
                             f"regimes.margins = {r.regimes_margins!r} has no 'describing'")
        r.describing_amplitudes_v = check_describing_amplitudes(reg["describing_amplitudes_v"])
    for name, b in data.get("bounds", {}).items():
        if not (isinstance(b, list) and len(b) == 2):
            raise ValueError(f"bounds for '{name}' must be [lower, upper]")
        r.bounds[name] = (num(f"bounds.{name}", b[0]), num(f"bounds.{name}", b[1]))
    return r.validate()
