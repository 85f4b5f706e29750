"""Describing-function margins inside the sizing NLP (issue 11 item 3): a one-corner optimum where the DF gain
margin at 0.05 V is the active constraint, re-checked by analysis.describing.describing_margins; the
verification's DF rows; `ehsa size` without the DF regime unchanged."""
import json

import pytest

from design import SizingProblem, load_requirements, verify
from design.describing import GAIN_RTOL, solve_describing
from ehsa.cli import main

# one corner (the nominal 20 °C, 17/0.3 MPa point), the printed PI gains kept (so the loop gain is set by the
# geometry and the nozzle), margins in the rest and the DF regime at 0.05 V, GM 10 dB: the mass optimum
# without the DF constraint has a DF gain margin of ≈ 8.2 dB there, so the DF constraint must bind
ONE_CORNER = """
[dynamics]
gain_margin_db = 10.0
[variables]
names = ["D_piston", "d_rod", "L_la", "K_spring", "F_spring0"]
optional = ["d_jet"]
[regimes]
bandwidth = ["sliding"]
margins = ["rest", "describing"]
describing_amplitudes_v = [0.05]
"""


@pytest.fixture(scope="module")
def one_corner(tmp_path_factory):
    f = tmp_path_factory.mktemp("df") / "one.toml"
    f.write_text(ONE_CORNER)
    req = load_requirements(f)
    pb, res = solve_describing(req)
    return req, pb, res


@pytest.fixture(scope="module")
def reference(one_corner):
    """The mass optimum of the same requirements without the DF constraint (round 0 of the iteration)."""
    req = one_corner[0]
    ref = SizingProblem(_without_df(req)).solve()
    assert ref.success
    return ref


@pytest.fixture(scope="module")
def verified(one_corner):
    """design.verify at the DF optimum (linear checks and the DF rows by analysis.describing.describing_margins)."""
    _, pb, res = one_corner
    return verify(pb, res, run_nonlinear=False)


def test_df_gain_margin_is_active_at_the_optimum_and_confirmed_by_the_analysis(one_corner, reference, verified):
    req, pb, res = one_corner
    assert res.success, res.status
    dfi = res.aux["describing"]
    assert dfi["converged"] and dfi["gain_change"] < GAIN_RTOL
    assert len(dfi["rounds"]) >= 2 and not dfi["rounds"][0]["describing"]
    (row,) = dfi["nlp_margins"]
    # the NLP's DF gain margin sits on the 10 dB target, the constraint active with a nonzero multiplier
    assert row["gain_margin_db"] == pytest.approx(10.0, abs=0.1)
    act = {c["name"]: c for c in res.constraints if c["active"]}
    assert "gain_margin:describing0.05V@1" in act and abs(act["gain_margin:describing0.05V@1"]["multiplier"]) > 1e-3
    # the rest regime's gain margin is not the binding one
    gm_rest = next(c for c in res.constraints if c["name"] == "gain_margin:rest@1")
    assert gm_rest["value"] > -10 ** (-10.5 / 20)
    # the constraint costs mass: the round-0 optimum (without it) is lighter and its DF margin is below target
    ref = reference
    assert res.aux["moving_mass_kg"] > ref.aux["moving_mass_kg"] * 1.01
    # the analysis code at the optimum: design.verify's DF row is analysis.describing.describing_margins
    # (fundamental-only, as in the NLP; 160 points 0.1 Hz–2 kHz)
    m = verified["corners"][0]["regimes"]["describing"]["amplitudes"]["describing0.05V"]
    assert m["all_converged"]
    assert m["gain_margin_db"] == pytest.approx(row["gain_margin_db"], abs=0.3)
    assert m["phase_crossover_hz"] == pytest.approx(row["phase_crossover_hz"], rel=0.02)


def _without_df(req):
    import copy
    r = copy.copy(req)
    r.regimes_margins = [x for x in req.regimes_margins if x != "describing"]
    return r


def test_verification_has_the_df_rows(one_corner, verified):
    req, pb, res = one_corner
    ver = verified
    rows = {c["name"]: c for c in ver["corners"][0]["checks"]}
    assert rows["gain_margin_db:describing0.05V"]["passed"]
    assert rows["gain_margin_db:describing0.05V"]["value"] == pytest.approx(10.0, abs=0.3)
    assert "phase_margin_deg:describing0.05V" in rows
    assert ver["corners"][0]["regimes"]["describing"]["gain_margin_db"] == pytest.approx(10.0, abs=0.3)
    assert ver["worst"]["gain_margin_db:describing0.05V"]["passed"]
    assert not any("describing" in f["name"] for f in ver["failing"])


@pytest.mark.slow
def test_verification_fails_the_design_sized_without_the_df_margins(one_corner, reference):
    """The mass optimum without the DF constraint, verified against the same requirements: the DF row fails
    (≈ 10 s CPU: describing_margins extends its bandwidth search to 1 mHz at this design)."""
    req, pb, res = one_corner
    ver0 = verify(pb, reference, run_nonlinear=False)
    assert not ver0["verified"]
    assert any(f["name"] == "gain_margin_db:describing0.05V@1" for f in ver0["failing"])
    row0 = next(c for c in ver0["corners"][0]["checks"] if c["name"] == "gain_margin_db:describing0.05V")
    assert row0["value"] < 10.0 - 0.5


def test_without_the_describing_regime_the_optimum_is_unchanged(one_corner, reference):
    """solve_describing (so size() and ehsa size) with margins only in rest/sliding is the ordinary staged solve:
    the same NLP (no DF variables or constraints) and the same optimum."""
    req = _without_df(one_corner[0])
    r0 = reference
    pb1, r1 = solve_describing(req)
    assert r1.success
    assert pb1.nx == len(r0.aux["x"]) and not any(k.startswith("wc_describing") for k in pb1.blocks)
    assert r1.aux["moving_mass_kg"] == pytest.approx(r0.aux["moving_mass_kg"], rel=1e-9)
    assert not any("describing" in c["name"] for c in r1.constraints)
    assert len(r1.aux["describing"]["rounds"]) == 1


@pytest.mark.slow
def test_cli_size_with_the_describing_regime(tmp_path, capsys):
    f = tmp_path / "one.toml"
    f.write_text(ONE_CORNER)
    out = tmp_path / "o"
    rc = main(["size", "--requirements", str(f), "--no-nonlinear", "--json", "--out", str(out)])
    s = json.loads(capsys.readouterr().out)
    assert rc == 1 and not s["verified"]        # --no-nonlinear: never "verified"
    data = json.loads((out / "size.json").read_text())
    chk = {c["name"]: c for c in data["verification"]["checks"]}
    assert chk["gain_margin_db:describing0.05V@1"]["passed"]
    assert chk["gain_margin_db:describing0.05V@1"]["value"] == pytest.approx(10.0, abs=0.3)
    assert data["describing"]["converged"] and data["stats"]["describing_rounds"] >= 1
    (row,) = data["describing"]["nlp_margins"]
    assert row["gain_margin_db"] == pytest.approx(10.0, abs=0.1)
