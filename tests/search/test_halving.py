"""Successive halving over the coarse grid with view pruning: rungs, term bookkeeping, basins, bad input."""

from pathlib import Path

import pytest
import torch
from _toy import Quadratic

from gen2sm.search import Bounds, Candidate, GridSearch, HalvingGridSearch
from gen2sm.search.halving import nearest_terms, spread_terms


OFFICIAL_ROUNDS = ((-30.0, -15.0, 15.0, 30.0), (-10.0, -5.0, 5.0, 10.0))


def points(call):
    return sorted(zip(call["elevation"].tolist(), call["azimuth"].tolist()))


def test_spread_and_nearest_terms_known_answers():
    assert spread_terms(64, 4) == [0, 16, 32, 48]
    assert spread_terms(10, 3) == [0, 3, 6]
    assert spread_terms(3, 8) == [0, 1, 2]
    vp = torch.tensor([[0.0, 0.0], [30.0, 90.0], [30.0, 100.0], [-20.0, 270.0], [89.0, 0.0]], dtype=torch.float64)
    assert nearest_terms(vp, 30.0, 95.0)[:2] in ([1, 2], [2, 1])
    assert nearest_terms(vp, 30.0, 99.0)[0] == 2
    assert nearest_terms(vp, -25.0, 265.0)[0] == 3
    assert nearest_terms(vp, 90.0, 123.0)[0] == 4  # at the pole the azimuth does not matter
    assert sorted(nearest_terms(vp, 10.0, 10.0)) == list(range(5))


def test_rungs_candidate_by_candidate_and_their_terms():
    f = Quadratic(e0=47.0, a0=100.0, n_terms=16)
    s = HalvingGridSearch(rungs=(4, 8), keep=(8,), basins=1, view_order="spread", azimuth_rounds=OFFICIAL_ROUNDS, decide_terms=None,
                          final_elevation_offsets=None)
    res = s.run(f, Candidate(30.0))
    spent = f.rows
    coarse = f.calls[0]
    assert points(coarse) == sorted((e, float(a)) for e in (0.0, 30.0, 60.0) for a in range(0, 360, 45))
    assert coarse["terms"] == [0, 4, 8, 12]  # rung 0: 4 spread terms
    rung1 = f.calls[1]
    assert len(rung1["elevation"]) == 8 and rung1["terms"] == [2, 6, 10, 14]  # the next stride, for the 8 best only
    # the 8 survivors are the 8 best coarse candidates
    coarse_loss = f(coarse["elevation"], coarse["azimuth"])
    best8 = set(sorted(zip(coarse_loss.tolist(), points(coarse)))[i][1] for i in range(8))
    assert set(points(rung1)) == best8
    # azimuth rounds: new candidates get all 8 terms in one call
    az1 = f.calls[2]
    assert az1["terms"] == [0, 4, 8, 12, 2, 6, 10, 14]
    assert points(az1) == [(60.0, 60.0), (60.0, 75.0), (60.0, 105.0), (60.0, 120.0)]
    assert points(f.calls[3]) == [(60.0, 95.0), (60.0, 100.0), (60.0, 110.0), (60.0, 115.0)]
    assert points(f.calls[4]) == [(45.0, 100.0), (75.0, 100.0)]
    assert (res.elevation, res.azimuth) == (45.0, 100.0)
    # the reported loss is the sum over the last rung's 8 terms, as every compared candidate's
    assert res.loss == pytest.approx(f(45.0, 100.0).item() * 8 / 16)
    assert res.rows == spent == 24 * 4 + 8 * 4 + 10 * 8
    assert [e.stage for e in res.trace][0] == "halving:rung0" and res.trace[-1].stage == "halving:elevation"


def test_default_rounds_halve_the_distance_to_a_unimodal_minimum():
    for a0 in (100.0, 112.0, 67.6, 359.0):
        f = Quadratic(e0=30.0, a0=a0, n_terms=32)
        res = HalvingGridSearch().run(f, Candidate(30.0))
        assert abs((res.azimuth - a0 + 180.0) % 360.0 - 180.0) <= 2.5
        assert len(f.calls[2]["elevation"]) <= 4  # 2 offsets in each of at most 2 basins


def test_far_fewer_rows_than_the_grid_for_the_same_answer():
    f, g = Quadratic(e0=47.0, a0=100.0, n_terms=64), Quadratic(e0=47.0, a0=100.0, n_terms=64)
    res = HalvingGridSearch(rungs=(4, 8), keep=(8,), basins=1, azimuth_rounds=OFFICIAL_ROUNDS, final_elevation_offsets=None).run(
        f, Candidate(30.0))
    ref = GridSearch().run(g, Candidate(30.0))
    assert (res.elevation, res.azimuth) == (ref.elevation, ref.azimuth)
    # 24 x 4 + 8 x 4 + 10 x 8 term evaluations against 34 x 64
    assert res.rows == 24 * 4 + 8 * 4 + 10 * 8 and ref.rows == 34 * 64


