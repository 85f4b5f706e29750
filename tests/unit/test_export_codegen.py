"""Unit checks of the export's generated functions and its Radau IIA step (issue 13)."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import casadi as ca
import numpy as np
import pytest

from analysis.export.build import model_description, write_config_header
from analysis.export.codegen import (DEFAULT_OUTPUTS, RADAU_A, RADAU_C, ExportError, build_export_model,
                                     radau_residual, validate_outputs)
from analysis.simulation import get_model
from ehsa_sym.parameters import ParameterSet


@pytest.fixture(scope="module")
def em():
    return build_export_model()


def test_radau_coefficients_order_conditions():
    A = np.array(RADAU_A)
    c = np.array(RADAU_C)
    b = A[-1]                                          # stiffly accurate
    assert np.allclose(A.sum(axis=1), c)               # row sums = nodes
    assert c[-1] == 1.0
    assert b.sum() == pytest.approx(1.0)               # order 1
    assert b @ c == pytest.approx(1 / 2)               # order 2
    assert b @ c ** 2 == pytest.approx(1 / 3)          # order 3
    assert b @ A @ c == pytest.approx(1 / 6)
    assert b @ c ** 3 != pytest.approx(1 / 4)          # not order 4 (two stages: 2s − 1 = 3)


@pytest.mark.parametrize("lam_h", [-0.5, -3.0, -50.0])
def test_radau_step_on_a_linear_dae_is_the_stability_function(lam_h):
    """x' = z, 0 = z − λx: one step multiplies x by R(hλ) = (1 + hλ/3)/(1 − 2hλ/3 + (hλ)²/6)."""
    x, z, u, p, t = (ca.SX.sym(n) for n in ("x", "z", "u", "p", "t"))
    lam = -7.0
    h = lam_h / lam
    fg = ca.Function("fg", [x, z, u, p, t], [z, z - lam * x])
    W = ca.SX.sym("W", 4)
    x0, hh = ca.SX.sym("x0"), ca.SX.sym("h")
    R = radau_residual(fg, W, x0, u, p, t, hh, 1, 1)
    # linear in W: one Newton step from 0 solves it exactly
    J = ca.Function("J", [W, x0, hh], [ca.jacobian(R, W), R])
    Jn, r0 = (np.array(v) for v in J(np.zeros(4), 1.0, h))
    w = np.linalg.solve(Jn, -r0).ravel()
    zh = lam_h
    assert w[2] == pytest.approx((1 + zh / 3) / (1 - 2 * zh / 3 + zh ** 2 / 6), rel=1e-12)
    assert w[3] == pytest.approx(lam * w[2], rel=1e-12)          # algebraic equation at the new point


def test_generated_functions_at_the_stored_equilibrium(em):
    nx, nz = em.nx, em.nz
    F = em.functions
    p = em.params.vector(em.model.param_names)
    u = em.u0
    w = np.concatenate([em.x0, em.z0])
    assert np.max(np.abs(np.array(F["ehsa_ss"](w, u, p)))) < 1e-6
    assert np.max(np.abs(np.array(F["ehsa_g"](em.x0, em.z0, u, p, 0.0)))) < 1e-6
    # at rest the dynamic rates vanish too (the loop is not saturated at x_set = 0)
    assert np.max(np.abs(np.array(F["ehsa_f"](em.x0, em.z0, u, p, 0.0)))) < 1e-4
    # the equilibrium is a fixed point of the implicit step
    W = np.tile(w, len(RADAU_C))
    assert np.max(np.abs(np.array(F["ehsa_irk"](W, em.x0, u, p, 0.0, 1e-5)))) < 1e-8
    # outputs in SI: rod at 0, chamber pressures between return and supply
    y = dict(zip(em.outputs, np.array(F["ehsa_y"](em.x0, em.z0, u, p, 0.0)).ravel()))
    assert abs(y["x"]) < 1e-9
    assert em.params["p_r"] < y["p1"] < em.params["p_s"]
    assert y["q_supply"] > 0
    assert F["ehsa_irkj"].size_out(0) == (len(RADAU_C) * (nx + nz),) * 2


def test_dense_jacobians_match_finite_differences(em):
    F = em.functions
    p = em.params.vector(em.model.param_names)
    u = em.u0
    J = np.array(F["ehsa_gz"](em.x0, em.z0, u, p, 0.0))
    eps = 1e-7
    for k in range(em.nz):
        dz = np.zeros(em.nz)
        dz[k] = eps
        fd = (np.array(F["ehsa_g"](em.x0, em.z0 + dz, u, p, 0.0)) - np.array(F["ehsa_g"](em.x0, em.z0 - dz, u, p, 0.0)))
        assert np.allclose(J[:, k], fd.ravel() / (2 * eps), rtol=1e-5, atol=1e-8)


def test_outputs_are_checked():
    model = get_model()
    assert validate_outputs(model, None) == list(DEFAULT_OUTPUTS)
    with pytest.raises(ExportError, match="'nope' does not exist"):
        validate_outputs(model, ["x", "nope"])
    with pytest.raises(ExportError, match="twice"):
        validate_outputs(model, ["x", "x"])
    with pytest.raises(ExportError, match="input of the FMU"):
        validate_outputs(model, ["x_set"])


def test_model_description_structure(em):
    root = ET.fromstring(model_description(em, "{guid}", "both"))
    svs = root.find("ModelVariables").findall("ScalarVariable")
    names = [v.get("name") for v in svs]
    vrs = [int(v.get("valueReference")) for v in svs]
    assert len(set(names)) == len(names) and len(set(vrs)) == len(vrs)
    assert vrs == list(range(len(vrs)))          # the C wrapper's layout
    for v in svs:
        assert v.get("description")
        if v.get("causality") == "parameter":
            assert v.find("Real").get("start") is not None
    for i, v in enumerate(svs):
        d = v.find("Real").get("derivative")
        if d is not None:
            assert names[int(d) - 1] == "state." + v.get("name")[len("der(state."):-1]
    ders = [int(u.get("index")) for u in root.find("ModelStructure/Derivatives")]
    assert len(ders) == em.nx and all(names[i - 1].startswith("der(") for i in ders)


def test_exported_parameter_values_are_the_start_values(tmp_path):
    em14 = build_export_model(params=ParameterSet().with_values(p_s=14e6))
    root = ET.fromstring(model_description(em14, "{g}", "me"))
    ps = next(v for v in root.iter("ScalarVariable") if v.get("name") == "p_s")
    assert float(ps.find("Real").get("start")) == 14e6
    assert root.find("CoSimulation") is None and root.find("ModelExchange") is not None
    write_config_header(em14, tmp_path / "ehsa_config.h", "{g}")
    txt = (tmp_path / "ehsa_config.h").read_text()
    assert f"#define EHSA_NX {em14.nx}\n" in txt and "14000000.0" in txt
    # the stored equilibrium is the 14 MPa one: its null chamber pressure is below the 17 MPa one
    i_p1 = em14.model.state_names.index("p1")
    em17 = build_export_model()
    assert em14.x0[i_p1] < em17.x0[i_p1]
