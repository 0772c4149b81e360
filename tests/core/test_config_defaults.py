"""One default per setting: a class built with its constructor's defaults is the class its config builds.

Every class a shipped config instantiates has one *home* option — the group's default option where
the class is in it, else the option named after what it does — whose values are the constructor's
defaults; other options of the same class are variants (``search=grid_trust`` trims the official
grid, ``score=two_side_paper`` keeps one direction) and presets override knobs, as presets do. The
configs are composed without a preset (``compose(None)``): what ``gen2sm.yaml`` and the groups give.
"""

import inspect
from pathlib import Path

import pytest
import torch
from omegaconf import DictConfig, OmegaConf

from gen2sm import Gen2SM
from gen2sm.backbones.base import resolve_dtype
from gen2sm.config import available, compose, instantiate_node

#: class (or loader) -> the group option whose values are its defaults (module docstring)
HOMES = {
    "gen2sm.backbones.zero123.Zero123Backbone.from_pretrained": "backbone=zero123_105000",
    "gen2sm.backbones.zero123.Zero123Backbone.random": "backbone=tiny_random",
    "gen2sm.backbones.shipped.load_shipped": "backbone=shipped",
    "gen2sm.backbones.oracle.OracleBackbone": "backbone=oracle",
    "gen2sm.scores.TwoSideScore": "score=two_side",
    "gen2sm.scores.OneSideScore": "score=one_side",
    "gen2sm.scores.GenerateMatchScore": "score=generate_match",
    "gen2sm.search.Chain": "search=grid_trust",
    "gen2sm.search.GridSearch": "search=grid",
    "gen2sm.search.TrustRegionRefine": "search=grid_trust",
    "gen2sm.search.SGDRefine": "search=grid_sgd",
    "gen2sm.search.CMASearch": "search=cma_sgd",
    "gen2sm.elevation.GivenElevation": "elevation=given",
    "gen2sm.elevation.One2345Elevation": "elevation=one2345",
    "gen2sm.search.RollSearch": "roll=grid",
    "gen2sm.generators.BackboneGenerator": "generator=backbone",
    "gen2sm.generators.FilesGenerator": "generator=files",
    "gen2sm.generators.zero123plus.Zero123PlusGenerator.from_pretrained": "generator=zero123plus",
    "gen2sm.generators.zero123plus.Zero123PlusGenerator.random": "generator=zero123plus_tiny_random",
    "gen2sm.generators.sv3d.SV3DGenerator.from_pretrained": "generator=sv3d",
    "gen2sm.generators.sv3d.SV3DGenerator.random": "generator=sv3d_tiny_random",
    "gen2sm.masks.GrabCutMasker": "masker=grabcut",
    "gen2sm.masks.RembgMasker": "masker=rembg",
}
#: the classes of the benchmarks' own configs (benchmarks/configs, composed with it on the search path)
BENCHMARK_HOMES = {"gen2sm.search.HalvingGridSearch": "search=halving"}
BENCHMARK_CONFIGS = Path(__file__).resolve().parents[2] / "benchmarks" / "configs"
#: nodes with a mandatory value, and what the test sets it to
REQUIRED = {"backbone=oracle": ["backbone.mesh=duck"]}


def _compose(option: str) -> DictConfig:
    extra = [BENCHMARK_CONFIGS] if option in BENCHMARK_HOMES.values() else []
    return compose(None, [option, *REQUIRED.get(option, [])], extra)


def _nodes(node, path=()):
    """``(path, node)`` of every node with a ``_target_`` below ``node``."""
    if isinstance(node, dict):
        if "_target_" in node:
            yield path, node
        for k, v in node.items():
            yield from _nodes(v, (*path, k))


def _every_option():
    for group in ("backbone", "generator", "score", "search", "elevation", "roll", "masker"):
        for name in available(group):
            yield f"{group}={name}"


def _target(path: str):
    from hydra.utils import get_object

    return get_object(path)


def _signature_chain(target) -> list:
    """``target`` and, following ``**kwargs``, the bases' and the class's ``__init__``."""
    fns = [target]
    owner = getattr(target, "__self__", None)  # a classmethod loader passes **kwargs on to the class
    for cls in (target.__mro__ if inspect.isclass(target) else (owner.__mro__ if inspect.isclass(owner) else ())):
        fns.append(cls.__init__)
    return fns


def _signature_defaults(target) -> dict:
    """Keyword defaults of ``target``, following ``**kwargs`` into the bases' and the class's ``__init__``."""
    out: dict = {}
    for fn in _signature_chain(target):
        for name, p in inspect.signature(fn).parameters.items():
            if p.default is not inspect.Parameter.empty and name not in out:
                out[name] = p.default
    return out


