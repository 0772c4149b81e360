"""The roll search: a coarse roll grid, a joint CMA-ES over (elevation, azimuth, roll), then the refinement."""

import pytest
import torch
from _toy import Quadratic, single_start_trust

from gen2sm.search import Candidate, Chain, GridSearch, RollSearch
from gen2sm.search.base import Evaluation, SearchResult


class RolledQuadratic(Quadratic):
    """A quadratic bowl in (elevation, azimuth) plus a roll term, minimal at de-roll ``rho0``.

    The roll couples with the azimuth (``coupling``), as near the poles a roll looks like an azimuth change.
    """

    def __init__(self, rho, rho0=-17.0, coupling=0.0, **kw):
        super().__init__(**kw)
        self.rho, self.rho0, self.coupling = rho, rho0, coupling

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        base = super().__call__(elevation, azimuth, d_radius, terms)
        return base + 1e-2 * (self.rho - self.rho0) ** 2 + self.coupling * 1e-2 * (self.rho - self.rho0) * (azimuth - self.a0)


def test_roll_search_finds_roll_and_viewpoint():
    made = []

    def objective_for(rho):
        made.append(rho)
        return RolledQuadratic(rho, e0=33.0, a0=101.0, a=1e-2, b=1e-2, coupling=1.5)

    search = Chain([GridSearch(azimuth_rounds=((-30.0, -15.0, 15.0, 30.0),)), single_start_trust(iterations=25)])
    res = RollSearch(range=(-45.0, 45.0), step=15.0, iterations=15).run(objective_for, search, Candidate(30.0))
    assert res.roll == pytest.approx(-17.0, abs=0.5)
    assert res.elevation == pytest.approx(33.0, abs=0.2) and res.azimuth == pytest.approx(101.0, abs=0.3)
    assert made[:7] == [-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0]  # the coarse grid first
    assert any(e.stage.startswith("roll-15:grid") for e in res.trace)
    assert any(":cma:" in e.stage for e in res.trace)


def test_roll_search_rows_add_up_and_is_deterministic():
    objectives = []

    def objective_for(rho):
        objectives.append(RolledQuadratic(rho))
        return objectives[-1]

    search = Chain([GridSearch(), single_start_trust()])
    settings = dict(step=45.0, iterations=2, popsize=4, keep=2, separation=0.0, extra_iterations=2)
    res = RollSearch(**settings).run(objective_for, search, Candidate(30.0))
    assert res.rows == sum(o.rows for o in objectives) > 0  # every start, the extra generations and the refinement
    again = RollSearch(**settings).run(lambda r: RolledQuadratic(r), search, Candidate(30.0))
    assert (again.roll, again.elevation, again.azimuth) == (res.roll, res.elevation, res.azimuth)
    no_joint = RollSearch(step=45.0, iterations=0, keep=1, extra_iterations=0).run(lambda r: RolledQuadratic(r), search, Candidate(30.0))
    assert no_joint.roll in RollSearch(step=45.0).coarse_rolls


def test_coarse_rolls_and_bad_settings():
    assert RollSearch(range=(-45, 45), step=15).coarse_rolls == [-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0]
    assert RollSearch(range=(0, 0), step=10).coarse_rolls == [0.0]
    with pytest.raises(ValueError, match="lo <= hi"):
        RollSearch(range=(10, -10))
    with pytest.raises(ValueError, match="step must be positive"):
        RollSearch(step=0.0)
    with pytest.raises(ValueError, match="iterations must be an integer >= 0"):
        RollSearch(iterations=-1)
    with pytest.raises(ValueError, match="extra_iterations must be an integer >= 0"):
        RollSearch(extra_iterations=1.5)
    with pytest.raises(ValueError, match="popsize must be a positive integer"):
        RollSearch(popsize=0)
    with pytest.raises(ValueError, match="keep must be a positive integer"):
        RollSearch(keep=0)
    with pytest.raises(ValueError, match=r"separation must be in \[0, 180\]"):
        RollSearch(separation=200.0)
    with pytest.raises(ValueError, match="midpoints must be an integer >= 0"):
        RollSearch(midpoints=-1)


