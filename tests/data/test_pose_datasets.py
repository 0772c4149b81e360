"""Dataset readers on fake trees in the E2VG, folder and COLMAP layouts; pair sampling; bad input."""

import json
import os
import pickle

import numpy as np
import pytest
from PIL import Image

from gen2sm import geometry
from gen2sm.data.e2vg import quaternion_to_rotation, read_gso, read_navi, safe_load_pickle
from gen2sm.data.folder import read_colmap, read_folder
from gen2sm.data.pose_pairs import check_pose, e2vg_pair_indices, sample_pairs

VIEWPOINTS = [(30.0, 0.0), (10.0, 90.0), (45.0, 200.0), (0.0, 300.0)]


def _pose(el, az, r=2.0):
    return geometry.viewpoint_to_pose(el, az, r).numpy()


def _png(path, rgba=True):
    path.parent.mkdir(parents=True, exist_ok=True)
    a = np.zeros((8, 8, 4 if rgba else 3), np.uint8)
    a[2:6, 2:6] = 200
    Image.fromarray(a).save(path)


def _gso(root, name="alarm", n=10):
    folder = root / f"GSO_{name}"
    for i in range(n):
        _png(folder / f"{i:03d}.png")
    K = np.array([[100.0, 0, 4], [0, 100.0, 4], [0, 0, 1]])
    poses = [_pose(*VIEWPOINTS[i % 4])[:3] for i in range(n)]
    (folder / "meta.pkl").write_bytes(pickle.dumps((K, poses)))
    return folder


def test_gso_reader_poses_elevations_and_pairs(tmp_path):
    _gso(tmp_path)
    (obj,) = read_gso(tmp_path)
    assert obj.name == "GSO_alarm" and len(obj) == 10 and obj.reference == 8  # E2VG's Q0 of "alarm"
    assert obj.K.shape == (10, 3, 3) and obj.z_up
    assert obj.elevation(2) == pytest.approx(45.0)
    pairs = sample_pairs(obj, reference=0)
    assert len(pairs) == 10 and {p.query_index for p in pairs} == set(range(10))  # n <= 20: every view, self included
    p = next(p for p in pairs if p.query_index == 1)
    want = geometry.viewpoint_to_rotation(10.0, 90.0).numpy() @ geometry.viewpoint_to_rotation(30.0, 0.0).numpy().T
    np.testing.assert_allclose(p.rotation, want, atol=1e-9)
    assert p.reference_elevation == pytest.approx(30.0) and p.query_elevation == pytest.approx(10.0)
    assert p.viewpoint_change == pytest.approx(float(geometry.rotation_error(want, np.eye(3))))
    assert all(q.query_index != 0 for q in sample_pairs(obj, reference=0, include_self=False))


def test_gso_pickle_is_read_without_running_code(tmp_path):
    folder = _gso(tmp_path)

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo pwned > " + str(tmp_path / "pwned"),))

    (folder / "meta.pkl").write_bytes(pickle.dumps((Evil(), [])))
    with pytest.raises(ValueError, match="refusing to load"):
        read_gso(tmp_path)
    assert not (tmp_path / "pwned").exists()
    ok = tmp_path / "ok.pkl"
    ok.write_bytes(pickle.dumps({"a": [np.arange(3.0), (1, 2.5)]}))
    assert safe_load_pickle(ok)["a"][1] == (1, 2.5)