def _signature_names(target) -> set:
    """Every named parameter of ``target`` and of what its ``**kwargs`` reach (:func:`_signature_chain`)."""
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return {n for fn in _signature_chain(target) for n, p in inspect.signature(fn).parameters.items() if p.kind in kinds}


def _plain(v):
    if isinstance(v, torch.dtype) or isinstance(v, str) and v in ("float32", "float16", "bfloat16"):
        return resolve_dtype(v)
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    return v


def _state(obj) -> dict:
    """The settings an object keeps (plain values; a member with an ``identity()`` by its identity)."""
    out = {}
    for k, v in vars(obj).items():
        if hasattr(v, "identity") and callable(v.identity):  # a generator, a matcher
            out[k] = v.identity()
        elif isinstance(v, (bool, int, float, str, tuple, list, dict, type(None))):
            out[k] = _plain(v)
    return out


def test_every_configured_class_has_a_home_option():
    seen = set()
    for option in _every_option():
        cfg = OmegaConf.to_container(_compose(option), resolve=True)
        seen |= {node["_target_"] for _, node in _nodes(cfg)}
    assert not seen - set(HOMES), f"classes without a home option (add them to HOMES): {sorted(seen - set(HOMES))}"
    assert set(HOMES.values()) <= set(_every_option())


@pytest.mark.parametrize("target,option", sorted({**HOMES, **BENCHMARK_HOMES}.items()))
def test_the_home_option_sets_the_constructor_defaults(target, option):
    cfg = OmegaConf.to_container(_compose(option), resolve=True)
    nodes = [n for _, n in _nodes(cfg[option.split("=")[0]]) if n["_target_"] == target]
    assert nodes, f"{option} does not build {target}"
    defaults = _signature_defaults(_target(target))
    names = _signature_names(_target(target))
    for node in nodes:
        assert set(node) - {"_target_"} <= names, f"{option}: {sorted(set(node) - {'_target_'} - names)} are no parameters of {target}"
        for key, value in node.items():
            if key == "_target_" or key not in defaults or isinstance(value, dict) and "_target_" in value:
                continue
            if isinstance(value, dict) and defaults[key] is None:
                continue  # a settings dict whose None default the constructor fills: compared on the built objects
            assert _plain(value) == _plain(defaults[key]), f"{option}: {key} = {value!r} in the config, {defaults[key]!r} in {target}"


@pytest.mark.parametrize("option", ["score=two_side", "score=one_side", "score=generate_match", "elevation=given",
                                    "elevation=one2345", "roll=grid", "search=grid", "search=grid_trust", "search=grid_sgd",
                                    "search=cma_sgd", "generator=backbone", "masker=grabcut"])
def test_objects_built_by_their_home_option_equal_the_default_objects(option):
    """Beyond the signatures: what the constructors make of their defaults (e.g. ``generation=None``)."""
    group = option.split("=")[0]
    cfg = _compose(option)
    from gen2sm.elevation import ElevationEstimator
    from gen2sm.generators import Generator
    from gen2sm.masks import Masker
    from gen2sm.scores.base import Score
    from gen2sm.search.base import SearchStrategy
    from gen2sm.search.roll import RollSearch

    kind = {"generator": Generator, "score": Score, "search": SearchStrategy, "elevation": ElevationEstimator, "roll": RollSearch,
            "masker": Masker}[group]
    built = instantiate_node(cfg, group, kind)
    members = built.strategies if group == "search" else [built]
    for member in members:
        path = f"{type(member).__module__.split('.')[0]}.{type(member).__module__.split('.')[1]}.{type(member).__name__}"
        if HOMES.get(path) != option:
            continue  # a member whose home is another option (grid_trust's grid, grid_sgd's grid)
        assert _state(member) == _state(type(member)()), f"{option}: {type(member).__name__}"


@pytest.mark.parametrize("name", ["sift", "loftr", "flow"])
def test_each_matcher_option_sets_its_constructor_defaults(name):
    """The matcher group is built by name (:func:`gen2sm.registry.build`), not chosen at the top: each option is the
    home of its class."""
    from gen2sm.registry import option_settings

    settings = option_settings("matcher", name)
    target = _target(settings.pop("_target_"))
    defaults = _signature_defaults(target)
    assert target.name == name and set(settings) == set(defaults), name
    assert {k: _plain(v) for k, v in settings.items()} == {k: _plain(defaults[k]) for k in settings}


def test_the_estimator_defaults_are_the_composed_ones():
    cfg = _compose("score=two_side")
    defaults = _signature_defaults(Gen2SM)
    assert cfg.upright == defaults["upright"] == "image"
    assert cfg.progress == defaults["progress"]
    assert tuple(cfg.bounds.elevation) == defaults["bounds"].elevation
    # the paper preset overrides the reading, as presets do
    paper = compose("paper")
    assert paper.upright == "looked_at"
