"""The exported FMU and C code checked by a tool no one here wrote (FMPy) against our IDAS result (issue 13).

Tolerances of the issue: rod position within 1 % of the commanded stroke over the run (the 1.5 mm step;
the sine's 1 mm peak to peak), chamber pressures within 2 % of the supply pressure.  The FMU is built
once per module.
"""
from __future__ import annotations

import os
import subprocess
import zipfile
import xml.etree.ElementTree as ET

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
from fmpy.validation import validate_fmu  # noqa: E402

from analysis.export import ExportError, export_c, export_fmu  # noqa: E402
from analysis.signals import Sine, Step  # noqa: E402
from analysis.simulation import Conditions, simulate  # noqa: E402

STEP = 1.5e-3
PS = 17e6
T_STEP = 0.2          # s: the step has settled (2 % band) within ≈ 20 ms; the run goes ten times longer


def _max_err(res_fmu, ref, name):
    return float(np.max(np.abs(res_fmu[name] - np.interp(res_fmu["time"], ref.t, ref[name]))))


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    """Built as a new user would: ``ehsa export fmu --out ...`` (registry defaults, both interfaces)."""
    out = tmp_path_factory.mktemp("fmu") / "ehsa.fmu"
    p = _cli("fmu", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"wrote {out}") and "Model Exchange + Co-Simulation" in p.stdout
    return str(out)


@pytest.fixture(scope="module")
def ref_step():
    return simulate(Step(STEP), t_end=T_STEP, dt_out=1e-4)


def _step_input(t_end):
    # the set point is 1.5 mm from t = 0 on; the FMU starts at rest at x_set_init = 0 (as simulate does)
    return np.array([(0.0, STEP), (t_end, STEP)], dtype=[("time", float), ("x_set", float)])


def _run(fmu, kind, t_end, **kw):
    opts = dict(relative_tolerance=1e-6) if kind == "ModelExchange" else {}
    opts.update(kw)
    return fmpy.simulate_fmu(fmu, fmi_type=kind, stop_time=t_end, output_interval=1e-4,
                             output=["x", "p1", "p2", "i_sv", "x_jp", "q_supply"], **opts)


def test_fmu_validates(fmu):
    assert validate_fmu(fmu) == []


def test_model_description_declares_the_issue_interface(fmu):
    md = fmpy.read_model_description(fmu)
    by = {v.name: v for v in md.modelVariables}
    assert md.fmiVersion == "2.0"
    assert md.modelExchange is not None and md.coSimulation is not None
    for name in ("x_set", "scas"):
        assert by[name].causality == "input"
    assert by["x_set"].unit == "m"
    for name, unit in (("x", "m"), ("i_sv", "A"), ("x_jp", "m"), ("p1", "Pa"), ("p2", "Pa"), ("q_supply", "m3/s")):
        assert by[name].causality == "output" and by[name].unit == unit
    from design import load_requirements
    for name in ["p_s", "p_r", "T", "K_p", "K_i", "v_fb_max", "L_la"] + list(load_requirements().variables):
        assert by[name].causality == "parameter" and by[name].variability == "tunable", name
    for v in md.modelVariables:
        assert v.description and v.unit, v.name           # every variable with its unit and description
    assert by["scas"].unit == "1" and by["air_fraction"].unit == "1"
    states = [v for v in md.modelVariables if v.name.startswith("state.")]
    assert len(md.derivatives) == len(states) == 19
    with zipfile.ZipFile(fmu) as z:
        assert "binaries/linux64/ehsa.so" in z.namelist()
        root = ET.fromstring(z.read("modelDescription.xml"))
    units = {u.get("name") for u in root.iter("Unit")}
    assert {v.unit for v in md.modelVariables if v.unit} <= units


@pytest.mark.parametrize("kind", ["ModelExchange", "CoSimulation"])
def test_step_matches_idas(fmu, ref_step, kind):
    r = _run(fmu, kind, T_STEP, input=_step_input(T_STEP))
    assert len(r) == round(T_STEP / 1e-4) + 1
    assert _max_err(r, ref_step, "x") <= 0.01 * STEP
    for p in ("p1", "p2"):
        assert _max_err(r, ref_step, p) <= 0.02 * PS
    # the FMU itself reaches the set point within 1 % (an oracle independent of IDAS: the PI loop's integral
    # action; seal friction holds the rod ≈ 8 µm short at 0.2 s)
    assert abs(r["x"][-1] - STEP) <= 0.01 * STEP
    assert r["x"][0] == pytest.approx(0.0, abs=1e-9)


