"""The sizing NLP: the symbolic EHSA model inside an Ipopt problem (issue: optimal design).

Decision variables (bounds from the parameter registry, ``ehsa_sym.parameters``): a subset of the
parameters (default D_piston, d_rod, L_la, K_spring, F_spring0; optionally K_p, K_i, d_jet), each
scaled by its registry default.  Auxiliary variables: the DAE equilibrium w = [x; z] at the centred
operating point, the blocked-load static state at full jet-pipe deflection, the gain-crossover and
phase-crossover frequencies of the open loop, and for the "bandwidth" objective the bandwidth itself.

Constraints (all exact, CasADi AD through the model):

* the equilibrium residual of the full DAE (so every linearisation below is at a true steady state);
* closed-loop bandwidth: |T(jω_k)|² ≥ ½ at grid points ω_k = s_k·ω_bw, s_k ∈ (0, 1], so the magnitude
  cannot dip below −3 dB before the target; T(jω) = C(jωI − A)⁻¹B + D solved in real arithmetic as the
  2n×2n system [[−A, −ωI], [ωI, −A]]·[X_r; X_i] = [B; 0];
* phase margin: at ω_c, |L(jω_c)|² = 1, Im L ≤ 0 and Re L ≥ −cos(PM) (L on the unit circle with phase
  ≥ −180° + PM);  gain margin: at ω_180 > ω_c, Im L = 0 and −10^(−GM/20) ≤ Re L < 0;
* inlet flow per jet pipe at the null ≤ the requirement;
* stall force (blocked-load pressure at full deflection × area) ≥ the requirement;
* stroke ≥ the required authority; recentring force at the stroke end ≥ (1 + margin)·unpressurised seal
  friction; opposed springs keep their preload over the stroke (F_spring0 ≥ K_spring·LeM);
* geometry: D − d ≥ 2·land; Euler buckling of the rod ≥ safety × stall force.

Over the envelope (issue 11) every constraint that depends on the operating condition is imposed at every
corner of ``req.envelope()`` (fluid, temperature, supply and return pressure) at once, sharing the design
variables: one equilibrium per corner and regime model, one blocked-load state per corner, the crossover
frequencies per corner and margin regime.  Regimes (``req.regimes_bandwidth``, ``req.regimes_margins``):
``rest`` linearises the LuGre model at rest (the bristle folded into the rod, its pre-sliding stiffness σ₀
acting), ``sliding`` the same model built with ``friction_law="viscous"`` (the seal acting only through its
viscous slope γ·v, the small-signal model of a rod in steady sliding).  The inlet-flow limit then binds at
its worst (hot) corner and the stall force at its worst (cold, lowest supply, highest return) corner on its
own; :meth:`SizingProblem.solve` reports where each binds.

The closed-loop pole constraint is in the NLP for the slowest real pole carrying the PI integrator (the one
the margins cannot see: it creeps to the origin when K_i shrinks): an eigenpair A·v = λ·v, v_I = 1,
λ ≤ −pole_margin per corner and margin regime (the construction of :class:`design.pi_tuning.OptimalPI`).
The other poles are held by the Nyquist margins and re-checked on the optimum by :mod:`design.verify`.
When K_p or K_i is a variable, T_i = K_p/K_i ≤ ``integral_time_max_s`` keeps the integral action honest.
The stall force must beat the spring force at the stroke end plus the seal friction by ``authority_margin``
at every corner (at −40 °C the thesis design's stall force is about its 100 N cage preload: the rod barely
leaves the centre).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from analysis.simulation import Conditions, equilibrium, get_model
from ehsa_sym import actuator
from ehsa_sym.parameters import REGISTRY, ParameterSet

from .requirements import Corner, Requirements

OBJECTIVES = ("mass", "volume", "bandwidth")
SPRINGS = ("caged", "opposed")
BW_GRID = (0.02, 0.1, 0.3, 0.5, 0.7, 0.85, 1.0)
# the bandwidth objective (a variable target f_bw) checks |T| at these fractions of f_bw: dense enough that
# |T| cannot dip below −3 dB between them unnoticed by more than the verification tolerance (the 7-point
# BW_GRID let a 404 Hz claim pass with the first crossing at 121 Hz); --refine adds any crossing it misses
BW_FRACTIONS_DENSE = tuple(float(v) for v in np.round(np.geomspace(0.005, 1.0, 25), 6))
_F_UNIT_HZ = 100.0                    # NLP scaling of the crossover frequencies: variables in units of 100 Hz
_W_UNIT = 2 * math.pi * _F_UNIT_HZ    # the same in rad/s
# Continuation of the large-step slew constraint over the key corners (fractions λ of the required speed): a
# direct jump from the nominal design (whose rod barely moves at −40 °C) to λ = 1 does not converge, steps of
# ≈ 0.1 converge in 10–40 iterations each; the first step that does not converge (in SLEW_STEP_MAX_ITER) ends it
SLEW_CONTINUATION = (0.6, 0.7, 0.75, 0.8, 0.9, 1.0)
SLEW_STEP_MAX_ITER = 150
SLEW_UNIT = 1e-2                    # m/s: NLP scaling of the slew speed variable of the max-slew NLP
# A fixed bandwidth target is checked on the absolute 1-2-5 series below it plus the target itself, so that
# the frequencies checked for a lower target are a subset of those for a higher one (nested feasible sets:
# a Pareto front over the target is monotone even where the closed loop dips below the target, e.g. at
# the load mode near 7 Hz); the bandwidth objective (a variable target) uses the fractions BW_GRID.
BW_ABS_GRID = tuple(m * 10.0 ** e for e in range(-1, 5) for m in (1.0, 2.0, 5.0))


def bandwidth_check_frequencies(bw_hz: float) -> list:
    """Frequencies [Hz] at which a fixed bandwidth target ``bw_hz`` is imposed (|T|² ≥ ½|T(0)|²)."""
    return [f for f in BW_ABS_GRID if f < bw_hz * (1 - 1e-9)] + [float(bw_hz)]


def _eliminated(model, w, p, u_idx, y_expr):
    """(A, B, C, D) of the index-1 DAE at w = [x; z] (scaled states), input u[u_idx], output y_expr."""
    nx = model.x.numel()
    f = ca.substitute(model.ode, model.t, ca.SX(0))
    g = model.alg
    y = ca.substitute(y_expr, model.t, ca.SX(0))
    u = model.u[u_idx]
    fx, fz, fu = ca.jacobian(f, model.x), ca.jacobian(f, model.z), ca.jacobian(f, u)
    gx, gz, gu = ca.jacobian(g, model.x), ca.jacobian(g, model.z), ca.jacobian(g, u)
    hx, hz, hu = ca.jacobian(y, model.x), ca.jacobian(y, model.z), ca.jacobian(y, u)
    gzx = ca.solve(gz, gx)
    gzu = ca.solve(gz, gu)
    A = fx - ca.mtimes(fz, gzx)
    B = fu - ca.mtimes(fz, gzu)
    C = hx - ca.mtimes(hz, gzx)
    D = hu - ca.mtimes(hz, gzu)
    names = model.state_names
    if "z_fr" in names:
        # at rest the LuGre bristle moves with the rod (ż = ẋ): fold z into x (see analysis.linearise)
        iz, ix = names.index("z_fr"), names.index("x")
        sz, sx = model.state_scale[iz], model.state_scale[ix]
        keep = [i for i in range(len(names)) if i != iz]
        A = A[:, keep] + ca.mtimes(A[:, iz], ca.DM([[sx / sz if i == ix else 0.0 for i in keep]]))
        C = C[:, keep] + ca.mtimes(C[:, iz], ca.DM([[sx / sz if i == ix else 0.0 for i in keep]]))
        A, B = A[keep, :], B[keep, :]
    fn = ca.Function("lin", [model.x, model.z, model.u, model.p], [A, B, C, D])
    return fn(w[:nx], w[nx:], _u0(model), p)


def linear_state_names(model):
    """States of the linear models built by :func:`_eliminated` (the LuGre bristle folded into x at rest)."""
    return [n for n in model.state_names if n != "z_fr"]


def _u0(model):
    return ca.DM(model.input_vector())


def freq_response(A, B, C, D, omega):
    """Real and imaginary part of C(jωI − A)⁻¹B + D (SISO) in real arithmetic (MX)."""
    n = A.shape[0]
    eye = ca.MX.eye(n)
    M = ca.vertcat(ca.horzcat(-A, -omega * eye), ca.horzcat(omega * eye, -A))
    rhs = ca.vertcat(B, ca.MX.zeros(n, 1))
    X = ca.solve(M, rhs, "lapacklu")
    re = ca.mtimes(C, X[:n]) + D
    im = ca.mtimes(C, X[n:])
    return re, im


def margin_constraints(add, loop_at, wc, w180, req, regime, corner):
    """The §3.2 margin constraints of one loop: ``loop_at(w)`` gives (Re, Im) of the open loop at the scaled
    frequency w (× ``_W_UNIT`` rad/s); wc, w180 are the gain and phase crossover variables."""
    up = getattr(req, "nlp_margin_raise", {}).get(regime, {})     # design.refine's raise (moving-point gap)
    pm = req.phase_margin_deg + up.get("phase_margin_deg", 0.0)
    gm = req.gain_margin_db + up.get("gain_margin_db", 0.0)
    re_c, im_c = loop_at(wc)
    add(re_c * re_c + im_c * im_c, 1.0, 1.0, f"gain_crossover:{regime}", corner)
    add(im_c, -ca.inf, 0.0, f"crossover_phase_quadrant:{regime}", corner)
    add(re_c, -math.cos(math.radians(pm)), ca.inf, f"phase_margin:{regime}", corner)
    re_p, im_p = loop_at(w180)
    add(im_p, 0.0, 0.0, f"phase_crossover:{regime}", corner)
    add(re_p, -10 ** (-gm / 20), -1e-6, f"gain_margin:{regime}", corner)
    add(w180 - 1.05 * wc, 0.0, ca.inf, f"crossover_order:{regime}", corner)


def _blocked_states(model, free_static, wb, w, x_jp_max):
    """Scaled state vector of the blocked-load static point: the ``free_static`` states from ``wb``, the jet
    pipes at full deflection, rod and velocities at rest, everything else from the equilibrium ``w``."""
    names_x = model.state_names
    idx_free = [names_x.index(n) for n in free_static]
    xs = []
    for i, n in enumerate(names_x):
        if i in idx_free:
            xs.append(wb[idx_free.index(i)])
        elif n.startswith("x_jp"):
            xs.append(x_jp_max / model.state_scale[i])
        elif n in ("v", "x") or n.startswith("v_jp"):
            xs.append(0)
        else:
            xs.append(w[i])
    return ca.vertcat(*xs)



def _moving_states(model, free, wf, w, x_jp_max, x_pos, v=None):
    """Scaled state vector of the rod moving at speed ``v`` [m/s] through ``x_pos`` with the jet pipes at full
    deflection ``x_jp_max`` (the loop saturated by a large error), the load mass moving with it (x_load = x,
    v_load = v: no load force at constant speed): the ``free`` states from ``wf``, everything else from the
    equilibrium ``w``.  ``v=None``: the rod speed is one of the free states (``wf[free.index("v")]``, the slew
    state's unknown)."""
    names_x = model.state_names
    sc = model.state_scale
    if v is None:
        v = wf[free.index("v")] * sc[names_x.index("v")]
    xs = []
    for i, n in enumerate(names_x):
        if n in free:
            xs.append(wf[free.index(n)])
        elif n.startswith("x_jp"):
            xs.append(x_jp_max / sc[i])
        elif n.startswith("v_jp"):
            xs.append(0)
        elif n in ("x", "x_load"):
            xs.append(x_pos / sc[i])
        elif n in ("v", "v_load"):
            xs.append(v / sc[i])
        else:
            xs.append(w[i])
    return ca.vertcat(*xs)


SLEW_FREE = ("p1", "p2", "v")


def slew_free_states(model):
    """Unknowns of the full-deflection slew state: the chamber pressures and the rod speed."""
    return list(SLEW_FREE)


def slew_inputs(model, P, ws, free):
    """Input vector of the slew state: the seal's running friction at the slew speed, g(v) = F_st(p1, p2)·
    (1 + a·e^{−(v/v_s)²}) of §2.4 (the LuGre law in steady sliding, ż = 0), applied through ``f_ext`` to the
    *sliding* model (whose own friction is the viscous slope γ·v): one smooth friction law for v > 0, with no
    break-away fold at v = 0 (where the rest model's bristle is)."""
    sc = model.state_scale
    names_x = model.state_names
    p1 = ws[free.index("p1")] * sc[names_x.index("p1")]
    p2 = ws[free.index("p2")] * sc[names_x.index("p2")]
    v = ws[free.index("v")] * sc[names_x.index("v")]
    f_run = actuator.stribeck_level(P, actuator.seal_friction_level(P, p1, p2), v)
    u0 = model.input_vector()
    i_f = model.input_names.index("f_ext")
    return ca.vertcat(*[(-f_run if i == i_f else u0[i]) for i in range(len(u0))])


def _slew_states(model, free, ws, w, x_jp_max, x_pos):
    """Scaled state vector of the *slew* state: both jet pipes on full deflection ``x_jp_max`` (the loop
    saturated by a large error), the rod at ``x_pos`` moving at the constant speed v = ``ws[free.index("v")]``
    with the load mass moving with it (x_load = x, v_load = v: no load force at constant speed), the chamber
    pressures from ``ws``, everything else from the equilibrium ``w`` -- the nozzle pressures and supply flows
    too: the jet discharges into the casing, so its flow does not depend on the deflection or the chambers;
    the controller, LVDT and coil states do not act once the jet pipe is on its stop."""
    return _moving_states(model, free, ws, w, x_jp_max, x_pos)


@functools.lru_cache(maxsize=32)
def slew_solver(model, x_pos):
    """Newton rootfinder of the slew state of ``model`` (the sliding model) at rod position ``x_pos``:
    ``ws = rf(ws_guess, w_eq, p)`` with ws = scaled [p1, p2, v], w_eq the centred equilibrium [x; z] (its
    nozzle pressures, supply flows and the fixed states) and p the parameter vector.  Three equations: the
    chamber pressure rates and the rod acceleration vanish (§2.3 receiver flows against A·v and the leakage,
    §2.4 force balance of pressure, springs at x_pos and the running friction)."""
    free = slew_free_states(model)
    nx, nz = model.x.numel(), model.z.numel()
    ws = ca.SX.sym("ws", len(free))
    w = ca.SX.sym("w", nx + nz)
    p = model.p
    P = {n: p[i] for i, n in enumerate(model.param_names)}
    xs = _slew_states(model, free, ws, w, P["x_jp_max"], x_pos)
    ode, _ = model.residual_function(steady=False)(xs, w[nx:], slew_inputs(model, P, ws, free), p, 0)
    res = ca.vertcat(*[ode[model.state_names.index(n)] for n in free])
    return ca.rootfinder("slew", "newton", ca.Function("slew_res", [ws, w, p], [res]),
                         {"error_on_fail": True, "max_iter": 60, "abstol": 1e-10})


def _crossovers(A, B, C, D):
    """Gain crossover (first |L| = 1 from above) and the following phase crossover (Im L = 0, Re L < 0) [Hz] of
    a numeric SISO open loop, from a log grid 0.1 Hz … 20 kHz refined by linear interpolation (starting values)."""
    A, B, C, D = (np.asarray(M, float) for M in (A, B, C, D))
    f = np.geomspace(0.1, 2e4, 600)
    n = A.shape[0]
    L = np.array([(C @ np.linalg.solve(2j * math.pi * fk * np.eye(n) - A, B) + D)[0, 0] for fk in f])
    mag = np.abs(L)
    fc = f180 = None
    for k in range(len(f) - 1):
        if mag[k] >= 1.0 > mag[k + 1]:
            a = (math.log(mag[k])) / (math.log(mag[k]) - math.log(mag[k + 1]))
            fc = f[k] * (f[k + 1] / f[k]) ** a
            k0 = k
            break
    if fc is not None:
        for k in range(k0, len(f) - 1):
            if L[k].imag * L[k + 1].imag <= 0 and L[k].real < 0:
                a = L[k].imag / (L[k].imag - L[k + 1].imag)
                f180 = f[k] * (f[k + 1] / f[k]) ** a
                break
    return fc, f180


def slowest_integrator_pole(A, i_I, i_skip=()):
    """The slowest real eigenvalue of ``A`` whose eigenvector carries the PI integrator state ``i_I`` (scaled
    states), with the eigenvector normalised to v_I = 1; ``None`` if there is none (states in ``i_skip``, e.g.
    the decoupled solenoid valve, must not dominate the eigenvector)."""
    ev, V = np.linalg.eig(np.asarray(A, float))
    best = None
    for j in range(ev.size):
        v = V[:, j]
        vmax = np.max(np.abs(v))
        if abs(ev[j].imag) > 1e-9 * max(1.0, abs(ev[j])) or abs(v[i_I]) < 1e-6 * vmax:
            continue
        if any(abs(v[i]) > 0.5 * vmax for i in i_skip):
            continue
        if best is None or ev[j].real > ev[best].real:
            best = j
    if best is None:
        return None
    return float(ev[best].real), np.real(V[:, best] / V[i_I, best])


def key_corner_indices(corners, nominal) -> list:
    """Indices of the corners that usually bind: the most viscous fluid state at the lowest supply and highest
    return pressure (bandwidth, stall force, slew), the least viscous at the highest supply and lowest return
    (inlet flow, loop gain, margins), and the nominal operating point ``nominal`` (a :class:`Conditions`) or
    the corner nearest to it."""
    from ehsa_sym.fluid import kinematic_viscosity
    nu = [float(kinematic_viscosity(c.fluid, c.temperature)) for c in corners]
    cold = max(range(len(nu)), key=lambda k: (nu[k], -corners[k].supply_pressure, corners[k].return_pressure))
    hot = min(range(len(nu)), key=lambda k: (nu[k], -corners[k].supply_pressure, corners[k].return_pressure))
    c0 = nominal
    nom = min(range(len(nu)), key=lambda k: (corners[k].fluid != c0.fluid,
                                             abs(corners[k].temperature - c0.temperature),
                                             abs(corners[k].supply_pressure - c0.supply_pressure),
                                             abs(corners[k].return_pressure - c0.return_pressure)))
    return sorted({cold, nom, hot})


@dataclass
class SizingResult:
    status: str
    success: bool
    iterations: int
    objective: str
    objective_value: float
    design: dict
    params: ParameterSet
    constraints: list = field(default_factory=list)   # dicts: name, corner, value, lower, upper, multiplier, active
    aux: dict = field(default_factory=dict)
    solve_time: float = 0.0
    stats: dict = field(default_factory=dict)         # Ipopt iterations, model (NLP function) evaluations, timings


class SizingProblem:
    """Build once; ``solve`` many times (warm starts for a Pareto sweep).

    Parameters
    ----------
    req : Requirements
        With ``req.corners`` the whole envelope is sized in one NLP; without, the operating point alone.
    params : ParameterSet, optional
        Base parameters the design variables scale (the registry's by default).
    objective : {"mass", "volume", "bandwidth"}
    springs : {"caged", "opposed"}
        Centring-spring arrangement; ``"caged"`` (the default) is the simulation model's default and the
        thesis design's.
    extra_bandwidth : dict, optional
        Corner index → extra frequencies [Hz] (fixed targets) or fractions (bandwidth objective) at which the
        bandwidth is imposed besides the grid (added by ``--refine`` where the verification found a dip).
    pole_constraint : bool
        Impose the integrator eigenpair (λ ≤ −pole_margin) at every corner and margin regime.
    slew_margins : dict, optional
        Corner index → margin of the large-step slew constraint there (default ``req.slew_margin``; raised
        by ``--refine`` at a corner whose measured large step was too slow).

    With ``"describing"`` in ``req.regimes_margins`` the DF margins are imposed only at the corners and
    amplitudes whose frozen quasi-linear gains are in ``req.describing_gains``
    (:func:`design.describing.solve_describing` supplies them round by round; :func:`size` calls it).
    """

    def __init__(self, req: Requirements, params: ParameterSet | None = None, objective: str = "mass",
                 springs: str = "caged", extra_bandwidth: dict | None = None, pole_constraint: bool = True,
                 slew_margins: dict | None = None, slew_constraint: bool = True, slew_corner: int | None = None):
        import time
        t0, c0 = time.perf_counter(), time.process_time()
        if objective == "slew":
            # the max-slew-speed NLP (:func:`max_slew_speed`): the rod speed at full jet-pipe deflection at one
            # corner is a variable, maximised under every other constraint of the sizing NLP
            if slew_corner is None or not 0 <= int(slew_corner) < len(req.envelope()):
                raise ValueError(f"slew_corner = {slew_corner!r} is invalid for objective 'slew': give a corner "
                                 f"index in [0, {len(req.envelope()) - 1}]")
        elif objective not in OBJECTIVES:
            raise ValueError(f"objective '{objective}' is unknown; valid: {', '.join(OBJECTIVES)}")
        if springs not in SPRINGS:
            raise ValueError(f"springs '{springs}' is unknown; valid: {', '.join(SPRINGS)}")
        req.validate()
        self.req, self.objective, self.springs = req, objective, springs
        self.corners = req.envelope()
        self.regimes = req.regimes()
        # the rest-model equilibrium is always solved (inlet flow, blocked-load state), constrained or not
        self.eq_regimes = ["rest"] + [r for r in self.regimes if r != "rest"]
        self.extra_bandwidth = {int(k): sorted(set(float(f) for f in v)) for k, v in (extra_bandwidth or {}).items()}
        self.pole_constraint = bool(pole_constraint)
        self.slew_margins = {int(k): float(v) for k, v in (slew_margins or {}).items()}
        self.slew_constraint = bool(slew_constraint)
        self.slew_corner = None if objective != "slew" else int(slew_corner)
        cond = Conditions(fluid=req.fluid, temperature=req.temperature, supply_pressure=req.supply_pressure,
                          return_pressure=req.return_pressure)
        cond.validate()
        self.conditions = cond                      # the nominal operating point
        self.params0 = ParameterSet() if params is None else params
        self.base = cond.apply(self.params0)
        self.corner_conditions = [c.conditions() for c in self.corners]
        self.corner_base = [cc.apply(self.params0) for cc in self.corner_conditions]
        self.opts = dict(include_load=req.include_load, springs=springs)
        self.mc = get_model(drive="closed", fluid=cond.fluid, **self.opts)
        self.mo = get_model(drive="open", fluid=cond.fluid, **self.opts)
        self.names = list(req.variables)
        self.nominal = np.array([REGISTRY[n].value for n in self.names])
        self._build()
        self.build_time = time.perf_counter() - t0
        self.build_cpu = time.process_time() - c0

    # ------------------------------------------------------------------------------------------
    def slew_margin(self, k) -> float:
        """Margin of the large-step slew constraint at corner ``k`` (``req.slew_margin`` unless ``--refine``
        raised it there from a measured step time)."""
        return self.slew_margins.get(int(k), float(self.req.slew_margin))

    def model_options(self, regime: str = "rest") -> dict:
        """Structural model options of ``regime`` (``friction_law="viscous"`` for sliding)."""
        o = dict(self.opts)
        if regime == "sliding":
            o["friction_law"] = "viscous"
        return o

    def models(self, fluid, regime="rest"):
        """(closed-loop, open-loop) model of a fluid in a regime (cached by ``get_model``)."""
        o = self.model_options(regime)
        return get_model(drive="closed", fluid=fluid, **o), get_model(drive="open", fluid=fluid, **o)

    def params_of(self, dvec, base=None) -> ParameterSet:
        vals = {}
        for n, v, s in zip(self.names, np.asarray(dvec, float), self.nominal):
            lo, hi = REGISTRY[n].bounds
            vals[n] = min(max(float(v) * s, lo), hi)     # Ipopt may relax a bound by ~1e-8
        return (self.base if base is None else base).with_values(**vals)

    def corner_params(self, dvec, k) -> ParameterSet:
        """The design ``dvec`` at corner ``k`` (its temperature and pressures applied)."""
        return self.params_of(dvec, self.corner_base[k])

    def _p_expr(self, d, model, base):
        pv = model.parameter_vector(base)
        items = []
        for i, n in enumerate(model.param_names):
            items.append(d[self.names.index(n)] * self.nominal[self.names.index(n)] if n in self.names
                         else ca.MX(pv[i]))
        return ca.vertcat(*items)

    def _bw_checks(self, k, fbw):
        extra = self.extra_bandwidth.get(k, [])
        if self.objective == "bandwidth":
            fr = sorted(set(BW_FRACTIONS_DENSE) | set(extra))
            return [(fbw * 100.0 * s, f"bandwidth_{s:g}") for s in fr]
        fs = sorted(set(bandwidth_check_frequencies(self.req.bandwidth_hz)) |
                    {f for f in extra if f < self.req.bandwidth_hz})
        return [(f, f"bandwidth_{f:g}Hz") for f in fs]

    def _build(self):
        req = self.req
        nd = len(self.names)
        d = ca.MX.sym("d", nd)
        fbw = ca.MX.sym("fbw")      # bandwidth / 100 Hz (variable only for the bandwidth objective)
        vsl = ca.MX.sym("vslew") if self.slew_corner is not None else None   # slew speed / SLEW_UNIT (max-slew NLP)
        blocks = [("d", d)]
        g, lbg, ubg, gname, gcorner = [], [], [], [], []

        def add(expr, lo, hi, name, corner=None):
            expr = ca.vec(expr)
            g.append(expr)
            lbg.extend([lo] * expr.numel())
            ubg.extend([hi] * expr.numel())
            gname.extend([name] * expr.numel())
            gcorner.extend([corner] * expr.numel())

        def var(name, n):
            v = ca.MX.sym(name, n)
            blocks.append((name, v))
            return v

        self.layout = {"nd": nd, "corners": []}
        stall_all, q_all, slew_all, P0 = [], [], [], None
        psmax = max(c.supply_pressure for c in self.corners)
        for k, corner in enumerate(self.corners):
            lay = {}
            mc_r, mo_r = self.models(corner.fluid, "rest")
            p = self._p_expr(d, mc_r, self.corner_base[k])
            P = {n: p[i] for i, n in enumerate(mc_r.param_names)}
            if P0 is None:
                P0 = P
            u0 = ca.DM(mc_r.input_vector())
            nx = mc_r.x.numel()
            eq = {}
            for rg in self.eq_regimes:
                mc, mo = self.models(corner.fluid, rg)
                w = var(f"w_{rg}_{k}", mc.x.numel() + mc.z.numel())
                pr = p if rg == "rest" else self._p_expr(d, mc, self.corner_base[k])
                ode, alg = mc.residual_function(steady=True)(w[:mc.x.numel()], w[mc.x.numel():], u0, pr, 0)
                add(ca.vertcat(ode, alg), 0.0, 0.0, f"equilibrium_{rg}", k)
                eq[rg] = (mc, mo, w, pr)
            w_r, mc_q = eq["rest"][2], eq["rest"][0]
            # ---- static blocked load at full deflection (rest model: the rod is held) ----------
            names_x = mc_r.state_names
            free_static = ["p1", "p2"] + [n for n in names_x if n.startswith("p_n")]
            wb = var(f"wb_{k}", len(free_static) + mc_r.z.numel())
            idx_free = [names_x.index(n) for n in free_static]
            xs = _blocked_states(mc_r, free_static, wb, w_r, P["x_jp_max"])
            ode_b, alg_b = mc_r.residual_function(steady=True)(xs, wb[len(idx_free):], u0, p, 0)
            add(ca.vertcat(ode_b[idx_free], alg_b), 0.0, 0.0, "blocked_load_state", k)
            area = actuator.piston_area(P)
            sc = mc_r.state_scale
            ip1, ip2 = names_x.index("p1"), names_x.index("p2")
            stall = (wb[free_static.index("p1")] * sc[ip1] - wb[free_static.index("p2")] * sc[ip2]) * area
            add(stall / 100.0, req.stall_force_min / 100.0, ca.inf, "stall_force", k)
            f_fric_k = actuator.seal_friction_level(P, P["p_r"], P["p_r"])
            if self.springs == "opposed":
                f_end = 2 * P["K_spring"] * P["L_la"]
            else:
                f_end = P["F_spring0"] + P["K_spring"] * P["L_la"]
            add((stall - (1 + req.authority_margin) * (f_end + f_fric_k)) / 100.0, 0.0, ca.inf, "authority", k)
            i_rod = math.pi * P["d_rod"] ** 4 / 64
            f_buckle = math.pi ** 2 * req.rod_modulus * i_rod / P["L_rod"] ** 2
            add((f_buckle - req.buckling_safety * stall) / 1e3, 0.0, ca.inf, "rod_buckling", k)
            stall_all.append(stall)
            # ---- large-step slew at full jet-pipe deflection (the step's rate limit, §2.3–2.4) -------------
            # the jet pipes on their stop, the rod at the step's end position (largest spring force on the way)
            # moving at a constant speed v against friction (LuGre in steady sliding) and springs, the
            # chambers fed by the stopped jet pipes' receiver flows at the corner's viscosity and pressures
            # the required speed v_req = (1 + margin)·step/settling time imposed on the rod at the step's end
            # position: the chamber pressures at which the stopped jet pipes deliver A·v_req (the blocked-load
            # state generalised from v = 0 to v_req: a point of the load characteristic, unique like it), and
            # the force left there after the springs and the running seal friction must be ≥ 0 -- the
            # slew speed at full deflection is then ≥ v_req (the available force falls with the speed)
            v_req = (1 + self.slew_margin(k)) * req.large_step_m / req.step_settling_max_s
            if vsl is not None and k == self.slew_corner:
                v_req = vsl * SLEW_UNIT
            wm = var(f"wm_{k}", len(free_static) + mc_r.z.numel())
            xm = _moving_states(mc_r, free_static, wm, w_r, P["x_jp_max"], req.large_step_m, v_req)
            ode_m, alg_m = mc_r.residual_function(steady=True)(xm, wm[len(idx_free):], u0, p, 0)
            add(ca.vertcat(ode_m[idx_free], alg_m), 0.0, 0.0, "slew_state", k)
            p1m = wm[free_static.index("p1")] * sc[ip1]
            p2m = wm[free_static.index("p2")] * sc[ip2]
            f_spring_x = actuator.spring_force(P, req.large_step_m, self.springs)
            f_fric_m = actuator.stribeck_level(P, actuator.seal_friction_level(P, p1m, p2m), v_req) + P["b_visc"] * v_req
            f_slew = (p1m - p2m) * area - f_spring_x - f_fric_m
            add(f_slew / 100.0, 0.0 if self.slew_constraint or k == self.slew_corner else -ca.inf, ca.inf,
                "large_step_slew", k)
            lay["slew"] = f"wm_{k}"
            slew_all.append(f_slew)
            # ---- inlet flow at the null ----------------------------------------------------------------
            wq = w_r
            iq = mc_q.alg_names.index("q_in1")
            q_in = wq[mc_q.x.numel() + iq] * mc_q.alg_scale[iq]
            add(q_in * 6e4, -ca.inf, req.inlet_flow_lpm_max, "inlet_flow", k)
            q_all.append(q_in)
            # ---- linear models per regime -------------------------------------------------------------
            for rg, (mc, mo, w_rg, pr) in eq.items():
                lin_c = self._lin_fn(mc, "x_set_c0", "x")
                A_c, B_c, C_c, D_c = lin_c(w_rg, pr)
                if rg in req.regimes_bandwidth:
                    re0, im0 = freq_response(A_c, B_c, C_c, D_c, 0.0)
                    dc2 = re0 * re0 + im0 * im0
                    for f_chk, cname in self._bw_checks(k, fbw):
                        re, im = freq_response(A_c, B_c, C_c, D_c, 2 * math.pi * f_chk)
                        add(re * re + im * im - 0.5 * dc2, 0.0, ca.inf, f"{cname}:{rg}", k)
                if rg in req.regimes_margins:
                    A_o, B_o, C_o, D_o = self._lin_fn(mo, "v_err_in", "v_fb")(w_rg, pr)
                    wc = var(f"wc_{rg}_{k}", 1)
                    w180 = var(f"w180_{rg}_{k}", 1)
                    margin_constraints(add, lambda wv: freq_response(A_o, B_o, C_o, D_o, wv * _W_UNIT), wc, w180,
                                       req, rg, k)
                    lay[f"wc_{rg}"] = f"wc_{rg}_{k}"
                    lay[f"w180_{rg}"] = f"w180_{rg}_{k}"
                    if self.pole_constraint:
                        n_lin = A_c.shape[0]
                        lam = var(f"lam_{rg}_{k}", 1)
                        vec = var(f"vec_{rg}_{k}", n_lin)
                        res = ca.mtimes(A_c, vec) - lam * vec
                        lay[f"pole_{rg}"] = (f"lam_{rg}_{k}", f"vec_{rg}_{k}", len(g))
                        add(res, 0.0, 0.0, f"integrator_eigenpair:{rg}", k)
            # ---- describing-function margins (design/describing.py: frozen quasi-linear gains) ----------
            from .describing import add_margin_constraints
            add_margin_constraints(self, k, corner, add, var, lay, w_r, p)
            self.layout["corners"].append(lay)
        P = P0
        # ---- corner-independent: forces at rest, geometry, gains -------------------------------------
        f_fric = actuator.seal_friction_level(P, P["p_r"], P["p_r"])
        lem = actuator.end_stop_position(P)
        if self.springs == "opposed":
            f_rec = 2 * P["K_spring"] * P["L_la"]
            add((P["F_spring0"] - P["K_spring"] * lem) / 100.0, 0.0, ca.inf, "spring_preload_kept")
        else:
            f_rec = P["F_spring0"]
        add((f_rec - (1 + req.recentring_margin) * f_fric) / 100.0, 0.0, ca.inf, "recentring")
        add((P["D_piston"] - P["d_rod"]) / 1e-3, 2 * req.land_min / 1e-3, ca.inf, "piston_land")
        add(P["L_la"] / 1e-3, req.stroke_min / 1e-3, ca.inf, "stroke")
        if "K_p" in self.names or "K_i" in self.names:
            add(P["K_i"] * req.integral_time_max_s - P["K_p"], 0.0, ca.inf, "integral_time")
        i_rod = math.pi * P["d_rod"] ** 4 / 64
        f_buckle = math.pi ** 2 * req.rod_modulus * i_rod / P["L_rod"] ** 2
        # ---- objective ----------------------------------------------------------------------------------
        rho = P["rho_steel"]
        m_moving = rho * math.pi / 4 * (P["d_rod"] ** 2 * P["L_rod"] + (P["D_piston"] ** 2 - P["d_rod"] ** 2)
                                        * req.piston_length)
        t_wall = psmax * P["D_piston"] / (2 * req.wall_stress_allow) + req.wall_min
        volume = math.pi / 4 * (P["D_piston"] + 2 * t_wall) ** 2 * (2 * lem + req.piston_length + 2 * req.gland_length)
        if self.objective == "mass":
            obj = m_moving / 1e-3        # grams
        elif self.objective == "volume":
            obj = volume / 1e-6          # cm³
        else:
            obj = -fbw
        if vsl is not None:
            obj = -vsl
        blocks.append(("fbw", fbw))
        if vsl is not None:
            blocks.append(("vslew", vsl))
        self.blocks = {}
        i = 0
        for name, v in blocks:
            self.blocks[name] = slice(i, i + v.numel())
            i += v.numel()
        xvar = ca.vertcat(*[v for _, v in blocks])
        self.nx = i
        self.gname, self.gcorner = gname, gcorner
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self._g_list = g
        self._xvar, self._obj = xvar, obj
        stall_v = ca.vertcat(*stall_all)
        q_v = ca.vertcat(*q_all)
        self.report_fn = ca.Function("report", [xvar], [m_moving, volume, ca.mmin(stall_v), ca.mmax(q_v), f_fric,
                                                        f_rec, f_buckle])
        self.corner_fn = ca.Function("corner_figures", [xvar], [stall_v, q_v, ca.vertcat(*slew_all)])
        self.solver = None

    def _make_solver(self, x0, warm=False, max_iter=None):
        """The Ipopt solver; the eigenpair residuals are row-scaled by the starting point's |A| (numeric)."""
        g = ca.vertcat(*self._g_list)
        scale = np.ones(g.numel())
        if self.pole_constraint:
            for k, lay in enumerate(self.layout["corners"]):
                for key, val in lay.items():
                    if not key.startswith("pole_"):
                        continue
                    rg = key[5:]
                    A = self._numeric_A(x0, k, rg)
                    rs = 1.0 / np.maximum(np.max(np.abs(A), axis=1), 1.0)
                    j0 = sum(int(ca.vec(e).numel()) for e in self._g_list[:val[2]])
                    scale[j0:j0 + rs.size] = rs
        g = g * ca.DM(scale)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 500,
                "ipopt.tol": 1e-8, "ipopt.hessian_approximation": "limited-memory",
                "ipopt.acceptable_tol": 1e-6, "ipopt.mu_strategy": "adaptive"}
        if warm:       # from a nearly feasible design: a small barrier, so the first steps stay near it
            opts.update({"ipopt.mu_init": 1e-5, "ipopt.warm_start_init_point": "yes",
                         "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_slack_bound_push": 1e-9,
                         "ipopt.warm_start_mult_bound_push": 1e-9})
        if max_iter is not None:
            opts["ipopt.max_iter"] = int(max_iter)
        self.g_scale = scale
        self.solver_warm = warm
        self.solver_max_iter = max_iter
        self.solver = ca.nlpsol("sizing", "ipopt", {"x": self._xvar, "f": self._obj, "g": g}, opts)

    def _numeric_A(self, x, k, rg):
        corner = self.corners[k]
        mc, _ = self.models(corner.fluid, rg)
        w = np.asarray(x)[self.blocks[f"w_{rg}_{k}"]]
        ps = self.corner_params(np.asarray(x)[self.blocks["d"]], k)
        A = self._lin_fn(mc, "x_set_c0", "x")(w, mc.parameter_vector(ps))[0]
        return np.array(ca.DM(A))

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def _lin_fn(model, u_name, y_name):
        nx = model.x.numel()
        w = ca.SX.sym("w", nx + model.z.numel())
        A, B, C, D = _eliminated(model, w, model.p, model.input_names.index(u_name), model.signals[y_name])
        f = ca.Function("lin_" + model.drive, [w, model.p], [A, B, C, D])
        return f

    # ------------------------------------------------------------------------------------------
    def bounds(self):
        lbx = np.full(self.nx, -np.inf)
        ubx = np.full_like(lbx, np.inf)
        for i, n in enumerate(self.names):
            lo, hi = self.req.bound(n)
            lbx[i], ubx[i] = lo / self.nominal[i], hi / self.nominal[i]
        for k, lay in enumerate(self.layout["corners"]):
            for key, val in lay.items():
                if key.startswith("wc_") or key.startswith("w180_"):
                    lbx[self.blocks[val]], ubx[self.blocks[val]] = 0.001, 100.0
                elif key.startswith("pole_"):
                    lam, vec, _ = val
                    lbx[self.blocks[lam]], ubx[self.blocks[lam]] = -1e6, -self.req.pole_margin
                    sl = self.blocks[vec]
                    i_I = linear_state_names(self.models(self.corners[k].fluid, key[5:])[0]).index("I_pi")
                    lbx[sl.start + i_I] = ubx[sl.start + i_I] = 1.0
            if "slew" in lay:
                # the moving-rod state on its physical branch: chamber pressures above half the return pressure
                # (the equations also have roots with a cavitating chamber, where the regularised receiver
                # flows "deliver" any speed), nozzle pressures between return and supply
                mr, _ = self.models(self.corners[k].fluid, "rest")
                sl = self.blocks[lay["slew"]]
                c = self.corners[k]
                names_x = mr.state_names
                for j, n in enumerate(["p1", "p2"] + [n for n in names_x if n.startswith("p_n")]):
                    s_ = mr.state_scale[names_x.index(n)]
                    lbx[sl.start + j], ubx[sl.start + j] = 0.5 * c.return_pressure / s_, c.supply_pressure / s_
        lbx[self.blocks["fbw"]], ubx[self.blocks["fbw"]] = 0.01, 50.0
        if "vslew" in self.blocks:
            lbx[self.blocks["vslew"]], ubx[self.blocks["vslew"]] = 0.01, 20.0
        return lbx, ubx

    def initial_guess(self, dvec=None):
        """Physical starting point: the given design (default: the registry's), its equilibrium and blocked-load
        state at every corner, its crossover frequencies and integrator pole per corner and regime."""
        if dvec is None:
            dvec = np.ones(len(self.names))
            if "K_i" in self.names:     # start inside the integral-time limit (the printed T_i is 25.6 s)
                kp = self.base["K_p"] if "K_p" not in self.names else self.nominal[self.names.index("K_p")]
                i = self.names.index("K_i")
                ki = min(max(self.nominal[i], 1.05 * kp / self.req.integral_time_max_s), self.req.bound("K_i")[1])
                dvec[i] = ki / self.nominal[i]
        dvec = np.asarray(dvec, float)
        x0 = np.zeros(self.nx)
        x0[self.blocks["d"]] = dvec
        self.init_notes = []
        prev = {}
        for k, corner in enumerate(self.corners):
            ps = self.corner_params(dvec, k)
            w_rest = None
            for rg in self.eq_regimes:
                mc, mo = self.models(corner.fluid, rg)
                w = self._equilibrium(mc, ps, prev.get((corner.fluid, rg), prev.get(rg)), self.corner_base[k])
                prev[(corner.fluid, rg)] = prev[rg] = w
                x0[self.blocks[f"w_{rg}_{k}"]] = w
                if rg == "rest":
                    w_rest = w
                lay = self.layout["corners"][k]
                if f"wc_{rg}" in lay:
                    pv = mo.parameter_vector(ps)
                    Ao, Bo, Co, Do = (np.array(ca.DM(M)) for M in self._lin_fn(mo, "v_err_in", "v_fb")(w, pv))
                    fc, f180 = _crossovers(Ao, Bo, Co, Do)
                    x0[self.blocks[lay[f"wc_{rg}"]]] = (fc or 30.0) / 100.0
                    x0[self.blocks[lay[f"w180_{rg}"]]] = (f180 or 300.0) / 100.0
                if f"pole_{rg}" in lay:
                    lam, vec, _ = lay[f"pole_{rg}"]
                    A = np.array(ca.DM(self._lin_fn(mc, "x_set_c0", "x")(w, mc.parameter_vector(ps))[0]))
                    names = linear_state_names(mc)
                    sp = slowest_integrator_pole(A, names.index("I_pi"), (names.index("s_va"),))
                    if sp is None:
                        self.init_notes.append(f"corner {k + 1}: no real integrator pole at the start ({rg})")
                        x0[self.blocks[lam]] = -max(1.0, self.req.pole_margin)
                        v = np.zeros(A.shape[0])
                        v[names.index("I_pi")] = 1.0
                        x0[self.blocks[vec]] = v
                    else:
                        x0[self.blocks[lam]] = sp[0]
                        x0[self.blocks[vec]] = sp[1]
            mc_r, _ = self.models(corner.fluid, "rest")
            x0[self.blocks[f"wb_{k}"]] = self._blocked_state(w_rest, ps, mc_r)
            v_req = (1 + self.slew_margin(k)) * self.req.large_step_m / self.req.step_settling_max_s
            x0[self.blocks[f"wm_{k}"]] = self._blocked_state(w_rest, ps, mc_r, moving=(self.req.large_step_m, v_req),
                                                            start=x0[self.blocks[f"wb_{k}"]])
        x0[self.blocks["fbw"]] = self.req.bandwidth_hz / 100.0
        if "vslew" in self.blocks:
            # the max-slew NLP starts at the start design's own slew speed (its force margin there is zero)
            k = self.slew_corner
            v0 = float(self.slew_speeds(x0, corners=[k])[0])
            v0 = v0 if math.isfinite(v0) and v0 > 0 else self.req.large_step_m / self.req.step_settling_max_s
            x0[self.blocks["vslew"]] = v0 / SLEW_UNIT
            mc_r, _ = self.models(self.corners[k].fluid, "rest")
            ps = self.corner_params(dvec, k)
            x0[self.blocks[f"wm_{k}"]] = self._blocked_state(x0[self.blocks[f"w_rest_{k}"]], ps, mc_r,
                                                            moving=(self.req.large_step_m, v0),
                                                            start=x0[self.blocks[f"wb_{k}"]])
        from .describing import initial_crossovers
        return initial_crossovers(self, x0)

    def _equilibrium(self, mc, ps, start=None, alt=None):
        """The centred equilibrium by :func:`analysis.simulation.equilibrium`; where that rejects every candidate
        (it happens at a few grid corners), Newton on the same residual from the previous corner's equilibrium
        in the same regime (same fluid if there is one: the state vectors of the fluids' models agree)."""
        from analysis.simulation import SimulationError
        try:
            xe, ze = equilibrium(mc, ps, mc.input_vector())
            return np.concatenate([xe, ze])
        except SimulationError:
            if start is None and alt is None:
                raise
        if start is None:           # the registry design's equilibrium at this corner as the start
            xe, ze = equilibrium(mc, alt, mc.input_vector())
            start = np.concatenate([xe, ze])
        nx = mc.x.numel()
        w = ca.SX.sym("w", nx + mc.z.numel())
        ode, alg = mc.residual_function(steady=True)(w[:nx], w[nx:], mc.input_vector(), mc.parameter_vector(ps), 0)
        rf = ca.rootfinder("eq", "newton", ca.Function("r", [w], [ca.vertcat(ode, alg)]),
                           {"error_on_fail": True, "max_iter": 100})
        self.init_notes.append("equilibrium by Newton from a neighbouring one")
        w0 = np.array(rf(start)).ravel()
        from analysis.simulation import _physical
        if not _physical(mc, w0):
            raise SimulationError("no physical equilibrium found (a chamber pressure ≤ 0)")
        return w0

    def _blocked_state(self, w0, ps, mc=None, moving=None, start=None):
        """Blocked-load static state at full jet-pipe deflection (Newton; a continuation in the deflection from
        the null when a direct start fails, e.g. for a far-off design at −40 °C).  With ``moving = (x, v)``
        the same chamber and nozzle pressures for the rod moving at speed v through x (the slew state of the
        NLP), by Newton from ``start`` (the blocked state) and, failing that, a continuation in v from 0."""
        mc = self.mc if mc is None else mc
        names_x = mc.state_names
        free_static = ["p1", "p2"] + [n for n in names_x if n.startswith("p_n")]
        idx_free = [names_x.index(n) for n in free_static]
        wb = ca.SX.sym("wb", len(free_static) + mc.z.numel())
        xj = ca.SX.sym("xj")
        pvec = mc.parameter_vector(ps)
        if moving is None:
            xs = _blocked_states(mc, free_static, wb, w0, xj)
        else:
            xs = _moving_states(mc, free_static, wb, w0, float(ps["x_jp_max"]), moving[0], xj)
        ode, alg = mc.residual_function(steady=True)(xs, wb[len(idx_free):], mc.input_vector(), pvec, 0)
        rf = ca.rootfinder("blk", "newton", ca.Function("r", [wb, xj], [ca.vertcat(ode[idx_free], alg)]),
                           {"error_on_fail": True, "max_iter": 100})
        if moving is not None:
            try:
                return np.array(rf(start, moving[1])).ravel()
            except RuntimeError:
                cur = np.asarray(start, float)
                for s_ in np.linspace(0.1, 1.0, 10):
                    cur = np.array(rf(cur, s_ * moving[1])).ravel()
                return cur
        nx = mc.x.numel()
        null = np.concatenate([w0[idx_free], w0[nx:]])
        x_full = float(ps["x_jp_max"])
        for f1, f2 in ((2.0, 0.5), (1.5, 0.7), (3.0, 0.3)):
            start = null.copy()
            start[0] *= f1
            start[1] *= f2
            try:
                return np.array(rf(start, x_full)).ravel()
            except RuntimeError:
                pass
        cur = null.copy()
        for s_ in np.linspace(0.05, 1.0, 20):
            cur = np.array(rf(cur, s_ * x_full)).ravel()
        return cur

    def slew_speeds(self, x, corners=None):
        """Rod slew speed [m/s] at full jet-pipe deflection at the step's end position, per corner, of the design
        in ``x`` (:func:`slew_solver`: Newton from a few starts about the centred equilibrium, kept on the
        physical branch with chamber pressures between half the return pressure and the supply).  A report
        figure: the NLP imposes the equivalent force margin at the required speed."""
        x = np.asarray(x, float)
        d = x[self.blocks["d"]]
        out = []
        for k in (range(len(self.corners)) if corners is None else corners):
            corner = self.corners[k]
            mc_r, _ = self.models(corner.fluid, "rest")
            mc_s, _ = self.models(corner.fluid, "sliding")
            w_r = x[self.blocks[f"w_rest_{k}"]]
            nx = mc_r.x.numel()
            w_fix = np.array([w_r[mc_r.state_names.index(n)] for n in mc_s.state_names] + list(w_r[nx:]))
            ws = self._slew_state(w_fix, self.corner_params(d, k), mc_s, corner)
            out.append(float(ws[2]) * mc_s.state_scale[mc_s.state_names.index("v")] if ws is not None else math.nan)
        return np.array(out)

    def slew_state_pressures(self, x, k) -> dict:
        """Chamber and nozzle pressures [Pa] of the NLP's moving-rod state at corner ``k`` (the rod at the large
        step's end position at the required speed, or at the max-slew NLP's speed), and the supply pressure
        left at the nozzle: what the supply pipe's loss (§2.3) leaves of p_s at that flow."""
        mc_r, _ = self.models(self.corners[k].fluid, "rest")
        names_x = mc_r.state_names
        free = ["p1", "p2"] + [n for n in names_x if n.startswith("p_n")]
        wm = np.asarray(x, float)[self.blocks[self.layout["corners"][k]["slew"]]]
        val = {n: float(wm[j] * mc_r.state_scale[names_x.index(n)]) for j, n in enumerate(free)}
        p_n = min(v for n, v in val.items() if n.startswith("p_n"))
        iq = mc_r.alg_names.index("q_in1")
        return {"slew_p1_pa": val["p1"], "slew_p2_pa": val["p2"], "slew_nozzle_pressure_pa": p_n,
                "slew_nozzle_fraction": p_n / self.corners[k].supply_pressure,
                "slew_inlet_flow_lpm": float(wm[len(free) + iq] * mc_r.alg_scale[iq] * 6e4)}

    def _slew_state(self, w_fix, ps, mc, corner):
        """Scaled [p1, p2, v] of the slew state of design ``ps`` (see :func:`slew_solver`)."""
        rf = slew_solver(mc, float(self.req.large_step_m))
        names = mc.state_names
        sc = np.array([mc.state_scale[names.index(n)] for n in SLEW_FREE])
        pv = mc.parameter_vector(ps)
        p1e, p2e = (w_fix[names.index(n)] for n in ("p1", "p2"))
        best = None
        for f1, f2, v in ((1.3, 0.7, 0.01), (1.6, 0.6, 0.02), (1.1, 0.9, 0.002), (2.0, 0.5, 0.05), (1.0, 1.0, 0.0)):
            try:
                ws = np.array(rf(np.array([p1e * f1, p2e * f2, v / sc[2]]), w_fix, pv)).ravel()
            except RuntimeError:
                continue
            p1, p2 = ws[0] * sc[0], ws[1] * sc[1]
            if 0.5 * corner.return_pressure <= min(p1, p2) and max(p1, p2) <= corner.supply_pressure:
                return ws
            best = ws if best is None else best
        return best

    def key_corners(self) -> list:
        """Indices of the corners that usually bind (:func:`key_corner_indices`)."""
        return key_corner_indices(self.corners, self.conditions)

    def solve(self, x0=None, staged=None, warm=False) -> SizingResult:
        """Solve from ``x0`` (default: staged from the registry design).

        ``staged`` (default: when no ``x0`` is given): a continuation over the corner set — first the nominal
        operating point alone, then (with more than three corners) the :meth:`key_corners`, then the whole
        envelope, each stage warm-started from the previous stage's design (its equilibria, crossovers and
        poles recomputed at every corner).  A far-off corner such as −40 °C is not solved from the registry
        design directly: there the thesis design barely moves (its stall force is about its cage preload).
        Iterations, evaluations and times add up in ``result.stats``; ``stats["stages"]`` has each stage's.
        A warm-started stage that fails is solved again cold from the same start (``retry: "cold"`` in its
        stage record).
        """
        staged = (x0 is None) if staged is None else bool(staged)
        if not staged:
            return self._solve(x0, warm=warm)
        import copy
        nominal = Corner(self.req.fluid, self.req.temperature, self.req.supply_pressure, self.req.return_pressure)
        # (corners, slew fraction λ: the slew constraint at λ·v_req, None = off, continuation step?)
        plan = []
        if self.corners != [nominal]:
            plan.append(([nominal], 1.0, False))
        lam_reached = 1.0
        if self.corners != [nominal]:
            key = [self.corners[k] for k in self.key_corners()] if len(self.corners) > 3 else list(self.corners)
            plan.append((key, None, False))
            plan += [(key, lam, True) for lam in SLEW_CONTINUATION]
            lam_reached = None
        stages, d = [], None
        nd = len(self.names)
        fbw = None

        def sub_problem(cs, lam, final=False):
            r1 = copy.copy(self.req)
            r1.corners = list(cs)
            if cs == [nominal] and "D_pipe" in self.names:
                # the supply pipe bore is sized for the cold corners' flow; at the operating point alone it only
                # duplicates the nozzle's throttling (a flat direction the stage wandered along: 121 instead of
                # 18 iterations, and the next stage failed), so the nominal stage holds it at its value
                v0 = float(self.params0["D_pipe"])
                r1.bounds = dict(self.req.bounds, D_pipe=(v0, v0))
            extra = {i: self.extra_bandwidth[self.corners.index(c)] for i, c in enumerate(cs)
                     if c in self.corners and self.corners.index(c) in self.extra_bandwidth}
            # the stages find a feasible design at the fixed target (for the bandwidth objective: the mass
            # optimum at req.bandwidth_hz, whose f_bw starts the last stage); the last stage has the objective
            bw_stage = self.objective == "bandwidth" and not final
            return SizingProblem(r1, params=self.params0, objective="mass" if bw_stage else self.objective,
                                 springs=self.springs, extra_bandwidth={} if bw_stage else extra,
                                 pole_constraint=self.pole_constraint,
                                 slew_margins={i: (self.slew_margin(self.corners.index(c)) if lam in (None, 1.0)
                                                   else lam * (1 + self.slew_margin(self.corners.index(c))) - 1)
                                               for i, c in enumerate(cs) if c in self.corners},
                                 slew_constraint=lam is not None)

        for cs, lam, cont in plan:
            if cont and lam_reached is not None and lam_reached < 0:
                continue                # the continuation stopped: no further steps
            sub = sub_problem(cs, lam)
            xs = None if d is None else sub.initial_guess(d)
            if xs is not None and fbw is not None:
                xs[sub.blocks["fbw"]] = fbw
            rs = sub._solve(xs, warm=d is not None, max_iter=SLEW_STEP_MAX_ITER if cont else None)
            stages.append(dict(rs.stats, corners=[c.label for c in cs], status=rs.status, slew_fraction=lam))
            if not rs.success and xs is not None and not cont:   # the warm start can stall: retry cold
                rs = sub._solve(xs, warm=False)
                stages.append(dict(rs.stats, corners=[c.label for c in cs], status=rs.status, retry="cold",
                                   slew_fraction=lam))
            if rs.success:
                d = rs.aux["x"][:nd]
                fbw = None if self.objective == "bandwidth" else rs.aux["x"][sub.blocks["fbw"]]
                if cont:
                    lam_reached = lam
            elif cont:
                # the slew requirement cannot be raised further from here: keep the last λ that converged
                lam_reached = -abs(lam_reached if lam_reached is not None else 0.0) - 1e-12
        lam_final = 1.0 if lam_reached is None else abs(lam_reached) if lam_reached < 0 else lam_reached
        if lam_reached is not None and lam_reached < 0 and lam_final < 1e-9:
            lam_final = None            # not even the first step: the last stage without the slew constraint
        fin = self if lam_final == 1.0 else sub_problem(self.corners, lam_final, final=True)
        xl = None if d is None else fin.initial_guess(d)
        if xl is not None and fbw is not None:
            xl[fin.blocks["fbw"]] = fbw
        res = fin._solve(xl, warm=xl is not None)
        stages.append(dict(res.stats, corners=[c.label for c in self.corners], status=res.status,
                           slew_fraction=lam_final))
        if not res.success and xl is not None:
            # a warm start (μ_init 1e-5 at the previous stage's design) can stall in a narrow valley -- which
            # one depends on round-off in the start point; the same start with Ipopt's default barrier does not
            res = fin._solve(xl, warm=False)
            stages.append(dict(res.stats, corners=[c.label for c in self.corners], status=res.status, retry="cold",
                               slew_fraction=lam_final))
        res.aux["slew_fraction"] = lam_final
        if lam_final != 1.0 and self.slew_constraint and self.objective != "slew" and res.success:
            # the continuation stopped short: is the slew requirement out of the design space's reach? The
            # max-slew-speed NLP at the corner furthest below its requirement, with the key corners' constraints
            res.aux["slew_limit"] = self.slew_limit(res)
        tot = lambda key: sum(s_[key] for s_ in stages)
        evals = {}
        for s_ in stages:
            for k, v in s_["model_evaluations"].items():
                evals[k] = evals.get(k, 0) + v
        res.stats = dict(res.stats, stages=stages, iterations=tot("iterations"), solve_wall_s=tot("solve_wall_s"),
                         solve_cpu_s=tot("solve_cpu_s"), model_evaluations=evals)
        res.iterations = res.stats["iterations"]
        res.solve_time = res.stats["solve_wall_s"]
        return res

    def slew_limit(self, res, simulate_step=True) -> dict:
        """The max-slew-speed NLP (:func:`max_slew_speed`) at the corner of ``res`` furthest below its required
        slew speed, with the key corners' constraints, started from ``res.design``; with ``simulate_step`` also
        the simulated large step of the max-slew design there (its settling time: the best the search found).
        The ``result`` entry is dropped (the dict goes into ``res.aux``)."""
        rows = res.aux["corners"]
        # the full requirement (``res`` may come from a stage at λ < 1, whose rows carry λ·v_req)
        v_req = [(1 + self.slew_margin(j)) * self.req.large_step_m / self.req.step_settling_max_s
                 for j in range(len(rows))]
        ratio = [r["slew_speed_m_s"] / v if math.isfinite(r["slew_speed_m_s"]) else -1.0 for r, v in zip(rows, v_req)]
        k = int(np.argmin(ratio))
        keys = [j for j in self.key_corners() if j != k]
        out = max_slew_speed(self.req, k, corners=[k] + keys, start=res.design, params=self.params0,
                             springs=self.springs)
        out.pop("result", None)
        out["required_m_s"] = v_req[k]
        out["reaches"] = bool(out["success"] and out["speed_m_s"] >= out["required_m_s"] * (1 - 1e-6))
        out["settling_s"] = None
        if simulate_step and out["success"]:
            out["settling_s"] = large_step_settling(self.params_of(
                [out["design"][n] / s for n, s in zip(self.names, self.nominal)], self.corner_base[k]),
                self.corner_conditions[k], self.model_options("rest"), self.req.large_step_m)
        return out

    def _solve(self, x0=None, warm=False, max_iter=None) -> SizingResult:
        import time
        x0 = self.initial_guess() if x0 is None else np.asarray(x0, float)
        if self.solver is None or self.solver_warm != warm or getattr(self, "solver_max_iter", None) != max_iter:
            self._make_solver(x0, warm=warm, max_iter=max_iter)
        lbx, ubx = self.bounds()
        x0 = np.clip(x0, lbx, ubx)
        t0, c0 = time.perf_counter(), time.process_time()
        sol = self.solver(x0=x0, lbx=lbx, ubx=ubx, lbg=self.lbg * self.g_scale, ubg=self.ubg * self.g_scale)
        dt, dcpu = time.perf_counter() - t0, time.process_time() - c0
        st = self.solver.stats()
        x = np.array(sol["x"]).ravel()
        gval = np.array(sol["g"]).ravel() / self.g_scale
        lam = np.array(sol["lam_g"]).ravel() * self.g_scale
        nd = len(self.names)
        # Ipopt may leave a variable ~1e-8 outside its bound: the design is reported inside the registry range
        design = {n: float(min(max(v * s, REGISTRY[n].bounds[0]), REGISTRY[n].bounds[1]))
                  for n, v, s in zip(self.names, x[:nd], self.nominal)}
        cons = []
        seen = {}
        for k, name in enumerate(self.gname):
            if name.startswith(("equilibrium", "blocked_load_state", "integrator_eigenpair")):
                continue
            lo, hi = self.lbg[k], self.ubg[k]
            active = (np.isfinite(lo) and abs(gval[k] - lo) <= 1e-6 * max(1, abs(lo))) or \
                     (np.isfinite(hi) and abs(gval[k] - hi) <= 1e-6 * max(1, abs(hi)))
            ck = self.gcorner[k]
            base = name if ck is None else f"{name}@{ck + 1}"
            key = base if base not in seen else f"{base}#{seen[base]}"
            seen[base] = seen.get(base, 0) + 1
            cons.append(dict(name=key, constraint=name, corner=ck, value=float(gval[k]), lower=float(lo),
                             upper=float(hi), multiplier=float(lam[k]), active=bool(active and lo != hi)))
        lam_x = np.array(sol["lam_x"]).ravel()
        for i, n in enumerate(self.names):
            at_lo = abs(x[i] - lbx[i]) <= 1e-7 * max(1, abs(lbx[i]))
            at_hi = abs(x[i] - ubx[i]) <= 1e-7 * max(1, abs(ubx[i]))
            cons.append(dict(name=f"bound:{n}", constraint=f"bound:{n}", corner=None, value=design[n],
                             lower=float(lbx[i] * self.nominal[i]), upper=float(ubx[i] * self.nominal[i]),
                             multiplier=float(lam_x[i]), active=bool(at_lo or at_hi)))
        for k, lay in enumerate(self.layout["corners"]):
            for key, val in lay.items():
                if key.startswith("pole_"):
                    j = self.blocks[val[0]].start
                    if abs(x[j] + self.req.pole_margin) <= 1e-6 * max(1.0, self.req.pole_margin):
                        cons.append(dict(name=f"pole_margin:{key[5:]}@{k + 1}", constraint=f"pole_margin:{key[5:]}",
                                         corner=k, value=float(x[j]), lower=-1e6, upper=-self.req.pole_margin,
                                         multiplier=float(lam_x[j]), active=True))
        m, vol, stall, q, ff, frec, fb = (float(v) for v in self.report_fn(x))
        stall_c, q_c, fslew_c = (np.array(v).ravel() for v in self.corner_fn(x))
        try:
            params = self.params_of(x[:nd])
            slew_c = self.slew_speeds(x)
        except ValueError:
            # a failed solve's last iterate can leave the physical parameter ranges (e.g. the bore below the
            # rod at an infeasible flow limit): reported as such, not raised -- the caller names the violations
            if st.get("success", False):
                raise
            params, slew_c = None, np.full(len(self.corners), math.nan)
        per_corner = []
        for k, c in enumerate(self.corners):
            lay = self.layout["corners"][k]
            row = {"corner": c.to_dict(), "stall_force_n": float(stall_c[k]), "inlet_flow_lpm": float(q_c[k] * 6e4),
                   "slew_speed_m_s": float(slew_c[k]), "slew_margin": self.slew_margin(k),
                   "slew_force_margin_n": float(fslew_c[k]),
                   "slew_speed_required_m_s": (1 + self.slew_margin(k)) * self.req.large_step_m /
                   self.req.step_settling_max_s,
                   "slew_time_s": (float(self.req.large_step_m / slew_c[k]) if slew_c[k] > 0 else math.inf)}
            row.update(self.slew_state_pressures(x, k))
            for rg in self.eq_regimes:
                if f"wc_{rg}" in lay:
                    row[f"gain_crossover_hz_{rg}"] = float(x[self.blocks[lay[f'wc_{rg}']]][0] * 100)
                    row[f"phase_crossover_hz_{rg}"] = float(x[self.blocks[lay[f'w180_{rg}']]][0] * 100)
                if f"pole_{rg}" in lay:
                    row[f"integrator_pole_{rg}"] = float(x[self.blocks[lay[f'pole_{rg}'][0]]][0])
            per_corner.append(row)
        fb_ = float(x[self.blocks["fbw"]][0] * 100)
        aux = dict(moving_mass_kg=m, envelope_volume_m3=vol, stall_force_n=stall, inlet_flow_lpm=q * 6e4,
                   seal_friction_unpressurised_n=ff, recentring_force_n=frec, buckling_load_n=fb,
                   bandwidth_target_hz=fb_ if self.objective == "bandwidth" else self.req.bandwidth_hz,
                   corners=per_corner, worst_stall_corner=int(np.argmin(stall_c)),
                   worst_flow_corner=int(np.argmax(q_c)), x=x)
        if per_corner and "gain_crossover_hz_rest" in per_corner[0]:
            aux["gain_crossover_hz"] = per_corner[0]["gain_crossover_hz_rest"]
            aux["phase_crossover_hz"] = per_corner[0]["phase_crossover_hz_rest"]
        stats = {"iterations": int(st.get("iter_count", -1)), "n_corners": len(self.corners),
                 "regimes": list(self.regimes), "n_variables": int(self.nx), "n_constraints": int(len(self.lbg)),
                 "solve_wall_s": dt, "solve_cpu_s": dcpu,
                 "model_evaluations": {k[7:]: int(v) for k, v in st.items() if k.startswith("n_call_")}}
        return SizingResult(status=st.get("return_status", "unknown"), success=bool(st.get("success", False)),
                            iterations=int(st.get("iter_count", -1)), objective=self.objective,
                            objective_value=float(sol["f"]), design=design, params=params,
                            constraints=cons, aux=aux, solve_time=dt, stats=stats)


