"""The batched denoiser-residual engine on its own: row accounting, chunking, common random numbers, gradients."""

import pytest
import torch
from _toy import ToyBackbone, features

from gen2sm.backbones.base import Condition
from gen2sm.scores.denoising import DenoiserObjective, DenoisingScore, RowBlock, mse_row_loss
from gen2sm.search.base import SearchObjective

M = 3


class Line(DenoiserObjective):
    """Terms are condition views at (30, 40 + 20 i); a candidate (el, az) denoises the target
    at (45, 150) from each of them. The loss of a term vanishes at the target's viewpoint."""

    def __init__(self, backbone, n_terms=4, chunk_rows=256, grad_chunk_rows=None, weight=None, seed=0):
        g = torch.Generator().manual_seed(seed)
        noise = torch.randn((M, 4, 2, 2), generator=g)
        super().__init__(backbone, noise, torch.tensor([400, 407, 415]), chunk_rows, n_terms=n_terms, grad_chunk_rows=grad_chunk_rows)
        self.cond_vp = torch.tensor([[30.0, 40.0 + 20.0 * i, 1.8] for i in range(n_terms)], dtype=torch.float64)
        self.cond = Condition({"viewpoint": self.cond_vp})
        self.target = features(torch.tensor([45.0]), torch.tensor([150.0]), torch.tensor([1.8]))
        self.weight = 1.0 / M if weight is None else weight

    def blocks(self, elevation, azimuth, d_radius, terms):
        K = elevation.numel()
        kk, ii, jj = (g.reshape(-1) for g in torch.meshgrid(torch.arange(K), terms, torch.arange(M), indexing="ij"))

        def pose(rows):
            k, i = kk[rows], ii[rows]
            return (torch.deg2rad(elevation[k] - self.cond_vp[i, 0]), torch.deg2rad(azimuth[k] - self.cond_vp[i, 1]),
                    d_radius[k], torch.deg2rad(self.cond_vp[i, 0]))

        return [RowBlock(kk, self.target, torch.zeros_like(kk), self.cond, ii, jj, pose, self.weight)]


def test_rows_are_counted_per_candidate_term_and_sample():
    f = Line(ToyBackbone())
    f(torch.tensor([10.0, 20.0, 30.0]), torch.tensor([0.0, 1.0, 2.0]))
    assert f.rows == 3 * 4 * M
    f(torch.tensor([10.0]), torch.tensor([0.0]), terms=[1, 3])
    assert f.rows == 3 * 4 * M + 1 * 2 * M
    assert isinstance(f, SearchObjective) and f.n_samples == M and f.n_terms == 4


def test_chunking_never_splits_work_per_candidate_and_does_not_change_the_loss():
    bb = ToyBackbone()
    el, az = torch.tensor([10.0, 45.0, 60.0]), torch.tensor([100.0, 150.0, 170.0])
    big = Line(bb, chunk_rows=1000)(el, az)
    calls = len(bb.calls)
    assert calls == 1 and bb.calls[0]["rows"] == 3 * 4 * M  # all candidates in one model call
    small = Line(bb, chunk_rows=5)(el, az)
    assert [c["rows"] for c in bb.calls[calls:]] == [5] * 7 + [1]  # 36 rows in chunks of at most 5
    torch.testing.assert_close(small, big, rtol=1e-6, atol=1e-12)


def test_common_random_numbers_make_equal_candidates_equal_and_the_truth_zero():
    bb = ToyBackbone()
    f = Line(bb)
    loss = f(torch.tensor([45.0, 20.0, 45.0, 45.0]), torch.tensor([150.0, 90.0, 150.0, 160.0]))
    assert loss[0] < 1e-10 and float(loss[0]) == float(loss[2])  # same candidate, same noise: the same loss
    assert loss[1] > 1e-3 and loss[3] > 1e-4
    # every candidate and term sees the same M noise samples and timesteps
    xs = bb.calls[-1]["x_t"]
    torch.testing.assert_close(xs[0:M], xs[4 * M : 5 * M])
    assert bb.calls[-1]["t"][:M].tolist() == [400, 407, 415]


