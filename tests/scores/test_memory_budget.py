"""``max_memory_gb``: the scores' rows per model call chosen from a memory budget, the results unchanged."""

import pytest
import torch

from gen2sm.backbones import memory
from gen2sm.backbones.zero123 import Zero123Backbone, random_components
from gen2sm.generators import BackboneGenerator
from gen2sm.images import load_view
from gen2sm.scores import OneSideScore, TwoSideScore


@pytest.fixture(scope="module")
def setup():
    memory.clear_cache()
    bb = Zero123Backbone.from_components(*random_components("tiny", seed=0))
    rng = torch.Generator().manual_seed(0)
    whole = torch.ones(64, 64, dtype=torch.bool).numpy()  # noise images: the whole image is the "object"
    ref = load_view((torch.rand(3, 64, 64, generator=rng) * 255).to(torch.uint8).permute(1, 2, 0).numpy(), mask=whole, elevation=30.0)
    query = load_view((torch.rand(3, 64, 64, generator=rng) * 255).to(torch.uint8).permute(1, 2, 0).numpy(), mask=whole, elevation=20.0)
    return bb, ref, query


def _generator():
    return BackboneGenerator(n_views=3, generation={"steps": 2})


def test_budget_caps_the_chunks_and_leaves_the_loss(setup):
    bb, ref, query = setup
    gb = memory.row_memory(bb, grad=True).bytes_for(5) / memory.GB  # room for 5 gradient rows
    plain = TwoSideScore(generator=_generator(), n_samples=2)
    budget = TwoSideScore(generator=_generator(), n_samples=2, max_memory_gb=gb)
    assert plain.chunk_sizes(bb) == (256, 32)
    rows, grad_rows = budget.chunk_sizes(bb)
    assert grad_rows == memory.rows_for_budget(bb, gb, grad=True) == 5 and rows == min(256, memory.rows_for_budget(bb, gb, grad=False))
    state = plain.prepare_reference(bb, ref, 30.0)
    el, az = torch.tensor([20.0, 35.0, 50.0]), torch.tensor([0.0, 90.0, 200.0])
    f, g = plain.objective(bb, state, query), budget.objective(bb, state, query)
    assert g.grad_chunk_rows == 5 and f.grad_chunk_rows == 32
    torch.testing.assert_close(g(el, az), f(el, az), rtol=1e-6, atol=0.0)
    lf, *gf = f.value_and_grad(el, az)
    lg, *gg = g.value_and_grad(el, az)
    torch.testing.assert_close(lg, lf, rtol=1e-6, atol=0.0)
    for a, b in zip(gg, gf):  # the random model's gradients are tiny: compare at their own scale
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4 * float(b.abs().max()))
    # a huge budget: the configured chunks are the limits
    assert TwoSideScore(generator=_generator(), max_memory_gb=1e4).chunk_sizes(bb) == (256, 32)
    assert OneSideScore(max_memory_gb=gb).chunk_sizes(bb)[1] == 5


def test_bad_budgets_are_refused(setup):
    bb, _, _ = setup
    for bad in (0, -2.0, "24", True):
        with pytest.raises(ValueError, match="max_memory_gb"):
            TwoSideScore(generator=_generator(), max_memory_gb=bad)
    with pytest.raises(ValueError, match="too small for one"):
        TwoSideScore(generator=_generator(), max_memory_gb=1e-6).chunk_sizes(bb)


def test_the_config_knob_reaches_the_score():
    from gen2sm.config import compose, instantiate_node
    from gen2sm.scores.base import Score

    assert instantiate_node(compose("light", ["backbone=tiny_random", "max_memory_gb=24"]), "score", Score).max_memory_gb == 24.0
    assert instantiate_node(compose("paper", ["backbone=tiny_random"]), "score", Score).max_memory_gb is None
    assert instantiate_node(compose("paper", ["score=one_side", "max_memory_gb=8"]), "score", Score).max_memory_gb == 8.0
