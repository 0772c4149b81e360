"""Elevation estimation: the epipolar geometry (known answers), One-2-3-45 on the oracle, given, the API and CLI."""

import json
import warnings

import numpy as np
import pytest
import torch

from gen2sm import geometry
from gen2sm.elevation import GivenElevation, One2345Elevation, hypothesis_poses, sampson_distance
from gen2sm.elevation.one2345 import OFFSETS, _free_translation_F, fundamental_matrix
from gen2sm.matching import Matches


def _project(K, P, X):
    x = (K @ (P[:3, :3] @ X.T + P[:3, 3:4])).T
    return x[:, :2] / x[:, 2:]


def _points(n=60, seed=0):
    return np.random.default_rng(seed).uniform(-0.4, 0.4, (n, 3))


K = np.array([[280.0, 0, 128], [0, 280.0, 128], [0, 0, 1]])


def test_hypothesis_poses_are_the_four_offset_viewpoints():
    P = hypothesis_poses(30.0, 10.0)
    got = [tuple(round(float(v), 6) % 360 for v in geometry.pose_to_viewpoint(torch.from_numpy(p))[:2]) for p in P]
    assert got == [(40.0, 0.0), (20.0, 0.0), (30.0, 350.0), (30.0, 10.0)]
    assert OFFSETS[0] == (1.0, 0.0)  # the first view is the higher one (Zero123's "polar -10")
    five = hypothesis_poses(30.0, 10.0, include_image=True)
    assert five.shape == (5, 4, 4) and np.allclose(five[:4], P)
    assert [round(float(v), 6) % 360 for v in geometry.pose_to_viewpoint(torch.from_numpy(five[4]))[:2]] == [30.0, 0.0]


def test_sampson_distance_is_zero_for_exact_matches_and_grows_with_noise():
    X = _points()
    P = hypothesis_poses(25.0)
    x0, x1 = _project(K, P[0], X), _project(K, P[2], X)
    F = fundamental_matrix(K, K, P[0], P[2])
    assert sampson_distance(F, x0, x1).max() < 1e-6
    moved = x1 + np.array([0.0, 3.0])
    d = sampson_distance(F, x0, moved)
    assert 0.3 < np.median(d) < 3.0  # a 3-px shift, partly along the epipolar line


def test_sampson_distance_scores_many_matrices_and_a_degenerate_one_as_infinite():
    X = _points()
    P = hypothesis_poses(25.0)
    x0, x2 = _project(K, P[0], X), _project(K, P[2], X) + np.array([0.0, 3.0])
    F = fundamental_matrix(K, K, P[0], P[2])
    one = sampson_distance(F, x0, x2)
    many = sampson_distance(np.stack([F, -7.0 * F, np.zeros((3, 3))]), x0, x2)
    assert many.shape == (3, len(X))
    np.testing.assert_allclose(many[:2], [one, one], rtol=1e-12)  # the scale of F does not matter
    assert np.isinf(many[2]).all()  # a zero F fits nothing: not a distance of 0


def test_fundamental_matrix_refuses_two_cameras_with_one_centre():
    P = hypothesis_poses(30.0)
    with pytest.raises(ValueError, match="same centre"):
        fundamental_matrix(K, K, P[0], P[0])
    turned = P[0].copy()  # the same centre, looking elsewhere: a pure rotation has no epipolar geometry either
    turned[:3, :3] = geometry.rotation_z(20.0).numpy() @ P[0][:3, :3]
    turned[:3, 3] = turned[:3, :3] @ (P[0][:3, :3].T @ P[0][:3, 3])
    with pytest.raises(ValueError, match="same centre"):
        fundamental_matrix(K, K, P[0], turned)
    with pytest.raises(ValueError, match="invertible"):
        fundamental_matrix(np.zeros((3, 3)), K, P[0], P[2])


def test_matches_that_fix_no_translation_score_the_cap_not_zero():
    """A pair with one match, or with its constraints all parallel, has no translation hypothesis: uninformative."""
    est = One2345Elevation(min_matches=1)  # cap: max_error = 2 px at 256 px
    one = Matches([[100.0, 120.0]], [[110.0, 118.0]], [1.0])
    assert est.error(30.0, {(0, 2): one, (0, 3): one}, [K] * 4, 256) == pytest.approx(4.0)
    twice = Matches([[100.0, 120.0]] * 2, [[110.0, 118.0]] * 2, [1.0, 0.5])
    assert est.error(30.0, {(0, 2): twice}, [K] * 4, 512) == pytest.approx(4.0)  # the cap scales with the size
    assert _free_translation_F(K, K, np.eye(3), one, cap=2.0) is None


