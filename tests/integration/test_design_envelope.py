"""Sizing over the envelope (issue 11): requirements with [envelope]/[regimes], one NLP over every corner,
per-corner verification with a limit-cycle check, the CLI's outputs and failures."""
import copy
import json
import math

import numpy as np
import pytest

from design import SizingProblem, load_requirements, verify
from design.requirements import Corner
from design.verify import limit_cycle
from ehsa.cli import main

COLD = Corner(temperature=233.15, supply_pressure=17e6, return_pressure=0.7e6)
HOT = Corner(temperature=408.15, supply_pressure=20e6, return_pressure=0.3e6)
from design.requirements import DEFAULT_FILE

# the shipped requirements with a two-corner envelope (the cold and the hot end of the table)
SMALL_ENVELOPE = DEFAULT_FILE.read_text().split("\n[envelope]\n")[0] + """
[regimes]
bandwidth = ["sliding"]
margins = ["rest", "sliding"]

[envelope]
corners = [
  { fluid = "MIL-PRF-83282", temperature_c = -40.0, supply_pressure_mpa = 17.0, return_pressure_mpa = 0.7 },
  { fluid = "MIL-PRF-83282", temperature_c = 135.0, supply_pressure_mpa = 20.0, return_pressure_mpa = 0.3 },
]
"""


@pytest.fixture(scope="module")
def req2():
    r = load_requirements()
    r.corners = [COLD, HOT]
    return r


@pytest.fixture(scope="module")
def opt2(req2):
    prob = SizingProblem(req2)
    return prob, prob.solve()


# ---- requirements --------------------------------------------------------------------------------

def test_default_envelope_spans_the_requirements_table():
    r = load_requirements()
    ts = {round(c.temperature - 273.15) for c in r.corners}
    assert {-40, 20, 135} <= ts
    assert {c.supply_pressure for c in r.corners} == {17e6, 20e6}
    assert {c.return_pressure for c in r.corners} == {0.3e6, 0.7e6}
    assert {c.fluid for c in r.corners} == {"MIL-PRF-83282", "MIL-PRF-5606", "MIL-PRF-87257"}
    assert r.regimes() == ["rest", "sliding"]


def test_grid_form_expands_to_the_full_factorial(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text('[envelope]\nfluids = ["MIL-PRF-83282", "MIL-PRF-5606", "MIL-PRF-87257"]\n'
                 'temperatures_c = [-40.0, -10.0, 20.0, 80.0, 135.0]\nsupply_pressures_mpa = [17.0, 20.0]\n'
                 'return_pressures_mpa = [0.3, 0.7]\n')
    r = load_requirements(f)
    assert len(r.corners) == 60 and len(set(r.corners)) == 60
    assert min(c.temperature for c in r.corners) == pytest.approx(233.15)


@pytest.mark.parametrize("text,needle", [
    ("[envelope]\ncorners = [{ temperature_c = -80.0 }]\n", "corner 1"),
    ("[envelope]\ncorners = [{ colour = 'red' }]\n", "colour"),
    ("[envelope]\ncorners = []\n", "non-empty"),
    ("[envelope]\ncorners = [{ supply_pressure_mpa = 0.2 }]\n", "supply_pressure_mpa"),
    ("[regimes]\nbandwidth = ['describing']\n", "nonlinear verification"),
    ("[regimes]\nmargins = []\n", "regimes.margins"),
    ("[wishes]\nfast = true\n", "wishes"),
    ("[dynamics]\nintegral_time_max_s = -1.0\n", "integral_time_max_s"),
])
def test_malformed_envelope_or_regimes_exit_2_with_one_line(tmp_path, capsys, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError, match=needle):
        load_requirements(f)
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0]


# ---- the envelope NLP --------------------------------------------------------------------------------

def test_envelope_optimum_holds_at_every_corner_by_the_analysis_code(opt2):
    prob, res = opt2
    assert res.success, res.status
    ver = verify(prob, res, run_nonlinear=False)
    failed = [c for c in ver["checks"] if not c["passed"]]
    assert not failed, failed
    # both regimes re-linearised at both corners, margins and bandwidth measured there
    for c in ver["corners"]:
        assert set(c["regimes"]) == {"rest", "sliding"}
        assert c["regimes"]["sliding"]["bandwidth_hz"] >= prob.req.bandwidth_hz * 0.99
        for rg in ("rest", "sliding"):
            assert c["regimes"][rg]["gain_margin_db"] >= prob.req.gain_margin_db - 0.1
            assert c["regimes"][rg]["max_pole_real"] < -prob.req.pole_margin


