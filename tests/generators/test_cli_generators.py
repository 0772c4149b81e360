"""`gen2sm prepare --json` with each generator: one JSON object on stdout, the views' viewpoints, export and read back."""

import json

import numpy as np
import pytest
from PIL import Image

from gen2sm.cli import main
from gen2sm.generators.layouts import fibonacci, sv3d_orbit, zero123plus_viewpoints

TINY = ["--quiet", "--config", "light", "backbone=tiny_random"]
STEPS = ["generator.generation.steps=2"]  # generator=backbone's sampler


@pytest.fixture(scope="module")
def ref_png(tmp_path_factory):
    d = tmp_path_factory.mktemp("gen")
    yy, xx = np.mgrid[:128, :128]
    img = np.full((128, 128, 3), 255, np.uint8)
    img[(yy - 60) ** 2 + (xx - 70) ** 2 < 30**2] = (40, 120, 200)
    img[50:70, 60:110] = (220, 180, 30)
    Image.fromarray(img).save(d / "ref.png")
    return d / "ref.png"


def _prepare(capsys, ref_png, out, *extra):
    capsys.readouterr()
    rc = main(["prepare", str(ref_png), str(out), "--ref-elevation", "30", "--json", *extra])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    return json.loads(captured.out)  # the whole of stdout is one JSON object


def test_prepare_json_lists_the_views_and_an_export_reads_back(ref_png, tmp_path, capsys):
    out = _prepare(capsys, ref_png, tmp_path / "state", *TINY, *STEPS, "n_views=3", "--export-views", str(tmp_path / "views"))
    el, az = fibonacci(3)
    assert [v["elevation"] for v in out["views"]] == el.tolist() and [v["azimuth"] for v in out["views"]] == az.tolist()
    assert out["elevation"] == 30.0 and out["generator"]["class"].endswith("BackboneGenerator")
    assert out["licenses"] == {"backbone": "n/a (random weights)", "generator": "n/a (random weights)"}
    assert (tmp_path / "views" / "views.json").is_file() and out["exported_views"] == str(tmp_path / "views")
    back = _prepare(capsys, ref_png, tmp_path / "state2", *TINY, "generator=files", f"generator.path={tmp_path / 'views'}")
    assert back["views"] == out["views"] and back["generator"]["class"].endswith("FilesGenerator")
    # a state made by one generator is refused by an estimator configured with another
    rc = main(["estimate", str(tmp_path / "state"), str(ref_png), *TINY, "generator=files", f"generator.path={tmp_path / 'views'}"])
    assert rc == 2 and "made by the generator" in capsys.readouterr().err


def test_a_bad_files_folder_is_one_line_on_stderr(ref_png, tmp_path, capsys):
    rc = main(["prepare", str(ref_png), str(tmp_path / "s"), "--ref-elevation", "30", *TINY, "generator=files",
               f"generator.path={tmp_path}"])
    err = capsys.readouterr().err
    assert rc == 2 and "has no views.json" in err and err.count("\n") == 1


@pytest.mark.parametrize("generator,n", [("zero123plus_tiny_random", 6), ("sv3d_tiny_random", 21)])
def test_the_tiny_random_generators_run_from_the_command_line(ref_png, tmp_path, capsys, generator, n):
    pytest.importorskip(f"gen2sm.generators.{generator.split('_')[0]}")
    out = _prepare(capsys, ref_png, tmp_path / "state", "--quiet", "--config", "light", "backbone=tiny_random",
                   f"generator={generator}", "generator.steps=3")
    assert len(out["views"]) == n
    el, az = zero123plus_viewpoints("v1.2") if n == 6 else sv3d_orbit(30.0)
    # noise images are framed as they are (the whole frame): the viewpoints stay those of the layout
    assert np.allclose([v["elevation"] for v in out["views"]], el.tolist(), atol=1.0)
    d_az = (np.array([v["azimuth"] for v in out["views"]]) - az.numpy() + 180.0) % 360.0 - 180.0
    assert np.abs(d_az).max() < 1.0
    assert out["licenses"]["generator"] == "n/a (random weights)"  # the real weights' licences: test_licences_of_the_real_weights