def test_hypothesised_cameras_without_baseline_score_the_cap_not_zero():
    """At elevation 90 the left and right views both sit at the pole: no epipolar geometry, not a perfect fit."""
    rng = np.random.default_rng(0)
    m = Matches(rng.uniform(50, 200, (20, 2)), rng.uniform(50, 200, (20, 2)), np.ones(20))
    est = One2345Elevation(translation="hypothesis", elevation_range=(0.0, 90.0))
    assert est.error(90.0, {(2, 3): m}, [K] * 4, 256) == pytest.approx(2.0)
    assert est.error(80.0, {(2, 3): m}, [K] * 4, 256) < 2.0  # with a baseline the random matches fit somewhat


@pytest.mark.parametrize("views", [4, 5])
def test_only_the_true_elevation_explains_exact_matches(views):
    est = One2345Elevation(matcher="sift", repeats=1)
    X = _points(80, 1)
    for truth in (5.0, 33.0, 58.0):
        P = hypothesis_poses(truth, include_image=views == 5)
        matches = {(i, j): Matches(_project(K, P[i], X), _project(K, P[j], X), np.ones(len(X)))
                   for i in range(views) for j in range(i + 1, views)}
        errs = {e: est.error(float(e), matches, [K] * views, 256) for e in range(0, 90, 1)}
        assert min(errs, key=errs.get) == pytest.approx(truth, abs=1.0)


def test_free_translation_absorbs_moved_camera_centres():
    """Cameras turned as hypothesised but not centred on the origin (a look-at warp): the rotation still tells."""
    X = _points(80, 2)
    P = hypothesis_poses(40.0)
    Q = P.copy()
    Q[:, :3, 3] += np.array([[0.03, -0.02, 0.0], [0.0, 0.04, 0.01], [-0.03, 0.0, 0.0], [0.02, 0.02, 0.0]])
    x0, x2 = _project(K, Q[0], X), _project(K, Q[2], X)
    m = Matches(x0, x2, np.ones(len(X)))
    fixed = sampson_distance(fundamental_matrix(K, K, P[0], P[2]), x0, x2)
    free = sampson_distance(_free_translation_F(K, K, P[2][:3, :3] @ P[0][:3, :3].T, m, cap=2.0), x0, x2)
    assert np.median(fixed) > 1.0 and np.median(free) < 1e-3


@pytest.mark.parametrize("name,elevation,azimuth,tol", [("procedural:200001", 24.0, 40.0, 8.0), ("duck", 40.0, 120.0, 15.0)])
def test_one2345_recovers_the_oracle_elevation(name, elevation, azimuth, tol):
    from gen2sm.backbones.oracle import OracleBackbone
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.images import load_view

    with Renderer(load_mesh(name), size=128) as r:
        view = load_view(r.render(elevation, azimuth))
    truth = view.meta["looked_at_viewpoint"]["elevation"]
    found = One2345Elevation(repeats=1).estimate(OracleBackbone(name), view)
    # one image (the median over many is benchmarks/elevation_accuracy.py's); the duck is nearly
    # textureless, so SIFT finds few matches on it and its estimates scatter more
    assert abs(found.elevation - truth) < tol
    assert found.method == "one2345" and not found.details["fallback"] and found.details["repeats_used"] == 1


def test_one2345_falls_back_with_a_warning_when_nothing_matches():
    from tests._toy import ToyBackbone, toy_view  # a backbone whose generations are blank

    view = toy_view(30.0, 0.0)
    with pytest.warns(RuntimeWarning, match="fallback elevation 45"):
        found = One2345Elevation(repeats=2, fallback=45.0).estimate(ToyBackbone(), view)
    assert found.elevation == 45.0 and found.details["fallback"] and found.details["repeats_used"] == 0


def test_settings_are_checked():
    with pytest.raises(ValueError, match="unknown matcher"):
        One2345Elevation(matcher="surf")
    with pytest.raises(ValueError, match="needs a weights file"):
        One2345Elevation(matcher="loftr")
    with pytest.raises(ValueError, match="for matcher=loftr"):
        One2345Elevation(matcher="sift", matcher_weights="x.ckpt")
    with pytest.raises(ValueError, match="offset"):
        One2345Elevation(offset=0.0)
    with pytest.raises(ValueError, match="elevation_range"):
        One2345Elevation(elevation_range=(50.0, 10.0))
    with pytest.raises(ValueError, match="repeats must be a positive integer"):
        One2345Elevation(repeats=0)