def test_gso_errors_name_the_problem(tmp_path):
    folder = _gso(tmp_path)
    os.remove(folder / "001.png")
    with pytest.raises(ValueError, match=r"ids must be 0..n-1; missing \[1\]"):
        read_gso(tmp_path)
    _gso(tmp_path)
    K = np.eye(3)
    bad = [_pose(10, 10)[:3] for _ in range(10)]
    bad[2][:3, :3] *= 2.0  # scaled: not a rotation
    (folder / "meta.pkl").write_bytes(pickle.dumps((K, bad)))
    with pytest.raises(ValueError, match="pose 2: the pose's 3x3 block is not a rotation"):
        read_gso(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        read_gso(tmp_path / "nowhere")


def test_navi_reader_quaternions_and_intrinsics(tmp_path):
    folder = tmp_path / "chicken_racer" / "multiview_12_pixel_5"
    anns = []
    for i, (el, az) in enumerate(VIEWPOINTS):
        P = _pose(el, az)
        w, x, y, z = _quaternion(P[:3, :3])
        anns.append({"camera": {"q": [w, x, y, z], "t": P[:3, 3].tolist(), "focal_length": 50.0},
                     "filename": f"{i:03d}.jpg", "image_size": [8, 10]})
        _png(folder / "images" / f"{i:03d}.jpg", rgba=False)
        _png(folder / "masks" / f"{i:03d}.png", rgba=False)
    (folder / "annotations.json").write_text(json.dumps(anns))
    (obj,) = read_navi(tmp_path)
    assert obj.name == "chicken_racer" and obj.reference == 0 and not obj.z_up and obj.elevation(0) is None
    np.testing.assert_allclose(obj.poses[1], _pose(*VIEWPOINTS[1]), atol=1e-9)
    np.testing.assert_allclose(obj.K[0], [[50.0, 0, 5], [0, 50.0, 4], [0, 0, 1]])
    os.remove(folder / "masks" / "002.png")
    with pytest.raises(ValueError, match="mask .*002.png is missing"):
        read_navi(tmp_path)


def _quaternion(R):
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x, y, z = np.copysign(x, R[2, 1] - R[1, 2]), np.copysign(y, R[0, 2] - R[2, 0]), np.copysign(z, R[1, 0] - R[0, 1])
    return w, x, y, z


def test_quaternion_convention_is_w_first():
    R = geometry.rotation_z(37.0).numpy()
    np.testing.assert_allclose(quaternion_to_rotation(_quaternion(R)), R, atol=1e-9)


def test_folder_format_and_its_errors(tmp_path):
    obj_dir = tmp_path / "mug"
    frames = []
    for i, (el, az) in enumerate(VIEWPOINTS[:3]):
        _png(obj_dir / "images" / f"{i}.png")
        frames.append({"image": f"images/{i}.png", "pose": _pose(el, az).tolist()})
    spec = {"K": [[60.0, 0, 4], [0, 60.0, 4], [0, 0, 1]], "z_up": True, "reference": 1, "frames": frames}
    (obj_dir / "poses.json").write_text(json.dumps(spec))
    obj = read_folder(obj_dir)
    assert obj.name == "mug" and len(obj) == 3 and obj.reference == 1 and obj.masks is None
    assert obj.elevation(0) == pytest.approx(30.0) and obj.K[2, 0, 0] == 60.0
    assert {p.reference_index for p in sample_pairs(obj)} == {1}
    frames[1]["pose"] = (3.0 * _pose(10, 90)).tolist()  # scaled: not a rotation
    (obj_dir / "poses.json").write_text(json.dumps({**spec, "frames": frames}))
    with pytest.raises(ValueError, match="frame|pose 1"):
        read_folder(obj_dir)
    frames[1]["pose"] = _pose(10, 90).tolist()
    frames[2]["image"] = "images/missing.png"
    (obj_dir / "poses.json").write_text(json.dumps({**spec, "frames": frames}))
    with pytest.raises(ValueError, match="image .*missing.png is missing"):
        read_folder(obj_dir)
    (obj_dir / "poses.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_folder(obj_dir)
    with pytest.raises(ValueError, match="no poses.json and no sparse/images.txt"):
        read_folder(tmp_path)


def test_colmap_text_model(tmp_path):
    root = tmp_path / "shoe"
    (root / "sparse").mkdir(parents=True)
    (root / "sparse" / "cameras.txt").write_text("# comment\n1 PINHOLE 8 8 70 71 4 3.5\n2 SIMPLE_RADIAL 8 8 65 4 4 0.01\n")
    lines = ["# IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME"]
    for i, (el, az) in enumerate(VIEWPOINTS[:2]):
        P = _pose(el, az)
        q = _quaternion(P[:3, :3])
        lines += [f"{i + 1} {' '.join(map(str, q))} {' '.join(map(str, P[:3, 3]))} {i + 1} b{i}.png", "1.0 2.0 -1"]
        _png(root / "images" / f"b{i}.png")
    (root / "sparse" / "images.txt").write_text("\n".join(lines) + "\n")
    obj = read_folder(root)  # falls through to COLMAP
    assert obj.images[0].name == "b0.png" and not obj.z_up
    np.testing.assert_allclose(obj.poses[1], _pose(*VIEWPOINTS[1]), atol=1e-6)
    np.testing.assert_allclose(obj.K[0], [[70, 0, 4], [0, 71, 3.5], [0, 0, 1]])
    assert obj.K[1, 0, 0] == obj.K[1, 1, 1] == 65
    (root / "sparse" / "cameras.txt").write_text("1 FISHEYE_X 8 8 1 2 3\n")
    with pytest.raises(ValueError, match="camera model FISHEYE_X is not read"):
        read_colmap(root)


def test_e2vg_sampling_matches_the_official_rule():
    # n > 20: 20 distinct queries that depend on n only, and the same list for any reference
    a, b = e2vg_pair_indices(30, 9), e2vg_pair_indices(30, 3)
    assert len(a) == 20 and len({q for _, q in a}) == 20 and [q for _, q in a] == [q for _, q in b]
    # the walk itself: the shuffled (j, i) list of legacy RandomState(0), first-seen i
    order = [(j, i) for i in range(30) for j in range(30) if i != j]
    np.random.RandomState(0).shuffle(order)
    first = list(dict.fromkeys(i for _, i in order))[:20]
    assert [q for _, q in a] == first
    with pytest.raises(ValueError, match="reference index"):
        e2vg_pair_indices(3, 5)


def test_check_pose_accepts_3x4_and_refuses_reflections():
    P = check_pose(_pose(20, 40)[:3], "x")
    assert P.shape == (4, 4) and P[3, 3] == 1.0
    bad = _pose(20, 40)
    bad[0, :3] *= -1  # a reflection: det = -1
    with pytest.raises(ValueError, match="not a rotation"):
        check_pose(bad, "x")
    with pytest.raises(ValueError, match="3x4 or 4x4"):
        check_pose(np.eye(3), "x")


def test_dataset_detection_pairs_json_round_trip_and_cli(tmp_path, capsys):
    from gen2sm.cli import main
    from gen2sm.data.datasets import dataset_pairs, detect_kind, pair_from_dict, pair_to_dict, read_dataset

    gso = tmp_path / "gso"
    _gso(gso)
    assert detect_kind(gso) == "gso" and len(read_dataset(gso)) == 1
    pairs = dataset_pairs(gso, max_pairs=3)
    assert len(pairs) == 3 and all(p.reference_index == 8 for p in pairs)  # from E2VG's Q0
    back = pair_from_dict(json.loads(json.dumps(pair_to_dict(pairs[1]))))
    np.testing.assert_allclose(back.rotation, pairs[1].rotation)
    assert back.query == pairs[1].query and back.viewpoint_change == pytest.approx(pairs[1].viewpoint_change)
    out = tmp_path / "pairs.jsonl"
    assert main(["pairs", str(gso), "--max-pairs", "5", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == 5 and rows[0]["object"] == "GSO_alarm" and "5 pairs of 1 objects" in capsys.readouterr().out
    assert main(["pairs", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown dataset kind"):
        read_dataset(gso, kind="co3d")


def test_the_renderer_as_a_dataset(tmp_path):
    pytest.importorskip("pyrender")
    from gen2sm.data.datasets import dataset_pairs
    from gen2sm.data.folder import render_folder_dataset
    from gen2sm.images import load_view

    (folder,) = render_folder_dataset(["procedural:5"], 3, tmp_path, seed=1, size=64)
    assert folder.name == "procedural_5"
    pairs = dataset_pairs(tmp_path, include_self=False)
    assert len(pairs) == 2 and all(p.reference_index == 0 for p in pairs)
    p = pairs[0]
    view = load_view(p.query)  # the render's metadata travel with the image
    el, az = view.meta["viewpoint"]["elevation"], view.meta["viewpoint"]["azimuth"]
    assert p.query_elevation == pytest.approx(el, abs=1e-6)
    ref = load_view(p.reference).meta["viewpoint"]
    want = geometry.viewpoint_to_rotation(el, az).numpy() @ geometry.viewpoint_to_rotation(ref["elevation"], ref["azimuth"]).numpy().T
    np.testing.assert_allclose(p.rotation, want, atol=1e-9)
    from gen2sm.data.datasets import load_views

    ref_view, query_view = load_views(p)
    truth = np.asarray(query_view.meta["pose"])[:3, :3] @ np.asarray(ref_view.meta["pose"])[:3, :3].T
    np.testing.assert_allclose(truth, p.rotation, atol=1e-9)
    assert ref_view.elevation is not None and load_views(p, known_elevations=False)[0].elevation is None
