"""Chunking of simulate() (issue 14): long chunks, the largest step, and what a failure reports.

``simulate`` integrates a 1-s run at the default 0.1-ms grid in one IDAS call (``CHUNK_POINTS`` = 10 000
output points) with the largest step held at ``MAX_STEP`` = 2 ms (20 output intervals); ``chunk=0.05``
integrates the same run in the former twenty 500-point chunks, so the two can be compared run against run.
"""

import numpy as np
import pytest

from analysis import SimulationError
from analysis import simulation as S
from analysis.signals import Step
from bench.cases import scenarios

BOUND_M = 1e-7            # the accuracy bound of tests/integration/test_accuracy_reference.py


@pytest.mark.parametrize("name", ["step", "trapezoid", "sine"])
def test_one_long_chunk_gives_the_rod_trajectory_of_500_point_chunks(name):
    sig = scenarios()[name]
    new = S.simulate(sig, t_end=1.0)                  # defaults: one IDAS call for the whole second
    old = S.simulate(sig, t_end=1.0, chunk=0.05)      # the former default: 20 chunks of 500 points
    assert new.stats["chunks"] == 1 and old.stats["chunks"] == 20
    assert np.array_equal(new.t, old.t)
    # two different integrations (20 restarts at order 1 cost steps) ...
    assert new.stats["nsteps"] < old.stats["nsteps"]
    # ... of the same trajectory, to within the accuracy bound, on a run that really moves the rod
    assert np.max(np.abs(new["x"] - old["x"])) < BOUND_M
    assert np.ptp(old["x"]) > 4e-4


def test_the_largest_step_is_capped_inside_a_long_chunk():
    """At rest (Step(0) from the equilibrium) nothing limits IDAS's step but the cap, MAX_STEP = 2 ms (20
    output intervals of 0.1 ms; 2 of 1 ms): a second takes at least 1 s / 2 ms = 500 steps (without the cap
    IDAS needs ≈ 25), and one start adds only a few."""
    for dt in (1e-4, 1e-3):
        r = S.simulate(Step(0.0), t_end=1.0, dt_out=dt)
        assert r.stats["chunks"] == 1
        assert 500 <= r.stats["nsteps"] < 540
        assert r.stats["last_step_s"] <= 2e-3 * (1 + 1e-9)


def test_a_rod_held_by_stiction_stays_where_the_reference_holds_it():
    """SCAS OFF with opposed springs: the rod stops in the friction band at ≈ 0.5 s and the LuGre bristles
    let it drift by 0.55 µm over the last 0.4 s (rtol 1e-10 reference).  With one long chunk that drift is
    only right if the step stays small (measured: 2 ms 0.551 µm, ≥ 10 ms 1.26 µm, held position off by
    0.52 µm): the hold is within 0.1 µm of the reference and the drift within 0.05 µm."""
    from analysis.signals import Table
    from analysis.simulation import ScasSchedule
    kw = dict(t_end=1.0, scas=ScasSchedule(((0.0, False),)), dt_out=1e-3, model_options={"springs": "opposed"})
    ref = S.simulate(Table((0.0,), (1.5e-3,)), rtol=1e-10, atol=1e-10, **kw)
    r = S.simulate(Table((0.0,), (1.5e-3,)), **kw)
    assert r.stats["chunks"] == 1
    hold = r.t > 0.6
    assert 3e-7 < np.ptp(ref["x"][hold]) < 1e-6                        # the drift is real, and small
    assert np.max(np.abs(r["x"][hold] - ref["x"][hold])) < BOUND_M
    assert abs(np.ptp(r["x"][hold]) - np.ptp(ref["x"][hold])) < 5e-8
    assert np.ptp(ref["x"]) > 4e-4                      # the rod moved (1.5 mm → ≈ 1 mm, where stiction holds it)


def test_the_largest_step_in_output_intervals_follows_a_1_2_5_ladder():
    assert S._max_step_points(10_000, 1e-4) == 20.0 and S._max_step_points(1000, 1e-3) == 2.0
    assert S._max_step_points(10_000, 2e-5) == 100.0
    assert S._max_step_points(10_000, 3.3e-4) == 5.0            # 1.65 ms: rounded down, never above 2 ms
    assert S._max_step_points(10_000, 1e-2) == 0.2
    assert S._max_step_points(7, 1e-5) == 7.0                   # at most the chunk
    for dt in np.geomspace(1e-6, 0.5, 37):
        h = S._max_step_points(10**9, dt) * dt
        assert 0.4 * S.MAX_STEP * (1 - 1e-9) <= h <= S.MAX_STEP * (1 + 1e-9)


def test_chunk_sizes_cover_the_run_with_few_sizes():
    assert S._chunk_sizes(10_000) == [10_000]
    assert S._chunk_sizes(25_000) == [10_000, 10_000, 5000]
    assert S._chunk_sizes(3500) == [2000, 1000, 500]
    assert S._chunk_sizes(10_000, 500) == [500] * 20
    assert S._chunk_sizes(1234, 500) == [500, 500, 200, 20, 10, 2, 2]
    for n in (1, 7, 999, 10_001, 123_457):
        assert sum(S._chunk_sizes(n)) == n


