"""The bounded degree-step refinement: the same steps at any loss scale, never uphill, several starts."""

import math

import pytest
import torch
from _toy import Quadratic, single_start_trust

from gen2sm.search import Bounds, Candidate, Chain, GridSearch, TrustRegionRefine


@pytest.mark.parametrize("scale", [1e-8, 1.0, 1e6])
def test_converges_whatever_the_loss_scale(scale):
    f = Quadratic(e0=33.3, a0=101.7, a=scale, b=scale)
    res = single_start_trust(iterations=20).run(f, Candidate(30.0, 97.0))
    assert res.elevation == pytest.approx(33.3, abs=0.1) and res.azimuth == pytest.approx(101.7, abs=0.1)


def test_identical_path_at_two_loss_scales():
    paths = []
    for scale in (1e-6, 1e3):
        res = single_start_trust(iterations=10).run(Quadratic(e0=40.0, a0=50.0, a=scale, b=3 * scale), Candidate(35.0, 45.0))
        paths.append([(round(e.elevation, 9), round(e.azimuth, 9)) for e in res.trace])
    assert paths[0] == paths[1]


def test_steps_are_bounded_and_never_uphill():
    f = Quadratic(e0=80.0, a0=300.0, a=1e-4, b=1e-4)
    r = single_start_trust(iterations=12, step=2.0, max_step=5.0)
    res = r.run(f, Candidate(10.0, 0.0))
    accepted = [e for e in res.trace]
    best = math.inf
    prev = (10.0, 0.0)
    for e in accepted:
        if e.loss < best:
            # degrees of arc on the viewing sphere where the refinement starts: an azimuth degree is cos(10°) of one
            d = math.hypot(e.elevation - prev[0], math.cos(math.radians(10.0)) * ((e.azimuth - prev[1] + 180) % 360 - 180))
            assert d <= 5.0 + 1e-9
            best, prev = e.loss, (e.elevation, e.azimuth)
    assert res.loss == pytest.approx(min(e.loss for e in res.trace))
    assert res.loss <= res.trace[0].loss  # never worse than the start


def test_elevation_stays_in_bounds():
    res = single_start_trust(iterations=10).run(Quadratic(e0=80.0, a0=0.0), Candidate(55.0, 0.0), Bounds((-10.0, 60.0)))
    assert res.elevation <= 60.0


class TwoBasins:
    """A wide, shallow basin at azimuth 41 (where a coarse grid stops) and a narrow, deeper one at 205."""

    n_terms, rows = 1, 0

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        el, az = torch.as_tensor(elevation, dtype=torch.float64), torch.as_tensor(azimuth, dtype=torch.float64)
        self.rows += el.numel()
        d1 = torch.remainder(az - 41.0 + 180.0, 360.0) - 180.0
        d2 = torch.remainder(az - 205.0 + 180.0, 360.0) - 180.0
        return (1.0 - 0.95 * torch.exp(-(d1 / 20) ** 2) - 1.0 * torch.exp(-(d2 / 10) ** 2)) + 1e-3 * (el - 30.0) ** 2


def test_grid_alternatives_let_the_refinement_find_the_second_basin():
    f = TwoBasins()
    grid = GridSearch(keep=2, separation=60.0, azimuth_rounds=())  # coarse 45° grid only: 45° beats 225° there
    coarse = grid.run(f, Candidate(30.0))
    assert coarse.azimuth == pytest.approx(45.0) and coarse.alternatives and coarse.alternatives[0][1] == pytest.approx(225.0)
    one = Chain([GridSearch(keep=2, azimuth_rounds=()), single_start_trust(iterations=10, starts=1)]).run(f, Candidate(30.0))
    two = Chain([GridSearch(keep=2, azimuth_rounds=()), single_start_trust(iterations=20, starts=2)]).run(f, Candidate(30.0))  # 10 tries each
    assert one.azimuth == pytest.approx(41.0, abs=0.5) and two.azimuth == pytest.approx(205.0, abs=0.5)


def test_term_stride_uses_every_other_term_and_one_evaluation_per_try():
    full, half = Quadratic(e0=33.0, a0=101.0, n_terms=8), Quadratic(e0=33.0, a0=101.0, n_terms=8)
    r_full = single_start_trust(iterations=6).run(full, Candidate(30.0, 97.0))
    r_half = single_start_trust(iterations=6, term_stride=2).run(half, Candidate(30.0, 97.0))
    assert all(c["terms"] == [0, 2, 4, 6] for c in half.calls)
    assert len(full.calls) == 1 + 6  # a start and one loss-and-gradient evaluation per try
    assert half.rows * 2 == full.rows and r_half.rows * 2 == r_full.rows
    assert (r_half.elevation, r_half.azimuth) == pytest.approx((r_full.elevation, r_full.azimuth))  # terms share the loss equally


