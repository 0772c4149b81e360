"""Without the ``render`` extra: every module imports, dataset commands work, and what renders names the extra.

The subprocesses hide trimesh, pyrender and pybullet_data (``sys.modules[name] = None``: importing one
raises ImportError, ``importlib.util.find_spec`` reports it missing), as on an install without
``gen2sm[render]``.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import gen2sm
from gen2sm import geometry

HIDE = "import sys\nfor _name in ('trimesh', 'pyrender', 'pybullet_data'):\n    sys.modules[_name] = None\n"
CLI = HIDE + "from gen2sm.cli import main\nsys.exit(main(sys.argv[1:]))\n"
EXTRA = 'pip install "gen2sm[render]"'

#: a cheap real estimator: a random tiny Zero123, one-side score, the official grid
TINY = ["--config", "light", "--quiet", "backbone=tiny_random", "n_views=2", "score=one_side", "search=grid"]


def _python(code: str, *args, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(Path(gen2sm.__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=timeout)


def _failures(setup: str, calls: str) -> list[list]:
    """Without the extra, run each ``(label, callable)`` of the list expression ``calls``.

    Returns ``[label, type, is an ImportError, is a ValueError, message]`` of each call that raised.
    """
    code = HIDE + setup + (
        "import json\n"
        "failed = []\n"
        f"for label, call in {calls}:\n"
        "    try:\n"
        "        call()\n"
        "    except Exception as exc:\n"
        "        failed.append([label, type(exc).__name__, isinstance(exc, ImportError), isinstance(exc, ValueError), str(exc)])\n"
        "print(json.dumps(failed))\n"
    )
    done = _python(code)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.fixture
def photos(tmp_path):
    """A folder-format object of three plain PNGs (no gen2sm metadata) and their poses, z-up."""
    root = tmp_path / "data" / "blocks"
    (root / "images").mkdir(parents=True)
    frames = []
    for i, (el, az) in enumerate([(20.0, 0.0), (30.0, 60.0), (10.0, 150.0)]):
        img = np.full((64, 64, 3), 255, np.uint8)
        img[20 + i:44, 16:40 + 2 * i] = (200, 40 + 60 * i, 30)
        img[28:36, 30:50] = (20, 90, 200)
        Image.fromarray(img).save(root / "images" / f"{i:03d}.png")
        frames.append({"image": f"images/{i:03d}.png", "pose": geometry.viewpoint_to_pose(el, az, 1.8).tolist()})
    spec = {"K": [[70.0, 0.0, 32.0], [0.0, 70.0, 32.0], [0.0, 0.0, 1.0]], "z_up": True, "frames": frames}
    (root / "poses.json").write_text(json.dumps(spec))
    return root.parent


def test_every_module_imports_without_the_render_extra():
    every_module = "[(m.name, lambda m=m: importlib.import_module(m.name)) for m in pkgutil.walk_packages(gen2sm.__path__, 'gen2sm.')]"
    assert _failures("import importlib, pkgutil, gen2sm\n", every_module) == []


def test_pairs_and_eval_of_a_folder_dataset_need_no_renderer(photos, tmp_path):
    pairs = _python(CLI, "pairs", photos, "--out", tmp_path / "pairs.jsonl")
    assert pairs.returncode == 0, pairs.stderr[-2000:]
    lines = [json.loads(line) for line in (tmp_path / "pairs.jsonl").read_text().splitlines()]
    assert len(lines) == 3 and {p["query_index"] for p in lines} == {0, 1, 2}  # E2VG's sampling keeps the self-pair
    truth = geometry.relative_rotation(20.0, 30.0, 60.0)  # reference (20°, 0°) -> query (30°, 60°)
    row = next(p for p in lines if p["query_index"] == 1)
    np.testing.assert_allclose(row["rotation"], truth.numpy(), atol=1e-9)

    out = tmp_path / "r.jsonl"
    ev = _python(CLI, "eval", photos, "--out", out, "--limit", 1, *TINY)
    assert ev.returncode == 0, ev.stderr[-2000:]
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert rows[0]["kind"] == "header" and len(rows) == 2
    assert rows[1]["kind"] == "pair" and 0.0 <= rows[1]["rotation_error"] <= 180.0
    assert rows[1]["elevation_error"] is not None  # the dataset's elevations reached the views


def test_what_needs_the_renderer_says_which_extra_to_install(photos):
    images = photos / "blocks" / "images"
    est = _python(CLI, "estimate", images / "000.png", images / "001.png", "--ref-elevation", 20, "--quiet",
                  "backbone=oracle", "backbone.mesh=procedural:1")
    assert est.returncode == 2 and "Traceback" not in est.stderr, est.stderr[-2000:]
    assert est.stderr.startswith("gen2sm: error:") and EXTRA in est.stderr and "trimesh" in est.stderr
    failed = _failures("from gen2sm.data.synthetic import Renderer, load_mesh\n",
                       "[('renderer', lambda: Renderer('procedural:1')), ('duck', lambda: load_mesh('duck'))]")
    # a MissingExtraError: an ImportError that the command line reports as bad input (a ValueError)
    assert [f[:4] for f in failed] == [["renderer", "MissingExtraError", True, True], ["duck", "MissingExtraError", True, True]]
    assert all(EXTRA in f[4] for f in failed) and "trimesh" in failed[0][4] and "pybullet" in failed[1][4]


def test_optional_import_names_the_extra(monkeypatch):
    from gen2sm._optional import MissingExtraError, optional_import

    monkeypatch.setitem(sys.modules, "pybullet_data", None)
    with pytest.raises(MissingExtraError, match=r'the duck needs pybullet .*pip install "gen2sm\[render\]"; or a mesh file'):
        optional_import("pybullet_data", "the duck", hint="or a mesh file")
    with pytest.raises(ValueError, match="not an optional dependency"):
        optional_import("json", "anything")
