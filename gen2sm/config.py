"""Compose a configuration (a name or a file, plus overrides) with Hydra and build objects from it.

The configs ship **inside the package** (``gen2sm/configs``), so that a plain ``pip install`` (not
only an editable one) carries them. Layout (:func:`available` lists a group's options)::

    gen2sm.yaml          primary config: group choices + shared knobs (n_views, n_samples, ...)
    backbone/*.yaml      zero123_105000 (default), zero123_xl, shipped, tiny_random, oracle, ...
    generator/*.yaml     backbone (default), zero123plus, sv3d, files, *_tiny_random: the two-side
                         score's intermediate views (the score's ``generator: ${generator}``)
    generator/base/*.yaml  the settings a generator shares with its *_tiny_random twin
    score/*.yaml         two_side (default), two_side_paper, one_side, generate_match
    search/*.yaml        grid_trust (default), grid_sgd, grid_cma_trust, grid, ...
    search/stage/*.yaml  the stages the searches include (grid, cma, sgd, trust)
    elevation/*.yaml     given (default), one2345
    roll/*.yaml          none (default), grid
    initializer/*.yaml   none (default), essential, vggt: starting viewpoints proposed to the search
    masker/*.yaml        grabcut (default), rembg: the automatic mask (``mask="auto"``, ``--ref-mask auto``)
    matcher/*.yaml       sift, loftr, flow: not chosen here; named in the elevation estimator's and the
                         initializer's settings (``elevation.matcher=loftr``; :func:`gen2sm.matching.build_matcher`)
    protocol/*.yaml      paper: ``gen2sm eval --protocol paper``'s fixed settings (``+protocol=paper``)
    preset/*.yaml        paper, light, fast, demo (``Gen2SM.from_config(NAME)``)

Each folder is a config group, one option per file (:func:`groups` lists them); a plugin kind's
group is its registry, each option naming its class with ``_target_`` (:mod:`gen2sm.registry`).

**One default per setting.** ``compose(None)`` is the primary config with no preset: the groups'
default options and ``gen2sm.yaml``'s knobs, which equal the constructors' defaults (a class built
with its defaults is the class its home option builds); a preset overrides some of them. A score
may choose the search it needs (its config overrides ``/search`` after the preset: ``one_side``,
``generate_match``); a score without pose gradients composed with a search that has a gradient
stage is refused here, at compose time, with the searches that work named
(:attr:`gen2sm.scores.base.Score.differentiable`, :attr:`gen2sm.search.base.SearchStrategy.uses_gradient`).

Resolvers: ``${gen2sm.model_timestep_range:FOLDER}`` is the score timestep range a model folder
declares in its ``gen2sm.json`` (``"score_timestep_range"``, written by training from the diagnosed
rank-1; ``FOLDER`` null: the shipped model), or the official ``[0.4, 0.43]`` if it declares none —
how the ``demo`` preset reads the shipped model's range instead of hard-coding it.

``compose("light", ["backbone=oracle", "backbone.mesh=duck", "n_views=16"])`` composes the primary
config with ``preset=light`` and the overrides. ``name_or_path`` may also be a YAML file of the
user's: it is composed as the primary config, with gen2sm's groups on the search path, so it can
say ``defaults: [backbone: oracle, score: two_side, search: grid_sgd, preset: paper, _self_]``
and override anything; a user's own groups can be added with ``extra_search_path``.

A generator other than ``backbone`` composed with a score that uses none (``one_side``,
``generate_match``) is refused too: it would be silently ignored.

Objects are built with Hydra's ``instantiate`` from their ``_target_`` — only the nodes
``backbone``, ``score`` (with the ``generator`` it names), ``search``, ``elevation``, ``roll``, ``initializer`` and ``masker`` are instantiated, by
:meth:`gen2sm.Gen2SM.from_config`, and each result must implement its interface. A plugin is any importable class named by ``_target_``
(e.g. ``score._target_=my_pkg.MyScore``).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from gen2sm.registry import CONFIG_DIR, options

__all__ = ["CONFIG_DIR", "available", "compose", "gradient_stages", "groups", "instantiate_node", "model_timestep_range"]

PRIMARY = "gen2sm"


def model_timestep_range(folder: str | os.PathLike | None = None) -> list[float]:
    """The score timestep range declared by a model folder's ``gen2sm.json`` (module docstring).

    Args:
        folder: the model folder; ``None`` (or ``"null"``) for the shipped model.

    Returns:
        ``[lo, hi]`` fractions of the schedule: the folder's ``"score_timestep_range"``, or the
        official ``[0.4, 0.43]`` when the folder declares none (or is not a local folder).
    """
    from gen2sm.backbones.shipped import shipped_path
    from gen2sm.backbones.zero123_io import read_provenance
    from gen2sm.diffusion import OFFICIAL_TIMESTEP_RANGE

    path = shipped_path() if folder in (None, "", "null", "None") else Path(os.path.expanduser(str(folder)))
    declared = read_provenance(path).get("score_timestep_range") if path.is_dir() else None
    return [float(declared[0]), float(declared[1])] if declared else list(OFFICIAL_TIMESTEP_RANGE)


if not OmegaConf.has_resolver("gen2sm.model_timestep_range"):
    OmegaConf.register_new_resolver("gen2sm.model_timestep_range", model_timestep_range)


def available(group: str) -> list[str]:
    """Names of the shipped configs in a group (``backbone``, ``score``, ``search``, ``preset``, ...):
    :func:`gen2sm.registry.options`."""
    return options(group)


def groups() -> list[str]:
    """Every shipped config group, as ``GROUP`` or ``GROUP/SUB`` (``search/stage``), sorted."""
    return sorted(str(p.relative_to(CONFIG_DIR)) for p in CONFIG_DIR.rglob("*") if p.is_dir() and any(p.glob("*.yaml")))


def _hydra_compose(config_dir: Path, config_name: str, overrides: list[str]) -> tuple[DictConfig, dict[str, Any]]:
    """The composed config (without Hydra's own node) and the option chosen in each group."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import open_dict

    gh = GlobalHydra.instance()
    previous = gh.hydra  # a Hydra app of the caller's, if any: restored afterwards
    gh.clear()
    try:
        with initialize_config_dir(config_dir=str(config_dir), version_base=None):
            cfg = hydra_compose(config_name=config_name, overrides=overrides, return_hydra_config=True)
    finally:
        gh.clear()
        gh.hydra = previous
    choices = {k: v for k, v in OmegaConf.to_container(cfg.hydra.runtime.choices).items() if not k.startswith("hydra/")}
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices


def _target_class(node: Any) -> Any:
    """The class (or function) a config node's ``_target_`` names, or ``None`` if it names none or cannot be imported."""
    if not isinstance(node, DictConfig) or not isinstance(node.get("_target_"), str):
        return None
    from hydra.utils import get_object

    try:
        return get_object(node["_target_"])
    except Exception:  # reported with its cause when the node is instantiated
        return None


def gradient_stages(search: Any) -> list[str]:
    """The keys of the strategies of a ``search`` config node whose class calls ``value_and_grad``
    (:attr:`gen2sm.search.base.SearchStrategy.uses_gradient`), e.g. ``["trust"]`` for ``grid_trust``."""
    found = []
    if getattr(_target_class(search), "uses_gradient", False) is True:
        found.append("search")
    strategies = search.get("strategies") if isinstance(search, DictConfig) else None
    if isinstance(strategies, DictConfig):
        found += [str(k) for k, v in strategies.items() if getattr(_target_class(v), "uses_gradient", False) is True]
    return found


def _check_score_search(cfg: DictConfig, choices: dict[str, Any]) -> None:
    """Refuse a score without pose gradients composed with a search that needs them, naming searches that work."""
    score = _target_class(cfg.get("score"))
    stages = gradient_stages(cfg.get("search"))
    if score is None or getattr(score, "differentiable", True) is not False or not stages:
        return
    usable = [name for name in available("search") if not gradient_stages(compose(None, [f"search={name}"]).search)]
    score_name = f"the score {cfg.score._target_}" + (f" (score={choices['score']})" if choices.get("score") else "")
    search_name = f"search={choices['search']}" if choices.get("search") else "the configured search"
    raise ValueError(
        f"{score_name} has no gradient in the pose, but {search_name} refines with gradients (its stage(s) "
        f"{', '.join(stages)}); use a search without a gradient stage: {', '.join('search=' + n for n in usable)}"
    )


def _check_generator(cfg: DictConfig, choices: dict[str, Any]) -> None:
    """Refuse a generator other than ``backbone`` with a score that makes no intermediate views."""
    chosen = choices.get("generator")
    score = _target_class(cfg.get("score"))
    if chosen in (None, "backbone") or score is None or getattr(score, "uses_generator", False):
        return
    raise ValueError(
        f"generator={chosen} makes intermediate views, but the score {cfg.score._target_}"
        + (f" (score={choices['score']})" if choices.get("score") else "")
        + " uses none; drop generator=..., or use a score with intermediate views (score=two_side)"
    )


def compose(
    name_or_path: str | os.PathLike | None = "paper",
    overrides: Sequence[str] = (),
    extra_search_path: Sequence[str | os.PathLike] = (),
) -> DictConfig:
    """Compose a configuration.

    Args:
        name_or_path: a preset name (``"paper"``, ``"light"``), the path of a YAML file, or ``None``
            for no preset: the groups' default options and ``gen2sm.yaml``'s knobs, which are the
            constructors' defaults (a preset overrides some of them).
        overrides: Hydra overrides, e.g. ``["backbone=oracle", "score.n_samples=4"]``.
        extra_search_path: more folders holding config groups (a user's own ``backbone/`` etc.).

    Returns:
        The composed config (interpolations unresolved; :func:`instantiate_node` resolves them).

    Raises:
        ValueError: unknown name, unknown group option, unknown override key, malformed override,
            a score without pose gradients with a search that needs them (the message names the
            searches that work), or a generator for a score that uses none.
    """
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    overrides = [str(o) for o in overrides]
    for o in overrides:
        if "=" not in o:
            raise ValueError(f"override {o!r} is not of the form KEY=VALUE (e.g. score.n_samples=4)")
    search = [CONFIG_DIR, *(Path(p).resolve() for p in extra_search_path)]
    path = None if name_or_path is None else Path(name_or_path)
    if path is None:
        config_dir, config_name = CONFIG_DIR, PRIMARY
        overrides = ["~preset", *overrides]
        search = search[1:]
    elif path.suffix in (".yaml", ".yml") or path.is_file():
        if not path.is_file():
            raise ValueError(f"config file '{path}' does not exist")
        config_dir, config_name = path.resolve().parent, path.stem
        search = [p for p in search if p != config_dir]
    else:
        name = str(name_or_path)
        presets = available("preset")
        if name not in presets:
            raise ValueError(f"unknown config name {name!r}; available presets: {presets}, or pass a path to a YAML file")
        config_dir, config_name = CONFIG_DIR, PRIMARY
        overrides = [f"preset={name}", *overrides]
        search = search[1:]
    if search:
        overrides = ["hydra.searchpath=[" + ",".join(f"file://{p}" for p in search) + "]", *overrides]
    try:
        cfg, choices = _hydra_compose(config_dir, config_name, overrides)
    except (HydraException, OmegaConfBaseException) as exc:
        raise ValueError(_explain(exc)) from exc
    _check_value_types(config_dir, config_name, overrides, choices)
    _check_score_search(cfg, choices)
    _check_generator(cfg, choices)
    return cfg


@functools.lru_cache(maxsize=64)
def _defaults(config_dir: Path, config_name: str, overrides: tuple[str, ...]) -> DictConfig:
    """The config composed with only the group choices of a user's overrides (cached; read only)."""
    return _hydra_compose(config_dir, config_name, list(overrides))[0]


#: what a config value of each default's type must look like, for the error of :func:`_check_value_types`
_KINDS = ((bool, "true or false"), (int, "an integer"), (float, "a number"), (list, "a list, e.g. [1, 2]"),
          (dict, "a mapping, e.g. {a: 1}"))


def _check_value_types(config_dir: Path, config_name: str, overrides: list[str], choices: dict[str, Any]) -> None:
    """Refuse an override that gives text where its key's default is a boolean, number, list or mapping.

    Hydra reads ``seed=3`` as an integer and ``seed=abc`` as text; the text would reach a
    constructor's ``int()`` and fail there without naming the key (or, for a boolean, be taken as
    true). Only overrides whose value is text are checked, against the config composed with the same
    group choices and no value overrides (:func:`_defaults`); an interpolation (``${...}``) or a key
    whose default is null or text passes.

    Raises:
        ValueError: naming the key, what it must be, its default and the value given.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(overrides)

    def is_choice(o: Any) -> bool:
        key = o.key_or_group
        return key in choices or "/" in key or "@" in key or key.startswith("hydra") or key == "preset"

    texts = [(o.key_or_group, o.value()) for o in parsed
             if not is_choice(o) and not o.is_add() and not o.is_delete() and not o.is_force_add()
             and isinstance(o.value(), str) and "${" not in o.value()]
    if not texts:
        return
    base = _defaults(config_dir, config_name, tuple(o.input_line for o in parsed if is_choice(o) or o.is_delete()))
    for key, value in texts:
        default = OmegaConf.select(base, key, default=None, throw_on_resolution_failure=False)
        if isinstance(default, (DictConfig, ListConfig)):
            default = OmegaConf.to_container(default, resolve=False)
        for kind, text in _KINDS:
            if isinstance(default, kind):
                raise ValueError(f"config key {key!r} must be {text} (default {default!r}), got {value!r}")


def _explain(exc: Exception) -> str:
    msg = str(exc).strip()
    first = msg.splitlines()[0] if msg else type(exc).__name__
    if "Could not override" in msg or "Key '" in msg and "is not in struct" in msg:
        return f"unknown config key: {first.rstrip('.')}. Use an existing key, or prefix with '+' to add a new one"
    if "Could not find" in msg or "In 'gen2sm'" in msg and "not found" in msg:
        every = {g: available(g) for g in groups()}
        return f"unknown config option: {first.rstrip('.')}. Available: {every}"
    return f"invalid configuration: {first}"


def instantiate_node(cfg: DictConfig, key: str, expected: type, **kwargs: Any) -> Any:
    """Instantiate ``cfg[key]`` from its ``_target_`` and check it implements ``expected``.

    Raises:
        ValueError: the node is missing, has no ``_target_``, a mandatory value (``???``) is unset,
            the target cannot be imported or constructed, or the object has the wrong type.
    """
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate
    from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

    if key not in cfg or cfg[key] is None:
        raise ValueError(f"the configuration has no '{key}' section")
    node = cfg[key]
    if not isinstance(node, DictConfig) or "_target_" not in node:
        raise ValueError(f"config '{key}' must name a class with _target_")
    try:
        container = OmegaConf.to_container(node, resolve=True, throw_on_missing=True)
    except MissingMandatoryValue as exc:
        missing = exc.full_key or str(exc)
        raise ValueError(f"config value {missing!r} must be set (e.g. {missing}=VALUE)") from exc
    except OmegaConfBaseException as exc:
        raise ValueError(f"config '{key}' cannot be resolved: {exc}") from exc
    try:
        obj = instantiate(container, _convert_="all", **kwargs)
    except InstantiationException as exc:
        cause = exc.__cause__ or exc
        if isinstance(cause, ValueError):
            raise ValueError(f"config '{key}': {cause}") from exc
        raise ValueError(f"cannot build '{key}' from {container.get('_target_')!r}: {cause}") from exc
    if not isinstance(obj, expected):
        raise ValueError(
            f"config '{key}' built a {type(obj).__module__}.{type(obj).__qualname__}, which does not implement "
            f"{expected.__module__}.{expected.__qualname__}"
        )
    return obj