def test_supply_pressure_is_tunable(fmu, ref_step):
    ps = 12e6
    ref = simulate(Step(STEP), t_end=0.05, dt_out=1e-4, conditions=Conditions(supply_pressure=ps))
    r = _run(fmu, "ModelExchange", 0.05, input=_step_input(0.05), start_values={"p_s": ps})
    assert _max_err(r, ref, "x") <= 0.01 * STEP
    for p in ("p1", "p2"):
        assert _max_err(r, ref, p) <= 0.02 * ps
    # and it did follow: the 17 MPa run differs by far more than the tolerance (chamber null pressure)
    r17 = np.interp(r["time"], ref_step.t, ref_step["p1"])
    assert np.max(np.abs(r["p1"] - r17)) > 0.05 * PS


@pytest.mark.parametrize("kind", ["ModelExchange", "CoSimulation"])
def test_scas_off_and_load_step_match_idas(fmu, kind):
    """The SCAS command and the external-force input: valves shut at 30 ms, a 200 N load step at 60 ms."""
    from analysis.simulation import ScasSchedule
    t_end = 0.1
    ref = simulate(Step(STEP), t_end=t_end, dt_out=1e-4, scas=ScasSchedule(((0.03, False),)),
                   f_ext=lambda t: np.where(np.asarray(t) >= 0.06, 200.0, 0.0))
    rows = [(0.0, STEP, 1.0, 0.0), (0.03, STEP, 1.0, 0.0), (0.03, STEP, 0.0, 0.0), (0.06, STEP, 0.0, 0.0),
            (0.06, STEP, 0.0, 200.0), (t_end, STEP, 0.0, 200.0)]
    inp = np.array(rows, dtype=[("time", float), ("x_set", float), ("scas", float), ("f_ext", float)])
    r = _run(fmu, kind, t_end, input=inp)
    assert _max_err(r, ref, "x") <= 0.01 * STEP
    for p in ("p1", "p2"):
        assert _max_err(r, ref, p) <= 0.02 * PS
    # with the valves shut the load pushes the rod on (200 N against the springs and the trapped oil)
    assert r["x"][-1] - r["x"][590] > 1e-6


@pytest.mark.parametrize("kind", ["ModelExchange", "CoSimulation"])
def test_cold_soak_start_is_re_solved(fmu, kind):
    """−40 °C set through FMPy: the FMU re-solves its initial equilibrium (viscosity ≈ 100× the 20 °C one)."""
    t_end = 0.03
    ref = simulate(Step(STEP), t_end=t_end, dt_out=1e-4, conditions=Conditions(temperature=233.15))
    r = _run(fmu, kind, t_end, input=_step_input(t_end), start_values={"T": 233.15})
    assert _max_err(r, ref, "x") <= 0.01 * STEP
    for p in ("p1", "p2"):
        assert _max_err(r, ref, p) <= 0.02 * PS


def test_long_communication_step(fmu, ref_step):
    """Co-Simulation with a 5 ms communication step: the embedded integrator substeps inside it."""
    r = fmpy.simulate_fmu(fmu, fmi_type="CoSimulation", stop_time=0.1, output_interval=5e-3,
                          input=_step_input(0.1), output=["x", "p1", "p2"])
    assert len(r) == 21
    assert _max_err(r, ref_step, "x") <= 0.01 * STEP
    for p in ("p1", "p2"):
        assert _max_err(r, ref_step, p) <= 0.02 * PS


def _stepped(fmu, instances, n=60, h=1e-4):
    """Co-Simulation instances {name: p_s} stepped in lockstep through FMPy's low-level API: x, p1 per step."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = extract(fmu)
    sl = {}
    for name, ps in instances.items():
        s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="ehsa", instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.setReal([vr["p_s"]], [ps])
        s.enterInitializationMode()
        s.exitInitializationMode()
        s.setReal([vr["x_set"]], [STEP])
        sl[name] = s
    out = {name: [] for name in sl}
    for k in range(n):
        for name, s in sl.items():
            s.doStep(k * h, h)
            out[name].append(s.getReal([vr["x"], vr["p1"]]))
    for s in sl.values():
        s.terminate()
        s.freeInstance()
    return {name: np.array(v) for name, v in out.items()}


def test_two_instances_are_independent(fmu):
    """Two instances in one process, different supply pressures, stepped alternately = each alone."""
    both = _stepped(fmu, {"a": 17e6, "b": 12e6})
    alone_b = _stepped(fmu, {"b": 12e6})["b"]
    assert np.array_equal(both["b"], alone_b)
    assert abs(both["a"][-1, 0] - both["b"][-1, 0]) > 0.05 * STEP      # they did differ


def test_out_of_range_parameter_is_refused(fmu):
    from fmpy.fmi1 import FMICallException
    with pytest.raises(FMICallException, match="fmi2SetReal"):
        _run(fmu, "ModelExchange", 0.001, start_values={"p_s": -5.0})


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ModelExchange", "CoSimulation"])
def test_sine_50hz_matches_idas(fmu, kind):
    """0.5 mm, 50 Hz (Figs. 60–62) over 1 s, with the FMU's built-in set-point sine (exact, like IDAS)."""
    ref = simulate(Sine(0.5e-3, 50.0), t_end=1.0, dt_out=1e-4)
    r = _run(fmu, kind, 1.0, start_values={"x_set_amp": 0.5e-3, "x_set_freq": 50.0})
    assert _max_err(r, ref, "x") <= 0.01 * 1e-3
    for p in ("p1", "p2"):
        assert _max_err(r, ref, p) <= 0.02 * PS


