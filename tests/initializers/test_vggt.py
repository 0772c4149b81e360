"""The VGGT adapter against a stand-in package with VGGT's call signature: known-answer poses, errors."""

import sys
import textwrap
import types

import numpy as np
import pytest
import torch

from gen2sm import geometry
from gen2sm.eval.baseline import InitializerEstimator
from gen2sm.initializers import VGGTInitializer

STANDIN = {
    "__init__.py": "",
    "models/__init__.py": "",
    "utils/__init__.py": "",
    # VGGT's documented calls: VGGT(), load_state_dict, model(images (B, S, 3, H, W) in [0, 1]) -> {"pose_enc": (B, S, 9)}
    "models/vggt.py": '''
        import torch
        from ..utils.pose_enc import encode

        EXTRINSICS = None  # (S, 3, 4) camera-from-world (OpenCV) that the stand-in "predicts"; set by the test
        SEEN = []

        class VGGT(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.w = torch.nn.Parameter(torch.zeros(1))

            def forward(self, images):
                SEEN.append(tuple(images.shape))
                assert images.dim() == 5 and images.shape[2] == 3 and float(images.min()) >= 0 and float(images.max()) <= 1
                assert images.shape[-1] % 14 == 0 and images.shape[-2] % 14 == 0
                return {"pose_enc": encode(torch.as_tensor(EXTRINSICS, dtype=torch.float32))[None] + 0 * self.w}
    ''',
    # VGGT's encoding: [T (3), quaternion (x, y, z, w) (4), field of view (2)]
    "utils/pose_enc.py": '''
        import torch

        def _quat(R):
            w = torch.sqrt(torch.clamp(1 + R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2], min=1e-12)) / 2
            x = (R[..., 2, 1] - R[..., 1, 2]) / (4 * w)
            y = (R[..., 0, 2] - R[..., 2, 0]) / (4 * w)
            z = (R[..., 1, 0] - R[..., 0, 1]) / (4 * w)
            return torch.stack([x, y, z, w], -1)

        def _mat(q):
            x, y, z, w = q.unbind(-1)
            return torch.stack([
                torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                torch.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                torch.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)

        def encode(E):
            return torch.cat([E[..., :3, 3], _quat(E[..., :3, :3]), torch.full(E.shape[:-2] + (2,), 0.8)], -1)

        def pose_encoding_to_extri_intri(pose_encoding, image_size_hw=None, pose_encoding_type="absT_quaR_FoV", build_intrinsics=True):
            assert pose_encoding.shape[-1] == 9
            R = _mat(pose_encoding[..., 3:7] / pose_encoding[..., 3:7].norm(dim=-1, keepdim=True))
            return torch.cat([R, pose_encoding[..., :3, None]], -1), None
    ''',
}


@pytest.fixture()
def standin(tmp_path, monkeypatch):
    root = tmp_path / "pkgs"
    for rel, text in STANDIN.items():
        path = root / "standin_vggt" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    monkeypatch.syspath_prepend(str(root))
    for name in [m for m in sys.modules if m.startswith("standin_vggt")]:
        monkeypatch.delitem(sys.modules, name)
    import standin_vggt.models.vggt as mod

    weights = tmp_path / "model.pt"
    torch.save(mod.VGGT().state_dict(), weights)
    return mod, weights


def _view(name, rect=None, roll=0.0):
    return types.SimpleNamespace(image=torch.rand(3, 64, 64), rect=torch.eye(3, dtype=torch.float64) if rect is None else rect,
                                 roll=roll, name=name, elevation=None)


def _extrinsics(world_turn, *poses):
    """Camera-from-world [R | t] of each pose in a world turned by ``world_turn`` (VGGT's world is its own)."""
    out = []
    for P in poses:
        E = P[:3, :4].copy()
        E[:3, :3] = P[:3, :3] @ world_turn.T
        out.append(E)
    return np.stack(out)


@pytest.mark.parametrize("world", ["first_camera", "arbitrary"])
@pytest.mark.parametrize("ref_el, q_el, q_az", [(20.0, 35.0, 70.0), (40.0, 10.0, 300.0)])
def test_known_answer_pose_through_the_standin(standin, world, ref_el, q_el, q_az):
    mod, weights = standin
    P0 = geometry.viewpoint_to_pose(ref_el, 0.0, 2.0).numpy()
    P1 = geometry.viewpoint_to_pose(q_el, q_az, 2.0).numpy()
    # VGGT's world is the first camera's frame; "arbitrary" checks the adapter uses R1 R0^T, not R1 alone
    turn = P0[:3, :3] if world == "first_camera" else geometry.rotation_x(17.0).double().numpy() @ P0[:3, :3]
    mod.EXTRINSICS = _extrinsics(turn, P0, P1)
    ini = VGGTInitializer(weights=weights, package="standin_vggt", image_size=56)
    (p,) = ini.propose(_view("ref"), _view("query"), ref_el)
    assert p.elevation == pytest.approx(q_el, abs=1e-3) and float(geometry.azimuth_difference(p.azimuth, q_az)) == pytest.approx(0, abs=1e-3)
    assert p.roll == pytest.approx(0.0, abs=1e-3) and p.confidence == 0.5
    assert mod.SEEN[-1] == (1, 2, 3, 56, 56)  # reference and query, resized to image_size
    # run alone as the estimator: the original cameras' relative rotation
    est = InitializerEstimator(ini)
    pose = est.estimate(est.prepare_reference(_view("ref")), _view("query"))
    assert float(geometry.rotation_error(pose.rotation, P1[:3, :3] @ P0[:3, :3].T)) < 0.05 and pose.rows == 0  # float32 through VGGT


def test_missing_package_or_weights_say_what_to_do(standin, tmp_path):
    _, weights = standin
    with pytest.raises(ValueError, match="not importable.*pip install git\\+https://github.com/facebookresearch/vggt"):
        VGGTInitializer(weights=weights, package="no_such_vggt_pkg").model()
    with pytest.raises(ValueError, match="weights file is unset"):
        VGGTInitializer(package="standin_vggt").model()
    with pytest.raises(ValueError, match="does not exist"):
        VGGTInitializer(weights=tmp_path / "missing.pt", package="standin_vggt").model()
    with pytest.raises(ValueError, match="multiple of 14"):
        VGGTInitializer(image_size=500)
    with pytest.raises(ValueError, match="dtype"):
        VGGTInitializer(dtype="float64")


def test_safetensors_weights_load(standin, tmp_path):
    from safetensors.torch import save_file

    mod, _ = standin
    path = tmp_path / "model.safetensors"
    save_file(mod.VGGT().state_dict(), str(path))
    assert isinstance(VGGTInitializer(weights=path, package="standin_vggt").model(), mod.VGGT)


def test_the_vggt_config_composes_and_needs_its_weights():
    from gen2sm.config import compose, instantiate_node
    from gen2sm.initializers import Initializer

    with pytest.raises(ValueError, match="initializer.weights"):
        instantiate_node(compose("paper", ["initializer=vggt"]), "initializer", Initializer)
    ini = instantiate_node(compose("paper", ["initializer=vggt", "initializer.weights=/nonexistent/model.pt"]), "initializer", Initializer)
    assert isinstance(ini, VGGTInitializer) and ini.image_size == 518
