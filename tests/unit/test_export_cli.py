"""``ehsa export`` argument handling without compiling anything (issue 13)."""
from __future__ import annotations

import json

import pytest

import analysis.export as export_mod
from ehsa.cli import main


@pytest.fixture
def captured(monkeypatch):
    calls = {}

    def fake_fmu(out, **kw):
        calls["fmu"] = (out, kw)
        return out

    def fake_c(out, **kw):
        calls["c"] = (out, kw)
        return out
    monkeypatch.setattr(export_mod, "export_fmu", fake_fmu)
    monkeypatch.setattr(export_mod, "export_c", fake_c)
    monkeypatch.setattr(export_mod, "find_compiler", lambda: "cc")
    return calls


def test_params_file_and_conditions_reach_the_export(tmp_path, captured, capsys):
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"K_p": 2.5, "p_s": 15e6}))
    rc = main(["export", "fmu", "--params", str(f), "--supply-pressure", "14", "--temperature", "40",
               "--kind", "cs", "--outputs", "x, p1,q_supply", "--fluid", "MIL-PRF-5606", "--out", str(tmp_path / "a.fmu")])
    assert rc == 0
    out, kw = captured["fmu"]
    assert kw["kind"] == "cs" and kw["outputs"] == ["x", "p1", "q_supply"] and kw["fluid"] == "MIL-PRF-5606"
    ps = kw["params"]
    assert ps["K_p"] == 2.5                      # from the file
    assert ps["p_s"] == 14e6                     # the option wins over the file
    assert ps["T"] == pytest.approx(313.15)
    assert "CS" in capsys.readouterr().out


def test_c_export_arguments(tmp_path, captured):
    assert main(["export", "c", "--out", str(tmp_path / "c")]) == 0
    out, kw = captured["c"]
    assert str(out) == str(tmp_path / "c") and kw["outputs"] is None


@pytest.mark.parametrize("argv, needle", [
    (["export"], "say what to export"),
    (["export", "fmu", "--kind", "xx"], "invalid choice"),
    (["export", "fmu", "--temperature", "500"], "temperature 500.00 °C is outside"),      # in °C, as simulate
    (["export", "fmu", "--supply-pressure", "abc"], "pressure"),
])
def test_bad_arguments_exit_2_with_one_line(argv, needle, captured, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert "fmu" not in captured