class _FailsAt:
    """Wraps a chunk integrator: any chunk whose interval holds ``t_bad`` fails as IDAS would."""

    def __init__(self, F, t_chunk, t_bad, calls):
        self.F, self.t_chunk, self.t_bad, self.calls = F, t_chunk, t_bad, calls

    def run(self, x0, z0, p, u, *rows):
        t_off = float(np.asarray(p).ravel()[-1])
        self.calls.append((round(t_off, 9), round(self.t_chunk, 9)))
        if t_off <= self.t_bad < t_off + self.t_chunk:
            raise RuntimeError('IDASolve returned "IDA_CONV_FAIL". Consult IDAS documentation.')
        return self.F.run(x0, z0, p, u, *rows)

    def stats(self):
        return self.F.stats()


def test_a_failing_long_chunk_reports_the_last_good_time(monkeypatch):
    """The 1-s chunk fails at 0.1234 s; it is re-run in 500-point pieces, of which the one from 0.10 s fails
    at both tolerances: the error names 0.10 s as the last good time, with the state the 500-point run has
    there (the pieces are exactly the former chunks)."""
    real = S._integrator
    calls = []

    def patched(model, solver, n_out, t_chunk, rtol, atol, max_step):
        return _FailsAt(real(model, solver, n_out, t_chunk, rtol, atol, max_step), t_chunk, 0.1234, calls)

    sig = scenarios()["step"]
    good = S.simulate(sig, t_end=1.0, chunk=0.05)
    monkeypatch.setattr(S, "_integrator", patched)
    with pytest.raises(SimulationError) as info:
        S.simulate(sig, t_end=1.0, scenario="failing step")
    e = info.value
    assert calls[0] == (0.0, 1.0)                                  # the long chunk first
    assert calls[1:] == [(0.0, 0.05), (0.05, 0.05), (0.1, 0.05), (0.1, 0.05)]   # then pieces; the bad one twice
    assert e.t_reached == pytest.approx(0.1) and e.cause == "convergence"
    assert str(e).startswith("failing step: IDAS failed") and "t = 0.1 s to 0.15 s" in str(e)
    k = int(round(0.1 / 1e-4))
    assert e.last_state["x"] == pytest.approx(good["x"][k], rel=1e-12, abs=1e-15)
    assert e.last_state["p1"] == pytest.approx(good["p1"][k], rel=1e-12)


def test_a_failing_long_chunk_that_succeeds_in_pieces_returns_the_whole_run(monkeypatch):
    """Only the long chunk fails (an IDAS failure that a restart cures): the pieces give the whole run, equal
    to the 500-point run, and the failure is counted as a retry."""
    real = S._integrator

    def patched(model, solver, n_out, t_chunk, rtol, atol, max_step):
        F = real(model, solver, n_out, t_chunk, rtol, atol, max_step)
        return _FailsAt(F, t_chunk, 0.5, []) if n_out > S.FALLBACK_POINTS else F

    sig = scenarios()["step"]
    good = S.simulate(sig, t_end=1.0, chunk=0.05)
    monkeypatch.setattr(S, "_integrator", patched)
    r = S.simulate(sig, t_end=1.0)
    assert r.stats["retries"] == 1 and r.stats["chunks"] == 20
    assert np.array_equal(r["x"], good["x"])


@pytest.fixture
def starved_scaled_integrators(monkeypatch):
    """Every time-scaled integrator built interpreted with max_num_steps = 40 (a real IDAS failure); the
    integrator caches are cleared before and after so that no other test gets one."""
    from analysis import compiled

    def starving(parts, build, name="f"):
        return build({"max_num_steps": 40}), "interpreted"
    S._scaled_integrator.cache_clear()
    S._integrator.cache_clear()
    monkeypatch.setattr(compiled, "cached_function", starving)
    yield
    monkeypatch.undo()
    S._scaled_integrator.cache_clear()
    S._integrator.cache_clear()


def test_a_real_idas_failure_reports_its_time_in_seconds(starved_scaled_integrators, capfd):
    """IDAS counts time in output intervals inside the time-scaled integrator; the reported failure time
    is converted to seconds.  40 steps an interval do not get through the first output interval of the
    1.5 mm step (IDAS stops at ≈ 0.14 of it, ≈ 14 µs): the time lies inside that interval (0 to 0.1 ms), not
    at the interval count itself (≈ 0.14 "s")."""
    with pytest.raises(SimulationError) as info:
        S.simulate(Step(1.5e-3), t_end=1.0, scenario="starved")
    e = info.value
    assert e.cause == "too much work" and e.t_reached == 0.0
    assert e.t_failed is not None and 0.0 < e.t_failed <= 1e-4
    assert "mxstep" not in capfd.readouterr().err       # IDAS's own message captured, not printed