@pytest.mark.slow
def test_sine_through_the_input_table(fmu):
    """The set point as an FMPy input table: FMPy holds it over each output interval, so a fine one."""
    t_end = 0.1
    ref = simulate(Sine(0.5e-3, 50.0), t_end=t_end, dt_out=1e-5)
    tt = np.arange(0.0, t_end + 1e-12, 1e-5)
    inp = np.array(list(zip(tt, 0.5e-3 * np.sin(2 * np.pi * 50 * tt))), dtype=[("time", float), ("x_set", float)])
    r = fmpy.simulate_fmu(fmu, fmi_type="ModelExchange", stop_time=t_end, output_interval=1e-5, input=inp,
                          output=["x", "p1", "p2"], relative_tolerance=1e-6)
    assert _max_err(r, ref, "x") <= 0.01 * 1e-3


def test_c_example_step(tmp_path, ref_step):
    d = export_c(tmp_path / "c")
    exe = tmp_path / "ehsa_step"
    subprocess.run(["cc", "-O1", "-std=c99", "-o", str(exe), "main.c", "ehsa_core.c", "ehsa_model.c", "-lm"],
                   cwd=d, check=True, capture_output=True)
    p = subprocess.run([str(exe), "2e-5", str(T_STEP), str(STEP), "5"], capture_output=True, text=True, check=True)
    assert "cpu_per_step_us" in p.stderr
    lines = p.stdout.strip().splitlines()
    head = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    res = {name: data[:, k] for k, name in enumerate(head)}
    res["time"] = res.pop("t")
    assert res["time"][-1] == pytest.approx(T_STEP)
    assert _max_err(res, ref_step, "x") <= 0.01 * STEP
    for q in ("p1", "p2"):
        assert _max_err(res, ref_step, q) <= 0.02 * PS


# ---- bad requests: one line, exit 2, nothing half-written ----------------------------------------------
def _cli(*argv, env=None):
    import sys
    return subprocess.run([sys.executable, "-m", "ehsa", "export", *argv], capture_output=True, text=True,
                          env=env)


def test_cli_unknown_output(tmp_path):
    out = tmp_path / "a.fmu"
    p = _cli("fmu", "--outputs", "x,no_such_signal", "--out", str(out))
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "no_such_signal" in p.stderr and "Traceback" not in p.stderr
    assert not out.exists() and os.listdir(tmp_path) == []


def test_cli_no_compiler(tmp_path):
    env = dict(os.environ, CC="no-such-compiler-ehsa")
    out = tmp_path / "a.fmu"
    p = _cli("fmu", "--out", str(out), env=env)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "compiler" in p.stderr
    assert not out.exists()


def test_cli_unwritable_path(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for what, out in (("fmu", blocker / "sub" / "a.fmu"), ("c", blocker / "sub")):
        p = _cli(what, "--out", str(out))
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr


def test_c_export_into_an_existing_directory_keeps_other_files(tmp_path):
    d = tmp_path / "proj"
    d.mkdir()
    (d / "mine.txt").write_text("keep me")
    (d / "main.c").write_text("old main")
    export_c(d)
    assert (d / "mine.txt").read_text() == "keep me"
    assert "Radau IIA" in (d / "main.c").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["proj"]          # no temporary left beside it


def test_failed_build_leaves_old_fmu_untouched(tmp_path, monkeypatch):
    from analysis.export import build
    out = tmp_path / "a.fmu"
    out.write_bytes(b"old contents")

    def broken(*a, **k):
        raise ExportError("C compilation failed (cc): simulated")
    monkeypatch.setattr(build, "compile_shared", broken)
    with pytest.raises(ExportError):
        export_fmu(out)
    assert out.read_bytes() == b"old contents"
    assert sorted(os.listdir(tmp_path)) == ["a.fmu"]
