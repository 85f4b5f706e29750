"""The small-signal answers do not depend on a smoothing width (issue: physics where it sets the answers).

At rest the seal friction is the LuGre bristle law, which linearises to the physical spring σ₀ and damper
σ₁ + σ₂; every remaining width of the model is numerical.  Halving or doubling each of them (one at a
time, and all together) must leave the linearised margins within 0.5 dB / 2° and the bandwidth within 3 %.
"""
from __future__ import annotations

import numpy as np
import pytest

from analysis.linearise import closed_loop, open_loop, transfer
from analysis.margins import analyse
from ehsa_sym.actuator import moving_mass
from ehsa_sym.parameters import REGISTRY, ParameterSet

# every numerical width or guard of the default model (the tanh width v_coulomb belongs to the tanh law
# only; the laminar cores Re_cr and p_leak_cr are flow physics, not smoothing)
NUMERICAL_WIDTHS = ("w_stop_jp", "w_es", "w_es_force", "w_spring", "w_cage", "w_seal_dp", "w_lugre", "w_sat",
                    "w_err_aw", "k_V_floor")


def _figures(params):
    mo = analyse(open_loop(params=params), loop=True)
    mc = analyse(closed_loop(params=params), loop=False)
    return mo.gain_margin_db, mo.phase_margin_deg, mc.bandwidth_hz


@pytest.fixture(scope="module")
def nominal():
    return _figures(ParameterSet())


def test_the_widths_listed_are_the_registry_numerical_ones():
    for n in NUMERICAL_WIDTHS:
        p = REGISTRY[n]
        assert p.bounds[0] <= 0.5 * p.value and 2 * p.value <= p.bounds[1], n      # both variants are valid


@pytest.mark.parametrize("factor", [0.5, 2.0])
@pytest.mark.parametrize("name", NUMERICAL_WIDTHS + ("all",))
def test_halving_or_doubling_a_width_leaves_margins_and_bandwidth(nominal, name, factor):
    base = ParameterSet()
    names = NUMERICAL_WIDTHS if name == "all" else (name,)
    ps = base.with_values(**{n: factor * base[n] for n in names})
    gm, pm, bw = _figures(ps)
    gm0, pm0, bw0 = nominal
    assert abs(gm - gm0) < 0.5 and abs(pm - pm0) < 2.0 and abs(bw / bw0 - 1) < 0.03, (gm, pm, bw, nominal)


def test_friction_at_rest_is_the_bristle_spring_and_damper():
    """Current drive, rod at rest: m·v̇ = … − (σ₀ + k_load)·x − (σ₁ + σ₂ + c_load)·v (the caged springs act only
    outside their clearance): the A-matrix row of v holds exactly these physical values."""
    P = ParameterSet()
    s = transfer("i_in", "x", drive="current")
    n = s.state_labels
    A = np.asarray(s.A)
    m = float(moving_mass(P, True))
    iv, ix = n.index("v"), n.index("x")
    assert -A[iv, ix] * m == pytest.approx(P["sigma0"] + P["k_load"], rel=1e-6)
    assert -A[iv, iv] * m == pytest.approx(P["sigma1"] + P["b_visc"] + P["c_load"], rel=1e-6)
    # and doubling σ₀ or σ₁ moves them (the friction is not a smoothing width)
    s2 = transfer("i_in", "x", drive="current", params=P.with_values(sigma0=2 * P["sigma0"], sigma1=2 * P["sigma1"]))
    A2 = np.asarray(s2.A)
    assert -A2[iv, ix] * m == pytest.approx(2 * P["sigma0"] + P["k_load"], rel=1e-6)
    assert -A2[iv, iv] * m == pytest.approx(2 * P["sigma1"] + P["b_visc"] + P["c_load"], rel=1e-6)


def _sine_rod(params, t_end=0.06):
    """Rod position of the thesis's 0.5 mm / 50 Hz sine (jet pipe on its stop most of the time) at tight
    tolerances, so that the integrator's error is far below the width effect being measured."""
    from analysis.signals import Sine
    from analysis.simulation import simulate
    return simulate(Sine(0.5e-3, 50.0), t_end=t_end, params=params, rtol=1e-8, atol=1e-8)["x"]


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_jet_pipe_stop_width_does_not_set_the_large_signal_answer(factor):
    """Large signal: halving or doubling w_stop_jp moves the sine's rod by < 0.02 µm (with the former 1 µm
    width: 0.5–1.8 µm within 0.3 s)."""
    base = ParameterSet()
    x0 = _sine_rod(base)
    x1 = _sine_rod(base.with_values(w_stop_jp=factor * base["w_stop_jp"]))
    assert np.max(np.abs(x1 - x0)) < 2e-8, np.max(np.abs(x1 - x0))
