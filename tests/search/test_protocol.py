"""The objective protocol of the search: real objectives implement it, plain callables are adapted."""

import pytest
import torch
from _toy import Quadratic, ToyBackbone, toy_view

from gen2sm.generators import BackboneGenerator
from gen2sm.scores import GenerateMatchScore, OneSideScore, TwoSideScore
from gen2sm.search import Candidate, GridSearch, SearchObjective
from gen2sm.search.base import as_search_objective, autograd_value_and_grad


@pytest.mark.parametrize("score", [TwoSideScore(generator=BackboneGenerator(n_views=4)), OneSideScore()])
def test_score_objectives_implement_the_protocol(score):
    bb = ToyBackbone()
    state = score.prepare_reference(bb, toy_view(30.0, 40.0), 30.0)
    f = score.objective(bb, state, toy_view(45.0, 80.0))
    assert isinstance(f, SearchObjective) and as_search_objective(f) is f
    assert isinstance(f.stage("refine"), SearchObjective)


def test_a_plain_callable_is_adapted_with_its_own_counters_and_stage():
    f = Quadratic(n_terms=3)
    g = as_search_objective(f)
    assert not isinstance(f, SearchObjective) and isinstance(g, SearchObjective)
    assert g.n_terms == 3 and g.rows == 0
    g(torch.tensor([1.0, 2.0]), torch.tensor([3.0, 4.0]))
    assert g.rows == f.rows == 6
    assert g.stage("refine").n_terms == 3  # no stage of its own: the same function

    def bare(el, az, dr=None, terms=None):
        return (torch.as_tensor(el) - 1.0) ** 2 + 2.0 * torch.as_tensor(az)

    b = as_search_objective(bare)
    assert b.rows == 0 and b.n_terms == 1
    loss, g_el, g_az, g_dr = b.value_and_grad(torch.tensor([3.0]), torch.tensor([5.0]))
    assert loss.tolist() == [14.0] and g_el.tolist() == [4.0] and g_az.tolist() == [2.0] and g_dr.tolist() == [0.0]
    with pytest.raises(ValueError, match="callable"):
        as_search_objective(42)


def test_autograd_value_and_grad_of_an_analytic_function():
    f = Quadratic(e0=10.0, a0=20.0, d0=0.5, a=2.0, b=3.0, c=4.0, n_terms=1)
    loss, g_el, g_az, g_dr = autograd_value_and_grad(f, [12.0], [25.0], [1.0])
    assert loss.item() == pytest.approx(2 * 4 + 3 * 25 + 4 * 0.25)
    assert (g_el.item(), g_az.item(), g_dr.item()) == (pytest.approx(8.0), pytest.approx(30.0), pytest.approx(4.0))


def test_a_generate_and_match_objective_is_searched_through_the_protocol():
    bb = ToyBackbone()
    score = GenerateMatchScore(steps=2, guidance=1.0)
    state = score.prepare_reference(bb, toy_view(30.0, 40.0), 30.0)
    f = score.objective(bb, state, toy_view(30.0, 130.0))
    assert isinstance(f, SearchObjective)
    res = GridSearch().run(f, Candidate(30.0))
    assert res.rows == f.rows > 0 and abs(res.azimuth - 90.0) <= 5.0