def test_the_loss_is_the_weighted_sum_of_mean_squared_residuals_over_terms():
    bb = ToyBackbone()
    el, az = torch.tensor([20.0, 50.0]), torch.tensor([120.0, 200.0])
    f = Line(bb)
    whole = f(el, az)
    parts = f(el, az, terms=[0, 2]) + f(el, az, terms=slice(1, None, 2))
    torch.testing.assert_close(whole, parts)
    torch.testing.assert_close(Line(bb, weight=2.0 / M)(el, az), 2 * whole)
    r = torch.randn(5, 4, 2, 2)
    torch.testing.assert_close(mse_row_loss(r), r.pow(2).flatten(1).mean(1))


def test_value_and_grad_matches_autograd_and_is_chunk_invariant():
    bb = ToyBackbone()
    el, az, dr = (torch.tensor(v, dtype=torch.float64) for v in ([40.0, 50.0], [140.0, 165.0], [0.05, -0.02]))
    e, a, d = (x.clone().requires_grad_(True) for x in (el, az, dr))
    ref = Line(bb)(e, a, d)
    ge, ga, gd = torch.autograd.grad(ref.sum(), [e, a, d])
    for grad_chunk in (1, 7, 100):
        loss, g_el, g_az, g_dr = Line(bb, grad_chunk_rows=grad_chunk).value_and_grad(el, az, dr)
        torch.testing.assert_close(loss, ref.detach())
        for got, want in ((g_el, ge), (g_az, ga), (g_dr, gd)):
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-12)
    assert float(ga.abs().min()) > 0 and float(ge.abs().min()) > 0


def test_sample_weights_multiply_each_samples_rows():
    bb = ToyBackbone()
    el, az = torch.tensor([20.0, 50.0]), torch.tensor([120.0, 200.0])
    plain = Line(bb)(el, az)
    torch.testing.assert_close(Line(bb, weight=None)(el, az), plain)
    parts = [Line(bb)(el, az) * 0 for _ in range(M)]
    for j in range(M):
        f = Line(bb)
        f.sample_weight = torch.nn.functional.one_hot(torch.tensor(j), M).double()
        parts[j] = f(el, az)
    torch.testing.assert_close(sum(parts), plain)
    w = torch.tensor([0.5, 2.0, 3.0], dtype=torch.float64)
    f = Line(bb)
    f.sample_weight = w
    torch.testing.assert_close(f(el, az), sum(wj * p for wj, p in zip(w, parts)))


def test_bad_inputs_are_named():
    f = Line(ToyBackbone())
    with pytest.raises(ValueError, match="same length"):
        f(torch.tensor([1.0, 2.0]), torch.tensor([1.0]))
    with pytest.raises(ValueError, match="no candidates"):
        f(torch.tensor([]), torch.tensor([]))
    with pytest.raises(ValueError, match="NaN"):
        f(torch.tensor([float("nan")]), torch.tensor([1.0]))
    with pytest.raises(ValueError, match="terms must be indices"):
        f(torch.tensor([1.0]), torch.tensor([1.0]), terms=[4])
    with pytest.raises(ValueError, match="chunk_rows"):
        Line(ToyBackbone(), chunk_rows=0)
    with pytest.raises(ValueError, match="has no 'refine' stage"):
        f.stage("refine")


class Settings(DenoisingScore):
    def prepare_reference(self, backbone, view, elevation, progress=False):
        raise NotImplementedError

    def objective(self, backbone, state, query):
        raise NotImplementedError


def test_denoising_score_settings_and_samples():
    s = Settings(n_samples=2, n_samples_refine=4, timestep_range=(0.4, 0.43), seed=5)
    bb = ToyBackbone()
    n1, t1 = s.samples(bb, "search")
    n2, t2 = s.samples(bb, "refine")
    assert n1.shape == (2, 4, 2, 2) and t1.tolist() == [400, 415] and t2.tolist() == [400, 407, 415, 422]
    assert torch.equal(s.samples(bb, "search")[0], n1) and not torch.equal(n2[:2], n1)  # fixed, and one stream per stage
    assert s.identity() == {"n_samples": 2, "n_samples_refine": 4, "timestep_range": [0.4, 0.43], "reference_input": "generation", "seed": 5}
    with pytest.raises(ValueError, match="purpose"):
        s.samples(bb, "polish")
    for bad in ({"n_samples": 0}, {"n_samples": 2.0}, {"chunk_rows": True}, {"reference_input": "thumbnail"}):
        with pytest.raises(ValueError):
            Settings(**bad)
