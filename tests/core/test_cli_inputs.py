"""Odd inputs to the gen2sm command: each refused with rc 2 and one line (before any model is built where
it can be checked up front), or accepted with the stated note; never a traceback. One table holds
every case; each row names its input, the expected exit status and a phrase of the message."""

import json
import re
import warnings

import numpy as np
import pytest
from PIL import Image

from gen2sm.cli import main

pytest.importorskip("pyrender")

#: the oracle on a procedural object at a small size: an estimate in seconds
FAST = ["--config", "light", "backbone=oracle", "backbone.mesh=procedural:2", "backbone.lighting=flat", "n_views=4",
        "backbone.render_size=96", "--quiet"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The images, files and folders the table's rows name (``{d}`` in a row)."""
    from gen2sm.data.folder import render_folder_dataset
    from gen2sm.data.synthetic import Renderer, save_render

    d = tmp_path_factory.mktemp("inputs")
    with Renderer("procedural:2", size=96, lighting="flat") as r:
        save_render(r.render(30.0, 0.0), d / "ref.png")
        query = r.render(40.0, 90.0)
        save_render(query, d / "query.png")
    from PIL.PngImagePlugin import PngInfo

    with Image.open(d / "query.png") as img:
        grey = np.asarray(img.convert("L"))
        info = PngInfo()  # the render's metadata (its true viewpoint, which the oracle reads), kept in both
        for key, value in img.text.items():
            info.add_text(key, value)
    Image.fromarray(grey).save(d / "grey8.png", pnginfo=info)
    Image.fromarray(grey.astype(np.uint16) * 257).save(d / "grey16.png", pnginfo=info)  # mode I;16, full 16-bit range
    assert Image.open(d / "grey16.png").mode == "I;16"
    for n in (1, 2):
        Image.new("RGB", (n, n), "white").save(d / f"tiny{n}.png")
    Image.new("1", (20000, 20000), 1).save(d / "bomb.png")  # 400 M pixels in a small file
    (d / "a_file").write_text("not a folder")
    results = [{"kind": "header", "version": 1}, {"object": "a", "rotation_error": 3.0, "reference_index": 0, "query_index": 1},
               {"object": "a", "rotation_error": 40.0, "reference_index": 0, "query_index": 2}]
    text = "".join(json.dumps(r) + "\n" for r in results)
    (d / "cut.jsonl").write_text(text + '{"object": "a", "rotation_err')  # a run killed mid-line
    render_folder_dataset(["procedural:200011"], 3, d / "folder_data", size=64)
    return d


def _gpu_visible() -> bool:
    import torch

    return torch.cuda.is_available()


#: (id, argv with {d} for the files' folder, expected rc, a phrase of the message, stream of the phrase, the model may be built)
CASES = [
    ("1x1 image", ["estimate", "{d}/tiny1.png", "{d}/query.png", "--ref-elevation", "30", *FAST], 2,
     r"tiny1\.png' is 1x1 pixels: too small \(at least 8x8", "err", False),
    ("2x2 image", ["estimate", "{d}/ref.png", "{d}/tiny2.png", "--ref-elevation", "30", *FAST], 2,
     r"tiny2\.png' is 2x2 pixels: too small", "err", False),
    ("2x2 image, automatic mask", ["estimate", "{d}/ref.png", "{d}/tiny2.png", "--ref-elevation", "30", "--query-mask", "auto",
                                   *FAST], 2, r"2x2 pixels: too small", "err", False),
    ("decompression bomb", ["estimate", "{d}/bomb.png", "{d}/query.png", "--ref-elevation", "30", *FAST], 2,
     r"20000x20000 = 400,000,000 pixels, more than the limit of 89,478,485.*GEN2SM_MAX_IMAGE_PIXELS", "err", False),
    ("--save-masks a file", ["estimate", "{d}/ref.png", "{d}/query.png", "--ref-elevation", "30", "--save-masks", "{d}/a_file",
                             *FAST], 2, r"--save-masks '.*a_file' is a file; name a folder", "err", False),
    ("--save-masks under a file", ["prepare", "{d}/ref.png", "{d}/state", "--ref-elevation", "30", "--save-masks",
                                   "{d}/a_file/masks", *FAST], 2, r"is under '.*a_file', which is a file", "err", False),
    ("prepare OUT_DIR a file", ["prepare", "{d}/ref.png", "{d}/a_file", "--ref-elevation", "30", *FAST], 2,
     r"OUT_DIR '.*a_file' is a file", "err", False),
    ("demo --out a file", ["demo", "--out", "{d}/a_file", "--quiet"], 2, r"--out '.*a_file' is a file", "err", False),
    ("report --out a file", ["report", "{d}/cut.jsonl", "--out", "{d}/a_file"], 2, r"--out '.*a_file' is a file", "err", False),
    ("eval --out a folder", ["eval", "{d}/folder_data", "--out", "{d}", *FAST], 2, r"--out '.*' is a folder; name a file", "err",
     False),
    ("--devices 2 --accelerator gpu, no GPU", ["estimate", "{d}/ref.png", "{d}/query.png", "--ref-elevation", "30", "--devices",
                                               "2", "--accelerator", "gpu", *FAST], 2,
     r"--accelerator gpu: torch sees no CUDA GPU.*use --accelerator cpu", "err", False),
    ("eval --accelerator gpu, no GPU", ["eval", "{d}/folder_data", "--out", "{d}/gpu.jsonl", "--accelerator", "gpu", *FAST], 2,
     r"torch sees no CUDA GPU", "err", False),
    ("--devices not a number", ["eval", "{d}/folder_data", "--out", "{d}/n.jsonl", "--devices", "two", *FAST], 2,
     r"--devices must be a positive integer or 'auto', got 'two'", "err", False),
    ("seed=abc", ["estimate", "{d}/ref.png", "{d}/query.png", "--ref-elevation", "30", *FAST, "seed=abc"], 2,
     r"config key 'seed' must be an integer \(default 0\), got 'abc'", "err", False),
    ("progress=maybe", ["estimate", "{d}/ref.png", "{d}/query.png", "--ref-elevation", "30", *FAST, "progress=maybe"], 2,
     r"config key 'progress' must be true or false", "err", False),
    ("a folder as prepare's REF", ["prepare", "{d}/folder_data", "{d}/state2", "--ref-elevation", "30", *FAST], 2,
     r"is a folder; 'prepare' takes a reference image", "err", False),
    ("16-bit greyscale PNG", ["estimate", "{d}/ref.png", "{d}/grey16.png", "--ref-elevation", "30", "--json", *FAST], 0,
     r'"azimuth"', "out", True),
    ("report on a cut file", ["report", "{d}/cut.jsonl", "--out", "{d}/report"], 0,
     r"^gen2sm: warning: .*cut\.jsonl:4: skipped an unfinished last line \(a run cut mid-write\); rerun the same gen2sm eval",
     "err", True),
    ("prepare without an elevation", ["prepare", "{d}/ref.png", "{d}/state3", "--json", *[a for a in FAST if a != "--quiet"],
                                      "elevation.repeats=1", "progress=false"], 0,
     r"no reference elevation given: estimated by One-2-3-45 \(elevation=one2345", "err", True),
    ("eval --protocol paper on a folder dataset", ["eval", "{d}/folder_data", "--out", "{d}/paper.jsonl", "--protocol", "paper",
                                                   *[a for a in FAST if a != "--quiet"], "score=one_side", "search=grid",
                                                   "backbone.mesh=procedural:200011", "elevation.repeats=1", "progress=false"],
     0, r"--protocol paper: dataset kind 'other' \(detected: a folder layout\), so One-2-3-45 runs 8 repeats", "err", True),
]


@pytest.mark.parametrize("argv, rc, phrase, stream, builds", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_every_odd_input_exits_cleanly_with_one_line(files, capsys, monkeypatch, argv, rc, phrase, stream, builds):
    if "gpu" in argv and _gpu_visible():
        pytest.skip("a GPU is visible: the refusal is for machines without one")
    import gen2sm.config

    built = []  # every config node built (a backbone, a score, ...): a model is built only through these
    instantiate = gen2sm.config.instantiate_node

    def recording(cfg, key, *args, **kwargs):
        built.append(key)
        return instantiate(cfg, key, *args, **kwargs)

    monkeypatch.setattr(gen2sm.config, "instantiate_node", recording)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the oracle's small views may match too little for One-2-3-45
        assert main([a.format(d=files) for a in argv]) == rc
    captured = capsys.readouterr()
    text = captured.out if stream == "out" else captured.err
    assert re.search(phrase, text, flags=re.MULTILINE), text
    assert "Traceback" not in captured.err
    if rc == 2:
        lines = [line for line in captured.err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("gen2sm: error: "), captured.err
        assert not built, "the input could be checked before any model was built"
    elif not builds:
        assert not built


def test_a_16_bit_png_gives_the_mask_of_its_8_bit_version(files):
    from gen2sm.images import load_view

    eight, sixteen = load_view(files / "grey8.png"), load_view(files / "grey16.png")
    assert eight.original["mask_method"] == sixteen.original["mask_method"] == "white background"
    assert eight.original["mask"].any() and np.array_equal(eight.original["mask"], sixteen.original["mask"])
    assert np.abs(eight.original["image"].astype(int) - sixteen.original["image"].astype(int)).max() <= 1


def test_a_raised_pixel_limit_is_honoured_and_a_bad_one_refused(files, monkeypatch):
    from gen2sm.images import load_view

    monkeypatch.setenv("GEN2SM_MAX_IMAGE_PIXELS", str(20000 * 20000))
    with pytest.raises(ValueError, match="mask is 1x1"):  # past the size check: it reached the mask
        load_view(files / "bomb.png", mask=np.zeros((1, 1), bool))
    monkeypatch.setenv("GEN2SM_MAX_IMAGE_PIXELS", "lots")
    with pytest.raises(ValueError, match="GEN2SM_MAX_IMAGE_PIXELS must be a positive integer"):
        load_view(files / "ref.png")


def test_every_option_of_every_command_has_help():
    from gen2sm.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = [f"{name} {'/'.join(a.option_strings) or a.dest}" for name, p in sub.choices.items() for a in p._actions
               if not a.help and a.dest != "help"]
    assert not missing, missing


def test_config_help_lists_the_presets_of_the_config_folder(capsys):
    from gen2sm.config import available

    with pytest.raises(SystemExit):
        main(["estimate", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert f"preset name ({', '.join(available('preset'))})" in out and "fast" in available("preset")
    assert "examples: gen2sm estimate ref.png query.png" in out
