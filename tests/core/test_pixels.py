"""Tests of gen2sm.pixels: the pixel rules' known answers, and that the package uses them instead of copies.

The known answers are the rules as the loader, the maskers, the matchers and the generators apply
them; the last tests scan every module under ``gen2sm/`` (its syntax tree, so docstrings and
comments do not count) for a literal copy of a shared value where the constant should be imported.
"""

from __future__ import annotations

import ast
import inspect
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from gen2sm import pixels
from gen2sm.pixels import (
    ALPHA_THRESHOLD,
    FLOAT_MASK_THRESHOLD,
    GENERATED_BACKGROUND_TOLERANCE,
    ONE2345_WHITE_THRESHOLD,
    SPLAT_FOREGROUND_DARKNESS,
    UINT16_TO_UINT8,
    WHITE_THRESHOLD,
    ZERO123_FOCAL,
    ZERO123_FOV,
    is_white,
    levels_to_uint8,
    mask_to_uint8,
    to_float,
    to_uint8,
)

PACKAGE = Path(pixels.__file__).resolve().parent


# -- the constants ------------------------------------------------------------------------------------


def test_constant_values():
    assert (WHITE_THRESHOLD, ONE2345_WHITE_THRESHOLD, ALPHA_THRESHOLD) == (250, 245, 125)
    assert FLOAT_MASK_THRESHOLD == 0.5 and GENERATED_BACKGROUND_TOLERANCE == 12.0 and SPLAT_FOREGROUND_DARKNESS == 0.03
    assert ZERO123_FOCAL == 1.09375 == 35.0 / 32.0  # f = 280 px at 256 px: a 35 mm lens on a 32 mm sensor
    assert UINT16_TO_UINT8 == 255.0 / 65535.0


def test_zero123_fov_is_its_focal_rounded():
    exact = math.degrees(2.0 * math.atan(0.5 / ZERO123_FOCAL))
    assert exact == pytest.approx(49.134, abs=1e-3)
    assert ZERO123_FOV == round(exact, 1) == 49.1


def test_white_rule_at_250_and_251():
    img = np.array([[[251, 251, 251], [250, 255, 255], [255, 255, 255], [0, 0, 0]]], np.uint8)
    assert is_white(img).tolist() == [[True, False, True, False]]
    assert is_white(img, ONE2345_WHITE_THRESHOLD).tolist() == [[True, True, True, False]]


def test_load_view_white_rule():
    """On a white background, a square at 250 is the object and one at 251 is not."""
    from gen2sm.images import load_view

    a = np.full((48, 48, 3), 255, np.uint8)
    a[5:15, 5:15] = 251
    a[25:35, 25:35] = 250
    v = load_view(a)
    assert v.original["mask_method"] == "white background"
    m = v.original["mask"]
    assert m.sum() == 100 and m[25:35, 25:35].all() and not m[5:15, 5:15].any()


def test_matching_foreground_rule_is_245():
    from gen2sm.matching.base import foreground

    img = np.array([[[245, 255, 255], [246, 246, 246], [250, 250, 250]]], np.uint8)
    assert foreground(img).tolist() == [[True, False, False]]
    assert foreground(img, WHITE_THRESHOLD).tolist() == [[True, True, True]]


def test_alpha_and_mask_thresholds():
    from gen2sm.images import _read_mask

    u8 = np.array([[0, 125, 126, 255]], np.uint8)
    assert _read_mask(u8, (1, 4)).tolist() == [[False, False, True, True]]
    f = np.array([[0.0, 0.5, np.nextafter(0.5, 1.0), 1.0]])
    assert _read_mask(f, (1, 4)).tolist() == [[False, False, True, True]]
    # the two rules disagree on 126 and 127: an 8-bit alpha read as level / 255 keeps 128..255
    levels = np.arange(256, dtype=np.uint8)
    by_alpha = levels > ALPHA_THRESHOLD
    by_float = to_float(levels) > FLOAT_MASK_THRESHOLD
    assert np.nonzero(by_alpha != by_float)[0].tolist() == [126, 127]


def test_load_view_alpha_rule():
    from gen2sm.images import load_view

    rgba = np.zeros((32, 32, 4), np.uint8)
    rgba[..., :3] = 90
    rgba[4:14, 4:14, 3] = 125
    rgba[18:28, 18:28, 3] = 126
    m = load_view(rgba).original["mask"]
    assert m.sum() == 100 and m[18:28, 18:28].all()


def test_matte_tolerance():
    from gen2sm.generators.base import matte

    img = np.array([[[127 + 12, 127, 127], [127 - 13, 127, 127], [255 - 12, 255, 255]]], np.uint8)
    assert matte(img, 127).tolist() == [[False, True, True]]
    assert matte(img[:, 2:], 255).tolist() == [[False]]


