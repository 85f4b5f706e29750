"""First-order propagation of the gain margin and the stall force (issue 12, round 2): the exact AD
derivatives (implicit-function theorem on the phase crossover and on the blocked-rod equilibrium) against
central finite differences of the kernel's figures (numeric linearisation + analysis.margins, and the
blocked-rod Newton solve): an independent path."""
import math

import pytest

from analysis import montecarlo as amc
from analysis.tolerances import load_tolerances
from design.montecarlo import figure_gradients, first_order
from design.pi_tuning import default_model_options
from ehsa_sym.parameters import ParameterSet

FIGS = ("gain_margin_db_rest", "gain_margin_db_sliding", "stall_force_n")


@pytest.fixture(scope="module")
def grads():
    return figure_gradients(model_options=default_model_options(), regimes=("rest", "sliding"))


@pytest.fixture(scope="module")
def kernel():
    return amc.build_kernel(model_options=default_model_options())


def test_nominal_values_are_the_kernel_figures(grads, kernel):
    f = amc.evaluate_units(kernel, amc.parameter_vectors(kernel, [ParameterSet()]))
    for fig in FIGS:
        assert grads[fig][0] == pytest.approx(f[fig][0], rel=1e-9)
    assert grads["gain_margin_db_sliding"][0] == pytest.approx(5.28, abs=0.005)


@pytest.mark.parametrize("name", ["Cd_jet", "D_piston", "NSD", "i_max", "Cd_jet_dev2"])
def test_gain_margin_and_stall_force_derivatives_equal_central_differences(grads, kernel, name):
    ps = ParameterSet()
    v = ps[name]
    h = 1e-4 * abs(v) if v != 0 else 1e-4 * abs(ps[name[:-len("_dev2")]])
    f = amc.evaluate_units(kernel, amc.parameter_vectors(kernel, [ps.with_values(**{name: v + h}),
                                                                  ps.with_values(**{name: v - h})]))
    for fig in FIGS:
        fd = (f[fig][0] - f[fig][1]) / (2 * h)
        ad = grads[fig][1].get(name, 0.0)
        scale = abs(grads[fig][0]) / abs(v if v != 0 else h / 1e-4)     # |y|/|p|: what a 1 % error would move
        assert ad == pytest.approx(fd, rel=1e-5, abs=1e-7 * scale), (name, fig)
    # a known case: i_max moves the stall force (the current drives the jet pipe) but not the margins
    if name == "i_max":
        assert grads["stall_force_n"][1]["i_max"] > 0
        assert grads["gain_margin_db_rest"][1].get("i_max", 0.0) == 0.0


def test_first_order_sigma_of_the_stall_force_of_one_normal_tolerance(grads, tmp_path):
    """One shared normal tolerance: σ_F = |dF/dCd|·σ, the whole variance from that one draw."""
    p = tmp_path / "one.toml"
    p.write_text('[parameters.Cd_jet]\ndistribution = "normal"\nsigma = 0.01\nsource = "test"\n')
    tol = load_tolerances(p)
    fo = first_order(tol, model_options=default_model_options(), regimes=("sliding",))
    assert fo["stall_force_n"]["sigma"] == pytest.approx(abs(grads["stall_force_n"][1]["Cd_jet"]) * 0.01, rel=1e-9)
    assert fo["gain_margin_db_sliding"]["sigma"] == pytest.approx(
        abs(grads["gain_margin_db_sliding"][1]["Cd_jet"]) * 0.01, rel=1e-9)
    assert fo["stall_force_n"]["contributions"] == [["Cd_jet", pytest.approx(1.0)]]
    assert "gain_margin_db_rest" not in fo
    assert math.isfinite(fo["gain_margin_db_sliding"]["mean"])