class TermObjective:
    """Terms with viewpoints; term ``i``'s loss is its own bowl around the truth, scaled by how near the
    view is to the candidate (near views discriminate). Records the terms of every call."""

    def __init__(self, e0=40.0, a0=200.0, n_terms=12):
        self.e0, self.a0, self.n_terms = e0, a0, n_terms
        self.term_viewpoints = torch.stack([torch.full((n_terms,), 30.0, dtype=torch.float64),
                                            torch.arange(n_terms, dtype=torch.float64) * 360.0 / n_terms], 1)
        self.calls, self.rows = [], 0

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        el, az = torch.as_tensor(elevation, dtype=torch.float64), torch.as_tensor(azimuth, dtype=torch.float64)
        idx = list(range(self.n_terms)) if terms is None else list(terms)
        self.calls.append({"elevation": el.clone(), "azimuth": az.clone(), "terms": terms})
        self.rows += el.numel() * len(idx)
        d = torch.remainder(az - self.a0 + 180.0, 360.0) - 180.0
        bowl = 1e-4 * (el - self.e0) ** 2 + 1e-4 * d**2
        return bowl * len(idx)

    def stage(self, purpose):
        return self


def test_nearest_view_order_takes_the_views_nearest_the_best_candidate():
    f = TermObjective(n_terms=12)  # views every 30 degrees of azimuth at 30 elevation
    HalvingGridSearch(rungs=(3, 6), keep=(4,), basins=1, view_order="nearest").run(f, Candidate(30.0))
    assert f.calls[0]["terms"] == [0, 4, 8]
    best = min(points(f.calls[0]), key=lambda p: f(p[0], p[1], terms=[0]).item())
    assert best == (30.0, 180.0)
    # rung 1 adds the 3 views nearest (30, 180) that rung 0 did not use: azimuths 180 (6), 150/210 (5, 7)
    assert sorted(f.calls[1]["terms"]) == [5, 6, 7]
    # without term viewpoints, "nearest" falls back to "spread"
    g = Quadratic(e0=40.0, a0=200.0, n_terms=12)
    HalvingGridSearch(rungs=(3, 6), keep=(4,), basins=1, view_order="nearest").run(g, Candidate(30.0))
    assert g.calls[1]["terms"] == [2, 6, 10]


class TwoBasins(Quadratic):
    """A wide shallow basin at azimuth 90 and a narrow deeper one at 250, between the coarse azimuths
    225 and 270 (the coarse grid sees it only as the second basin)."""

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        base = super().__call__(elevation, azimuth, d_radius, terms)
        az = torch.as_tensor(azimuth, dtype=torch.float64)
        d = torch.remainder(az - 250.0 + 180.0, 360.0) - 180.0
        n_used = self.n_terms if terms is None else len(terms)
        narrow = (0.25 - 0.6 * torch.exp(-(d / 20.0) ** 2)) * n_used / self.n_terms
        return torch.minimum(base + 0.1 * n_used / self.n_terms, narrow + 0.1 * n_used / self.n_terms + 0.0 * base)


def test_two_basins_finds_the_narrow_basin_the_first_one_hides():
    one = HalvingGridSearch(rungs=(4, 8), keep=(8,), basins=1, final_elevation_offsets=(), azimuth_rounds=OFFICIAL_ROUNDS)
    two = HalvingGridSearch(rungs=(4, 8), keep=(8,), basins=2, final_elevation_offsets=(), azimuth_rounds=OFFICIAL_ROUNDS)
    f = TwoBasins(e0=30.0, a0=90.0, a=1e-4, b=2e-5, n_terms=16)
    # the coarse grid ranks the wide basin first ...
    assert f(30.0, 90.0).item() < f(30.0, 270.0).item() and f(30.0, 90.0).item() < f(30.0, 225.0).item()
    r1, r2 = one.run(f, Candidate(30.0)), two.run(f, Candidate(30.0))
    assert abs(r1.azimuth - 90.0) < 1e-6
    assert abs(r2.azimuth - 250.0) <= 5.0 and r2.loss < r1.loss
    assert r2.alternatives and abs(r2.alternatives[0][1] - 90.0) < 30.0  # the other basin is carried on


