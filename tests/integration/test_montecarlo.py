"""Monte Carlo campaigns (issue 12): kernel figures, an analytic yield, chunking, resume, CLI."""
import json
import math

import numpy as np
import pytest

from analysis import montecarlo as amc
from analysis.executor import Executor, InProcess
from analysis.tolerances import load_tolerances
from design.montecarlo import run_montecarlo, yield_interval
from design.pi_tuning import default_model_options
from ehsa.cli import main
from ehsa_sym.parameters import REGISTRY, ParameterSet

GAIN = REGISTRY["x_jp_max"].value / REGISTRY["i_max"].value        # m of jet-pipe travel per A (§2.2)

ANALYTIC = """
[parameters.x_null]
distribution = "normal"
sigma = 1e-6
source = "test: both pipes' receivers offset alike"
"""


@pytest.fixture(scope="module")
def kernel():
    return amc.build_kernel(model_options=default_model_options())


def test_the_kernel_gives_the_analysis_figures_of_the_nominal_unit(kernel):
    """The serialised Functions reproduce the analysis path (equilibrium → linearise → margins) and the
    static characteristics' stall force."""
    from analysis.static import load_flow
    from ehsa_sym.actuator import piston_area
    from design.sensitivity import evaluate_outputs
    f = amc.evaluate_units(kernel, amc.parameter_vectors(kernel, [ParameterSet()]))
    ref = evaluate_outputs()
    assert f["converged"][0]
    assert f["bandwidth_hz_rest"][0] == pytest.approx(ref["bandwidth"], rel=1e-9)
    assert f["phase_margin_deg_rest"][0] == pytest.approx(ref["phase_margin"], rel=1e-9)
    assert f["gain_margin_db_rest"][0] == pytest.approx(ref["gain_margin_db"], rel=1e-9)
    assert f["inlet_flow_pipe1_lpm"][0] == pytest.approx(ref["inlet_flow"], rel=1e-9)
    assert f["inlet_flow_lpm"][0] == pytest.approx(ref["inlet_flow"], rel=1e-9)      # equal pipes
    assert abs(f["null_bias_ma"][0]) < 1e-12
    # blocked rod at full-scale current vs the static solver (analysis.static: the rod moving at the flow's
    # velocity, x_jp held at x_jp,max): the zero of its load flow, bracketed at ±0.5 % and interpolated,
    # within 0.2 % (the kernel drives the current, the static solver the deflection)
    ps = ParameterSet()
    p_stall = f["stall_force_n"][0] / float(piston_area(ps))
    grid = list(np.linspace(0.0, 0.9 * p_stall, 7)) + [0.995 * p_stall, 1.005 * p_stall]
    q = load_flow(ps["x_jp_max"], grid, params=ps, model_options=default_model_options())["q_load"]
    assert q[-2] > 0 > q[-1]
    p_zero = grid[-2] - q[-2] * (grid[-1] - grid[-2]) / (q[-1] - q[-2])
    assert p_stall == pytest.approx(p_zero, rel=2e-3)


def test_the_kernel_sliding_regime_equals_analysis_linearise_and_the_worst_regime_is_checked(kernel):
    """Sliding regime (the viscous-friction model, its own serialised residual and Jacobians) against
    analysis.linearise.open_loop/closed_loop(regime="sliding") + analysis.margins, to 1e-9; the plain figures
    are the worst regime's (the nominal unit: sliding is the less damped, GM 5.28 dB, PM 49.37°)."""
    from analysis import linearise, margins
    opts = default_model_options()
    f = amc.evaluate_units(kernel, amc.parameter_vectors(kernel, [ParameterSet()]))
    ol = margins.analyse(linearise.open_loop(model_options=opts, regime="sliding"), loop=True)
    cl = margins.analyse(linearise.closed_loop(model_options=opts, regime="sliding"), loop=False)
    assert f["phase_margin_deg_sliding"][0] == pytest.approx(ol.phase_margin_deg, rel=1e-9)
    assert f["gain_margin_db_sliding"][0] == pytest.approx(ol.gain_margin_db, rel=1e-9)
    assert f["bandwidth_hz_sliding"][0] == pytest.approx(cl.bandwidth_hz, rel=1e-9)
    assert f["gain_margin_db_sliding"][0] == pytest.approx(5.28, abs=0.005)
    assert f["phase_margin_deg_sliding"][0] == pytest.approx(49.37, abs=0.005)
    for k in amc.REGIME_FIGURES:
        assert f[k][0] == min(f[f"{k}_rest"][0], f[f"{k}_sliding"][0])
    assert f["bandwidth_hz"][0] == f["bandwidth_hz_rest"][0]         # the sliding loop is faster (485 Hz)
    assert f["phase_margin_deg"][0] == f["phase_margin_deg_sliding"][0]