def test_steps_are_arcs_on_the_sphere():
    # at 60 degrees elevation an azimuth-only gradient turns twice as many azimuth degrees as at 0
    at = {}
    for el in (0.0, 60.0):
        res = single_start_trust(iterations=1, step=2.0, sphere_metric=True).run(Quadratic(e0=el, a0=150.0, a=1.0, b=1e-4), Candidate(el, 100.0))
        at[el] = res.trace[1].azimuth - 100.0
    assert at[0.0] == pytest.approx(2.0) and at[60.0] == pytest.approx(4.0)
    plain = single_start_trust(iterations=1, step=2.0, sphere_metric=False).run(Quadratic(e0=60.0, a0=150.0, a=1.0, b=1e-4), Candidate(60.0, 100.0))
    assert plain.trace[1].azimuth - 100.0 == pytest.approx(2.0)


def test_grid_refines_the_other_basin_when_asked():
    f = TwoBasins()
    plain = GridSearch(keep=2).run(f, Candidate(30.0))
    assert plain.azimuth == pytest.approx(40.0, abs=5.0)  # the wide basin wins at the grid's resolution
    both = GridSearch(keep=2, refine_alternatives=True).run(f, Candidate(30.0))
    assert both.azimuth == pytest.approx(205.0, abs=5.0) and both.alternatives[0][1] == pytest.approx(40.0, abs=5.0)
    assert any(e.stage.startswith("grid:basin:azimuth") for e in both.trace)
    assert len(both.trace) - len(plain.trace) == 4 * 2 + 2  # the rounds again in the second basin


def test_alternatives_far_worse_than_the_start_are_not_refined():
    f = TwoBasins()
    grid = GridSearch(keep=2, azimuth_rounds=())
    never_stop = dict(iterations=10, starts=2, min_step=1e-12)  # every try is spent
    pruned = Chain([grid, single_start_trust(alternative_ratio=1.01, **never_stop)]).run(f, Candidate(30.0))
    assert [e.stage for e in pruned.trace if e.stage.startswith("trust:1:")] == ["trust:1:start"]
    assert sum(e.stage.startswith("trust:0:") for e in pruned.trace) == 1 + 10  # its share went to the first start
    both = Chain([grid, single_start_trust(**never_stop)]).run(f, Candidate(30.0))
    # the chosen start may use all but 10 // 3 = 3 tries, the other gets the rest
    assert [sum(e.stage.startswith(f"trust:{i}:") for e in both.trace) for i in (0, 1)] == [1 + 7, 1 + 3]
    # a start that stops early (converged: its radius fell below min_step) leaves its tries to the next
    early = Chain([grid, single_start_trust(iterations=10, starts=2)]).run(f, Candidate(30.0))
    first, second = (sum(e.stage.startswith(f"trust:{i}:") and not e.stage.endswith("start") for e in early.trace) for i in (0, 1))
    assert first < 7 and second == 10 - first


def _first_steps(res, start):
    """The first two tries' steps from the start, in degrees of arc at the start (the first is rejected below)."""
    c = math.cos(math.radians(start[0]))
    tries = [e for e in res.trace if not e.stage.endswith("start")]
    return [(e.elevation - start[0], c * ((e.azimuth - start[1] + 180.0) % 360.0 - 180.0)) for e in tries[:2]], tries


@pytest.mark.parametrize("reset", [1.0, 0.0])
def test_a_rejected_try_restarts_the_model_from_steepest_descent(reset):
    # the first step (4 degrees) overshoots a minimum 1.6 degrees away and is rejected; with the reset the
    # second try steps exactly down the gradient at the start, by the narrowed radius (0.25 x 4 = 1 degree)
    f = Quadratic(e0=30.0, a0=100.0, a=1e-4, b=3e-3)
    start = (29.0, 101.3)
    res = single_start_trust(iterations=6, step=4.0, shrink=0.25, reset_cos=reset).run(f, Candidate(*start))
    (s1, s2), tries = _first_steps(res, start)
    assert tries[0].loss > res.trace[0].loss and math.hypot(*s1) == pytest.approx(4.0)  # rejected
    c = math.cos(math.radians(start[0]))
    g = (2 * f.a * (start[0] - f.e0), 2 * f.b * ((start[1] - f.a0 + 180.0) % 360.0 - 180.0) / c)
    cos = -(s2[0] * g[0] + s2[1] * g[1]) / (math.hypot(*s2) * math.hypot(*g))
    if reset:
        assert cos == pytest.approx(1.0, abs=1e-9) and math.hypot(*s2) == pytest.approx(1.0, abs=1e-9)
    else:  # the model learned from the rejected try bends the step away from steepest descent
        assert cos < 0.999
    assert res.loss < res.trace[0].loss