def test_keep_starts_the_joint_search_from_several_rolls():
    search = Chain([GridSearch(), single_start_trust()])
    def joint_evaluations(**kw):
        res = RollSearch(**{"step": 45.0, "iterations": 2, "popsize": 4, "keep": 2, "extra_iterations": 0, "midpoints": 0,
                            **kw}).run(lambda r: RolledQuadratic(r), search, Candidate(30.0))
        return len([e for e in res.trace if ":cma:" in e.stage])

    assert joint_evaluations(separation=0.0) == 2 * 2 * 4  # two joint runs of 2 x 4
    assert joint_evaluations() == 1 * 2 * 4  # the second best is the same basin at a neighbouring roll
    # the best start's CMA-ES runs on for 3 more generations, the other start's does not
    assert joint_evaluations(separation=0.0, extra_iterations=3) == 2 * 2 * 4 + 3 * 4
    # a midpoint start is one more joint run (the best start's neighbouring roll has a point in its basin)
    assert joint_evaluations(midpoints=1) == 2 * 2 * 4


def _coarse(el, az, loss, alternatives=()):
    """A coarse stage's result whose trace holds it and its alternatives ``(el, az, loss)``."""
    trace = [Evaluation("grid:coarse", el, az, loss)] + [Evaluation("grid:coarse", e, a, v) for e, a, v in alternatives]
    return SearchResult(el, az, loss, trace, 0, 0.0, [(e, a) for e, a, _ in alternatives])


def test_joint_starts_take_every_rolls_basins_one_per_basin_of_neighbouring_rolls():
    coarse = [(-15.0, _coarse(30.0, 60.0, 1.0, [(30.0, 240.0, 2.0)])),
              (0.0, _coarse(30.0, 70.0, 1.5, [(30.0, 250.0, 1.8), (10.0, 330.0, 9.0)])),
              (30.0, _coarse(30.0, 65.0, 3.0))]
    coarse[1][1].alternatives.append((45.0, 150.0))  # not in its trace: it cannot be ranked
    starts = RollSearch(step=15.0, keep=4)._starts(coarse)
    # (0, 70) is (-15, 60)'s basin at a neighbouring roll, (-15, 240) is (0, 250)'s; (30, 65) is two rolls away
    assert [(rho, r.elevation, r.azimuth, r.loss) for rho, r in starts] == [
        (-15.0, 30.0, 60.0, 1.0), (0.0, 30.0, 250.0, 1.8), (30.0, 30.0, 65.0, 3.0), (0.0, 10.0, 330.0, 9.0)]
    assert [(rho, r.azimuth) for rho, r in RollSearch(step=15.0, keep=2)._starts(coarse)] == [(-15.0, 60.0), (0.0, 250.0)]
    # with no separation every start is its own basin
    assert [(rho, r.azimuth) for rho, r in RollSearch(step=15.0, keep=3, separation=0.0)._starts(coarse)] == [
        (-15.0, 60.0), (0.0, 70.0), (0.0, 250.0)]


class NarrowWell(Quadratic):
    """A broad bowl at azimuth 200° (loss >= 1) and a narrow deep well at (azimuth 24°, de-roll -30°): 4° wide
    in azimuth, 20° in roll — a basin a 45° coarse grid steps over at every roll."""

    def __init__(self, rho, **kw):
        super().__init__(e0=30.0, a0=200.0, a=1e-3, b=1e-5, **kw)
        self.rho = rho

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        import math

        base = super().__call__(elevation, azimuth, d_radius, terms) + 1.0
        az = torch.as_tensor(azimuth, dtype=torch.float64)
        gap = torch.remainder(az - 24.0 + 180.0, 360.0) - 180.0
        return base - 2.0 * torch.exp(-(gap / 4.0) ** 2) * math.exp(-((self.rho + 30.0) / 20.0) ** 2)


def test_staggered_coarse_rolls_sample_a_basin_the_grid_steps_over():
    search = Chain([GridSearch(azimuth_rounds=((-30.0, -15.0, 15.0, 30.0),)), single_start_trust(iterations=10)])
    settings = dict(range=(-45.0, 45.0), step=15.0, iterations=6, popsize=8, extra_iterations=6)
    plain = RollSearch(**settings).run(lambda r: NarrowWell(r), search, Candidate(30.0))
    staggered = RollSearch(**settings, stagger=True).run(lambda r: NarrowWell(r), search, Candidate(30.0))
    assert plain.loss > 0.9 and abs(plain.azimuth - 24.0) > 30.0  # the grid never saw the well
    assert staggered.loss < -0.5 and staggered.azimuth == pytest.approx(24.0, abs=1.0)
    assert staggered.roll == pytest.approx(-30.0, abs=5.0)
    coarse = {}
    for e in staggered.trace:
        if e.stage.endswith(":grid:coarse"):
            coarse.setdefault(e.stage.split(":")[0], set()).add(e.azimuth % 45.0)
    assert coarse["roll-45"] == coarse["roll-15"] == {0.0} and coarse["roll-30"] == coarse["roll+0"] == {22.5}
    assert staggered.rows == pytest.approx(plain.rows, rel=0.25)  # no extra coarse rows: the same lattice, shifted
    with pytest.raises(ValueError, match="stagger needs a coarse stage with azimuth_step"):
        RollSearch(stagger=True).run(lambda r: NarrowWell(r), Chain([single_start_trust()]), Candidate(30.0))
    with pytest.raises(ValueError, match="stagger must be true or false"):
        RollSearch(stagger="yes")