def test_a_kernel_of_one_regime_has_only_its_figures():
    k = amc.build_kernel(model_options=default_model_options(), regimes=("sliding",))
    f = amc.evaluate_units(k, amc.parameter_vectors(k, [ParameterSet()]))
    assert "phase_margin_deg_rest" not in f
    assert f["phase_margin_deg"][0] == f["phase_margin_deg_sliding"][0]
    with pytest.raises(ValueError, match="regime 'describing' is unknown; valid: rest, sliding"):
        amc.check_regimes(["rest", "describing"])


def test_a_pipe_mismatch_moves_the_figures_of_that_unit_only(kernel):
    units = [ParameterSet(), ParameterSet({"x_null_dev2": 2e-6}), ParameterSet()]
    f = amc.evaluate_units(kernel, amc.parameter_vectors(kernel, units))
    assert f["null_bias_ma"][1] == pytest.approx(-1e-6 / GAIN * 1e3, rel=2e-5)
    assert f["null_bias_ma"][0] == f["null_bias_ma"][2]
    assert f["bandwidth_hz"][0] == f["bandwidth_hz"][2]


def test_yield_matches_the_analytic_case_of_one_normal_parameter(tmp_path):
    """Shared null offset s ~ N(0, 1 µm): both armatures sit at −s, so the null bias is −s/GAIN exactly and
    |bias| ≤ 1 µm/GAIN passes with probability 2Φ(1) − 1 = 0.6827.  First order is exact here."""
    p = tmp_path / "tol.toml"
    p.write_text(ANALYTIC)
    limit = 1e-6 / GAIN * 1e3
    n = 32
    rep = run_montecarlo(n, str(p), seed=5, limits={"null_bias_ma_max": limit})
    exact = math.erf(1 / math.sqrt(2))
    assert rep["pass_fraction"] == {"null_bias_ma_max": rep["yield"]}
    assert abs(rep["yield"] - exact) <= 2.0 / n              # scrambled Sobol in 1-D: stratified
    lo, hi = rep["yield_ci"]
    assert lo <= exact <= hi
    fo = rep["first_order"]["null_bias_ma"]
    assert fo["sigma"] == pytest.approx(1e-6 / GAIN * 1e3, rel=1e-4)
    assert fo["sample_sigma"] == pytest.approx(fo["sigma"], rel=0.1)
    assert fo["contributions"][0] == ["x_null", pytest.approx(1.0)]
    # the sample ranks the offset as the driver of failing
    assert rep["drivers"]["all"] == [] or rep["drivers"]["all"][0][0] == "x_null"


def test_clopper_pearson_interval_hand_values():
    # k = 0: upper limit 1 − 0.025^(1/n); k = n: lower limit 0.025^(1/n)
    assert yield_interval(0, 10) == pytest.approx((0.0, 1 - 0.025 ** 0.1), rel=1e-9)
    assert yield_interval(10, 10) == pytest.approx((0.025 ** 0.1, 1.0), rel=1e-9)
    lo, hi = yield_interval(5, 10)
    assert lo == pytest.approx(0.187086, abs=1e-5) and hi == pytest.approx(0.812914, abs=1e-5)


SMALL = """
[parameters.x_null]
distribution = "normal"
sigma = 1e-6
per_pipe = true
source = "test"
[parameters.Cd_jet]
distribution = "normal"
sigma_rel = 0.02
per_pipe = true
source = "test"
[parameters.K_f]
distribution = "normal"
sigma_rel = 0.03
per_pipe = true
source = "test"
"""


@pytest.fixture(scope="module")
def small_tol(tmp_path_factory):
    p = tmp_path_factory.mktemp("tol") / "small.toml"
    p.write_text(SMALL)
    return load_tolerances(p)


@pytest.fixture(scope="module")
def reference(small_tol, tmp_path_factory):
    return run_montecarlo(10, small_tol, seed=11, chunk_size=4, out=tmp_path_factory.mktemp("ref"), propagate=False)


def _units(rep):
    return [{k: v for k, v in u.items()} for u in rep["units"]]


def test_the_numbers_do_not_depend_on_the_chunking(small_tol, reference):
    rep = run_montecarlo(10, small_tol, seed=11, chunk_size=3, propagate=False)
    assert _units(rep) == _units(reference)
    assert rep["yield"] == reference["yield"] and rep["percentiles"] == reference["percentiles"]


class _Interrupted(Exception):
    pass


class _StopsAfter(Executor):
    """Runs in process and dies (as a Ctrl-C would) after ``k`` tasks."""

    def __init__(self, k):
        self.k = k

    def map(self, fn, shared, tasks, on_result):
        for i, t in enumerate(tasks):
            if i == self.k:
                raise _Interrupted()
            on_result(i, fn(shared, t))


