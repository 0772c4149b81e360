"""Optional dependencies: import one, or say which extra of ``pyproject.toml`` installs it.

gen2sm's core (estimation, dataset readers, evaluation of real images) needs none of them; the
``render`` extra (``pip install "gen2sm[render]"``: pyrender, trimesh, PyOpenGL, pybullet) draws
synthetic objects. A module that needs one calls :func:`optional_import` where it is used, so that
importing gen2sm never fails for want of it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["EXTRAS", "MissingExtraError", "optional_import"]

#: the distribution of each optional top-level module, and the extra that installs it
EXTRAS: dict[str, tuple[str, str]] = {
    "trimesh": ("trimesh", "render"),
    "pyrender": ("pyrender-maintained", "render"),
    "OpenGL": ("PyOpenGL", "render"),
    "pybullet_data": ("pybullet", "render"),
}


class MissingExtraError(ImportError, ValueError):
    """An optional dependency is not installed; the message names the extra that installs it.

    It is an :class:`ImportError` (what a missing module is) and a :class:`ValueError`, so the
    ``gen2sm`` command reports it in one line like any other input it cannot act on.
    """


def optional_import(module: str, purpose: str, hint: str = "") -> ModuleType:
    """Import ``module`` (a key of :data:`EXTRAS`, or a submodule of one) for ``purpose``.

    Args:
        module: e.g. ``"trimesh"`` or ``"OpenGL.EGL"``.
        purpose: what needs it, for the message (e.g. ``"rendering synthetic objects"``).
        hint: more advice appended to the message (e.g. the OpenGL platform a renderer needs).

    Returns:
        The imported module.

    Raises:
        MissingExtraError: the module (or one it imports) is not installed; the message says
            ``pip install "gen2sm[<extra>]"``.
        ValueError: ``module`` is not one of :data:`EXTRAS` (a programming error).

    Example:
        >>> trimesh = optional_import("trimesh", "loading meshes")  # doctest: +SKIP
    """
    top = module.split(".", 1)[0]
    if top not in EXTRAS:
        raise ValueError(f"{top!r} is not an optional dependency of gen2sm; known: {sorted(EXTRAS)}")
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        dist, extra = EXTRAS[top]
        raise MissingExtraError(
            f"{purpose} needs {dist} (module {top!r}), which cannot be imported ({exc}); "
            f'install the {extra!r} extra: pip install "gen2sm[{extra}]"' + (f"; {hint}" if hint else ""),
            name=top,
        ) from exc
