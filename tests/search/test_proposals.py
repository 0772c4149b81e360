"""An initializer's proposals in the search: added to the grid's coarse round, or the grid skipped when confident."""

import math
from pathlib import Path

import pytest
import torch

from gen2sm.search import Candidate, Chain, GridSearch, HalvingGridSearch


class NarrowWell:
    """A narrow deep well at (47, 100) (2° wide: the 45° coarse grid steps over it) and a broad shallow one at (30, 250)."""

    n_terms = 1

    def __init__(self):
        self.calls, self.rows = [], 0

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        el = torch.as_tensor(elevation, dtype=torch.float64)
        az = torch.as_tensor(azimuth, dtype=torch.float64)
        self.calls.append((el.clone(), az.clone()))
        self.rows += el.numel()

        def d2(e0, a0):
            return (el - e0) ** 2 + ((az - a0 + 180.0) % 360.0 - 180.0) ** 2

        narrow = 1.0 - torch.exp(-d2(47.0, 100.0) / (2 * 2.0**2))
        broad = 0.5 + 1e-5 * d2(30.0, 250.0)
        return torch.minimum(narrow, broad)


def test_a_proposal_in_the_coarse_round_finds_the_basin_the_grid_steps_over():
    alone = GridSearch().run(NarrowWell(), Candidate(30.0))
    assert abs((alone.azimuth - 250.0 + 180) % 360 - 180) < 20  # the grid alone settles in the broad well
    f = NarrowWell()
    res = GridSearch().run(f, Candidate(30.0, proposals=((46.0, 102.0, 0.4),)))
    assert math.hypot(res.elevation - 47.0, (res.azimuth - 100.0 + 180) % 360 - 180) < 3.0
    stages = [e.stage for e in res.trace]
    assert stages.count("grid:coarse") == 3 * 8 + 1 and "grid:proposal" not in stages  # the grid plus the proposal
    assert len(f.calls[0][0]) == 25  # in the coarse round's one call


def test_a_confident_proposal_skips_the_coarse_grid():
    f = NarrowWell()
    res = GridSearch(skip_when_confident=0.9).run(f, Candidate(30.0, proposals=((46.0, 102.0, 0.95),)))
    stages = [e.stage for e in res.trace]
    assert stages[0] == "grid:proposal" and "grid:coarse" not in stages and len(f.calls[0][0]) == 1
    assert math.hypot(res.elevation - 47.0, (res.azimuth - 100.0 + 180) % 360 - 180) < 3.0
    assert res.rows == 1 + 4 + 4 + 2  # the proposal, two azimuth rounds, the final elevation round
    # below the confidence the grid runs as without skipping
    g = NarrowWell()
    GridSearch(skip_when_confident=0.9).run(g, Candidate(30.0, proposals=((46.0, 102.0, 0.5),)))
    assert len(g.calls[0][0]) == 25


def test_proposals_outside_the_bounds_are_dropped_and_bad_ones_refused():
    from gen2sm.search import Bounds

    f = NarrowWell()
    GridSearch().run(f, Candidate(30.0, proposals=((-40.0, 103.0, 0.4),)), Bounds((-5.0, 90.0)))
    assert len(f.calls[0][0]) == 24
    with pytest.raises(ValueError, match="confidence"):
        Candidate(30.0, proposals=((46.0, 102.0, 1.5),))
    with pytest.raises(ValueError, match="elevation, azimuth, confidence"):
        Candidate(30.0, proposals=((45.0, 103.0),))
    with pytest.raises(ValueError, match="skip_when_confident"):
        GridSearch(skip_when_confident=2.0)


def test_which_searches_take_proposals():
    assert Chain([GridSearch()]).accepts_proposals and not Chain([HalvingGridSearch()]).accepts_proposals


def test_the_estimator_records_proposals_and_refusals_and_refuses_a_search_without_them(tmp_path):
    from gen2sm import Gen2SM
    from gen2sm.data.synthetic import Renderer, load_mesh, save_render

    with pytest.raises(ValueError, match="does not evaluate an initializer's proposals"):
        Gen2SM.from_config("fast", ["backbone=tiny_random", "initializer=essential", "n_views=2", "search=halving_trust"],
                           extra_search_path=[Path(__file__).resolve().parents[2] / "benchmarks" / "configs"])
    est = Gen2SM.from_config("fast", ["backbone=tiny_random", "initializer=essential", "n_views=2", "progress=false"])
    with Renderer(load_mesh("procedural:3"), size=64) as r:
        save_render(r.render(30.0, 0.0), tmp_path / "ref.png")
        save_render(r.render(35.0, 160.0), tmp_path / "other.png")
    from gen2sm.images import load_view

    state = est.prepare_reference(tmp_path / "ref.png", elevation=30.0)
    # the same image twice: the homography's identity (30, 0), evaluated in the coarse round
    pose = est.estimate(state, load_view(tmp_path / "ref.png", elevation=30.0))
    rec = pose.initializer
    assert rec["name"] == "essential" and rec["refused"] is None and pose.to_dict()["initializer"] == rec and not rec["skipped_grid"]
    (p,) = rec["proposals"]
    assert p["elevation"] == pytest.approx(30.0, abs=1e-6) and p["azimuth"] % 360 == pytest.approx(0.0, abs=1e-6) and p["confidence"] == 1.0
    assert sum(e.stage == "grid:coarse" for e in pose.trace) == 3 * 8  # (30, 0) is a grid point already: nothing added
    # too few matches at 64 px and a 160 degree change (the flow drops out): refused, recorded, and the search runs as without it
    other = est.estimate(state, load_view(tmp_path / "other.png", elevation=35.0))
    assert "fewer than 12" in other.initializer["refused"] and other.initializer["proposals"] == [] and other.refused is None
    assert math.isfinite(other.elevation) and sum(e.stage == "grid:coarse" for e in other.trace) == 3 * 8
    assert Gen2SM.from_config("fast", ["backbone=tiny_random", "n_views=2"]).initializer is None