def test_an_interrupted_campaign_resumes_to_the_same_results(small_tol, reference, tmp_path):
    out = tmp_path / "mc"
    with pytest.raises(_Interrupted):
        run_montecarlo(10, small_tol, seed=11, chunk_size=4, out=out, executor=_StopsAfter(2), propagate=False)
    chunks = sorted(p.name for p in (out / "chunks").iterdir())
    assert chunks == ["chunk_000000.json", "chunk_000001.json"]            # whole files only
    seen = []

    class _Counting(InProcess):
        def map(self, fn, shared, tasks, on_result):
            seen.extend(t["index"] for t in tasks)
            super().map(fn, shared, tasks, on_result)

    rep = run_montecarlo(10, small_tol, seed=11, chunk_size=4, out=out, resume=True, executor=_Counting(),
                         propagate=False)
    assert seen == [2]                                                    # only the missing chunk ran
    assert _units(rep) == _units(reference)
    # a different campaign does not resume from these chunks
    with pytest.raises(ValueError, match="cannot resume: .* differs in .*seed"):
        run_montecarlo(10, small_tol, seed=12, chunk_size=4, out=out, resume=True, propagate=False)


def test_cli_json_and_bad_input(tmp_path, capsys):
    tol = tmp_path / "small.toml"
    tol.write_text(SMALL)
    out = tmp_path / "cli"
    assert main(["montecarlo", "--samples", "4", "--tolerances", str(tol), "--seed", "3", "--out", str(out),
                 "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("samples", "seed", "yield", "yield_ci", "pass_fraction", "percentiles"):
        assert key in d
    assert d["samples"] == 4 and d["seed"] == 3
    assert set(d["pass_fraction"]) >= {"bandwidth_hz_min", "phase_margin_deg_min", "null_bias_ma_max"}
    assert (out / "montecarlo.md").exists() and (out / "hist_null_bias_ma.png").exists()
    assert d["regimes"] == ["rest", "sliding"]
    for reg in ("rest", "sliding"):                                    # per-regime figures in the percentiles
        assert d["percentiles"][f"gain_margin_db_{reg}"]["n"] == 4
    assert d["percentiles"]["gain_margin_db"]["p50"] <= d["percentiles"]["gain_margin_db_rest"]["p50"]
    assert main(["montecarlo", "--samples", "4", "--regimes", "rest,bogus", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "regime 'bogus' is unknown" in err[0]
    bad = tmp_path / "bad.toml"
    bad.write_text('[parameters.R_coil]\ndistribution = "normal"\nsigma = -2.0\nsource = "x"\n')
    assert main(["montecarlo", "--samples", "4", "--tolerances", str(bad), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sigma = -2 is negative" in err[0]
    assert not (tmp_path / "b").exists()                                   # before any work
    assert main(["montecarlo", "--samples", "4", "--scheduler", "not-an-address"]) == 2
    assert "not an address" in capsys.readouterr().err


def test_the_describing_regime_of_a_chunk_is_describing_margins_and_enters_the_worst_regime(kernel):
    """--describing: a chunk's <figure>_describing<A> of the nominal unit are analysis.describing's
    describing_margins at that amplitude (to 1e-9), and the plain (worst-regime) figures take them in."""
    from analysis.describing import describing_margins
    from analysis.simulation import Conditions
    pv = amc.parameter_vectors(kernel, [ParameterSet()])
    plain = amc.evaluate_chunk(kernel, {"index": 0, "start": 0, "pvecs": pv})
    res = amc.evaluate_chunk(kernel, {"index": 0, "start": 0, "pvecs": pv, "describing": [0.02, 0.2]})
    for a in (0.02, 0.2):
        d = describing_margins(a, conditions=Conditions(), params=ParameterSet(),
                               model_options=default_model_options())
        assert res[f"gain_margin_db_describing{a:g}"][0] == pytest.approx(d["gain_margin_db"], rel=1e-9)
        assert res[f"phase_margin_deg_describing{a:g}"][0] == pytest.approx(d["phase_margin_deg"], rel=1e-9)
        assert res[f"bandwidth_hz_describing{a:g}"][0] == pytest.approx(d["bandwidth_hz"], rel=1e-9)
    for key in ("gain_margin_db", "phase_margin_deg", "bandwidth_hz"):
        worst = min([plain[key][0]] + [res[f"{key}_describing{a:g}"][0] for a in (0.02, 0.2)])
        assert res[key][0] == pytest.approx(worst, rel=1e-12)
    # at 0.02 V the describing loop is near the rest linearisation but below it (docs/linearisation.md §8)
    assert res["gain_margin_db_describing0.02"][0] < plain["gain_margin_db_rest"][0]
    assert res["gain_margin_db_describing0.2"][0] == pytest.approx(8.4, abs=0.1)
