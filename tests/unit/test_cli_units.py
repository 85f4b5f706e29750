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


def test_the_margin_report_explains_a_cold_describing_bandwidth():
    """The full report's worst bandwidth is a describing row (0.0019 Hz at 5 V, −40 °C 17/0.7 MPa): the headline
    says it is a large-signal limit; a describing row above 1 Hz and a rest row near its crossover get no note."""
    from ehsa.cli.report import _plateau_note
    where = {"fluid": "MIL-PRF-83282", "temperature_c": -40.0, "supply_mpa": 17.0, "return_mpa": 0.7,
             "regime": "describing", "amplitude_v": 5.0}
    row = dict(where, bandwidth_hz=0.00192, gain_crossover_hz=0.00245)
    other = dict(where, amplitude_v=0.5, bandwidth_hz=40.0, gain_crossover_hz=30.0)
    note = _plateau_note({"rows": [other, row]}, where)
    assert note and "at 5 V" in note and "0.00192 Hz" in note and "large-signal" in note
    assert _plateau_note({"rows": [other]}, dict(where, amplitude_v=0.5)) is None
    rest = dict(where, regime="rest", amplitude_v=None, bandwidth_hz=460.0, gain_crossover_hz=180.0)
    assert _plateau_note({"rows": [rest]}, dict(where, regime="rest", amplitude_v=None)) is None
