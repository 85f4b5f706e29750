"""On-demand signals of SimulationResult and the bracketed root finder of the equilibrium guess."""
import math

import numpy as np
import pytest

from analysis import simulation as S
from analysis.signals import Step


@pytest.fixture(scope="module")
def run():
    return S.simulate(Step(1e-3), t_end=0.01, dt_out=1e-4, chunk=0.005)


def test_lazy_signals_equal_the_signal_function_at_every_point(run):
    m = S.get_model(drive="closed", fluid=S.Conditions().fluid)
    names = m.signal_names()
    assert run.names == names and len(run.signals) == len(names)
    f = m.signal_function()
    pvec = m.parameter_vector(run.params)
    for k in (0, 37, len(run.t) - 1):
        x = run.states[:, k] / m.state_scale
        z = run.alg[:, k] / m.alg_scale
        u = m.input_vector(x_set_c0=1e-3)
        u[m.input_names.index("scas")] = 1.0
        vals = f(x, z, u, pvec, run.t[k])
        for name, v in zip(names, vals):
            assert run[name][k] == pytest.approx(float(v), rel=1e-12, abs=1e-300), name


def test_state_signals_are_the_integrated_states(run):
    m = S.get_model(drive="closed", fluid=S.Conditions().fluid)
    i = m.state_names.index("x")
    assert np.array_equal(run["x"], run.states[i])
    assert "x" in run and "no_such_signal" not in run
    with pytest.raises(KeyError):
        run["no_such_signal"]


def test_dict_of_signals_and_csv_still_work(run, tmp_path):
    d = dict(run.signals)
    assert set(d) == set(run.names) and all(len(v) == len(run.t) for v in d.values())
    run.to_csv(tmp_path / "r.csv", names=["x", "v_err"])
    data = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1)
    assert data.shape == (len(run.t), 3)
    np.testing.assert_allclose(data[:, 1], run["x"], rtol=1e-8, atol=1e-15)


@pytest.mark.parametrize("f, a, b, root", [
    (lambda x: x ** 3 - 2.0, 0.0, 2.0, 2.0 ** (1 / 3)),
    (lambda x: math.cos(x) - x, 0.0, 1.0, 0.7390851332151607),
    (lambda x: math.exp(x) - 1e-6, -20.0, 0.0, math.log(1e-6)),
    (lambda x: (x - 1e-9) * 1e12, 0.0, 1.0, 1e-9),             # a root at the very edge of the bracket
])
def test_bracketed_root_finds_known_roots(f, a, b, root):
    x = S._bracketed_root(f, a, b, xtol=1e-16, rtol=1e-12)
    assert x == pytest.approx(root, rel=1e-11, abs=1e-16)


def test_bracketed_root_rejects_a_bracket_without_a_sign_change():
    with pytest.raises(ValueError, match="does not change sign"):
        S._bracketed_root(lambda x: x * x + 1, -1.0, 1.0)