def test_splat_foreground_darkness():
    from gen2sm.backbones.pathways import foreground_mask

    # in 2 x - 1: a darkness of 0.02 is not the object, one of 0.04 is
    x = torch.tensor([1.0 - 2 * 0.02, 1.0 - 2 * 0.04, 1.0]).reshape(1, 1, 1, 3).expand(1, 3, 1, 3)
    assert foreground_mask(x).reshape(-1).tolist() == [False, True, False]


# -- the conversions ----------------------------------------------------------------------------------


def test_to_uint8_known_answers():
    x = np.array([-1.0, 0.0, 0.5 / 255, 1.5 / 255, 2.5 / 255, 0.6 / 255, 128.49 / 255, 254.5 / 255, 1.0, 2.0])
    out = to_uint8(x)
    assert out.dtype == np.uint8
    # half to even: 0.5 -> 0, 1.5 -> 2, 2.5 -> 2, 254.5 -> 254; clipped below 0 and above 1
    assert out.tolist() == [0, 0, 0, 2, 2, 1, 128, 254, 255, 255]
    assert to_uint8(x, rounding="down").tolist() == [0, 0, 0, 1, 2, 0, 128, 254, 255, 255]
    with pytest.raises(ValueError, match="rounding"):
        to_uint8(x, rounding="up")


def test_to_uint8_computes_in_the_input_dtype():
    x32 = np.array([989888641], np.uint32).view(np.float32)  # just under 0.5 / 255 as float32
    assert to_uint8(x32).tolist() == [0]  # float32: x * 255 rounds to exactly 0.5, then to even
    assert to_uint8(x32.astype(np.float64)).tolist() == [1]  # float64: just over 0.5


def test_to_uint8_tensor_matches_numpy():
    x = torch.rand(3, 40, 50, generator=torch.Generator().manual_seed(0)) * 1.2 - 0.1
    t = to_uint8(x)
    assert isinstance(t, torch.Tensor) and t.dtype == torch.uint8
    assert np.array_equal(t.numpy(), to_uint8(x.numpy()))
    assert np.array_equal(to_uint8(x, rounding="down").numpy(), to_uint8(x.numpy(), rounding="down"))
    assert torch.equal(t, (x.clamp(0, 1) * 255).round().to(torch.uint8))


def test_to_float_known_answers():
    levels = np.arange(256, dtype=np.uint8)
    f = to_float(levels)
    assert f.dtype == np.float32 and f[0] == 0.0 and f[255] == 1.0 and f[51] == np.float32(0.2)
    assert np.array_equal(f, levels.astype(np.float32) / np.float32(255.0))
    assert to_float(levels, np.float64).dtype == np.float64 and to_float(levels, np.float64)[51] == 0.2
    t = to_float(torch.from_numpy(levels))
    assert t.dtype == torch.float32 and np.array_equal(t.numpy(), f)
    assert to_float(torch.from_numpy(levels), torch.float64).dtype == torch.float64
    assert np.array_equal(to_uint8(f), levels)  # a round trip is exact


def test_to_float_reciprocal():
    levels = np.arange(256, dtype=np.uint8)
    r, d = to_float(levels, reciprocal=True), to_float(levels)
    assert r.dtype == np.float32 and r[0] == 0.0 and r[255] == 1.0
    differ = np.nonzero(r != d)[0]
    assert 3 in differ.tolist() and 0 < len(differ) < 256  # one unit in the last place for some levels
    assert np.abs(r.astype(np.float64) - d).max() <= np.spacing(np.float32(1.0))
    with pytest.raises(ValueError):
        to_float(torch.from_numpy(levels), reciprocal=True)
    with pytest.raises(ValueError):
        to_float(levels, np.float64, reciprocal=True)


def test_levels_to_uint8():
    assert levels_to_uint8(np.array([-3.0, 0.4, 12.5, 13.5, 254.6, 300.0])).tolist() == [0, 0, 12, 14, 255, 255]
    assert levels_to_uint8(np.array([0, 128, 129, 32896, 65535], np.float64), UINT16_TO_UINT8).tolist() == [0, 0, 1, 128, 255]
    x = np.random.default_rng(0).random(1000)
    assert np.array_equal(levels_to_uint8(x, 255.0), to_uint8(x))


def test_mask_to_uint8():
    out = mask_to_uint8(np.array([[True, False], [False, True]]))
    assert out.dtype == np.uint8 and out.tolist() == [[255, 0], [0, 255]]


