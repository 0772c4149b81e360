"""The diagnostic on view banks: all ordered pairs and the bank's own viewpoints."""

import pytest
import torch

from gen2sm.eval.diagnose import all_bank_pairs, bank_sensitivity, diagnose_objects, pose_sensitivity
from gen2sm.data.view_bank import ViewBank


def _bank():
    g = torch.Generator().manual_seed(0)
    n = 5
    return ViewBank(torch.rand(n, 3, 16, 16, generator=g).half(), torch.rand(n, 3, 16, 16, generator=g).half(),
                    torch.tensor([10.0, 20.0, 30.0, 5.0, 40.0]), torch.tensor([0.0, 90.0, 200.0, 10.0, 300.0]),
                    torch.tensor([0, 0, 0, 1, 1]), ["a", "b"])


def test_all_bank_pairs_are_every_ordered_pair_within_an_object():
    ci, ti = all_bank_pairs(_bank())
    pairs = sorted(zip(ci.tolist(), ti.tolist()))
    assert pairs == [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1), (3, 4), (4, 3)]


def test_bank_sensitivity_uses_the_bank_viewpoints():
    from _tiny import small_unet

    from gen2sm.backbones.pixel import PixelBackbone
    from gen2sm.backbones.shipped import SHIPPED_SCHEDULER_CONFIG

    bb = PixelBackbone(small_unet(), pathways=("camera_rays", "camera_warp", "camera_film"), scheduler_config=SHIPPED_SCHEDULER_CONFIG)
    bank = _bank()
    ci, ti = all_bank_pairs(bank)
    got = bank_sensitivity(bb, bank, ci, ti, timesteps=(400,), seed=3)
    want = pose_sensitivity(bb, bank.images[ci].float(), bank.images[ti].float(),
                            torch.deg2rad(bank.elevation[ti] - bank.elevation[ci]), torch.deg2rad(bank.azimuth[ti] - bank.azimuth[ci]),
                            cond_elevation=torch.deg2rad(bank.elevation[ci]), timesteps=(400,), seed=3)
    assert got.to_dict() == want.to_dict() and got.pairs == 8
    with pytest.raises(ValueError, match="two views"):
        diagnose_objects(bb, ["procedural:0"], views=1)

