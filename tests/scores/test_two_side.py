"""Two-side score: rows, directions, deltas, noise sharing, chunking, gradients, state round trip."""

import math

import pytest
import torch
from _toy import ToyBackbone, features, toy_view

from gen2sm import geometry
from gen2sm.diffusion import stratified_timesteps
from gen2sm.generators import BackboneGenerator
from gen2sm.scores import ReferenceState, TwoSideScore

REF = (30.0, 40.0)  # true viewpoint of the reference (elevation, absolute azimuth)
QUERY = (45.0, 40.0 + 110.0)  # the query: 110 degrees of azimuth from the reference


@pytest.fixture()
def setup():
    bb = ToyBackbone()
    score = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=2, n_samples_refine=3, chunk_rows=7)
    ref = toy_view(*REF)
    state = score.prepare_reference(bb, ref, REF[0])
    query = toy_view(*QUERY)
    return bb, score, state, query


def test_prepare_reference_generates_fibonacci_views(setup):
    bb, score, state, _ = setup
    el, az = geometry.fibonacci_viewpoints(8)
    assert state.info["views"]["elevation"] == pytest.approx(el.tolist())
    gen = bb.generated[0]
    # generation deltas: (theta_i - theta_r, phi_i, 0) in radians, official settings
    assert torch.allclose(gen["d_elevation"].double(), torch.deg2rad(el - REF[0]), atol=1e-6)
    assert torch.allclose(gen["d_azimuth"].double(), torch.deg2rad(az), atol=1e-6)
    assert (gen["steps"], gen["guidance"], gen["eta"]) == (50, 3.0, 1.0)
    assert torch.allclose(gen["cond_elevation"].double(), torch.full((8,), math.radians(REF[0]), dtype=torch.float64), atol=1e-6)
    # the generated views sit at the absolute elevations and at reference azimuth + phi_i
    metas = state.info["views"]["meta"]
    assert [m["viewpoint"]["elevation"] for m in metas] == pytest.approx(el.tolist(), abs=1e-4)
    assert [m["viewpoint"]["azimuth"] for m in metas] == pytest.approx(((az + REF[1]) % 360).tolist(), abs=1e-4)
    assert state.tensors["views.image"].dtype == torch.uint8
    assert state.tensors["views.image"].shape == (8, 3, 16, 16)
    assert state.tensors["views.x0"].shape == (8, 4, 2, 2)


def test_loss_is_zero_at_the_truth_and_positive_elsewhere(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    true_az = QUERY[1] - REF[1]
    loss = f(torch.tensor([QUERY[0], QUERY[0], QUERY[0] + 10]), torch.tensor([true_az, true_az + 10, true_az]))
    assert loss.shape == (3,) and loss.dtype == torch.float64
    assert loss[0] < 1e-10
    assert loss[1] > 1e-3 and loss[2] > 1e-3


def test_argmin_over_a_grid_is_the_truth(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    els, azs = torch.meshgrid(torch.arange(0.0, 90.0, 15.0), torch.arange(0.0, 360.0, 10.0), indexing="ij")
    loss = f(els.reshape(-1), azs.reshape(-1))
    i = int(loss.argmin())
    assert (float(els.reshape(-1)[i]), float(azs.reshape(-1)[i])) == (45.0, 110.0)


def test_rows_directions_and_chunking(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    bb.calls.clear()
    f(torch.tensor([10.0, 20.0, 30.0]), torch.tensor([0.0, 50.0, 100.0]))
    rows = 3 * 8 * 2 * 2  # candidates x views x samples x directions
    assert f.rows == rows
    assert sum(c["rows"] for c in bb.calls) == rows
    assert max(c["rows"] for c in bb.calls) <= 7
    assert len(bb.calls) == 2 * math.ceil(rows / 2 / 7)  # each direction is chunked on its own
    one = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=2, directions="query_to_view", chunk_rows=1000)
    g = one.objective(bb, state.__class__(**{**state.__dict__, "score": state.score}), query)
    bb.calls.clear()
    g(torch.tensor([10.0]), torch.tensor([0.0]))
    assert g.rows == 8 * 2 and len(bb.calls) == 1


def test_chunk_size_and_batching_do_not_change_the_loss(setup):
    bb, score, state, query = setup
    el, az = torch.tensor([5.0, 33.0, 61.0]), torch.tensor([300.0, 12.0, 140.0])
    small = score.objective(bb, state, query)(el, az)
    big = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=2, chunk_rows=4096).objective(bb, state, query)(el, az)
    single = torch.cat([score.objective(bb, state, query)(el[i : i + 1], az[i : i + 1]) for i in range(3)])
    assert torch.allclose(small, big, rtol=1e-6, atol=1e-12)
    assert torch.allclose(small, single, rtol=1e-6, atol=1e-12)


def test_deltas_and_condition_elevation(setup, monkeypatch):
    bb, score, state, query = setup
    seen = []
    orig = bb.predict_noise

    def spy(x_t, t, cond, de, da, dr, ce=None):
        seen.append((cond["viewpoint"].clone(), de.clone(), da.clone(), dr.clone(), ce.clone()))
        return orig(x_t, t, cond, de, da, dr, ce)

    monkeypatch.setattr(bb, "predict_noise", spy)
    f = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=1, chunk_rows=10_000).objective(bb, state, query)
    el_c, az_c, dr_c = 20.0, 70.0, 0.05
    f(torch.tensor([el_c]), torch.tensor([az_c]), torch.tensor([dr_c]))
    v_el, v_az = (torch.tensor(state.info["views"][k], dtype=torch.float64) for k in ("elevation", "azimuth"))
    (c1, de1, da1, dr1, ce1), (c2, de2, da2, dr2, ce2) = seen
    # query -> view: condition = query, delta = view - candidate, -d_radius, cond elevation = candidate
    assert torch.allclose(c1[:, 0], torch.full((8,), QUERY[0], dtype=torch.float64))
    assert torch.allclose(de1.double(), torch.deg2rad(v_el - el_c), atol=1e-6)
    assert torch.allclose(da1.double(), torch.deg2rad(v_az - az_c), atol=1e-6)
    assert torch.allclose(dr1.double(), torch.full((8,), -dr_c, dtype=torch.float64), atol=1e-7)
    assert torch.allclose(ce1.double(), torch.full((8,), math.radians(el_c), dtype=torch.float64), atol=1e-6)
    # view -> query: condition = view i, delta = candidate - view, +d_radius, cond elevation = view's
    assert torch.allclose(de2.double(), torch.deg2rad(el_c - v_el), atol=1e-6)
    assert torch.allclose(da2.double(), torch.deg2rad(az_c - v_az), atol=1e-6)
    assert torch.allclose(dr2.double(), torch.full((8,), dr_c, dtype=torch.float64), atol=1e-7)
    assert torch.allclose(ce2.double(), torch.deg2rad(v_el), atol=1e-6)