def test_given_passes_the_number_on_or_says_what_to_do():
    from gen2sm.images import load_view

    img = np.full((64, 64, 3), 255, np.uint8)
    img[10:50, 20:40] = 0
    assert GivenElevation().estimate(None, load_view(img, elevation=12.0)).elevation == 12.0
    assert GivenElevation(30.0).estimate(None, load_view(img)).elevation == 30.0
    with pytest.raises(ValueError, match="elevation=one2345"):
        GivenElevation().estimate(None, load_view(img))
    with pytest.raises(ValueError, match="elevation"):
        GivenElevation(120.0)


def test_estimator_estimates_unknown_elevations_and_records_them():
    from gen2sm import Gen2SM
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.images import load_view

    with Renderer(load_mesh("procedural:200002"), size=128) as r:
        ref, query = load_view(r.render(37.0, 100.0)), load_view(r.render(30.0, 150.0))
    base = ["backbone=oracle", "backbone.mesh=procedural:200002", "search=grid", "score=one_side", "progress=false"]
    with pytest.raises(ValueError, match="reference: the elevation of .* is unknown"):
        Gen2SM.from_config("light", base).prepare_reference(ref)
    est = Gen2SM.from_config("light", [*base, "elevation=one2345", "elevation.repeats=1"])
    state = est.prepare_reference(ref)
    assert state.info["elevation"]["method"] == "one2345"
    assert abs(state.elevation - ref.meta["looked_at_viewpoint"]["elevation"]) < 5.0
    pose = est.estimate(state, query)
    assert pose.elevations["query"]["method"] == "one2345" and pose.initial_elevation == pose.elevations["query"]["elevation"]
    assert json.loads(json.dumps(pose.to_dict()))["elevations"]["reference"]["method"] == "one2345"
    # a given elevation always wins over the estimator
    state2 = est.prepare_reference(ref, elevation=20.0)
    assert state2.elevation == 20.0 and state2.info["elevation"]["method"] == "view"


