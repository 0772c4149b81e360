"""Training gen2sm's small model: view banks, pairs, the Lightning run, resuming, the export."""

import json
from pathlib import Path

import pytest
import torch

pytest.importorskip("pyrender")

from gen2sm.backbones.shipped import load_shipped  # noqa: E402
from gen2sm.data.view_bank import render_view_bank  # noqa: E402
from gen2sm.training.data import PairSampler  # noqa: E402
from gen2sm.training.train import load_config, main  # noqa: E402

CONFIG = "shipped_warp"


@pytest.fixture(scope="module")
def bank():
    return render_view_bank(["procedural:0", "procedural:1"], 5, seed=3, progress=False)


def test_pairs_are_two_views_of_one_object_with_their_delta(bank):
    s = PairSampler(bank, generation_framing=0.0, seed=0)
    b = s.sample(32)
    assert torch.equal(bank.object_index[b.cond_index], bank.object_index[b.target_index])
    assert bool((b.cond_index != b.target_index).all())
    torch.testing.assert_close(b.d_azimuth, torch.deg2rad(bank.azimuth[b.target_index] - bank.azimuth[b.cond_index]))
    torch.testing.assert_close(b.condition, bank.images[b.cond_index].float())
    s.set_object_weights(torch.tensor([0.0, 1.0]).numpy())
    assert set(bank.object_index[s.sample(16).cond_index].tolist()) == {1}
    with pytest.raises(ValueError, match="weights"):
        s.set_object_weights(torch.zeros(2).numpy())


def _overrides(tmp_path, steps):
    return [
        f"run_dir={tmp_path / 'run'}", f"data.cache={tmp_path / 'banks'}", f"output={tmp_path / 'out'}",
        "data.core.objects=2", "data.core.views=6", "data.core_heldout.objects=2", "data.core_heldout.views=3",
        "data.wide.objects=2", "data.wide.views=3", "data.heldout_objects.objects=2", "data.heldout_objects.views=3",
        "curriculum.diagnose_every=2", "curriculum.stage1_min_steps=2", "curriculum.stage1_max_steps=4",
        "curriculum.diagnose_pairs=4", "curriculum.timesteps=[400]", f"trainer.max_steps={steps}", "optim.batch_size=4",
        "trainer.checkpoint_every=3", "model.block_out_channels=[8,16,16]", "model.norm_num_groups=8", "model.attention_head_dim=8",
    ]


@pytest.mark.slow
def test_training_runs_resumes_and_exports_a_loadable_model(tmp_path):
    out = main(CONFIG, _overrides(tmp_path, 6))
    run = tmp_path / "run"
    diag = [json.loads(line) for line in (run / "diagnostics.jsonl").read_text().splitlines()]
    assert [d["step"] for d in diag[:3]] == [2, 4, 6] and diag[-1]["stage"] == 2  # switched at step 4
    assert "gap" in diag[0]["core_heldout"] and (run / "samples" / "step000002.png").is_file()
    model = load_shipped(out)
    info = json.loads((out / "gen2sm.json").read_text())
    assert info["training"]["steps"] == 6 and info["latent"] == "pixel" and (out / "training.png").is_file()
    assert model.capabilities.latent_shape == (3, 32, 32)
    main(CONFIG, _overrides(tmp_path, 9))  # resumes from step 6, not from scratch
    info = json.loads((out / "gen2sm.json").read_text())
    steps = [json.loads(line)["step"] for line in (run / "diagnostics.jsonl").read_text().splitlines()]
    assert info["training"]["steps"] == 9 and 2 not in steps[len(diag):] and 8 in steps


def test_recipes_ship_in_the_package_and_name_package_files():
    from gen2sm.backbones.shipped import shipped_path
    from gen2sm.training.train import RECIPE_DIR, package_path, recipes

    assert recipes() == ["shipped", "shipped_warp"]
    assert RECIPE_DIR.parent.name == "training" and RECIPE_DIR.parent.parent.name == "gen2sm"
    cfg = load_config("shipped")
    assert Path(cfg.init_from) == shipped_path().resolve()  # resolved against the package, not the working directory
    assert load_config("shipped_warp").init_from is None
    assert load_config(RECIPE_DIR / "shipped.yaml", ["seed=3"]).seed == 3  # a path works as before
    with pytest.raises(ValueError, match="inside the gen2sm package"):
        package_path("../../etc")


def test_config_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="neither a recipe"):
        load_config(tmp_path / "none.yaml")
    with pytest.raises(ValueError, match="unknown training config key"):
        load_config(CONFIG, ["optim.lrr=1"])
    with pytest.raises(ValueError, match="KEY=VALUE"):
        load_config(CONFIG, ["optim.lr"])
    assert load_config(CONFIG, ["model.block_out_channels=[8,16,16]"]).model.block_out_channels == [8, 16, 16]


def test_loss_curve_reads_every_session(tmp_path):
    from gen2sm.training.report import _read_metrics, loss_curve

    for v, rows in ((0, [(9, 0.5), (19, 0.4)]), (1, [(29, 0.3)])):
        d = tmp_path / "logs" / f"version_{v}"
        d.mkdir(parents=True)
        (d / "metrics.csv").write_text("epoch,step,train/loss\n" + "".join(f"0,{s},{x}\n" for s, x in rows))
    assert _read_metrics(tmp_path) == ([9, 19, 29], [0.5, 0.4, 0.3])
    assert loss_curve(tmp_path, tmp_path / "c.png").is_file()


@pytest.mark.slow
def test_splat_training_warm_starts_and_ships_its_depth_network(tmp_path):
    from _tiny import tiny_folder

    from gen2sm.backbones.depth import DepthNet

    source = tiny_folder(tmp_path)  # rays + warp + film, the small fixture's body
    depth = DepthNet((8, 8, 8)).save(tmp_path / "depth")
    out = main("shipped",
               [*_overrides(tmp_path, 4), f"init_from={source}", f"depth_net={depth}", "curriculum.timesteps=[400,600]"])
    info = json.loads((out / "gen2sm.json").read_text())
    assert sorted(info["pathways"]) == ["camera_film", "camera_rays", "camera_splat"] and (out / "depth" / "model.safetensors").is_file()
    diag = [json.loads(line) for line in (tmp_path / "run" / "diagnostics.jsonl").read_text().splitlines()]
    assert all(d["stage"] == 2 for d in diag)  # start_stage 2: straight to the wide set
    model = load_shipped(out)
    assert isinstance(model.depth_net, DepthNet) and model.unet.config.in_channels == 18
    # the depth network was trained end to end: it moved away from its start
    start = DepthNet.from_pretrained(depth)
    assert any(not torch.equal(a, b) for a, b in zip(start.state_dict().values(), model.depth_net.state_dict().values()))
