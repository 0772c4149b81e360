"""Shared config files: the search stages (``search/stage/``: grid, cma, sgd, trust) and the generators'
bases (``generator/base/``) compose exactly the configs the searches and generators had when each file
wrote its own copy (``known_configs.json``, recorded from those files), the stages in the same order."""

import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from gen2sm.config import CONFIG_DIR, available, compose

KNOWN = json.loads((Path(__file__).with_name("known_configs.json")).read_text())
BENCHMARK_CONFIGS = Path(__file__).resolve().parents[2] / "benchmarks" / "configs"
BENCHMARK_SEARCHES = ("grid_fast", "halving", "halving_trust")


def test_every_search_is_known_and_the_history_searches_are_the_benchmarks():
    assert set(available("search")) | set(BENCHMARK_SEARCHES) == set(KNOWN["search"])
    assert not set(BENCHMARK_SEARCHES) & set(available("search"))
    assert available("search/stage") == ["cma", "grid", "sgd", "trust"]


@pytest.mark.parametrize("name", sorted(KNOWN["search"]))
def test_the_shared_stages_compose_the_known_searches(name):
    extra = [BENCHMARK_CONFIGS] if name in BENCHMARK_SEARCHES else []
    search = OmegaConf.to_container(compose(None, [f"search={name}"], extra).search, resolve=False)
    known = KNOWN["search"][name]
    assert search == known
    assert list(search["strategies"]) == list(known["strategies"])  # the chain runs its stages in this order


@pytest.mark.parametrize("name", sorted(KNOWN["generator"]))
def test_a_tiny_random_generator_and_its_real_one_share_their_base(name):
    generator = OmegaConf.to_container(compose(None, [f"generator={name}"]).generator, resolve=False)
    assert generator == KNOWN["generator"][name]
    base = OmegaConf.load(CONFIG_DIR / "generator" / "base" / f"{name.removesuffix('_tiny_random')}.yaml")
    assert {k: generator[k] for k in base} == OmegaConf.to_container(base)


def test_each_shared_setting_is_stated_once():
    """``skip_when_confident`` and the trust region's block live in their stages only."""
    files = [p for p in CONFIG_DIR.rglob("*.yaml")] + list(BENCHMARK_CONFIGS.rglob("*.yaml"))
    assert [p.name for p in files if "skip_when_confident:" in p.read_text()] == ["grid.yaml"]
    assert [str(p.relative_to(CONFIG_DIR)) for p in files if "alternative_ratio:" in p.read_text()] == ["search/stage/trust.yaml"]
    assert [p.parent.name for p in files if "lr_radius:" in p.read_text()] == ["stage"]