def test_grid_azimuth_offset_shifts_the_coarse_azimuths():
    q = Quadratic(e0=30.0, a0=100.0)
    res = GridSearch(azimuth_offset=22.5).run(q, Candidate(30.0))
    coarse = sorted({e.azimuth for e in res.trace if e.stage == "grid:coarse"})
    assert coarse == [22.5 + 45.0 * k for k in range(8)] and res.azimuth == pytest.approx(100.0, abs=5.0)
    assert GridSearch(azimuth_offset=-22.5).azimuth_offset == 337.5
    with pytest.raises(ValueError, match="azimuth_offset must be a finite"):
        GridSearch(azimuth_offset=float("nan"))


def test_midpoint_starts_half_way_to_the_better_neighbouring_roll_in_the_basin():
    coarse = [(-45.0, _coarse(60.0, 240.0, 1.0, [(75.0, 45.0, 5.0)])),
              (-30.0, _coarse(60.0, 255.0, 1.2)),
              (-60.0, _coarse(-60.0, 100.0, 0.5, [(45.0, 230.0, 1.5)])),  # best point in another basin; 1.5 in it
              (-15.0, _coarse(60.0, 270.0, 0.9))]  # the same basin, but two rolls away
    search = RollSearch(step=15.0, keep=2)
    starts = search._starts(sorted(coarse, key=lambda c: c[1].loss))
    mids = search._midpoints([(-45.0, coarse[0][1])], coarse)
    assert [(rho, r.elevation, r.azimuth, r.loss) for rho, r in mids] == [(-37.5, 60.0, 247.5, float("inf"))]
    # the neighbour's alternative counts when it is the better point of the basin; azimuths meet across 0
    coarse[1] = (-30.0, _coarse(-20.0, 100.0, 0.1, [(40.0, 350.0, 0.8)]))
    first = (-45.0, _coarse(60.0, 20.0, 1.0))
    assert [(rho, r.elevation, r.azimuth) for rho, r in search._midpoints([first], coarse)] == [(-37.5, 50.0, 5.0)]
    assert RollSearch(step=15.0, midpoints=0)._midpoints(starts, coarse) == []
    assert RollSearch(step=15.0, separation=0.0)._midpoints([first], coarse) == []  # no point in its basin


class ValleyWell(Quadratic):
    """Near a pole: a long valley where a roll trades for an azimuth (azimuth = 285 + de-roll), a shallow dip at
    the coarse roll -45 and the true minimum, narrow and deep, between the coarse rolls -45 and -30."""

    def __init__(self, rho, **kw):
        super().__init__(e0=60.0, a0=0.0, a=1e-3, b=0.0, **kw)
        self.rho = rho

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        import math

        base = super().__call__(elevation, azimuth, d_radius, terms)
        az = torch.as_tensor(azimuth, dtype=torch.float64)
        off = torch.remainder(az - (285.0 + self.rho) + 180.0, 360.0) - 180.0  # across the valley
        along = self.rho + 37.0
        valley = 1.0 + 1e-2 * off ** 2 - 0.3 * math.exp(-((self.rho + 46.0) / 2.5) ** 2)
        return base + valley - 0.9 * math.exp(-(along / 2.5) ** 2) * torch.exp(-(off / 3.0) ** 2)


def test_a_midpoint_start_finds_a_minimum_between_two_coarse_rolls_of_a_valley():
    search = Chain([GridSearch(azimuth_rounds=((-30.0, -15.0, 15.0, 30.0),)), single_start_trust(iterations=10)])
    settings = dict(range=(-45.0, 45.0), step=15.0, iterations=6, popsize=8, extra_iterations=6, keep=2)
    ends = RollSearch(**settings, midpoints=0).run(lambda r: ValleyWell(r), search, Candidate(60.0))
    mid = RollSearch(**settings).run(lambda r: ValleyWell(r), search, Candidate(60.0))
    assert ends.loss > 0.5 and abs(ends.roll + 37.0) > 5.0  # stuck in the dip at the coarse roll
    assert mid.loss < 0.3 and mid.roll == pytest.approx(-37.0, abs=1.5)