# -- the package uses the constants -------------------------------------------------------------------


def test_defaults_are_the_constants():
    from gen2sm.backbones import pathways
    from gen2sm.backbones.oracle import OracleBackbone
    from gen2sm.data import synthetic
    from gen2sm.elevation import one2345
    from gen2sm.generators.base import frame_views, matte
    from gen2sm.generators.files import FilesGenerator
    from gen2sm.images import load_view
    from gen2sm.masks import plain_background
    from gen2sm.matching.base import Matcher, foreground

    def default(f, name):
        return inspect.signature(f).parameters[name].default

    assert default(load_view, "white_threshold") == WHITE_THRESHOLD
    assert default(plain_background, "white_threshold") == WHITE_THRESHOLD
    assert default(foreground, "threshold") == default(Matcher.match_foreground, "threshold") == ONE2345_WHITE_THRESHOLD
    assert default(matte, "tolerance") == default(frame_views, "tolerance") == GENERATED_BACKGROUND_TOLERANCE
    assert default(FilesGenerator, "tolerance") == GENERATED_BACKGROUND_TOLERANCE
    assert default(synthetic.Renderer, "fov") == default(OracleBackbone, "fov") == ZERO123_FOV
    assert synthetic.MAX_OBJECT_VALUE == WHITE_THRESHOLD
    assert pathways.FOREGROUND_THRESHOLD == SPLAT_FOREGROUND_DARKNESS
    assert one2345.ZERO123_FOCAL is ZERO123_FOCAL


#: integer literals of the shared 8-bit rules (a comparison, a default or a constant's value)
RULE_LITERALS = {WHITE_THRESHOLD, ONE2345_WHITE_THRESHOLD, ALPHA_THRESHOLD}
#: argument names whose literal default would copy a shared value
DEFAULTS = {"tolerance": GENERATED_BACKGROUND_TOLERANCE, "fov": ZERO123_FOV}
#: modules that still convert between float and 8 bits inline (``* 255`` / ``/ 255``), to move to
#: :mod:`gen2sm.pixels` as well
INLINE_CONVERSIONS = {"gen2sm/generators/sv3d.py", "gen2sm/generators/zero123plus.py"}


def _number(node: ast.AST) -> float | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return node.value
    return None


def _offences(tree: ast.AST) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for operand in (node.left, *node.comparators):
                if _number(operand) in RULE_LITERALS:
                    found.append((node.lineno, f"compares with {_number(operand)}"))
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            args = node.args
            positional = [*args.posonlyargs, *args.args]
            pairs = list(zip(positional[len(positional) - len(args.defaults):], args.defaults))
            pairs += [(a, d) for a, d in zip(args.kwonlyargs, args.kw_defaults) if d is not None]
            for arg, d in pairs:
                value = _number(d)
                if value in RULE_LITERALS or (arg.arg in DEFAULTS and value == DEFAULTS[arg.arg]):
                    found.append((d.lineno, f"default {arg.arg}={value}"))
        elif isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None and _number(node.value) in RULE_LITERALS:
            found.append((node.lineno, f"assigns {_number(node.value)}"))
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div) and (_number(node.left), _number(node.right)) == (280, 256):
            found.append((node.lineno, "Zero123's focal 280 / 256"))
    return found


def _conversions(tree: ast.AST) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and (
            (isinstance(node.op, ast.Mult) and 255 in (_number(node.left), _number(node.right)))
            or (isinstance(node.op, ast.Div) and _number(node.right) == 255)
        ):
            found.append((node.lineno, "an inline float <-> 8-bit conversion (x * 255, x / 255)"))
    return found


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "pixels.py" and path.parent == PACKAGE:
            continue
        yield path.relative_to(PACKAGE.parent).as_posix(), ast.parse(path.read_text(encoding="utf-8"))


def test_no_module_copies_the_shared_literals():
    found = [f"{name}:{line}: {what}" for name, tree in _modules() for line, what in _offences(tree)]
    assert not found, "import these from gen2sm.pixels instead:\n" + "\n".join(found)


def test_no_module_converts_inline():
    found = [f"{name}:{line}: {what}" for name, tree in _modules() if name not in INLINE_CONVERSIONS
             for line, what in _conversions(tree)]
    assert not found, "use gen2sm.pixels.to_uint8 / to_float / levels_to_uint8 instead:\n" + "\n".join(found)


def test_the_scan_sees_copies():
    tree = ast.parse("def f(x, threshold=250, tolerance=12.0):\n    return (x > 125) * 255 / 255 + 280 / 256\n")
    assert len(_offences(tree)) == 4 and len(_conversions(tree)) == 2
