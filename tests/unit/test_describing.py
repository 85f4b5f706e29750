"""Describing functions of the loop's nonlinear elements (analysis.describing) against hand values and an
independent time integration; the describing-function loop at a small amplitude against the exact
linearisation at rest."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.describing import (coulomb_df, describing_margins, describing_response, jet_pipe_chain_df, lugre_df,
                                 saturation_df, static_df)

# LuGre constants of the registry at the centred point (F_st from the seal law at p1 = p2 ≈ 2.4 MPa, 20 °C, 17 MPa)
F_ST, S0, S1, VD, S2, A_ST, V_ST = 18.3924, 1e6, 700.0, 2e-3, 1e-4, 0.2, 0.02


def test_saturation_df_hand_values():
    # N(2) = (2/π)(asin ½ + ½·√¾) = (2/π)(0.5235988 + 0.4330127) = 0.6089978 ; N(a ≤ 1) = 1 ;
    # N → 4/(πa) for a ≫ 1
    assert saturation_df(2.0, 1.0) == pytest.approx(0.6089978, abs=1e-6)
    assert saturation_df(0.5, 1.0) == 1.0
    assert saturation_df(200.0, 10.0) == pytest.approx(4 / (math.pi * 20), rel=1e-3)


def test_coulomb_df_and_bad_input():
    assert coulomb_df(10.0, 0.1) == pytest.approx(4 * 10 / (math.pi * 0.1))
    with pytest.raises(ValueError, match="velocity amplitude"):
        coulomb_df(10.0, 0.0)


def test_static_df_hand_values():
    assert static_df(lambda x: 3.0 * x, 1e-3) == pytest.approx(3.0, rel=1e-9)
    # cubic spring: N = (3/4)·k·X²
    assert static_df(lambda x: 5.0 * x ** 3, 2.0) == pytest.approx(0.75 * 5.0 * 4.0, rel=1e-9)
    with pytest.raises(ValueError, match="X > 0"):
        static_df(lambda x: x, 0.0)


def test_chain_df_limits():
    # neither limit reached: 1 ; saturation only: the saturation DF ; a rigid stop only: a saturation at x_lim
    assert jet_pipe_chain_df(1.0, 10.0, 1e-5, 3.5e4, 1.0, 7e5) == pytest.approx(1.0, abs=1e-6)
    assert jet_pipe_chain_df(30.0, 10.0, 1e-5, 3.5e4, 1.0, 7e5) == pytest.approx(saturation_df(3.0, 1.0), abs=1e-5)
    n = jet_pipe_chain_df(30.0, 1e9, 1e-5, 3.5e4, 1.2e-4, 1e12)
    assert n == pytest.approx(saturation_df(3e-4, 1.2e-4), abs=1e-5)
    # a soft stop gives back part of the overtravel: k_net/(k_net + k_stop) of it
    soft = jet_pipe_chain_df(30.0, 1e9, 1e-5, 3.5e4, 1.2e-4, 3.5e4)
    assert saturation_df(3e-4, 1.2e-4) < soft < 1.0


def test_lugre_df_presliding_limit_is_the_rest_linearisation():
    w = 2 * math.pi * 50
    N = lugre_df(1e-8, w, F_ST, S0, S1, VD, S2, A_ST, V_ST)
    assert N.real == pytest.approx(S0, rel=1e-3)
    assert N.imag / w == pytest.approx(S1 + S2, rel=2e-3)


def test_lugre_df_gross_sliding_is_the_coulomb_damper():
    # X = 2 mm at 50 Hz: V = 0.63 m/s ≫ v_s, the reversal (pre-sliding) zone is ~2F/σ₀ = 37 µm of 4 mm
    w, X = 2 * math.pi * 50, 2e-3
    N = lugre_df(X, w, F_ST, S0, S1, VD, S2, 0.0, V_ST)          # no Stribeck excess: level F_st
    assert N.imag / w == pytest.approx(coulomb_df(F_ST, w * X), rel=0.03)
    # the bristle stiffness is gone (σ₀ = 1e6 N/m at rest); what is left is the lag of the square-wave
    # force behind the reversal, ≈ the reversal angle √(2·(2F/σ₀)/X)/2 ≈ 0.1 rad of the dissipative part
    assert 0.0 < N.real < 0.01 * S0
    assert N.real / N.imag == pytest.approx(0.5 * math.sqrt(2 * (2 * F_ST / S0) / X), rel=0.35)


def _lugre_time_domain(X, w):
    """Independent oracle: integrate the LuGre ODE in time (scipy LSODA) for x = X cos ωt, 4 periods,
    and take the fundamental of the force over the last one (3 periods of run-in)."""
    from scipy.integrate import solve_ivp

    def g(v):
        return F_ST * (1 + A_ST * np.exp(-(v / V_ST) ** 2))

    def rhs(t, z):
        v = -X * w * math.sin(w * t)
        return [v - S0 * abs(v) * z[0] / g(v)]
    T = 2 * math.pi / w
    t = np.linspace(3 * T, 4 * T, 4001)[:-1]
    sol = solve_ivp(rhs, (0, 4 * T), [0.0], method="LSODA", t_eval=t, rtol=1e-10, atol=1e-14, max_step=T / 1000)
    v = -X * w * np.sin(w * t)
    z = sol.y[0]
    zd = v - S0 * np.abs(v) * z / g(v)
    F = S0 * z + S1 * np.exp(-(v / VD) ** 2) * zd + S2 * v
    Fh = 2 * np.mean(F * np.exp(-1j * w * t))
    return Fh / X


@pytest.mark.parametrize("X", [1e-5, 4e-5, 3e-4])
def test_lugre_df_against_time_integration(X):
    w = 2 * math.pi * 40
    ref = _lugre_time_domain(X, w)
    N = lugre_df(X, w, F_ST, S0, S1, VD, S2, A_ST, V_ST)
    assert abs(N - ref) < 5e-3 * abs(ref)


def test_lugre_df_bad_input():
    with pytest.raises(ValueError, match="X > 0"):
        lugre_df(0.0, 1.0, F_ST, S0, S1, VD, S2, A_ST, V_ST)


def test_small_amplitude_describing_response_is_the_rest_linearisation():
    from analysis.linearise import closed_loop, open_loop
    from analysis.margins import frequency_response
    f = np.array([2.0, 50.0, 200.0, 400.0])
    r = describing_response(f, 1e-4)            # 34 nm of rod: deep in pre-sliding, nothing saturates
    assert all(r["converged"])
    T = frequency_response(closed_loop(), 2 * np.pi * f)
    L = frequency_response(open_loop(), 2 * np.pi * f)
    assert np.max(np.abs(r["cl"] / T - 1)) < 2e-3
    assert np.max(np.abs(r["ol"] / L - 1)) < 2e-3
    assert r["mag_db"] == pytest.approx(20 * np.log10(np.abs(T)), abs=0.02)
    ro = describing_response(f, 1e-4, loop="open")
    assert ro["mag_db"] == pytest.approx(20 * np.log10(np.abs(L)), abs=0.02)


def test_large_amplitude_is_rate_limited():
    # 5 V at 100 Hz: the PI output saturates; the rod velocity amplitude is then set by the jet pipe at
    # full deflection: ωX nearly the same at 50 and 100 Hz (rate limit), far below the commanded 5 V
    r = describing_response([50.0, 100.0], 5.0)
    x = np.array([a["x_m"] for a in r["amplitudes"]])
    vel = 2 * np.pi * r["f_hz"] * x
    assert vel[1] == pytest.approx(vel[0], rel=0.03)
    assert r["df"][1]["saturation_gain"] < 0.1
    assert x[1] < 0.2 * 5.0 * 3.35e-3 / 10.0


def test_bad_input():
    with pytest.raises(ValueError, match="amplitude_v"):
        describing_response([10.0], 0.0)
    with pytest.raises(ValueError, match="amplitude_v"):
        describing_response([10.0], 12.0)
    with pytest.raises(ValueError, match="f_hz"):
        describing_response([-1.0], 1.0)
    with pytest.raises(ValueError, match="loop 'jet-pipe'"):
        describing_response([10.0], 1.0, loop="jet-pipe")
    with pytest.raises(ValueError, match="friction_law 'lugre'"):
        describing_response([10.0], 1.0, model_options={"friction_law": "tanh"})
    with pytest.raises(ValueError, match="points"):
        describing_margins(1.0, points=3)


def test_describing_margins_small_amplitude_close_to_rest():
    # at 0.02 V the rod moves 6–25 µm near crossover, approaching the 20 µm pre-sliding range: the bristle
    # stiffness falls and the margins are a little below the rest linearisation's 6.0 dB / 56.6°
    m = describing_margins(0.02, points=60, f_min=50.0, f_max=1000.0)
    assert 5.0 < m["gain_margin_db"] < 6.0
    assert 52.0 < m["phase_margin_deg"] < 56.6
    assert m["all_converged"]