def test_cli_elevation_prints_json(tmp_path, capsys):
    from gen2sm.cli import main
    from gen2sm.data.synthetic import Renderer, load_mesh, save_render

    with Renderer(load_mesh("procedural:200003"), size=128) as r:
        render = r.render(30.0, 60.0)
        save_render(render, tmp_path / "img.png")
    assert main(["elevation", str(tmp_path / "img.png"), "backbone=oracle", "backbone.mesh=procedural:200003",
                 "elevation.repeats=1", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "one2345" and 0.0 <= out["elevation"] <= 89.0
    assert main(["elevation", str(tmp_path / "img.png"), "elevation=given", "backbone=oracle", "backbone.mesh=duck", "--quiet"]) == 2
    assert "estimates nothing" in capsys.readouterr().err
    assert main(["elevation", str(tmp_path / "img.png"), "elevation.matcher=orb", "backbone=oracle",
                 "backbone.mesh=duck", "--quiet"]) == 2
    assert "unknown matcher 'orb'" in capsys.readouterr().err


@pytest.mark.slow
def test_loftr_path_returns_an_angle_in_range(tmp_path):
    from kornia.feature import LoFTR

    from gen2sm.backbones.oracle import OracleBackbone
    from gen2sm.data.synthetic import Renderer, load_mesh
    from gen2sm.images import load_view

    torch.manual_seed(0)
    path = tmp_path / "loftr.ckpt"
    torch.save({"state_dict": LoFTR(pretrained=None).state_dict()}, path)
    with Renderer(load_mesh("procedural:200001"), size=128) as r:
        view = load_view(r.render(30.0, 40.0))
    est = One2345Elevation(matcher="loftr", matcher_weights=str(path), matcher_options={"variant": "outdoor", "size": 128}, repeats=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # random weights may match nothing: the fallback
        found = est.estimate(OracleBackbone("procedural:200001"), view)
    assert 0.0 <= found.elevation <= 89.0 and found.details["matcher"] == "loftr"


def test_a_configured_fixed_elevation_also_starts_the_query():
    from gen2sm import Gen2SM
    from tests._toy import ToyBackbone, toy_view

    base = ["score=one_side", "search=grid", "progress=false"]
    est = Gen2SM.from_config("light", [*base, "elevation.elevation=33"], backbone=ToyBackbone())
    state = est.prepare_reference(toy_view(30.0, 0.0))
    assert state.elevation == 33.0 and state.info["elevation"]["method"] == "given"
    assert est.estimate(state, toy_view(20.0, 40.0)).initial_elevation == 33.0
    plain = Gen2SM.from_config("light", base, backbone=ToyBackbone())
    assert plain.estimate(plain.prepare_reference(toy_view(30.0, 0.0, known_elevation=30.0)), toy_view(20.0, 40.0)).initial_elevation is None


def test_official_search_candidates_are_the_authors():
    """Written out from the authors' code (not from gen2sm's constants): coarse polar angles
    arange(11, 90, 10), fine arange(c1 - 10, c1 + 10, 1) without polar 10; elevation = 90 - polar."""
    est = One2345Elevation(search="official")
    assert est.coarse_candidates() == [79.0, 69.0, 59.0, 49.0, 39.0, 29.0, 19.0, 9.0]
    # best coarse elevation 79 (polar 11): polar 1..20 without 10
    assert est.fine_candidates(79.0) == [89.0, 88.0, 87.0, 86.0, 85.0, 84.0, 83.0, 82.0, 81.0,
                                         79.0, 78.0, 77.0, 76.0, 75.0, 74.0, 73.0, 72.0, 71.0, 70.0]
    # best 39 (polar 51): polar 41..60, elevations 49 down to 30: ten above, nine below
    assert est.fine_candidates(39.0) == [float(e) for e in range(49, 29, -1)]
    # best 9 (polar 81): polar 71..90, elevations 19 down to 0
    assert est.fine_candidates(9.0) == [float(e) for e in range(19, -1, -1)]
    # gen2sm's grid: 0..80 by 10, then the best +- 10 by 1 within 0..89
    grid = One2345Elevation()
    assert grid.coarse_candidates() == [float(e) for e in range(0, 90, 10)]
    assert grid.fine_candidates(30.0) == [float(e) for e in range(20, 41)]
    assert grid.fine_candidates(80.0) == [float(e) for e in range(70, 90)]
    with pytest.raises(ValueError, match="search must be one of"):
        One2345Elevation(search="polar")
    with pytest.raises(ValueError, match="drop must be one of"):
        One2345Elevation(drop="views")
    with pytest.raises(ValueError, match="step_spacing must be one of"):
        One2345Elevation(step_spacing="uniform")
    with pytest.raises(ValueError, match="at most 500"):
        One2345Elevation(steps=999, step_spacing="ldm")


def _stub_matches(counts):
    """Matches of every pair (i, j) of five views with ``counts[(i, j)]`` identical random matches (default 8)."""
    out = {}
    for i in range(5):
        for j in range(i + 1, 5):
            k = counts.get((i, j), 8)
            pts = np.random.default_rng(10 * i + j).uniform(60, 200, (k, 2))
            out[(i, j)] = Matches(pts, pts + 1.0, np.ones(k))
    return out


@pytest.mark.parametrize("drop, used", [("repeats", 1), ("pairs", 2)])
def test_drop_repeats_is_the_authors_rule_and_pairs_gen2sms(monkeypatch, drop, used):
    """The authors' code leaves out a whole repeat in which some pair has no match; gen2sm's default
    leaves out only that pair (and keeps the repeat while enough informative pairs remain)."""
    from tests._toy import ToyBackbone, toy_view

    est = One2345Elevation(repeats=2, drop=drop, min_matches=1)
    repeats = iter([_stub_matches({}), _stub_matches({(0, 2): 0})])
    monkeypatch.setattr(est, "match_views", lambda images: next(repeats))
    found = est.estimate(ToyBackbone(), toy_view(30.0, 0.0))
    assert found.details["repeats_used"] == used and not found.details["fallback"]
    assert found.details["matches"][1][1] == 0  # pair (0, 2) of the second repeat: no match


def test_ldm_spacing_asks_the_backbone_for_the_official_timesteps(monkeypatch):
    """step_spacing="ldm" hands generate the 77 timesteps of the official "75" (every 13th from 1)."""
    from tests._toy import ToyBackbone, toy_view

    backbone, asked = ToyBackbone(), []
    generate = backbone.generate

    def spy(*args, **kwargs):
        asked.append(kwargs["steps"])
        return generate(*args, **kwargs)

    monkeypatch.setattr(backbone, "generate", spy)
    with pytest.warns(RuntimeWarning):  # the toy's blank views match nothing: the fallback
        One2345Elevation(repeats=1, steps=75, step_spacing="ldm").estimate(backbone, toy_view(30.0, 0.0))
        One2345Elevation(repeats=1, steps=75).estimate(backbone, toy_view(30.0, 0.0))
    assert list(asked[0]) == [1 + 13 * k for k in range(77)][::-1] and asked[1] == 75
