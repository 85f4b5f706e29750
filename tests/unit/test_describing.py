"""Describing functions of the loop's nonlinear elements (analysis.describing) against hand values and an
independent time integration; the describing-function loop at a small amplitude against the exact
linearisation at rest."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.simulation import Conditions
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


# ------------------------------------------------------------------------------------------------
# the odd-harmonic balance where the PI output saturates (harmonics > 1)
# ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def balance_parts():
    from analysis.describing import _loop, _ports
    lp = _loop(None, None, None)
    return lp, _ports(lp)


def test_chain_harmonics_of_a_hard_saturation(balance_parts):
    """Far into saturation (U = 100·v_max, stop out of reach) the chain output is a square wave of height
    v_max: fundamental (4/π)·v_max, third harmonic −(1/3) of it; with U3 = 0 the injection is that third
    harmonic and the gain is the saturation DF."""
    import dataclasses

    from analysis.describing import _MultiHarmonic
    lp, pt = balance_parts
    lp = dataclasses.replace(lp, x_lim=1.0)                 # no stop
    mh = _MultiHarmonic(lp, pt, 2 * math.pi * 50, 5.0, 3)
    U = 100 * lp.v_max
    ks, r = mh.chain([U, 0.0])
    assert ks.real == pytest.approx(saturation_df(U, lp.v_max), rel=1e-5)
    assert abs(ks.imag) < 1e-9
    assert r[0].real == pytest.approx(-(4 / math.pi) * lp.v_max / 3, rel=2e-3)
    # a third harmonic in phase with the fundamental flattens u further: smaller gain, still real
    ks3, _ = mh.chain([0.9 * lp.v_max, 0.3 * lp.v_max])
    assert ks3.real < 1.0 and abs(ks3.imag) < 1e-9
    # a quadrature third harmonic makes the gain complex (the phase lead the sine sweep shows at 5 V, 12 Hz)
    ksq, _ = mh.chain([3 * lp.v_max, 1j * lp.v_max])
    assert abs(ksq.imag) > 0.01


def test_receiver_flow_describing_function_limits(balance_parts):
    """Small deflection: the flow DF is the linear flow law (gain 1, no mean-pressure shift).  Deflection
    at the stop with 1 MPa of load pressure: the mean chamber pressures are those of zero mean flow into
    each chamber (mass conservation over a period; checked on an independent, finer grid), the same for
    both chambers of the symmetric actuator, and the fundamental of the flow is the DF gain times the
    linear flow."""
    import casadi as ca

    from analysis.describing import _MultiHarmonic
    lp, pt = balance_parts
    # at 0.5 Hz the coil and armature pass every harmonic of the flow grid unchanged (the chain is
    # quasi-static), so the independent check below can build the deflection from chain_wave
    mh = _MultiHarmonic(lp, pt, 2 * math.pi * 0.5, 5.0, 3)
    names = lp.op.model.state_names
    scale = np.array(lp.op.model.state_scale).ravel()
    X1 = np.zeros(len(names), complex)
    X1[names.index("x_jp1")] = X1[names.index("x_jp2")] = 1e-8 / scale[names.index("x_jp1")]
    X1[names.index("p1")] = 2e3 / scale[names.index("p1")] * 1j
    X1[names.index("p2")] = -X1[names.index("p1")]
    U = [1e-8 / lp.h0, 0.0]
    nq1, nq2, _, dp = mh.flow([X1, 0 * X1], U)
    assert abs(nq1 - 1) < 1e-3 and abs(nq2 - 1) < 1e-3
    assert np.max(np.abs(dp)) < 10.0                          # Pa
    # full deflection (the stop) with 1 MPa of load pressure in quadrature
    big = 150.0
    tf = np.arange(256) * 2 * math.pi / 256
    c1 = 2 * np.mean(mh.chain_wave([big, 0.0], tf) * np.exp(-1j * tf))     # the deflection's fundamental
    assert c1.real == pytest.approx(4 / math.pi * lp.x_lim, rel=0.05)      # ≈ a square wave at the stop
    c3 = 2 * np.mean(mh.chain_wave([big, 0.0], tf) * np.exp(-3j * tf))
    Xb, X3 = X1 * 0, X1 * 0
    Xb[names.index("x_jp1")] = Xb[names.index("x_jp2")] = c1 / scale[names.index("x_jp1")]
    X3[names.index("x_jp1")] = X3[names.index("x_jp2")] = c3 / scale[names.index("x_jp1")]
    Xb[names.index("p1")] = 1e6j / scale[names.index("p1")]
    Xb[names.index("p2")] = -Xb[names.index("p1")]
    nq1, nq2, _, dp = mh.flow([Xb, X3], [big, 0.0])
    assert dp[0] == pytest.approx(dp[1], rel=1e-6) and dp[0] > 3e5
    # independently, on a 4× finer grid, one CasADi call per sample: zero mean flow at the returned mean
    # pressure, and the fundamental equals the DF gain times the linear flow
    f = lp.op.model.signal_function(["q1"])
    th = np.arange(1024) * 2 * math.pi / 1024
    xs = np.asarray(lp.op.x0, float).ravel()[:, None] + (np.outer(Xb, np.exp(1j * th))).real
    xj = mh.chain_wave([big, 0.0], th)
    for n in ("x_jp1", "x_jp2"):                  # the full chain waveform, as the flow DF uses it
        xs[names.index(n)] = xj / scale[names.index(n)]
    xs[names.index("p1")] += dp[0] / scale[names.index("p1")]
    q = np.array([float(f(ca.DM(xs[:, k]), lp.op.z0, lp.op.u0, lp.op.pvec, 0.0)) for k in range(1024)])
    Q1 = 2 * np.mean(q * np.exp(-1j * th))
    assert abs(np.mean(q)) < 1e-3 * abs(Q1)
    # the DF gain acts on the deflection's part of the linear net flow (x_jp columns of Cq): linear flow +
    # (N_q − 1)·deflection part = the nonlinear fundamental
    jp = [names.index("x_jp1"), names.index("x_jp2")]
    lin, lin_jp = pt.Cq[0] @ Xb, pt.Cq[0, jp] @ Xb[jp]
    assert abs(lin + (nq1 - 1) * lin_jp - Q1) < 2e-3 * abs(Q1)
    # at the stop the deflection delivers less flow than the linear law: a gain below 1
    assert 0.8 < abs(nq1) < 0.99


def test_receiver_flow_gain_stays_finite_in_the_quasi_static_limit():
    """The receiver-flow DF is a gain on the deflection's part of the net flow, not on the net flow itself,
    which vanishes as ω → 0 (A·jωX) while its deflection and pressure parts cancel: at −40 °C, 5 V the old
    gain on the net flow ran to |N_q| ≈ 1e7 below 0.03 Hz and the balance did not converge below 0.6 Hz."""
    r = describing_response([0.1, 0.18, 0.32, 0.56, 1.0], 5.0, Conditions(temperature=233.15))
    assert all(r["converged"])
    for d in r["df"]:
        assert d["harmonics"] == 7 and 0.85 < d["flow_gain"] < 0.95       # 0.91 measured
    # highest frequency first, each started from its converged higher neighbour (from the fundamental-only
    # start the balance did not converge at 0.1–0.5 Hz here)
    assert [d["start"] for d in r["df"]] == ["neighbour"] * 4 + ["fundamental"]


def test_harmonics_option():
    """harmonics = 1 is the fundamental-only balance; where the PI output stays below half its nearer limit
    (5 V at 3 Hz: 2.6 V against the 7.2 V that reach the stop) the default gives the same; where it
    saturates (5 V at 12 Hz) the odd harmonics change the in-loop open loop by several dB
    (docs/linearisation.md §8: the sweep sides with the harmonics)."""
    one = describing_response([3.0, 12.0], 5.0, harmonics=1)
    many = describing_response([3.0, 12.0], 5.0)
    assert many["df"][0]["harmonics"] == 1 and many["df"][1]["harmonics"] == 7
    assert many["ol"][0] == one["ol"][0]
    assert abs(20 * np.log10(abs(many["ol"][1] / one["ol"][1]))) > 3.0
    assert many["df"][1]["chain_phase_deg"] > 10.0            # the chain's fundamental leads
    assert 0.9 < many["df"][1]["flow_gain"] < 0.99
    assert all(many["converged"])
    for bad in (0, 2, 17, 3.0):
        with pytest.raises(ValueError, match="harmonics"):
            describing_response([10.0], 1.0, harmonics=bad)


def test_compiled_and_interpreted_flow_maps_agree(balance_parts, monkeypatch):
    """The receiver-flow map of the balance is compiled where a compiler is found; EHSA_COMPILE=0 gives the
    interpreted one, which must give the same flows."""
    from analysis.describing import _FLOW_POINTS, _flow_map
    lp, pt = balance_parts
    rng = np.random.default_rng(1)
    dX = 0.05 * rng.standard_normal((len(pt.rows), _FLOW_POINTS))
    q_default = np.asarray(pt.flows(dX, *pt.constants))
    monkeypatch.setenv("EHSA_COMPILE", "0")
    interpreted = _flow_map(lp.op.model, pt.rows)
    q_interp = np.asarray(interpreted(dX, *pt.constants))
    assert q_interp.shape == (2, _FLOW_POINTS)
    assert np.max(np.abs(q_default - q_interp)) <= 1e-12 * np.max(np.abs(q_interp))


def test_bridge_receiver_model_needs_the_fundamental_only_balance():
    with pytest.raises(ValueError, match="harmonics = 7 needs the momentum receiver model"):
        describing_response([50.0], 5.0, model_options={"receiver_model": "bridge"})
    r = describing_response([50.0], 5.0, model_options={"receiver_model": "bridge"}, harmonics=1)
    assert r["converged"][0] and r["df"][0]["harmonics"] == 1
