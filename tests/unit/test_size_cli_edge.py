"""ehsa size at its edges: bad --pareto refused before any solve; design variables and worst cases in engineering units."""
import subprocess
import sys

import pytest

from ehsa.cli.size import _eng, _pareto_targets, _worst_value


@pytest.mark.parametrize("bad", ["abc", "10,,20", "-5", "0", "nan", "inf", ""])
def test_bad_pareto_targets_name_the_option_and_the_valid_range(bad):
    with pytest.raises(ValueError, match=r"--pareto"):
        _pareto_targets(bad, "mass")


def test_pareto_with_the_bandwidth_objective_is_refused():
    with pytest.raises(ValueError, match="--objective mass or volume"):
        _pareto_targets("10,20", "bandwidth")
    assert _pareto_targets("10, 20,30", "volume") == [10.0, 20.0, 30.0]
    assert _pareto_targets(None, "bandwidth") is None


def test_a_bad_pareto_list_exits_2_in_one_line_before_solving_and_writes_nothing(tmp_path):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "ehsa", "size", "--pareto", "abc", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "--pareto" in p.stderr and "Traceback" not in p.stderr
    assert "solving" not in p.stderr                  # refused before the NLP (it took 95 s before)
    assert not out.exists()


def test_design_variables_and_worst_cases_print_in_engineering_units():
    assert _eng("D_piston", 7.0467e-3) == "7.0467 mm"
    assert _eng("K_spring", 1623.5) == "1.6235 N/mm"
    assert _eng("F_spring0", 45.648) == "45.648 N"
    assert _eng("K_i", 284.27) == "284.27 1/s"
    assert _worst_value("large_step_settling", {"value": 0.113, "unit": "s"}) == "113 ms"
    assert _worst_value("large_step_limit_cycle", {"value": 1.503e-7, "unit": "m"}) == "0.1503 µm"
    assert _worst_value("gain_margin_db:sliding_moving", {"value": 9.834}) == "9.834 dB"
    assert _worst_value("large_step_overshoot", {"value": 0.001839, "unit": "%"}) == "0.001839 %"
