"""analysis.linearise.trajectory_point: the small-signal model at the state of a simulated trajectory
(a moving, non-equilibrium point), against the equilibrium linearisation where the run is at rest and
against hand values of the friction rows where the rod slides."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.linearise import closed_loop, linearise, open_loop, trajectory_point
from analysis.margins import frequency_response
from analysis.signals import Ramp, Step, Table
from analysis.simulation import simulate
from ehsa_sym.actuator import moving_mass
from ehsa_sym.parameters import ParameterSet

X0 = 0.15e-3                       # m: past the cage clearance (20 µm), the preload seated
W = 2 * math.pi * np.array([5.0, 50.0, 200.0, 420.0, 1500.0])


@pytest.fixture(scope="module")
def at_rest():
    return simulate(Table((0.0,), (X0,)), t_end=1e-3, dt_out=1e-4, rtol=1e-7, atol=1e-8)   # held at X0


@pytest.fixture(scope="module")
def sliding():
    # a 50 mm/s ramp from the centre: the rod slides at the ramp speed from ≈ 5 ms on
    return simulate(Ramp(2.5e-3, 0.05), t_end=0.03, dt_out=1e-4, rtol=1e-7, atol=1e-8)


def _rel(G_ref, G):
    return float(np.max(np.abs(G / G_ref - 1)))


def test_at_rest_it_is_the_equilibrium_linearisation(at_rest):
    # the run starts at the equilibrium at X0: the sliding-regime model there is closed_loop(regime="sliding")
    cl = linearise(trajectory_point(at_rest, 0.0, "closed", "viscous"), "v_set", "x_volt")
    assert _rel(frequency_response(closed_loop(x_set=X0, regime="sliding"), W), frequency_response(cl, W)) < 1e-6
    ol = linearise(trajectory_point(at_rest, 0.0, "open", "viscous"), "v_err_in", "v_fb")
    assert _rel(frequency_response(open_loop(x_set=X0, regime="sliding"), W), frequency_response(ol, W)) < 1e-6
    # the run's own LuGre law at rest: the bristle folds into x, as in the rest linearisation
    op = trajectory_point(at_rest, 0.0, "closed", "lugre")
    rest = linearise(op, "v_set", "x_volt")
    assert "z_fr" not in rest.state_labels
    assert _rel(frequency_response(closed_loop(x_set=X0), W), frequency_response(rest, W)) < 1e-6
    assert op.residual < 1e-9 and op.x_set == pytest.approx(X0)


def test_moving_point_friction_rows_hand_values(sliding):
    P = sliding.params
    op = trajectory_point(sliding, 0.02, "closed", "lugre")
    v, f_fr = op.signals["v"], op.signals["f_friction"]
    assert v == pytest.approx(0.05, rel=2e-3)                 # sliding at the ramp speed
    sysl = linearise(op, "v_set", "x_volt")
    names = list(sysl.state_labels)
    assert "z_fr" in names                                     # nothing folds at a moving point
    A = sysl.A
    iz, iv = names.index("z_fr"), names.index("v")
    # steady sliding: σ₀·z = g(v) = F − γ·v, so the bristle relaxes at −σ₀·v/g(v) (≈ −2.4e3 1/s)
    g = f_fr - P["b_visc"] * v
    assert A[iz, iz] == pytest.approx(-P["sigma0"] * v / g, rel=1e-3)
    assert A[iz, iz] == pytest.approx(-2.44e3, rel=0.02)
    # the sliding regime's model at the same state: no bristle, the friction acts only through γ,
    # so ∂v̇/∂v = −(γ + c_load)/m (the load's lever damper and the seal's slope; the stops are free)
    ops = trajectory_point(sliding, 0.02, "closed", "viscous")
    syss = linearise(ops, "v_set", "x_volt")
    ns = list(syss.state_labels)
    assert "z_fr" not in ns and len(ns) == len(names) - 1
    m = moving_mass(P, include_load=True)
    assert syss.A[ns.index("v"), ns.index("v")] == pytest.approx(-(P["b_visc"] + P["c_load"]) / m, rel=1e-6)
    # the same physical state in both models (x, jet pipe and pressures are those of the run)
    k = int(np.argmin(np.abs(sliding.t - 0.02)))
    for name in ("x", "x_jp", "p1", "p2", "v_err"):
        assert ops.signals[name] == pytest.approx(sliding[name][k], rel=1e-9, abs=1e-15)
    assert ops.x_set == pytest.approx(sliding["x_set"][k], rel=1e-12)
    # a moving point is not an equilibrium, yet its algebraic equations hold
    assert ops.residual < 1e-8


def test_open_drive_takes_the_error_of_the_run(sliding):
    op = trajectory_point(sliding, 0.02, "open", "viscous")
    k = int(np.argmin(np.abs(sliding.t - 0.02)))
    assert op.u0[op.model.input_names.index("v_err_in")] == pytest.approx(sliding["v_err"][k], rel=1e-12)
    assert op.signals["v_com"] == pytest.approx(sliding["v_com"][k], rel=1e-9)


def test_bad_input(sliding, at_rest):
    with pytest.raises(ValueError, match=r"t = 0.5 s is outside the run, valid range \[0, 0.03\] s"):
        trajectory_point(sliding, 0.5)
    with pytest.raises(ValueError, match="drive 'loop' is unknown"):
        trajectory_point(sliding, 0.01, drive="loop")
    with pytest.raises(ValueError, match="friction_law 'coulomb' is unknown"):
        trajectory_point(sliding, 0.01, friction_law="coulomb")
    viscous_run = simulate(Step(X0), t_end=2e-4, dt_out=1e-4, model_options={"friction_law": "viscous"})
    with pytest.raises(ValueError, match="no state z_fr"):
        trajectory_point(viscous_run, 0.0, friction_law="lugre")
    current_run = simulate(None, t_end=2e-4, dt_out=1e-4, drive="current", drive_value=0.0)
    with pytest.raises(ValueError, match="needs a closed-loop run"):
        trajectory_point(current_run, 0.0)
