"""Accuracy of simulate()'s defaults against a tight-tolerance reference (issue 14).

Every speed change (compiled functions, time-scaled integrator, default tolerances) must keep the rod
position of the three 1-s thesis scenarios (§3.1.4: 1.5 mm step, the validation trapezoid, 0.5 mm sine at
50 Hz) within 0.1 µm of an IDAS run at rtol = atol = 1e-10 on the same output grid.  The reference's own
error (against 1e-12) is ≈ 1e-12 m (bench/results.md), far below the bound.
"""
import numpy as np
import pytest

from analysis import simulation as S
from bench.cases import scenarios

BOUND_M = 1e-7            # 0.1 µm
REF_TOL = 1e-10


@pytest.mark.parametrize("name", ["step", "trapezoid", "sine"])
def test_rod_position_within_a_tenth_of_a_micron_of_the_reference(name):
    sig = scenarios()[name]
    ours = S.simulate(sig, t_end=1.0)                     # the public defaults
    ref = S.simulate(sig, t_end=1.0, rtol=REF_TOL, atol=REF_TOL)
    assert ours.t.shape == ref.t.shape and np.array_equal(ours.t, ref.t)
    err = np.max(np.abs(ours["x"] - ref["x"]))
    assert err < BOUND_M, f"{name}: rod error {err:.3g} m against the 1e-10 reference"
    # the scenario really moves the rod (an error bound on a rod at rest would prove nothing)
    assert np.ptp(ref["x"]) > 4e-4
    # and the looser defaults do less work than the reference (the point of the defaults)
    assert ours.stats["nsteps"] < ref.stats["nsteps"]
