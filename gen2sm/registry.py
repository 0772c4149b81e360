r"""The plugin registries: a plugin kind's options are the YAML files of its config group.

Every plugin kind has a config group under ``gen2sm/configs/<group>/``, one file per option, each
naming its class with ``_target_`` and holding that class's settings (its constructor's defaults
for the option named after the class). The groups the primary config chooses (``backbone``,
``masker``, ...) are built by :func:`gen2sm.config.instantiate_node`; a group whose option is named
inside another plugin's settings (``matcher``: ``initializer.matcher=sift``,
``elevation.matcher=loftr``) is built by name with :func:`build`, from the same files. Nothing here
imports the rest of gen2sm, so every package may use it.

Example:
    >>> "grabcut" in options("masker"), build("matcher", "sift", object, ratio=0.8).ratio
    (True, 0.8)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["CONFIG_DIR", "options", "option_settings", "build"]

#: the folder of the shipped config groups (inside the package, so that every install carries them)
CONFIG_DIR = Path(__file__).resolve().parent / "configs"


def options(group: str) -> list[str]:
    """The names of a config group's shipped options, sorted (``[]`` for an unknown group)."""
    folder = CONFIG_DIR / group
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def option_settings(group: str, name: str) -> dict[str, Any]:
    """The settings of ``group/name.yaml`` as a plain dict (``_target_`` included, interpolations unresolved).

    Raises:
        ValueError: an unknown group or option (the message lists the group's options).
    """
    from omegaconf import OmegaConf

    known = options(group)
    if name not in known:
        raise ValueError(f"unknown {group} {name!r}; known: {', '.join(known) or 'none'}")
    node = OmegaConf.to_container(OmegaConf.load(CONFIG_DIR / group / f"{name}.yaml"), resolve=False)
    return {str(k): v for k, v in node.items() if k != "defaults"}


def build(group: str, name: str, expected: type, **kwargs: Any) -> Any:
    """The object ``group/name.yaml`` describes, its settings overridden by ``kwargs``.

    The file's ``_target_`` is called with its settings updated by ``kwargs`` (objects among
    ``kwargs`` are passed as they are); a mandatory setting (``???``) that ``kwargs`` does not
    give is left to the constructor's default (and its own message when one is needed).

    Raises:
        ValueError: an unknown option, or an object that does not implement ``expected``.
    """
    from hydra.utils import get_object

    settings = option_settings(group, name)
    target = settings.pop("_target_")
    settings = {k: v for k, v in settings.items() if v != "???"}
    obj = get_object(target)(**{**settings, **kwargs})
    if not isinstance(obj, expected):
        raise ValueError(f"{group}={name} built a {type(obj).__module__}.{type(obj).__qualname__}, which does not implement "
                         f"{expected.__module__}.{expected.__qualname__}")
    return obj
