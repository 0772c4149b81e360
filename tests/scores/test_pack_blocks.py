"""Packing row blocks into model calls (``pack_blocks``): both directions of the two-side score in one call.

The packed computation must equal the unpacked one within 1e-5 (values and gradients), count the same
rows, and use fewer, fuller calls; the default keeps one block per call (the paper preset's computation).
"""

import math

import numpy as np
import pytest
import torch
from _toy import ToyBackbone, toy_view

from gen2sm.backbones.zero123 import Zero123Backbone, random_components
from gen2sm.config import compose
from gen2sm.generators import BackboneGenerator
from gen2sm.images import load_view
from gen2sm.scores import OneSideScore, TwoSideScore

REF = (30.0, 40.0)
QUERY = (45.0, 150.0)


def two_side(pack: bool, **kw) -> TwoSideScore:
    return TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=2, n_samples_refine=3, pack_blocks=pack, **kw)


@pytest.fixture()
def toy():
    bb = ToyBackbone()
    state = two_side(False, chunk_rows=7).prepare_reference(bb, toy_view(*REF), REF[0])
    return bb, state, toy_view(*QUERY)


def test_packed_calls_are_fewer_and_fuller(toy):
    bb, state, query = toy
    rows = 3 * 8 * 2 * 2  # candidates x views x samples x directions
    calls = {}
    for pack in (False, True):
        f = two_side(pack, chunk_rows=7).objective(bb, state, query)
        bb.calls.clear()
        f(torch.tensor([10.0, 20.0, 30.0]), torch.tensor([0.0, 50.0, 100.0]))
        assert f.rows == rows and sum(c["rows"] for c in bb.calls) == rows
        assert max(c["rows"] for c in bb.calls) <= 7
        calls[pack] = [c["rows"] for c in bb.calls]
    assert len(calls[False]) == 2 * math.ceil(rows / 2 / 7)  # each direction chunked on its own: 2 x 7 calls
    assert len(calls[True]) == math.ceil(rows / 7)  # packed: 14 calls, all full but the last
    assert calls[True][:-1] == [7] * (len(calls[True]) - 1)


def test_one_refinement_evaluation_is_one_call(toy):
    """A refinement's single candidate: both directions' rows in one call when they fit."""
    bb, state, query = toy
    for pack, n_calls in ((False, 2), (True, 1)):
        f = two_side(pack, grad_chunk_rows=64).objective(bb, state, query).stage("refine")
        bb.calls.clear()
        f.value_and_grad(torch.tensor([40.0]), torch.tensor([100.0]), terms=[0, 2, 4, 6])
        assert len(bb.calls) == n_calls and sum(c["rows"] for c in bb.calls) == 4 * 3 * 2


@pytest.mark.parametrize("chunk", [1, 5, 7, 64])
def test_packed_equals_unpacked_values_and_gradients(toy, chunk):
    bb, state, query = toy
    el, az, dr = torch.tensor([5.0, 33.0, 61.0]), torch.tensor([300.0, 12.0, 140.0]), torch.tensor([0.0, 0.01, -0.02])
    out = {}
    for pack in (False, True):
        f = two_side(pack, chunk_rows=chunk, grad_chunk_rows=chunk).objective(bb, state, query)
        out[pack] = (f(el, az, dr), *f.stage("refine").value_and_grad(el, az, dr))
    for a, b in zip(out[False], out[True]):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-12)
    assert bool((out[True][2].abs() > 0).all())  # the gradients are not trivially zero


def test_packing_keeps_the_x0_weighting_of_each_row(toy):
    bb, state, query = toy
    el, az = torch.tensor([20.0, 50.0]), torch.tensor([80.0, 200.0])
    a, b = (two_side(p, chunk_rows=5, weighting="x0").objective(bb, state, query)(el, az) for p in (False, True))
    plain = two_side(False, chunk_rows=5).objective(bb, state, query)(el, az)
    assert torch.allclose(a, b, rtol=1e-5) and not torch.allclose(a, plain, rtol=1e-3)


def test_one_side_packing_is_a_no_op(toy):
    bb, _, query = toy
    ref = toy_view(*REF)
    el, az = torch.tensor([20.0, 50.0]), torch.tensor([80.0, 200.0])
    vals = []
    for pack in (False, True):
        score = OneSideScore(n_samples=3, chunk_rows=2, pack_blocks=pack)
        state = score.prepare_reference(bb, ref, REF[0])
        vals.append(score.objective(bb, state, query)(el, az))
    assert torch.equal(vals[0], vals[1])


def test_bad_pack_blocks_is_refused():
    with pytest.raises(ValueError, match="pack_blocks must be True or False"):
        TwoSideScore(pack_blocks="yes")


def test_config_knob_reaches_the_score():
    assert compose("paper").score.pack_blocks is False  # the paper preset's computation: one block per call
    assert compose("light", overrides=["pack_blocks=true"]).score.pack_blocks is True


def test_packed_equals_unpacked_on_the_tiny_zero123():
    """The real Zero123 code path (diffusers UNet, random tiny weights): packed == unpacked within 1e-5."""
    torch.manual_seed(0)
    bb = Zero123Backbone.from_components(*random_components("tiny", seed=0))
    rng = np.random.default_rng(3)
    ref, query = (load_view(rng.integers(0, 256, (64, 64, 3), dtype=np.uint8), mask=np.ones((64, 64), bool)) for _ in range(2))
    gen = BackboneGenerator(n_views=3, generation={"steps": 2})
    state = TwoSideScore(generator=gen, n_samples=1).prepare_reference(bb, ref, 30.0)
    el, az = torch.tensor([20.0, 40.0]), torch.tensor([30.0, 250.0])
    out = {}
    for pack in (False, True):
        f = TwoSideScore(generator=gen, n_samples=1, n_samples_refine=1, chunk_rows=4, grad_chunk_rows=4,
                         pack_blocks=pack).objective(bb, state, query)
        out[pack] = (f(el, az), *f.stage("refine").value_and_grad(el[:1], az[:1])[:3])
    loss = float(out[False][0].abs().max())
    for a, b in zip(out[False], out[True]):
        rel = float((a - b).abs().max() / b.abs().max().clamp_min(1e-30))
        # a random tiny UNet barely sees the camera: its gradients per degree are ~1e-6 of the loss, so
        # float32 rounding of a different batch reaches their 5th digit; such a gradient must agree
        # within 1e-9 of the loss per degree (1e-5 relative for everything larger)
        assert rel < 1e-5 or float((a - b).abs().max()) < 1e-9 * loss, (rel, a, b)
    assert float((out[False][1] - out[True][1]).abs().max()) < 1e-5 * loss  # the refine stage's value
