"""Tolerance files: validation, distributions, reproducible sampling, per-pipe draws (issue 12, item 2)."""
import math

import numpy as np
import pytest

from analysis.tolerances import DEFAULT_FILE, load_tolerances
from ehsa_sym.parameters import PER_PIPE, REGISTRY


def _write(tmp_path, text, name="tol.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("body, match", [
    ('[parameters.foo]\ndistribution="normal"\nsigma=1\nsource="s"', r"parameter 'foo' is unknown"),
    ('[parameters.R_coil]\ndistribution="normal"\nsigma=-1\nsource="s"', r"'R_coil': sigma = -1 is negative"),
    ('[parameters.R_coil]\ndistribution="normal"\nsigma_rel=-0.1\nsource="s"', r"sigma_rel = -0.1 is negative"),
    ('[parameters.R_coil]\ndistribution="uniform"\nlow=10\nhigh=600\nsource="s"',
     r"'R_coil': low = 10 is outside the registry range \[50, 100000\] Ohm"),
    ('[parameters.R_coil]\ndistribution="truncnormal"\nsigma=10\nlow=400\nhigh=2e5\nsource="s"', r"high = 200000 is outside"),
    ('[parameters.R_coil]\ndistribution="uniform"\nlow=600\nhigh=400\nsource="s"', r"low = 600 must be below high = 400"),
    ('[parameters.R_coil]\ndistribution="normal"\nsigma=100\nsource="s"', r"mean ± 6σ .* leaves the registry range"),
    ('[parameters.K_spring]\ndistribution="normal"\nsigma=10\nper_pipe=true\nsource="s"', r"'K_spring' is shared"),
    ('[parameters.R_coil_dev2]\ndistribution="normal"\nsigma=1\nsource="s"', r"pipe deviation; give 'R_coil'"),
    ('[parameters.R_coil]\ndistribution="normal"\nsigma=1', r"'R_coil' needs a source"),
    ('[parameters.R_coil]\ndistribution="gamma"\nsigma=1\nsource="s"', r"distribution = 'gamma' is unknown"),
    ('[parameters.R_coil]\ndistribution="normal"\nsigma=1\nsigmaa=2\nsource="s"', r"unknown key 'sigmaa'"),
    ('[sampling]\nmethod="halton"', r"sampling method = 'halton' is unknown"),
    ('[requirements]\nnull_bias_ma_max=-1', r"requirement 'null_bias_ma_max' = -1 is outside"),
    ('[parameters.R_coil\n', r"is not valid TOML"),
])
def test_bad_tolerance_files_are_one_clear_value_error(tmp_path, body, match):
    with pytest.raises(ValueError, match=match) as exc:
        load_tolerances(_write(tmp_path, body))
    assert len(str(exc.value).splitlines()) == 1


def test_a_missing_file_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_tolerances(tmp_path / "nope.toml")


def test_the_shipped_defaults_load_and_every_entry_has_its_source():
    tol = load_tolerances()
    assert tol.path == str(DEFAULT_FILE)
    assert len(tol.tolerances) >= 8
    for t in tol.tolerances:
        assert t.name in REGISTRY and len(t.source) > 10
        assert not t.per_pipe or t.name in PER_PIPE
    nsd = next(t for t in tol.tolerances if t.name == "NSD")
    # thesis §4.2: NSD_min / NSD_max
    assert (nsd.low, nsd.high, nsd.per_pipe) == (0.1524e-3, 0.2032e-3, True)
    assert "null_bias_ma_max" in tol.requirements


def test_moments_are_the_hand_values(tmp_path):
    tol = load_tolerances(_write(tmp_path, """
[parameters.f_c_seal]
distribution = "uniform"
low = 200.0
high = 300.0
source = "s"
[parameters.R_coil]
distribution = "normal"
sigma_rel = 0.02
source = "s"
[parameters.K_f]
distribution = "truncnormal"
sigma = 1000.0
low = 70730.0
high = 1e6
source = "s"
"""))
    u, n, k = tol.tolerances
    assert u.moments() == pytest.approx((250.0, 100.0 / math.sqrt(12.0)), rel=1e-12)
    assert n.moments() == pytest.approx((500.0, 10.0), rel=1e-12)
    # a normal cut at its mean: half-normal, mean μ + σ·sqrt(2/π), σ·sqrt(1 − 2/π)
    m, s = k.moments()
    assert m == pytest.approx(70730.0 + 1000.0 * math.sqrt(2 / math.pi), rel=1e-9)
    assert s == pytest.approx(1000.0 * math.sqrt(1 - 2 / math.pi), rel=1e-9)


def test_sampling_is_reproducible_per_pipe_and_follows_the_distribution(tmp_path):
    tol = load_tolerances(_write(tmp_path, """
[parameters.d_jet]
distribution = "normal"
sigma = 2e-6
per_pipe = true
source = "s"
[parameters.f_c_seal]
distribution = "uniform"
low = 200.0
high = 300.0
source = "s"
"""))
    assert tol.columns() == [("d_jet", 1), ("d_jet", 2), ("f_c_seal", 0)]
    units, draws, u = tol.sample(256, seed=7)
    units2, draws2, _ = tol.sample(256, seed=7)
    assert np.array_equal(draws, draws2)
    assert not np.array_equal(draws, tol.sample(256, seed=8)[1])
    for ps, row in zip(units[:5], draws[:5]):
        assert ps["d_jet"] == row[0]
        assert ps.pipe("d_jet", 2) == pytest.approx(row[1], rel=1e-15)
        assert ps["f_c_seal"] == row[2]
    # Sobol points: the sample moments land close to the distribution's (QMC error ≪ 1/sqrt(N))
    assert draws[:, 0].mean() == pytest.approx(2.5e-4, abs=0.02 * 2e-6)
    assert draws[:, 1].std() == pytest.approx(2e-6, rel=0.03)
    assert draws[:, 2].min() >= 200.0 and draws[:, 2].max() <= 300.0
    assert draws[:, 2].mean() == pytest.approx(250.0, abs=0.5)
    # the two pipes draw independently
    assert abs(np.corrcoef(draws[:, 0], draws[:, 1])[0, 1]) < 0.1


def test_latin_hypercube_puts_one_point_in_each_stratum(tmp_path):
    tol = load_tolerances(_write(tmp_path, """
[sampling]
method = "lhs"
[parameters.f_c_seal]
distribution = "uniform"
low = 200.0
high = 300.0
source = "s"
"""))
    _, d, _ = tol.sample(20, seed=1)
    strata = np.floor((d[:, 0] - 200.0) / 100.0 * 20).astype(int)
    assert sorted(strata) == list(range(20))
