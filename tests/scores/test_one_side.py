"""One-side score: reference-conditioned residual of the noised query."""

import math

import pytest
import torch
from _toy import ToyBackbone, toy_view

from gen2sm.generators import BackboneGenerator
from gen2sm.scores import OneSideScore, ReferenceState

REF = (25.0, 10.0)
QUERY = (50.0, 10.0 + 200.0)


@pytest.fixture()
def setup():
    bb = ToyBackbone()
    score = OneSideScore(n_samples=3, chunk_rows=2)
    state = score.prepare_reference(bb, toy_view(*REF), REF[0])
    return bb, score, state, toy_view(*QUERY)


def test_nothing_is_generated_and_the_state_holds_the_reference_encoding(setup):
    bb, score, state, _ = setup
    assert bb.generated == []
    assert set(state.tensors) == {"reference.cond.viewpoint"}
    assert state.elevation == REF[0]


def test_loss_zero_at_truth_and_minimum_on_a_grid(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    assert f.n_terms == 1
    els, azs = torch.meshgrid(torch.arange(0.0, 90.0, 10.0), torch.arange(0.0, 360.0, 10.0), indexing="ij")
    loss = f(els.reshape(-1), azs.reshape(-1))
    i = int(loss.argmin())
    assert (float(els.reshape(-1)[i]), float(azs.reshape(-1)[i])) == (50.0, 200.0)
    assert float(loss[i]) < 1e-10
    assert f.rows == els.numel() * 3


def test_deltas_are_candidate_minus_reference(setup, monkeypatch):
    bb, score, state, query = setup
    seen = []
    orig = bb.predict_noise
    monkeypatch.setattr(bb, "predict_noise", lambda x, t, c, de, da, dr, ce=None: seen.append((c["viewpoint"], de, da, dr, ce)) or orig(x, t, c, de, da, dr, ce))
    f = OneSideScore(n_samples=1).objective(bb, state, query)
    f(torch.tensor([40.0]), torch.tensor([90.0]), torch.tensor([0.1]))
    cond, de, da, dr, ce = seen[0]
    assert float(cond[0, 0]) == REF[0]  # conditioned on the reference
    assert float(de) == pytest.approx(math.radians(40.0 - REF[0]), abs=1e-6)
    assert float(da) == pytest.approx(math.radians(90.0), abs=1e-6)
    assert float(dr) == pytest.approx(0.1, abs=1e-7)
    assert float(ce) == pytest.approx(math.radians(REF[0]), abs=1e-6)


def test_gradient_and_round_trip(setup, tmp_path):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    loss, g_el, g_az, _ = f.value_and_grad(torch.tensor([45.0]), torch.tensor([190.0]))
    assert g_el < 0 and g_az < 0  # moving towards (50, 200) lowers the loss
    state.save(tmp_path / "s")
    loaded = ReferenceState.load(tmp_path / "s")
    assert torch.equal(score.objective(bb, loaded, query)(torch.tensor([1.0]), torch.tensor([2.0])), f(torch.tensor([1.0]), torch.tensor([2.0])))
    assert not (tmp_path / "s" / "intermediate_views.png").exists()


def test_a_two_side_state_is_refused(setup):
    from gen2sm.scores import TwoSideScore

    bb, score, _, query = setup
    other = TwoSideScore(generator=BackboneGenerator(n_views=4)).prepare_reference(bb, toy_view(*REF), REF[0])
    with pytest.raises(ValueError, match="prepared by score"):
        score.objective(bb, other, query)
