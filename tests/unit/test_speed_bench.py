"""The scipy comparison of bench/speed.py gets the same model as simulate(): checks of its ODE."""
import numpy as np
import pytest

from bench import cases as C
from bench import speed as B


@pytest.fixture(scope="module")
def ode():
    return B.CasadiOde(C.Setup(C.scenarios()["step"]), compiled=False)


def test_rest_point_of_the_reduced_ode_is_the_equilibrium(ode):
    """At the equilibrium of a zero set point the reduced ODE is at rest (ẋ = 0 up to the rootfinder)."""
    st = C.Setup(C.scenarios()["step"].__class__(0.0))
    o = B.CasadiOde(st, compiled=False)
    rhs, _ = o.problem(0.1)
    xd = rhs(0.0, st.x0)
    assert np.max(np.abs(xd)) < 1e-6 * max(1.0, np.max(np.abs(st.x0)))


def test_reduced_ode_equals_the_dae_with_its_algebraic_solution(ode):
    """ẋ of the reduced ODE = the DAE's ode at the z that zeroes its alg (same equations as IDAS solves)."""
    st = ode.setup
    m = st.model
    rhs, _ = ode.problem(0.1)
    y = st.x0 * (1 + 0.01 * np.sin(np.arange(len(st.x0))))       # off the equilibrium
    t = 0.003
    xd = rhs(t, y)
    u = st.inputs(np.array([t]), 0.0)[:, 0]
    z = ode._keep[5]                                              # the z the last call solved for
    f = m.residual_function()
    ode_v, alg_v = (np.array(v).ravel() for v in f(y, z, u, st.pvec, t))
    assert np.max(np.abs(alg_v)) < 1e-9
    np.testing.assert_allclose(xd, ode_v, rtol=1e-12, atol=1e-12)


def test_exact_jacobian_matches_finite_differences(ode):
    st = ode.setup
    rhs, jac = ode.problem(0.1)
    y = st.x0.copy()
    t = 0.002
    J = jac(t, y)
    f0 = rhs(t, y)
    for j in (st.model.state_names.index("x"), st.model.state_names.index("p1"), 0):
        h = 1e-6 * max(1.0, abs(y[j]))
        yp = y.copy()
        yp[j] += h
        ym = y.copy()
        ym[j] -= h
        fd = (rhs(t, yp) - rhs(t, ym)) / (2 * h)
        scale = np.max(np.abs(fd)) + np.max(np.abs(f0)) + 1e-12
        assert np.max(np.abs(J[:, j] - fd)) < 1e-4 * scale, st.model.state_names[j]
