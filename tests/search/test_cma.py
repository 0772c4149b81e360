"""CMA-ES: batched asks, convergence, bounds, periodic azimuth, determinism."""

import pytest
from _toy import Quadratic

from gen2sm.search import Bounds, Candidate, CMASearch


def test_converges_with_one_batched_call_per_generation():
    f = Quadratic(e0=35.0, a0=120.0)
    res = CMASearch(iterations=25, popsize=10, sigma=20.0).run(f, Candidate(20.0, 90.0))
    assert len(f.calls) == 25 and all(c["elevation"].numel() == 10 for c in f.calls)
    assert res.elevation == pytest.approx(35.0, abs=0.5) and res.azimuth == pytest.approx(120.0, abs=0.5)
    assert len(res.trace) == 250 and res.loss == min(e.loss for e in res.trace)


def test_azimuth_is_periodic_and_elevation_bounded():
    f = Quadratic(e0=70.0, a0=5.0)
    res = CMASearch(iterations=20, popsize=8).run(f, Candidate(30.0, 350.0), Bounds((-10.0, 50.0)))
    assert all(-10.0 <= e.elevation <= 50.0 and 0.0 <= e.azimuth < 360.0 for e in res.trace)
    assert res.elevation == pytest.approx(50.0, abs=1.0)
    assert min(abs(res.azimuth - 5.0), abs(res.azimuth - 365.0)) < 2.0


def test_deterministic_for_a_seed():
    a = CMASearch(iterations=3, seed=3).run(Quadratic(), Candidate(10.0))
    b = CMASearch(iterations=3, seed=3).run(Quadratic(), Candidate(10.0))
    c = CMASearch(iterations=3, seed=4).run(Quadratic(), Candidate(10.0))
    assert [e.elevation for e in a.trace] == [e.elevation for e in b.trace]
    assert [e.elevation for e in a.trace] != [e.elevation for e in c.trace]


def test_bad_settings():
    with pytest.raises(ValueError, match="seed"):
        CMASearch(seed=0)
    with pytest.raises(ValueError):
        CMASearch(popsize=1)