def test_noise_and_timesteps_are_shared_by_all_rows(setup):
    bb, score, state, query = setup
    f = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=2, chunk_rows=10_000).objective(bb, state, query)
    bb.calls.clear()
    f(torch.tensor([10.0, 50.0]), torch.tensor([0.0, 200.0]))
    ab = bb.alphas_cumprod
    eps = None
    for call, target in zip(bb.calls, (state.tensors["views.x0"], None)):
        t = call["t"]
        assert sorted(set(t.tolist())) == stratified_timesteps(2).tolist() == [400, 415]
        # rows are (candidate, view, sample) with the sample fastest: t alternates 400, 415
        assert t.tolist()[:4] == [400, 415, 400, 415]
        if target is not None:
            x0 = target.repeat_interleave(2, 0).repeat(2, 1, 1, 1)
            a = ab[t].float().view(-1, 1, 1, 1)
            noise = (call["x_t"] - a.sqrt() * x0) / (1 - a).sqrt()
            eps = noise.reshape(2, 8, 2, 4, 2, 2)
            # the same noise for every candidate and every view, one per sample
            assert torch.allclose(eps, eps[:1, :1].expand_as(eps), atol=1e-5)
            assert not torch.allclose(eps[0, 0, 0], eps[0, 0, 1])


def test_gradient_matches_finite_differences(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    el, az, dr = torch.tensor([40.0]), torch.tensor([100.0]), torch.tensor([0.02])
    loss, g_el, g_az, g_dr = f.value_and_grad(el, az, dr)
    assert loss.shape == g_el.shape == g_az.shape == g_dr.shape == (1,)
    h = 1e-3
    for name, g in (("el", g_el), ("az", g_az)):
        plus = f(el + h, az, dr) if name == "el" else f(el, az + h, dr)
        minus = f(el - h, az, dr) if name == "el" else f(el, az - h, dr)
        fd = (plus - minus) / (2 * h)
        assert float(g) != 0.0
        assert float(g) == pytest.approx(float(fd), rel=2e-2)
    # the autograd path of __call__ agrees with the chunked value_and_grad
    e = el.clone().double().requires_grad_(True)
    f(e, az, dr).sum().backward()
    assert float(e.grad) == pytest.approx(float(g_el), rel=1e-5)


def test_terms_split_the_sum(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    el, az = torch.tensor([20.0, 60.0]), torch.tensor([30.0, 250.0])
    full = f(el, az)
    even, odd = f(el, az, terms=slice(0, None, 2)), f(el, az, terms=slice(1, None, 2))
    assert torch.allclose(full, even + odd, rtol=1e-6)
    with pytest.raises(ValueError, match="terms"):
        f(el, az, terms=[8])


def test_determinism_and_seed(setup):
    bb, score, state, query = setup
    el, az = torch.tensor([20.0]), torch.tensor([30.0])
    a = score.objective(bb, state, query)(el, az)
    b = score.objective(bb, state, query)(el, az)
    c = TwoSideScore(generator=BackboneGenerator(n_views=8), n_samples=2, seed=5).objective(bb, state, query)(el, az)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_refine_stage_has_its_own_samples_and_shares_encodings(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    r = f.stage("refine")
    assert r is f.stage("refine") and r.stage("search") is f
    assert f.n_samples == 2 and r.n_samples == 3
    assert r.query_x0 is f.query_x0 and r.views is f.views
    assert not torch.equal(r.noise[:2], f.noise)
    f(torch.tensor([1.0]), torch.tensor([2.0]))
    r(torch.tensor([1.0]), torch.tensor([2.0]))
    assert f.rows_all_stages == f.rows + r.rows


def test_state_save_load_round_trip(setup, tmp_path):
    bb, score, state, query = setup
    state.save(tmp_path / "ref")
    assert (tmp_path / "ref" / "intermediate_views.png").is_file()
    loaded = ReferenceState.load(tmp_path / "ref")
    assert loaded.elevation == state.elevation and loaded.info == state.info
    for k, v in state.tensors.items():
        assert torch.equal(loaded.tensors[k], v), k
    assert torch.equal(loaded.reference.image, state.reference.image)
    el, az = torch.tensor([33.0]), torch.tensor([77.0])
    assert torch.equal(score.objective(bb, loaded, query)(el, az), score.objective(bb, state, query)(el, az))


def test_mismatches_are_refused(setup, tmp_path):
    bb, score, state, query = setup
    with pytest.raises(ValueError, match="intermediate views"):
        TwoSideScore(generator=BackboneGenerator(n_views=16)).objective(bb, state, query)
    other = ToyBackbone(image_size=8)
    other.identity = lambda: {"class": "other"}
    with pytest.raises(ValueError, match="another backbone"):
        score.objective(other, state, query)
    with pytest.raises(ValueError, match="pose_mode"):
        score.prepare_reference(ToyBackbone(pose_mode="fixed_view_set"), toy_view(*REF), REF[0])
    with pytest.raises(ValueError, match="elevation"):
        score.prepare_reference(bb, toy_view(*REF), 120.0)
    with pytest.raises(ValueError, match="directions"):
        TwoSideScore(directions="sideways")
    with pytest.raises(ValueError, match="n_views"):
        TwoSideScore(generator=BackboneGenerator(n_views=0))
    with pytest.raises(ValueError, match="not a reference state"):
        ReferenceState.load(tmp_path)


def test_bad_candidates_are_refused(setup):
    bb, score, state, query = setup
    f = score.objective(bb, state, query)
    with pytest.raises(ValueError, match="same length"):
        f(torch.tensor([1.0, 2.0]), torch.tensor([1.0]))
    with pytest.raises(ValueError, match="NaN"):
        f(torch.tensor([float("nan")]), torch.tensor([1.0]))
    with pytest.raises(ValueError, match="empty"):
        f(torch.tensor([]), torch.tensor([]))


def test_score_arithmetic_is_float32_with_a_low_precision_model(setup, monkeypatch):
    bb, score, state, query = setup
    orig = bb.predict_noise
    monkeypatch.setattr(bb, "predict_noise", lambda *a, **k: orig(*a, **k).to(torch.bfloat16))
    f = score.objective(bb, state, query)
    loss = f(torch.tensor([QUERY[0]]), torch.tensor([QUERY[1] - REF[1]]))
    assert loss.dtype == torch.float64 and torch.isfinite(loss).all()


def test_features_helper_is_a_bowl():
    # sanity of the test backbone itself: the latent distance grows with the angle
    a = features(torch.tensor([30.0]), torch.tensor([0.0]), torch.tensor([1.8]))
    d = [float((features(torch.tensor([30.0]), torch.tensor([x]), torch.tensor([1.8])) - a).pow(2).sum()) for x in (5, 20, 60)]
    assert d[0] < d[1] < d[2]


def test_views_from_below_over_the_sphere():
    # intermediate views over the whole sphere, a query from below: the loss is still exact at the truth
    bb = ToyBackbone()
    score = TwoSideScore(generator=BackboneGenerator(n_views=16, band=(-90.0, 90.0)), n_samples=1)
    ref = toy_view(20.0, 0.0)
    state = score.prepare_reference(bb, ref, 20.0)
    el = torch.tensor(state.info["views"]["elevation"])
    assert int((el < 0).sum()) == 8 and state.generator["band"] == [-90.0, 90.0]
    gen = bb.generated[0]  # generation deltas reach below the equator: theta_i - theta_r < -20 degrees
    assert float(gen["d_elevation"].min()) == pytest.approx(math.radians(-90.0 - 20.0), abs=1e-6)
    f = score.objective(bb, state, toy_view(-35.0, 150.0))
    loss = f(torch.tensor([-35.0, -25.0, 35.0]), torch.tensor([150.0, 150.0, 150.0]))
    assert loss[0] < 1e-10 and loss[1] > 1e-4 and loss[2] > 1e-4
    # a state made for the upper hemisphere is refused by a sphere score, and the reverse
    upper = TwoSideScore(generator=BackboneGenerator(n_views=16), n_samples=1).prepare_reference(bb, ref, 20.0)
    with pytest.raises(ValueError, match="made by the generator"):
        score.objective(bb, upper, toy_view(-35.0, 150.0))
    with pytest.raises(ValueError, match="band"):
        BackboneGenerator(band=(30.0, 10.0))