def test_bounds_and_uninformed_elevation():
    f = Quadratic(e0=22.0, a0=350.0, n_terms=8)
    res = HalvingGridSearch(rungs=(2, 4), keep=(6,)).run(f, Candidate(None), Bounds((-10.0, 50.0)))
    assert sorted(set(f.calls[0]["elevation"].tolist())) == [0.0, 20.0, 40.0]
    assert -10.0 <= res.elevation <= 50.0 and all(0.0 <= a < 360.0 for c in f.calls for a in c["azimuth"].tolist())


def test_more_rungs_than_terms_are_capped():
    f = Quadratic(e0=47.0, a0=100.0, n_terms=3)
    res = HalvingGridSearch(rungs=(2, 8), keep=(4,)).run(f, Candidate(30.0))
    assert f.calls[0]["terms"] == [0, 1] and f.calls[1]["terms"] == [2]  # the one term left
    assert res.loss == pytest.approx(f(res.elevation, res.azimuth).item())


@pytest.mark.parametrize("kwargs, match", [
    ({"rungs": ()}, "increasing"), ({"rungs": (4, 4), "keep": (2,)}, "increasing"), ({"rungs": (4, 8), "keep": ()}, "one survivor count"),
    ({"rungs": (2, 4, 8), "keep": (4, 6)}, "not increase"), ({"view_order": "random"}, "view_order"), ({"schedule": "nope"}, "schedule"),
    ({"separation": 0.0}, "separation"), ({"basins": 0}, "basins"), ({"rungs": (0, 4)}, "rungs"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HalvingGridSearch(**kwargs)


#: the benchmarks' config groups, where the halving searches live (benchmarks/frontier.py adds them to the search path)
BENCHMARK_CONFIGS = Path(__file__).resolve().parents[2] / "benchmarks" / "configs"


def test_presets_light_and_fast_compose():
    from gen2sm.config import compose, instantiate_node
    from gen2sm.search import SearchStrategy, TrustRegionRefine

    halving, trust = instantiate_node(compose("fast", ["backbone=tiny_random", "search=halving_trust"], [BENCHMARK_CONFIGS]), "search",
                                      SearchStrategy).strategies
    assert isinstance(halving, HalvingGridSearch) and halving.rungs == (4, 8, 16) and isinstance(trust, TrustRegionRefine)
    light = compose("light", ["backbone=tiny_random"])  # the fast preset's search on 16 views
    grid, trust = instantiate_node(light, "search", SearchStrategy).strategies
    assert isinstance(grid, GridSearch) and grid.final_elevation_offsets == (-15.0, 15.0) and light.n_views == 16 and light.n_samples == 1
    assert isinstance(trust, TrustRegionRefine) and trust.iterations == 6 and trust.term_stride == 2
    fast = compose("fast", ["backbone=tiny_random"])
    grid, trust = instantiate_node(fast, "search", SearchStrategy).strategies
    assert isinstance(grid, GridSearch) and grid.final_elevation_offsets == (-15.0, 15.0) and fast.n_views == 6 and fast.n_samples == 1
    assert isinstance(trust, TrustRegionRefine) and trust.iterations == 6 and trust.starts == 1 and trust.term_stride == 2
    (grid,) = instantiate_node(compose("fast", ["search=grid_fast"], [BENCHMARK_CONFIGS]), "search", SearchStrategy).strategies
    assert grid.final_elevation_offsets == ()  # the fast preset before its final elevation round
    (halving,) = instantiate_node(compose("fast", ["search=halving"], [BENCHMARK_CONFIGS]), "search", SearchStrategy).strategies
    assert isinstance(halving, HalvingGridSearch) and halving.decide_terms == 20


def test_the_basin_decision_uses_more_views_nearest_each_end():
    f = TermObjective(n_terms=12)
    s = HalvingGridSearch(rungs=(3, 6), keep=(4,), basins=2, separation=30.0, view_order="nearest", decide_terms=10,
                          azimuth_rounds=(), final_elevation_offsets=())
    res = s.run(f, Candidate(30.0))
    decide = f.calls[-1]
    assert len(decide["elevation"]) == 2 and len(decide["terms"]) == 4  # the 2 basin ends on 4 more views
    used = set(f.calls[0]["terms"]) | set(f.calls[1]["terms"])
    assert not used & set(decide["terms"])
    # the added views alternate: the nearest unused one of each end first
    ends = points(decide)
    firsts = {nearest_terms(f.term_viewpoints, *e)[0] for e in ends} - used
    assert firsts <= set(decide["terms"])
    assert res.loss == pytest.approx(f(res.elevation, res.azimuth, terms=list(range(10))).item())  # 10 terms' sum
    assert [e.stage for e in res.trace][-1] == "halving:decide"
    with pytest.raises(ValueError, match="decide_terms"):
        HalvingGridSearch(decide_terms=0)