def test_the_reset_changes_nothing_when_no_try_is_rejected():
    f = Quadratic(e0=30.0, a0=100.0, a=1e-4, b=3e-3)
    paths = []
    for reset in (1.0, 0.0):
        res = single_start_trust(iterations=9, reset_cos=reset).run(f, Candidate(22.0, 93.0))
        assert all(b.loss < a.loss for a, b in zip(res.trace, res.trace[1:]))  # every try accepted
        paths.append([(e.elevation, e.azimuth) for e in res.trace])
    assert paths[0] == paths[1]


def test_a_rejected_step_close_to_steepest_descent_keeps_the_model():
    # the same overshoot as above, but the first step *is* steepest descent (cosine 1): a reset_cos below 1
    # keeps the model, whose update from the rejected try bends the second step
    f = Quadratic(e0=30.0, a0=100.0, a=1e-4, b=3e-3)
    start = (29.0, 101.3)
    paths = [[(e.elevation, e.azimuth) for e in single_start_trust(iterations=6, step=4.0, reset_cos=r).run(f, Candidate(*start)).trace]
             for r in (0.0, 0.5, 0.99, 1.0)]
    assert paths[0] == paths[1] == paths[2] != paths[3]


def test_the_early_stop_saves_tries_once_the_pose_is_settled():
    f = Quadratic(e0=33.3, a0=101.7, a=1e-4, b=3e-4)
    plain = single_start_trust(iterations=20, min_step=1e-4).run(f, Candidate(30.0, 97.0))
    early = single_start_trust(iterations=20, min_step=1e-4, settle=0.5).run(f, Candidate(30.0, 97.0))
    path = lambda r: [(e.elevation, e.azimuth, e.loss) for e in r.trace]  # noqa: E731
    assert len(early.trace) < len(plain.trace) and early.rows < plain.rows
    assert path(early) == path(plain)[: len(early.trace)]  # the same tries until it stops
    # it stops where the model's next step is under 0.5 degrees of arc: the pose is that close to the minimum
    c = math.cos(math.radians(33.3))
    assert math.hypot(early.elevation - 33.3, c * (early.azimuth - 101.7)) < 0.5
    assert plain.elevation == pytest.approx(33.3, abs=1e-2) and plain.azimuth == pytest.approx(101.7, abs=1e-2)


def test_one_short_step_does_not_stop_it():
    # the model learned along the azimuth takes one 0.3-degree step across the valley, then a 1.8-degree
    # one along it: a settle of 0.5 must not stop after the first
    f = Quadratic(e0=33.3, a0=101.7, a=1e-4, b=3e-4)
    res = single_start_trust(iterations=20, min_step=1e-4, settle=0.5).run(f, Candidate(30.0, 97.0))
    steps = [math.hypot(b.elevation - a.elevation, b.azimuth - a.azimuth) for a, b in zip(res.trace, res.trace[1:])]
    assert any(s < 0.5 for s in steps[:-2]) and res.elevation == pytest.approx(33.3, abs=0.1)


def test_bad_settings():
    for bad in (-0.1, math.inf, True, "1"):
        with pytest.raises(ValueError, match="settle must be a finite number"):
            TrustRegionRefine(settle=bad)
    with pytest.raises(ValueError, match="min_step <= step <= max_step"):
        TrustRegionRefine(step=10.0, max_step=5.0)
    with pytest.raises(ValueError, match="starts must be a positive integer"):
        TrustRegionRefine(starts=0)
    with pytest.raises(ValueError, match="term_stride must be a positive integer"):
        TrustRegionRefine(term_stride=0)
    with pytest.raises(ValueError, match="alternative_ratio must be >= 1"):
        TrustRegionRefine(alternative_ratio=0.5)
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match=r"reset_cos must be in \[0, 1\]"):
            TrustRegionRefine(reset_cos=bad)
    with pytest.raises(ValueError, match="needs an initial elevation"):
        TrustRegionRefine().run(Quadratic(), Candidate(None))
    with pytest.raises(ValueError, match="keep must be a positive integer"):
        GridSearch(keep=0)
