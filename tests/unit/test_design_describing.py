"""The describing-function regime of the sizing NLP (design/describing.py, issue 11 item 3): the quasi-linear
model against analysis.describing, the gain tables, and the requirement keys ([regimes] describing)."""
import math

import casadi as ca
import numpy as np
import pytest

from design import SizingProblem, load_requirements
from design.describing import (df_crossovers, quasi_linear_gains, regime_label, substituted, table_at)
from design.requirements import DESCRIBING_AMPLITUDES_V, check_describing_amplitudes
from ehsa.cli import main


@pytest.fixture(scope="module")
def nominal_problem():
    req = load_requirements()
    req.corners = []
    return SizingProblem(req)


def test_quasi_linear_rest_open_loop_is_the_df_open_loop(nominal_problem):
    """σ₀ → σ₀', σ₁ → σ₁', K_p, K_i → k_s·K_p, k_s·K_i in the NLP's rest open-loop model (v_err_in → v_fb) at the
    rest equilibrium reproduce analysis.describing's DF open loop to round-off, below and at the saturation of
    the PI output (0.05 V and 0.5 V, where k_s < 1); a k_s or σ₀' off by 2× does not."""
    pb = nominal_problem
    x0 = pb.initial_guess()
    ps = pb.corner_params(x0[pb.blocks["d"]], 0)
    _, mo = pb.models(pb.corners[0].fluid, "rest")
    names = list(mo.param_names)
    w = x0[pb.blocks["w_rest_0"]]
    pv = np.array(mo.parameter_vector(ps), float).ravel()
    lin = pb._lin_fn(mo, "v_err_in", "v_fb")

    def L(f, s0, s1, ks):
        A, B, C, D = (np.array(ca.DM(M)) for M in lin(w, substituted(pv, names, s0, s1, ks)))
        return complex((C @ np.linalg.solve(2j * math.pi * f * np.eye(A.shape[0]) - A, B) + D)[0, 0])
    saw_clip = False
    for amp, freqs in ((0.05, [60.0, 220.0, 430.0]), (0.5, [140.0, 440.0])):
        g = quasi_linear_gains(freqs, amp, pb.corner_conditions[0], pb.params_of(x0[pb.blocks["d"]]))
        for j, f in enumerate(freqs):
            ref = g["ol"][j]
            got = L(f, g["sigma0"][j], g["sigma1"][j], g["k_s"][j])
            assert abs(got / ref - 1) < 1e-9
            saw_clip |= g["k_s"][j] < 0.9
            assert abs(L(f, g["sigma0"][j], g["sigma1"][j], 2 * g["k_s"][j]) / ref - 1) > 0.3
            assert abs(L(f, 2 * g["sigma0"][j], g["sigma1"][j], g["k_s"][j]) / ref - 1) > 1e-3
    assert saw_clip        # the 0.5 V case exercises the chain DF (thesis design: k_s ≈ 0.65 at 138 Hz)


def test_substitution_scales_the_gains_and_replaces_the_seal_parameters():
    names = ["a", "sigma0", "K_p", "sigma1", "K_i"]
    q = substituted(np.array([1.0, 2.0, 3.0, 4.0, 5.0]), names, 20.0, 40.0, 0.5)
    assert q.tolist() == [1.0, 20.0, 1.5, 40.0, 2.5]
    p = ca.MX.sym("p", 5)
    e = ca.Function("e", [p], [substituted(p, names, 20.0, 40.0, 0.5)])
    assert np.array(e([1.0, 2.0, 3.0, 4.0, 5.0])).ravel().tolist() == [1.0, 20.0, 1.5, 40.0, 2.5]


def test_table_interpolates_in_log_frequency_and_clamps_at_the_ends():
    tab = {"f_hz": np.array([10.0, 100.0]), "sigma0": np.array([1.0, 3.0]), "sigma1": np.array([0.0, 2.0]),
           "k_s": np.array([1.0, 0.5])}
    mid = table_at(tab, math.sqrt(10.0 * 100.0))          # halfway in log f
    assert mid == pytest.approx({"sigma0": 2.0, "sigma1": 1.0, "k_s": 0.75})
    assert table_at(tab, 1.0) == pytest.approx({"sigma0": 1.0, "sigma1": 0.0, "k_s": 1.0})
    assert table_at(tab, 1e4) == pytest.approx({"sigma0": 3.0, "sigma1": 2.0, "k_s": 0.5})


def test_df_crossovers_of_a_known_loop():
    """L = 4/(1 + jf)³: |L| = 1 at f = √(4^(2/3) − 1) = 1.2328, phase −180° at f = √3 (|L| = ½)."""
    f = np.geomspace(0.1, 10.0, 400)
    L = 4.0 / (1 + 1j * f) ** 3
    fc, f180 = df_crossovers(f, L)
    assert fc == pytest.approx(math.sqrt(4 ** (2 / 3) - 1), rel=2e-3)
    assert f180 == pytest.approx(math.sqrt(3.0), rel=2e-3)
    assert df_crossovers(f, 0.5 / (1 + 1j * f)) == (None, None)


