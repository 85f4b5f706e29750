"""Per-pipe parameters (issue 12, item 1): jet pipe 2 reads the shared value plus its own deviation."""
import numpy as np
import pytest

from analysis import Step, simulate
from analysis.linearise import operating_point
from ehsa_sym.model import build_model
from ehsa_sym.parameters import PER_PIPE, PIPE_SUFFIX, REGISTRY, ParameterSet


def test_every_per_pipe_parameter_has_a_zero_deviation_entry_appended_after_the_shared_ones():
    names = list(REGISTRY)
    n_dev = len(PER_PIPE)
    assert names[-n_dev:] == [n + PIPE_SUFFIX for n in PER_PIPE]
    for n in PER_PIPE:
        d = REGISTRY[n + PIPE_SUFFIX]
        lo, hi = REGISTRY[n].bounds
        assert d.value == 0.0 and d.bounds == (lo - hi, hi - lo) and d.unit == REGISTRY[n].unit


def test_pipe_values_and_with_pipe_values():
    ps = ParameterSet().with_pipe_values(2, R_coil=520.0)
    assert ps.pipe("R_coil", 1) == 500.0 and ps.pipe("R_coil", 2) == 520.0
    assert ps["R_coil" + PIPE_SUFFIX] == 20.0
    # the shared value moves both pipes (the deviation stays)
    q = ps.with_values(R_coil=600.0)
    assert q.pipe("R_coil", 1) == 600.0 and q.pipe("R_coil", 2) == 620.0
    # setting pipe 1 keeps pipe 2
    r = ps.with_pipe_values(1, R_coil=480.0)
    assert r.pipe("R_coil", 1) == 480.0 and r.pipe("R_coil", 2) == 520.0


def test_a_pipe_2_value_outside_the_registry_range_is_a_value_error_naming_it():
    with pytest.raises(ValueError, match=r"'d_jet_dev2' = 0\.0008 .*outside the valid range \[5e-05, 0\.001\]"):
        ParameterSet({"d_jet_dev2": 8e-4})
    with pytest.raises(ValueError, match="Cd_jet_dev2"):
        ParameterSet({"Cd_jet_dev2": 0.2})


def test_identical_pipes_give_bit_identical_pipe_rates():
    """With zero deviations pipe 2's equations are pipe 1's to the last bit (X + 0.0 == X): at a state where
    both pipes' states are equal, their rates are equal exactly.  (The model with identical pipes was also
    checked bit-identical to the one before per-pipe parameters: same step response and closed-loop A, by
    hash; see docs/montecarlo.md.)"""
    m = build_model()
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, m.x.numel())
    for a, b in (("i_sv1", "i_sv2"), ("x_jp1", "x_jp2"), ("v_jp1", "v_jp2"), ("p_n1", "p_n2")):
        x[m.state_names.index(b)] = x[m.state_names.index(a)]
    z = rng.uniform(0.5, 1.0, m.z.numel())
    z[m.alg_names.index("q_in2")] = z[m.alg_names.index("q_in1")]
    ode, alg = (np.array(v).ravel() for v in m.residual_function()(x, z, m.input_vector(), m.parameter_vector(), 0.0))
    for a, b in (("i_sv1", "i_sv2"), ("x_jp1", "x_jp2"), ("v_jp1", "v_jp2"), ("p_n1", "p_n2")):
        assert ode[m.state_names.index(a)] == ode[m.state_names.index(b)], a
    assert alg[m.alg_names.index("q_in1")] == alg[m.alg_names.index("q_in2")]
    # a deviation breaks the tie
    pv = m.parameter_vector(ParameterSet({"K_f_dev2": 100.0}))
    ode2 = np.array(m.residual_function()(x, z, m.input_vector(), pv, 0.0)[0]).ravel()
    assert ode2[m.state_names.index("v_jp1")] != ode2[m.state_names.index("v_jp2")]


def test_model_parameter_vector_only_grows_at_its_end():
    m = build_model()
    assert m.param_names == list(REGISTRY)
    assert m.p.numel() == len(REGISTRY)


def test_null_offset_mismatch_gives_the_hand_null_bias_current():
    """Pipe 2's receivers 2 µm off its nozzle, pipe 1 centred: at rest with zero rod error the PI integral
    brings the rod to 0 but drives a null-bias current; the two pipes' control flows cancel, so by symmetry
    of each pipe's flow law the effective deflections are opposite: x_jp1 = −(x_jp2 + 2 µm), i.e. each
    armature at −1 µm, which the stroke gain x_jp_max / i_max = 0.104 mm / 10 mA needs −0.0962 mA for."""
    ps = ParameterSet({"x_null_dev2": 2e-6})
    s = operating_point(params=ps).signals
    assert s["x"] == pytest.approx(0.0, abs=1e-12)
    assert s["x_jp1"] == pytest.approx(-(s["x_jp2"] + 2e-6), abs=1e-12)
    gain = REGISTRY["x_jp_max"].value / REGISTRY["i_max"].value     # m/A
    # A_g is calibrated to 5 significant digits for 0.104 mm at 10 mA: the gain holds to ≈ 1e-5
    assert s["i_sv1"] == pytest.approx(-1e-6 / gain, rel=2e-5)
    # and identical pipes have no null bias at all
    s0 = operating_point().signals
    assert abs(s0["i_sv1"]) < 1e-15


def test_coil_resistance_mismatch_splits_the_steady_currents_in_the_inverse_ratio():
    """Both coils see the same drive voltage: steady i_k = k_amp·V / R_k (§2.1), so i₁/i₂ = R₂/R₁."""
    ps = ParameterSet({"x_null_dev2": 2e-6, "R_coil_dev2": 100.0})
    s = operating_point(params=ps).signals
    assert s["i_sv1"] / s["i_sv2"] == pytest.approx(600.0 / 500.0, rel=1e-9)
    assert s["i_sv1"] == pytest.approx(REGISTRY["k_amp"].value * s["v_com"] / 500.0, rel=1e-9)
