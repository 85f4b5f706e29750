"""Sizing with Ipopt: optimum re-checked by the analysis code, monotone trade-offs, clear failures."""
import copy
import json
import subprocess
import sys

import pytest

from ehsa.cli import main
from design import SizingProblem, load_requirements, pareto_front, verify


@pytest.fixture(scope="module")
def req():
    """The shipped requirements at the nominal operating point alone (the envelope: test_design_envelope.py)."""
    r = load_requirements()
    r.corners = []
    # as `ehsa size --single-point`: D_pipe (sized for the cold corners' supply flow) held at its value -- at
    # 20 °C alone it only duplicates the nozzle's throttling (the bandwidth objective then ran out of iterations)
    r.variables = [v for v in r.variables if v != "D_pipe"]
    return r


@pytest.fixture(scope="module")
def mass_opt(req):
    prob = SizingProblem(req, objective="mass")
    return prob, prob.solve()


def test_optimum_satisfies_every_constraint_when_rechecked(mass_opt):
    prob, res = mass_opt
    assert res.success, res.status
    ver = verify(prob, res, run_nonlinear=True)
    failed = [c for c in ver["checks"] if not c["passed"]]
    assert not failed, failed
    assert ver["nonlinear_completed"] and ver["verified"]
    assert ver["bandwidth_hz"] >= prob.req.bandwidth_hz * 0.99


def test_optimum_is_lighter_than_the_thesis_design(mass_opt):
    prob, res = mass_opt
    thesis = prob.report_fn(prob.initial_guess())
    assert res.aux["moving_mass_kg"] < float(thesis[0])


@pytest.mark.parametrize("field,relaxed", [("stall_force_min", 120.0), ("bandwidth_hz", 20.0),
                                           ("inlet_flow_lpm_max", 0.5)])
def test_relaxing_a_constraint_never_worsens_the_objective(req, mass_opt, field, relaxed):
    _, res = mass_opt
    r2 = copy.deepcopy(req)
    setattr(r2, field, relaxed)
    res2 = SizingProblem(r2, objective="mass").solve(res.aux["x"])
    assert res2.success
    assert res2.objective_value <= res.objective_value * (1 + 1e-6) + 1e-9


def test_pareto_front_is_monotone(req):
    front = pareto_front(req, [10.0, 20.0, 30.0, 38.0], objective="mass")
    ok = [p for p in front if p["success"]]
    assert len(ok) >= 3
    objs = [p["objective"] for p in ok]
    assert all(b >= a * (1 - 1e-6) for a, b in zip(objs, objs[1:]))


def test_bandwidth_objective_beats_the_fixed_target(req):
    res = SizingProblem(req, objective="bandwidth").solve()
    assert res.success and res.aux["bandwidth_target_hz"] > req.bandwidth_hz


def test_infeasible_target_exits_1_naming_the_limiting_constraint(tmp_path, capsys):
    f = tmp_path / "req.toml"
    # the momentum receivers reach ≈ 400 Hz at rest (docs/design.md): 1 kHz is out of reach
    f.write_text("[dynamics]\nbandwidth_hz = 1000.0\n[variables]\nnames = ['D_piston','d_rod','L_la','K_spring','F_spring0']\n"
                 "optional = ['d_jet']\n")
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 1
    assert "no feasible design" in err and "limiting constraint" in err


@pytest.mark.parametrize("text,needle", [
    ("[force]\nstall_force_min = -5.0\n", "stall_force_min"),
    ("[bounds]\nD_piston = [0.02, 0.01]\n", "lower"),
    ("[dynamics]\nbandwidth_hz = 'fast'\n", "bandwidth_hz"),
    ("[variables]\nnames = ['colour']\n", "colour"),
    ("this is not toml = = \n", "TOML"),
])
def test_bad_requirements_exit_2_with_one_line(tmp_path, capsys, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    rc = main(["size", "--requirements", str(f), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0]


def test_cli_size_json_keys(tmp_path):
    r = subprocess.run([sys.executable, "-m", "ehsa", "size", "--single-point", "--no-nonlinear", "--json", "--out",
                        str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 1, r.stderr        # not verified without the nonlinear re-check
    d = json.loads(r.stdout)
    for k in ("status", "design", "bandwidth_hz", "phase_margin_deg", "gain_margin_db", "inlet_flow_lpm", "verified",
              "active_constraints", "iterations"):
        assert k in d
    assert d["verified"] is False and d["linear_verified"] is True and set(d["design"]) >= {"D_piston", "d_rod", "L_la", "K_spring", "F_spring0"}
    assert (tmp_path / "design_report.md").exists() and (tmp_path / "design_params.json").exists()
