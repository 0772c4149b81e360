"""A small vocabulary of input checks shared by the whole package.

Every check raises :class:`ValueError` (never ``AssertionError``) with a message that names the
argument, what was wrong and, where it helps, what to do instead. Public functions call these at
their boundary; internal code trusts its inputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

__all__ = [
    "as_float_tensor",
    "check_finite",
    "check_elevation",
    "check_shape",
    "check_positive_int",
]


def as_float_tensor(x: Any, name: str, dtype: torch.dtype | None = None) -> torch.Tensor:
    """Return ``x`` as a floating tensor, keeping its dtype if it already is one.

    Python scalars, lists and numpy arrays become ``float64`` unless ``dtype`` is given; tensors keep
    their dtype, device and autograd graph (a cast happens only when ``dtype`` asks for it).
    """
    if isinstance(x, torch.Tensor):
        t = x
        if not t.is_floating_point():
            t = t.to(dtype or torch.float64)
    else:
        try:
            t = torch.as_tensor(np.asarray(x, dtype=np.float64))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} must be a number or an array of numbers, got {type(x).__name__}") from exc
    if dtype is not None and t.dtype != dtype:
        t = t.to(dtype)
    return t


def check_finite(x: torch.Tensor | np.ndarray | float, name: str) -> None:
    """Raise if ``x`` holds NaN or infinite values."""
    if isinstance(x, torch.Tensor):
        ok = bool(torch.isfinite(x).all())
    else:
        arr = np.asarray(x)
        ok = bool(np.isfinite(arr).all()) if arr.dtype.kind in "fc" else True
    if not ok:
        raise ValueError(f"{name} contains NaN or infinite values; pass finite numbers")


def check_elevation(x: Any, name: str = "elevation") -> None:
    """Raise unless every value of ``x`` is a finite elevation in degrees within [-90, 90]."""
    t = as_float_tensor(x, name)
    check_finite(t, name)
    if t.numel() and (float(t.min()) < -90.0 or float(t.max()) > 90.0):
        bad = float(t.min()) if float(t.min()) < -90.0 else float(t.max())
        raise ValueError(
            f"{name} must be within [-90, 90] degrees (elevation above the object's horizontal plane), "
            f"got {bad:g}; angles are in degrees, not radians"
        )


def check_shape(x: torch.Tensor | np.ndarray, shape: Sequence[int | None], name: str) -> None:
    """Raise unless ``x`` has the trailing ``shape`` (``None`` matches any size; leading dims are free)."""
    got = tuple(x.shape)
    n = len(shape)
    if len(got) < n or any(s is not None and g != s for g, s in zip(got[len(got) - n :], shape)):
        want = "(..., " + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {got}")


def check_nonnegative_int(x: Any, name: str) -> int:
    """Return ``x``, raising unless it is a Python ``int`` ``>= 0`` (never ``bool``)."""
    if isinstance(x, bool) or not isinstance(x, int) or x < 0:
        raise ValueError(f"{name} must be an integer >= 0, got {x!r}")
    return int(x)


def check_positive_int(x: Any, name: str, integral_floats: bool = True) -> int:
    """Return ``x`` as an int, raising unless it is a positive integer.

    Python and numpy integers are accepted (never ``bool``); so are integral floats such as ``2.0``
    unless ``integral_floats=False`` (for settings that must be exact counts everywhere, e.g. ``M``).
    """
    is_int = isinstance(x, (int, np.integer)) and not isinstance(x, bool)
    is_integral_float = integral_floats and isinstance(x, float) and math.isfinite(x) and x.is_integer()
    if not (is_int or is_integral_float) or int(x) < 1:
        raise ValueError(f"{name} must be a positive integer, got {x!r}")
    return int(x)