def test_regime_label():
    assert regime_label(0.05) == "describing0.05V" and regime_label(5) == "describing5V"


# ---- requirement keys ----------------------------------------------------------------------------------

def test_requirement_file_round_trip(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text('[regimes]\nbandwidth = ["sliding"]\nmargins = ["rest", "sliding", "describing"]\n'
                 'describing_amplitudes_v = [0.05, 0.2, 5]\n')
    r = load_requirements(f)
    assert r.regimes_margins == ["rest", "sliding", "describing"]
    assert r.describing_amplitudes_v == [0.05, 0.2, 5.0]
    assert r.regimes() == ["rest", "sliding"]            # the small-signal equilibria of the NLP
    f.write_text('[regimes]\nmargins = ["rest", "describing"]\n')
    r = load_requirements(f)
    assert r.regimes_margins == ["rest", "describing"] and r.describing_amplitudes_v == list(DESCRIBING_AMPLITUDES_V)
    d = load_requirements()                              # the shipped default keeps the NLP without the DF regime
    assert d.regimes_margins == ["rest", "sliding"] and "describing" not in d.regimes_bandwidth


@pytest.mark.parametrize("value,needle", [
    ("[0.0]", r"0\.0 is outside the valid range \(0, 10\] V"),
    ("[-0.1, 0.5]", r"-0\.1 is outside the valid range \(0, 10\] V"),
    ("[0.05, 20.0]", r"20\.0 is outside the valid range \(0, 10\] V"),
    ("[]", r"'regimes.describing_amplitudes_v' = \[\] is invalid; valid: a non-empty list"),
    ('"0.05"', r"'0\.05' is invalid"),
    ('["low"]', r"'low' is outside the valid range"),
    ("[true]", r"True is outside the valid range"),
    ("[0.05, 0.05]", r"repeats an amplitude"),
    ("[nan]", r"nan is outside the valid range"),
])
def test_malformed_amplitude_list_names_key_value_and_range(tmp_path, capsys, value, needle):
    f = tmp_path / "bad.toml"
    f.write_text(f'[regimes]\nmargins = ["rest", "describing"]\ndescribing_amplitudes_v = {value}\n')
    with pytest.raises(ValueError, match="regimes.describing_amplitudes_v") as exc:
        load_requirements(f)
    assert __import__("re").search(needle, str(exc.value)), str(exc.value)
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0] and "describing_amplitudes_v" in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text,needle", [
    ('[regimes]\nmargins = ["rest"]\ndescribing_amplitudes_v = [0.05]\n', "has no 'describing'"),
    ('[regimes]\nmargins = ["describing"]\n', "needs at least one of rest, sliding"),
    ('[regimes]\nbandwidth = ["describing"]\n', "margins only"),
    ('[regimes]\nmargins = ["rest", "describng"]\n', "valid: rest, sliding, describing"),
])
def test_describing_regime_misuse_is_rejected(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=needle):
        load_requirements(f)


def test_check_amplitudes_in_code():
    assert check_describing_amplitudes((0.05, 5)) == [0.05, 5.0]
    with pytest.raises(ValueError, match=r"'regimes.describing_amplitudes_v' = \[10.5\]: 10.5 is outside"):
        check_describing_amplitudes([10.5])


def test_a_failing_df_row_leaves_the_corner_unverified(monkeypatch):
    """verify_corner's DF rows: a DF gain margin below the target (a stand-in for describing_margins) fails the
    corner; one above passes (the linear rows of the registry design as they are)."""
    import importlib
    dv = importlib.import_module("design.verify")       # (design.verify the attribute is the function)
    req = load_requirements()
    req.corners = []
    req.regimes_margins = ["rest", "describing"]
    req.describing_amplitudes_v = [0.05]
    pb = SizingProblem(req)
    ps = pb.params_of(np.ones(len(pb.names)))
    calls = []

    def fake(params, conditions, amplitudes, model_options=None, gm=5.0):
        calls.append(list(amplitudes))
        return {0.05: {"phase_margin_deg": 70.0, "gain_margin_db": gm, "gain_crossover_hz": 100.0,
                       "phase_crossover_hz": 400.0, "all_converged": True}}
    monkeypatch.setattr(dv, "describing_figures", fake)
    rec = dv.verify_corner(pb, ps, 0, run_nonlinear=False)
    rows = {c["name"]: c for c in rec["checks"]}
    assert calls == [[0.05]]
    assert not rows["gain_margin_db:describing0.05V"]["passed"] and rows["phase_margin_deg:describing0.05V"]["passed"]
    assert rec["regimes"]["describing"]["gain_margin_db"] == 5.0 and not rec["linear_ok"]
    monkeypatch.setattr(dv, "describing_figures", lambda *a, **k: fake(*a, gm=8.05, **k))
    rec = dv.verify_corner(pb, ps, 0, run_nonlinear=False)
    assert {c["name"]: c for c in rec["checks"]}["gain_margin_db:describing0.05V"]["passed"]   # within 0.1 dB