def test_flow_binds_hot_and_stall_binds_cold(opt2):
    """The inlet flow rises with temperature (viscosity falls, Fig. 53); the stall force falls with it and with
    the supply-to-return difference: the NLP's worst corners must be the hot and the cold one."""
    prob, res = opt2
    q = [c["inlet_flow_lpm"] for c in res.aux["corners"]]
    f = [c["stall_force_n"] for c in res.aux["corners"]]
    assert q[1] > q[0] and res.aux["worst_flow_corner"] == 1
    assert f[0] < f[1] and res.aux["worst_stall_corner"] == 0
    assert res.aux["stall_force_n"] == pytest.approx(min(f))


def test_adding_corners_never_lightens_the_design(req2, opt2):
    _, res2 = opt2
    r1 = copy.deepcopy(req2)
    r1.corners = [COLD]
    res1 = SizingProblem(r1).solve()
    assert res1.success
    assert res2.objective_value >= res1.objective_value * (1 - 1e-6)


def test_one_corner_envelope_is_the_single_point_problem():
    r = load_requirements()
    r.corners = []
    a = SizingProblem(r).solve()
    r.corners = [Corner(r.fluid, r.temperature, r.supply_pressure, r.return_pressure)]
    b = SizingProblem(r).solve()
    assert a.success and b.success
    assert b.objective_value == pytest.approx(a.objective_value, rel=1e-6)


def test_integral_action_is_kept_honest(opt2):
    prob, res = opt2
    assert "K_i" in res.design
    assert res.design["K_p"] / res.design["K_i"] <= prob.req.integral_time_max_s * (1 + 1e-6)
    poles = [v for c in res.aux["corners"] for k, v in c.items() if k.startswith("integrator_pole")]
    assert len(poles) == 4 and max(poles) <= -prob.req.pole_margin * (1 - 1e-6)


@pytest.mark.slow
def test_integrator_pole_constraint_moves_the_pole(req2):
    """A pole margin above the optimum's integrator pole must be met (the constraint is in the NLP)."""
    r = copy.deepcopy(req2)
    r.pole_margin = 20.0
    r.integral_time_max_s = 10.0
    res = SizingProblem(r).solve()
    assert res.success, res.status
    poles = [v for c in res.aux["corners"] for k, v in c.items() if k.startswith("integrator_pole")]
    assert max(poles) <= -20.0 * (1 - 1e-6)


# ---- limit-cycle detection ----------------------------------------------------------------------------

def test_limit_cycle_amplitude_from_the_spectrum():
    t = np.linspace(0.0, 0.5, 25001)
    settle = 1.5e-3 * (1 - np.exp(-t / 0.01))
    x = settle + 3e-6 * np.sin(2 * np.pi * 230.0 * t) + 1e-5 * t      # oscillation on a slow creep
    a, f = limit_cycle(t, x)
    assert a == pytest.approx(3e-6, rel=0.03) and f == pytest.approx(230.0, abs=5.0)
    a0, _ = limit_cycle(t, settle + 1e-5 * t)
    assert a0 < 1e-9


# ---- CLI ----------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_size_writes_design_params_that_bode_takes(tmp_path, capsys):
    f = tmp_path / "req.toml"
    f.write_text(SMALL_ENVELOPE)
    out = tmp_path / "o"
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 1          # without the nonlinear re-check the optimum is not called verified
    assert "per corner" in text and "-40 °C" in text and "+135 °C" in text
    summary = json.loads((out / "size.json").read_text())
    assert len(summary["corner_table"]) == 2 and summary["n_corners"] == 2
    params = json.loads((out / "design_params.json").read_text())
    assert set(params) == set(summary["design"])
    rc = main(["bode", "--params", str(out / "design_params.json"), "--temperature", "-20", "--json",
               "--out", str(tmp_path / "b")])
    assert rc == 0


@pytest.mark.slow
def test_flow_limit_below_the_nozzle_minimum_is_infeasible_with_its_corner(tmp_path, capsys):
    f = tmp_path / "req.toml"
    f.write_text(SMALL_ENVELOPE.replace("inlet_flow_lpm_max = 0.45", "inlet_flow_lpm_max = 0.01"))
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "no feasible design" in err and "inlet_flow" in err and "+135 °C" in err


@pytest.mark.slow
def test_default_envelope_sizing_and_nonlinear_verification():
    """The shipped 16-corner envelope: solved, and every linear requirement holds at every corner; the nonlinear
    re-check runs at every corner (its outcome — the cold corners' large-step settling — is reported, see
    docs/design.md)."""
    req = load_requirements()
    prob = SizingProblem(req)
    res = prob.solve()
    assert res.success, res.status
    assert len(res.stats["stages"]) == 3
    ver = verify(prob, res, run_nonlinear=True)
    assert all(c["passed"] for c in ver["checks"]), [c for c in ver["checks"] if not c["passed"]]
    assert ver["nonlinear_completed"]
    assert len(ver["corners"]) == 16
    assert all(not c["limit_cycle"] for c in ver["corners"] if c["corner"]["temperature_c"] > 0)
