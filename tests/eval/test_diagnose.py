"""The pose-sensitivity diagnostic (gen2sm.eval.diagnose)."""

import pytest
import torch
from _toy import ToyBackbone

from gen2sm.backbones.base import Condition
from gen2sm.eval.diagnose import bank_pairs, pose_sensitivity
from gen2sm.data.view_bank import ViewBank


class _ImageToy(ToyBackbone):
    """The toy's exact denoiser, with the condition's viewpoint stored in a tensor (no metadata)."""

    def __init__(self, blind: bool = False):
        super().__init__()
        self.blind = blind

    def encode(self, images, meta=None):
        # viewpoint hidden in pixel (0, 0): elevation, azimuth / 4, radius
        vp = images[:, :, 0, 0].double() * torch.tensor([90.0, 360.0, 1.8], dtype=torch.float64)
        return Condition({"viewpoint": vp})

    def encode_target(self, images, generator=None, meta=None):
        vp = self.encode(images)["viewpoint"]
        from _toy import features

        return features(vp[:, 0], vp[:, 1], vp[:, 2])

    def predict_noise(self, x_t, t, cond, d_elevation, d_azimuth, d_radius, cond_elevation=None):
        if self.blind:
            d_azimuth = torch.zeros_like(d_azimuth)
        return super().predict_noise(x_t, t, cond, d_elevation, d_azimuth, d_radius, cond_elevation)


def _pairs(n=6):
    g = torch.Generator().manual_seed(0)
    el_c, el_t = torch.rand(n, generator=g) * 0.5, torch.rand(n, generator=g) * 0.5
    az_c, az_t = torch.rand(n, generator=g) * 0.9, torch.rand(n, generator=g) * 0.9
    cond, tgt = torch.zeros(n, 3, 4, 4), torch.zeros(n, 3, 4, 4)
    cond[:, 0, 0, 0], cond[:, 1, 0, 0], cond[:, 2, 0, 0] = el_c, az_c, 1.0
    tgt[:, 0, 0, 0], tgt[:, 1, 0, 0], tgt[:, 2, 0, 0] = el_t, az_t, 1.0
    d_el = torch.deg2rad((el_t - el_c) * 90.0)
    d_az = torch.deg2rad((az_t - az_c) * 360.0)
    return cond, tgt, d_el, d_az


def test_an_exact_model_has_a_full_gap_and_ranks_the_truth_first():
    res = pose_sensitivity(_ImageToy(), *_pairs(), timesteps=(100, 400))
    assert res.pairs == 6 and res.timesteps == [100, 400]
    assert all(g > 0.99 for g in res.gap) and res.rank1 == [1.0, 1.0]
    assert res.at(400) == res.gap[1]
    assert res.mse_true[0] < 1e-8 < res.mse_rotated[0]
    assert "rank-1" in res.table()


def test_a_pose_blind_model_has_no_gap():
    cond, tgt, d_el, _ = _pairs()
    res = pose_sensitivity(_ImageToy(blind=True), cond, tgt, d_el, torch.zeros(6), timesteps=(400,))
    assert abs(res.gap[0]) < 1e-6


def test_bad_input_is_refused():
    cond, tgt, d_el, d_az = _pairs()
    with pytest.raises(ValueError, match="pairs"):
        pose_sensitivity(_ImageToy(), cond, tgt[:3], d_el, d_az)
    with pytest.raises(ValueError, match="multiple of 360"):
        pose_sensitivity(_ImageToy(), cond, tgt, d_el, d_az, rotations=(90.0, 360.0))
    with pytest.raises(ValueError, match="timesteps"):
        pose_sensitivity(_ImageToy(), cond, tgt, d_el, d_az, timesteps=(1000,))
    with pytest.raises(ValueError, match="not measured"):
        pose_sensitivity(_ImageToy(), cond, tgt, d_el, d_az, timesteps=(100,)).at(400)


def test_bank_pairs_are_distinct_views_of_one_object():
    bank = ViewBank(torch.zeros(7, 3, 2, 2).half(), torch.zeros(7, 3, 2, 2).half(), torch.zeros(7), torch.zeros(7),
                    torch.tensor([0, 0, 0, 1, 1, 2, 2]), ["a", "b", "c"])
    ci, ti = bank_pairs(bank, 9, seed=0)
    assert torch.equal(bank.object_index[ci], bank.object_index[ti]) and bool((ci != ti).all())
    assert torch.equal(bank_pairs(bank, 9, seed=0)[0], ci)
