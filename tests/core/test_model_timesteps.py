"""The score's timestep range is a property of the model: recorded from its diagnosis, read by the demo preset."""

import json

from _tiny import tiny_folder

from gen2sm.backbones.shipped import shipped_path
from gen2sm.config import compose, model_timestep_range
from gen2sm.eval.diagnose import best_timestep_range


def test_the_best_range_is_centred_on_the_highest_mean_rank1():
    diag = {"step": 3, "a": {"timesteps": [250, 400, 600], "rank1": [0.3, 0.1, 0.2]},
            "b": {"timesteps": [250, 400, 600], "rank1": [0.0, 0.1, 0.4]}}
    assert best_timestep_range(diag) == [0.55, 0.65]  # means 0.15, 0.1, 0.3
    assert best_timestep_range({"a": {"timesteps": [20], "rank1": [1.0]}}) == [0.0, 0.07]  # clipped at 0
    assert best_timestep_range({"step": 1}) is None and best_timestep_range(None) is None


def test_the_shipped_model_records_the_range_of_its_own_diagnosis():
    info = json.loads((shipped_path() / "gen2sm.json").read_text())
    assert info["score_timestep_range"] == best_timestep_range(info["diagnostics"]) == [0.55, 0.65]
    assert model_timestep_range() == model_timestep_range(shipped_path()) == [0.55, 0.65]


def test_the_demo_preset_reads_the_range_of_the_model_it_runs(tmp_path):
    folder = tiny_folder(tmp_path)  # declares no range: the official one
    assert model_timestep_range(folder) == [0.4, 0.43] and model_timestep_range(tmp_path / "missing") == [0.4, 0.43]
    assert list(compose("demo", [f"backbone.path={folder}"]).score.timestep_range) == [0.4, 0.43]
    info = json.loads((folder / "gen2sm.json").read_text())
    (folder / "gen2sm.json").write_text(json.dumps({**info, "score_timestep_range": [0.7, 0.8]}))
    assert list(compose("demo", [f"backbone.path={folder}"]).score.timestep_range) == [0.7, 0.8]
    assert list(compose("demo", [f"backbone.path={folder}", "timestep_range=[0.3,0.35]"]).score.timestep_range) == [0.3, 0.35]
    assert list(compose("paper", ["backbone=shipped", f"backbone.path={folder}"]).score.timestep_range) == [0.4, 0.43]
