"""The set gain and the LVDT gain: the rod follows x_set whatever the PI output limit (thesis §2, Fig. 15; §2.5)."""
import pytest

from analysis import simulation as S
from analysis.signals import Table
from ehsa_sym import ParameterSet, controller, lvdt


def test_set_gain_is_the_lvdt_gain_not_the_pi_limit():
    P = ParameterSet().with_values(v_max=5.0, v_fb_max=10.0)
    assert float(controller.set_gain(P)) == pytest.approx(10.0 / 3.35e-3, rel=1e-12)     # V_fb,max/L_la
    assert float(controller.set_gain(P)) == pytest.approx(float(lvdt.gain(P)), rel=1e-15)


def _final_position(**values):
    sig = Table((0.0, 5e-3), (0.0, 0.5e-3))          # a 0.5 mm set-point step at 5 ms
    r = S.simulate(sig, t_end=0.3, params=ParameterSet().with_values(**values), dt_out=1e-3)
    assert r["x"][0] == pytest.approx(0.0, abs=1e-7)
    return float(r["x"][-1])


@pytest.mark.parametrize("v_max", [5.0, 20.0])
def test_the_pi_limit_does_not_scale_the_commanded_position(v_max):
    """The PI output limit v_max is not reached in the 0.5 mm hold (V_com ≈ 0.77 V), only during the step (the
    proportional term starts at ≈ 48 V), so the rod ends within 1 µm of where it does with the default 10 V limit
    (the slow integral keeps a trace of the different transient: 0.25 µm at 5 V).  With v_max in the set gain,
    5 V put it at 0.25 mm, 20 V at 1 mm."""
    assert _final_position(v_max=v_max) == pytest.approx(_final_position(), abs=1e-6)


def test_a_smaller_lvdt_scale_halves_the_loop_gain_not_the_position():
    """V_fb,max = 5 V: set gain and feedback gain both halve, the rod still goes to ≈ 0.5 mm (short of it by the
    proportional error that holds the cage preload, ≈ 2× the default's 8 µm at half the loop gain; thesis PI:
    K_i = 1.27 1/s, so the integral takes tens of seconds).  With v_max in the set gain it went to 1 mm."""
    x_default, x_half = _final_position(), _final_position(v_fb_max=5.0)
    short_default, short_half = 0.5e-3 - x_default, 0.5e-3 - x_half
    assert 2e-6 < short_default < 20e-6
    assert 1.5 < short_half / short_default < 3.0