def size(requirements=None, objective: str = "mass", springs: str = "caged",
         params: ParameterSet | None = None) -> SizingResult:
    """Optimal sizing with Ipopt: build the NLP for ``requirements`` and solve it once.

    Parameters
    ----------
    requirements : Requirements, path or None
        A :class:`~design.requirements.Requirements`, a TOML file, or ``None`` for the thesis's
        requirements table (``design/requirements_default.toml``).
    objective : {"mass", "volume", "bandwidth"}
        What to minimise (mass, envelope volume) or maximise (closed-loop bandwidth).
    springs : {"caged", "opposed"}
        Centring-spring arrangement (caged: the model's default and the thesis design's).
    params : ParameterSet, optional
        Base parameters the design variables scale.

    Returns
    -------
    SizingResult
        ``success``, ``design`` (design variable → SI value), ``params`` (the sized parameter set),
        ``constraints`` and ``aux``; re-check it with :func:`design.verify`.

    Examples
    --------
    >>> res = size(objective="mass")
    >>> res.success
    True
    """
    from .requirements import Requirements, load_requirements
    req = requirements if isinstance(requirements, Requirements) else load_requirements(requirements)
    if "describing" in req.regimes_margins:
        # the DF margins need the quasi-linear gains of the design: a fixed-point iteration over NLPs
        from .describing import solve_describing
        return solve_describing(req, params=params, objective=objective, springs=springs)[1]
    return SizingProblem(req, params=params, objective=objective, springs=springs).solve()


