"""Every option of every config group is reached by a preset, a benchmark or a test, and the
unknown-option error lists every group.

An option is *reached* when its choice (``GROUP=NAME``, a union's parts ``GROUP=a+b`` included)
appears in a test or a benchmark script, when the primary config or a preset chooses it (its
defaults list: ``GROUP: NAME``, ``override /GROUP: NAME``), or, for a group of included stages and
bases (``search/stage``, ``generator/base``), when a config includes it (``stage/NAME@...``).
"""

import re
from pathlib import Path

import pytest

from gen2sm.config import CONFIG_DIR, available, compose, groups

ROOT = Path(__file__).resolve().parents[2]
BENCHMARKS = ROOT / "benchmarks"


def _texts() -> str:
    """The tests and benchmark scripts, and the benchmarks' configs."""
    files = [*(ROOT / "tests").rglob("*.py"), *BENCHMARKS.glob("*.py"), *(BENCHMARKS / "configs").rglob("*.yaml")]
    return "\n".join(p.read_text(encoding="utf-8") for p in files)


def _chosen_by_configs() -> set[str]:
    """``GROUP=NAME`` of the choices the primary config, the presets and the options that choose another
    group's (``score=one_side`` brings its search) make in their defaults lists."""
    out = set()
    for path in CONFIG_DIR.rglob("*.yaml"):
        for group, name in re.findall(r"^\s*-\s*(?:override\s+/)?([a-z_]+):\s*([a-z0-9_]+)", path.read_text(), re.M):
            out.add(f"{group}={name}")
    return out


def _included() -> set[str]:
    """``SUBGROUP/NAME`` of the stages and bases some config includes (``- stage/trust@strategies.trust``)."""
    files = [*CONFIG_DIR.rglob("*.yaml"), *(BENCHMARKS / "configs").rglob("*.yaml")]
    return {m for p in files for m in re.findall(r"^\s*-\s*([a-z_]+/[a-z0-9_]+)@", p.read_text(), re.M)}


def _reached() -> set[str]:
    text = _texts()
    found = set()
    for group, names in re.findall(r"(?<![\w.])\+?([a-z_]+)=([a-z0-9_+]+)", text):
        found |= {f"{group}={n}" for n in names.split("+")}
    for group, names in re.findall(r"\.(matcher)=([a-z0-9_+]+)", text):  # elevation.matcher=..., initializer.matcher=...
        found |= {f"{group}={n}" for n in names.split("+")}
    # a preset by name: compose("light", ...), Gen2SM.from_config("fast", ...), --config demo, (preset, overrides) tables
    for name in re.findall(r"(?:compose|from_config)\(\s*\"(\w+)\"|\"--config\",\s*\"(\w+)\"|\(\"(\w+)\",\s*\[", text):
        found |= {f"preset={n}" for n in name if n}
    return found | _chosen_by_configs()


def test_every_option_of_every_group_is_reached_by_a_preset_a_benchmark_or_a_test():
    reached, included = _reached(), _included()
    missing = []
    for group in groups():
        for name in available(group):
            if "/" in group:  # included stages and bases: reached through the configs that include them
                if f"{group.split('/')[-1]}/{name}" not in included:
                    missing.append(f"{group}/{name} (included by no config)")
            elif f"{group}={name}" not in reached:
                missing.append(f"{group}={name}")
    assert not missing, f"options no preset, benchmark or test reaches: {missing}"


@pytest.mark.parametrize("option, folder, flavor", [("backbone=zero123_105000", "zero123-105000", "zero123"),
                                                    ("backbone=zero123_165000", "zero123-165000", "zero123"),
                                                    ("backbone=zero123_xl", "zero123-xl", "zero123"),
                                                    ("backbone=stable_zero123", "stable-zero123", "stable_zero123")])
def test_each_weights_backbone_names_its_folder_and_flavor(option, folder, flavor):
    cfg = compose(None, [option, "weights_dir=/w"])
    assert cfg.backbone.path == f"/w/{folder}" and cfg.backbone.flavor == flavor


def test_the_benchmark_searches_are_reached_too():
    reached = _reached()
    names = sorted(p.stem for p in (BENCHMARKS / "configs" / "search").glob("*.yaml"))
    assert names == ["grid_fast", "halving", "halving_trust"]
    assert [n for n in names if f"search={n}" not in reached] == []


def test_the_groups_are_every_folder_of_options():
    assert {"backbone", "generator", "score", "search", "search/stage", "elevation", "roll", "initializer", "preset",
            "masker", "matcher", "protocol"} <= set(groups())


def test_the_unknown_option_error_lists_every_group():
    with pytest.raises(ValueError, match="unknown config option") as info:
        compose("paper", ["backbone=nope"])
    message = str(info.value)
    for group in groups():
        assert f"'{group}': {available(group)}" in message, group
