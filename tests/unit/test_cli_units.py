"""CLI edges: the params table shows the bounds the registry validates against; gains in engineering units."""
from ehsa.cli.characteristics import ROWS
from ehsa.cli.params import format_table
from ehsa_sym.parameters import REGISTRY


def test_the_params_table_has_the_bounds_of_every_parameter():
    rows = [{"name": p.name, "value": p.value, "unit": p.unit, "source": "s", "printed": None, "bounds": p.bounds}
            for p in (REGISTRY["p_s"], REGISTRY["T"])]
    lines = format_table(rows).splitlines()
    assert lines[0].split()[:4] == ["name", "value", "unit", "bounds"]
    assert "[500000, 4e+07]" in lines[1] and "[233.15, 408.15]" in lines[2]


def test_the_null_pressure_gain_is_shown_in_mpa_per_mm():
    key, _, scale, unit = next(r for r in ROWS if r[0] == "pressure_gain_pa_per_m")
    assert unit == "MPa/mm" and abs(1.093e11 * scale - 109.3) < 1e-9     # 1.093e11 Pa/m = 109.3 MPa/mm


def test_sensitivity_derivative_units_read_as_units():
    from design.sensitivity import _per_unit
    assert _per_unit("Hz", "N·m/m") == "Hz/(N·m/m)"     # not "Hz/N·m/m"
    assert _per_unit("Hz", "-") == "Hz"                 # not "Hz/-"
    assert _per_unit("dB", "m") == "dB/m"