def max_slew_speed(req, corner: int, corners=None, start=None, params: ParameterSet | None = None,
                   springs: str = "caged") -> dict:
    """The largest large-step slew speed any design reaches at one corner (the max-slew-speed NLP).

    The sizing NLP's constraints (equilibria, bandwidth, margins, poles, inlet flow, stall force, authority,
    buckling, geometry, integral time) at the corners ``corners``, every design variable of ``req.variables``
    free within its bounds, the slew constraint of the other corners off; the objective is the rod speed at
    full jet-pipe deflection at the large step's end position at corner ``corner`` (the moving-rod state of
    §2.3–2.4 with the speed a variable and the force left after springs and running friction ≥ 0).

    Parameters
    ----------
    req : Requirements
    corner : int
        Index into ``req.envelope()`` of the corner whose slew speed is maximised.
    corners : list of int, optional
        Indices of the corners whose constraints hold (default: that corner and the sizing's
        :meth:`SizingProblem.key_corners`).
    start : dict, optional
        Starting design (variable → SI value); default: the staged mass optimum of the same corners without
        the slew constraint.

    Returns
    -------
    dict
        ``success``, ``status``, ``iterations``, ``speed_m_s`` (the maximum), ``step_time_s``
        (large_step_m/speed), ``required_m_s`` ((1 + slew_margin)·large_step_m/step_settling_max_s),
        ``reaches`` (speed ≥ required), ``design``, ``active`` (active constraints and bounds with
        multipliers, corner labels), ``nozzle_pressure_pa`` and ``nozzle_fraction`` (the supply pressure left
        at the nozzle in that state), ``corner_label``, ``result`` (the :class:`SizingResult`).
    """
    import copy
    allc = req.envelope()
    if not 0 <= int(corner) < len(allc):
        raise ValueError(f"corner = {corner!r} is invalid: give an index in [0, {len(allc) - 1}]")
    corner = int(corner)
    if corners is None:
        nominal = Conditions(fluid=req.fluid, temperature=req.temperature, supply_pressure=req.supply_pressure,
                             return_pressure=req.return_pressure)
        corners = [corner] + [k for k in key_corner_indices(allc, nominal) if k != corner]
    else:
        corners = [corner] + [int(k) for k in corners if int(k) != corner]
    r1 = copy.copy(req)
    r1.corners = [allc[k] for k in corners]
    if start is None:
        base = SizingProblem(r1, params=params, springs=springs, slew_constraint=False)
        rs = base._solve(base.initial_guess()) if len(corners) == 1 else None
        if rs is None or not rs.success:
            r0 = copy.copy(r1)
            rs = SizingProblem(r0, params=params, springs=springs, slew_constraint=False).solve(staged=True)
        start = rs.design
    pb = SizingProblem(r1, params=params, springs=springs, objective="slew", slew_corner=0, slew_constraint=False)
    d0 = np.array([start.get(n, pb.nominal[i]) for i, n in enumerate(pb.names)]) / pb.nominal
    x0 = pb.initial_guess(d0)
    # Ipopt's default barrier first: the warm start (small μ) stalled at the speed's lower bound from a start
    # rounded to 6 digits (500 iterations), where the default converged in 68 to the same maximum as from
    # the unrounded start
    res = pb._solve(x0, warm=False)
    if not res.success:
        res = pb._solve(x0, warm=True)
    x = res.aux["x"]
    v = float(x[pb.blocks["vslew"]][0] * SLEW_UNIT)
    v_req = (1 + req.slew_margin) * req.large_step_m / req.step_settling_max_s
    act = []
    for c in res.constraints:
        if c["active"]:
            ck = c.get("corner")
            act.append({"name": c["constraint"], "corner": None if ck is None else corners[ck],
                        "corner_label": None if ck is None else pb.corners[ck].label, "value": c["value"],
                        "multiplier": c["multiplier"]})
    pr = pb.slew_state_pressures(x, 0)
    return {"success": res.success, "status": res.status, "iterations": res.iterations, "speed_m_s": v,
            "step_time_s": req.large_step_m / v if v > 0 else math.inf, "required_m_s": v_req,
            "reaches": bool(res.success and v >= v_req * (1 - 1e-6)), "design": res.design, "active": act,
            "nozzle_pressure_pa": pr["slew_nozzle_pressure_pa"], "nozzle_fraction": pr["slew_nozzle_fraction"],
            "inlet_flow_lpm": pr["slew_inlet_flow_lpm"], "corner": corner, "corner_label": allc[corner].label,
            "corners": corners, "result": res}


def large_step_settling(params, conditions, model_options, step, t_end=0.6):
    """Settling time [s] (2 % band) of a ``step`` [m] on the nonlinear model at ``conditions`` (``None`` if it
    does not settle within ``t_end``): the simulated check of a slew-speed answer."""
    from analysis import Step, simulate
    from analysis.metrics import step_metrics
    r = simulate(Step(step), t_end=t_end, conditions=conditions, params=params, dt_out=2e-5,
                 model_options=model_options, scenario=f"large step {step * 1e3:g} mm")
    ts = step_metrics(r.t, r["x"], step)["settling_time"]
    return float(ts) if math.isfinite(ts) else None
