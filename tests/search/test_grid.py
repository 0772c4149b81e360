"""Grid search: the official and paper schedules, candidate by candidate."""

import pytest
from _toy import Quadratic

from gen2sm.search import Bounds, Candidate, GridSearch


def points(call):
    return sorted(zip(call["elevation"].tolist(), call["azimuth"].tolist()))


def test_official_schedule_candidate_by_candidate():
    f = Quadratic(e0=47.0, a0=100.0)
    res = GridSearch().run(f, Candidate(30.0))
    assert len(f.calls) == 4  # one batched objective call per round
    coarse = points(f.calls[0])
    assert coarse == sorted((e, a) for e in (0.0, 30.0, 60.0) for a in range(0, 360, 45))
    # best coarse elevation is 60 (loss at (60, 90) < (30, 90)); azimuth rounds at 60 around 90 then 105
    assert points(f.calls[1]) == [(60.0, 60.0), (60.0, 75.0), (60.0, 105.0), (60.0, 120.0)]
    assert points(f.calls[2]) == [(60.0, 95.0), (60.0, 100.0), (60.0, 110.0), (60.0, 115.0)]
    # final elevation round: 60 - 15 (60 > 12) and 60 + 15 (60 < 73) at the best azimuth
    assert points(f.calls[3]) == [(45.0, 100.0), (75.0, 100.0)]
    assert (res.elevation, res.azimuth) == (45.0, 100.0)
    assert len(res.trace) == 34 and res.rows == f.rows
    assert [e.stage for e in res.trace][:1] == ["grid:coarse"] and res.trace[-1].stage == "grid:elevation"
    assert res.loss == pytest.approx(f(45.0, 100.0).item())


def test_paper_schedule_final_round():
    f = Quadratic(e0=47.0, a0=100.0)
    res = GridSearch(schedule="paper").run(f, Candidate(30.0))
    assert points(f.calls[3]) == [(40.0, 100.0), (50.0, 100.0), (70.0, 100.0), (80.0, 100.0)]
    assert (res.elevation, res.azimuth) == (50.0, 100.0)


def test_official_elevation_limits():
    # theta* = 10: no -15 (needs theta* > 12), +15 only; coarse excludes -20 (outside (-5, 88))
    f = Quadratic(e0=10.0, a0=0.0)
    GridSearch().run(f, Candidate(10.0))
    assert sorted(set(f.calls[0]["elevation"].tolist())) == [10.0, 40.0]
    assert points(f.calls[-1]) == [(25.0, 0.0)]
    # theta* = 80: no +15 (needs theta* < 73)
    f = Quadratic(e0=80.0, a0=0.0)
    GridSearch().run(f, Candidate(80.0))
    assert sorted(set(f.calls[0]["elevation"].tolist())) == [50.0, 80.0]
    assert points(f.calls[-1]) == [(65.0, 0.0)]


def test_ties_go_to_the_first_evaluated():
    f = Quadratic(constant=True)
    res = GridSearch().run(f, Candidate(30.0))
    assert (res.elevation, res.azimuth) == (0.0, 0.0)


def test_uninformed_elevations_and_wraparound():
    f = Quadratic(e0=22.0, a0=350.0)
    res = GridSearch().run(f, Candidate(None))
    assert sorted(set(f.calls[0]["elevation"].tolist())) == [0.0, 20.0, 40.0, 60.0]
    assert all(0.0 <= a < 360.0 for c in f.calls for a in c["azimuth"].tolist())
    assert res.azimuth == 350.0 and res.elevation == 20.0


def test_cached_candidates_are_not_evaluated_twice():
    f = Quadratic(e0=30.0, a0=90.0)
    res = GridSearch(azimuth_rounds=[(-45.0, 45.0), (-15.0, 15.0)]).run(f, Candidate(30.0))
    # round 1 only revisits coarse grid points: no objective call for it
    assert len(f.calls) == 3
    keys = [(e.elevation, e.azimuth) for e in res.trace]
    assert len(keys) == len(set(keys))


def test_bounds_restrict_elevations():
    f = Quadratic(e0=45.0, a0=0.0)
    res = GridSearch().run(f, Candidate(30.0), Bounds((-90.0, 40.0)))
    assert max(max(c["elevation"].tolist()) for c in f.calls) <= 40.0
    assert res.elevation <= 40.0


def test_refine_all_elevations_batches_each_round():
    f = Quadratic(e0=47.0, a0=100.0)
    GridSearch(refine_all_elevations=True).run(f, Candidate(30.0))
    assert len(f.calls) == 4
    assert sorted(set(f.calls[1]["elevation"].tolist())) == [0.0, 30.0, 60.0]
    assert f.calls[1]["elevation"].numel() == 12


def test_bad_settings():
    with pytest.raises(ValueError, match="schedule"):
        GridSearch(schedule="fancy")
    with pytest.raises(ValueError, match="azimuth_step"):
        GridSearch(azimuth_step=0.0)


def test_sphere_schedule_reaches_views_from_below():
    f = Quadratic(e0=-40.0, a0=200.0, a=1.0, b=1.0)
    below = GridSearch(schedule="sphere").run(f, Candidate(-40.0))
    assert (below.elevation, below.azimuth) == (-40.0, 200.0)
    unknown = GridSearch(schedule="sphere").run(Quadratic(e0=-60.0, a0=200.0, a=1.0, b=1.0), Candidate(None))
    assert unknown.elevation == -60.0 and any(e.elevation == -30.0 for e in unknown.trace)
    official = GridSearch().run(f, Candidate(-40.0))
    assert official.elevation > -5.0  # the official grid stays on the upper hemisphere
