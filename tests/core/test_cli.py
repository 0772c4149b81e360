"""The gen2sm command: estimate (image or prepared folder), prepare, --json, --help, errors."""

import json

import pytest

from gen2sm.cli import main

pytest.importorskip("pyrender")

FAST = ["--config", "light", "backbone=oracle", "backbone.mesh=procedural:2", "backbone.lighting=flat", "n_views=4",
        "--quiet"]


@pytest.fixture(scope="module")
def pngs(tmp_path_factory):
    from gen2sm.data.synthetic import Renderer, save_render

    d = tmp_path_factory.mktemp("cli")
    with Renderer("procedural:2", size=96, lighting="flat") as r:
        save_render(r.render(30.0, 0.0), d / "ref.png")
        save_render(r.render(40.0, 90.0), d / "query.png")
    (d / "notes.txt").write_text("not an image")
    return d


def test_help(capsys):
    assert main([]) == 0
    assert "estimate" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["estimate", "--help"])
    assert e.value.code == 0
    assert "KEY=VALUE" in capsys.readouterr().out


def test_version_is_the_installed_distributions(capsys):
    from importlib.metadata import version

    import gen2sm

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"gen2sm {version('gen2sm')}" == f"gen2sm {gen2sm.__version__}"


def test_estimate_json_and_prepare_then_estimate(pngs, capsys):
    rc = main(["estimate", str(pngs / "ref.png"), str(pngs / "query.png"), "--ref-elevation", "30", "--json",
               "backbone.render_size=96", *FAST])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"elevation", "azimuth", "rotation", "score", "rows"}
    assert len(out["rotation"]) == 3 and out["query"] == "query.png"
    assert abs(((out["azimuth"] - 90.0 + 180.0) % 360.0) - 180.0) < 20.0  # coarse: 4 views, 1 step
    rc = main(["prepare", str(pngs / "ref.png"), str(pngs / "state"), "--ref-elevation", "30", "backbone.render_size=96", *FAST])
    assert rc == 0 and (pngs / "state" / "state.json").is_file()
    assert "prepared ref.png" in capsys.readouterr().out
    rc = main(["estimate", str(pngs / "state"), str(pngs / "query.png"), "backbone.render_size=96", *FAST])
    assert rc == 0
    text = capsys.readouterr().out
    assert "query azimuth" in text and "rotation" in text


@pytest.mark.parametrize(
    "args, message",
    [
        (["estimate", "{d}/ref.png", "{d}/missing.png", "--ref-elevation", "30"], "does not exist"),
        (["estimate", "{d}/ref.png", "{d}/notes.txt", "--ref-elevation", "30"], "cannot read"),
        (["estimate", "{d}/ref.png", "{d}/query.png", "elevation=given"], "elevation of ref.png is unknown"),
        (["estimate", "{d}/ref.png", "{d}/query.png", "--ref-elevation", "120"], "within \\[-90, 90\\]"),
        (["estimate", "{d}/ref.png", "{d}/query.png", "--ref-elevation", "30", "score.nope=3"], "unknown config key"),
        (["estimate", "{d}/ref.png", "{d}/query.png", "--ref-elevation", "30", "--bogus"], "unexpected argument"),
    ],
)
def test_errors_exit_2_with_a_message(pngs, capsys, args, message):
    import re

    args = [a.format(d=pngs) for a in args]
    rc = main([*args, *FAST, "backbone.render_size=96"])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("gen2sm: error:") and re.search(message, err)


def test_estimate_without_an_elevation_estimates_it_and_says_what_it_assumed(pngs, capsys):
    args = ["estimate", str(pngs / "ref.png"), str(pngs / "query.png"), *[a for a in FAST if a != "--quiet"],
            "backbone.render_size=96", "elevation.repeats=1", "progress=false", "--json"]
    assert main(args) == 0
    err = capsys.readouterr()
    out = json.loads(err.out)
    assert "no reference elevation given: estimated by One-2-3-45" in err.err
    assert "ref.png: mask from white background, K the image's metadata" in err.err
    assert out["elevations"]["reference"]["method"] == "one2345" and -90.0 <= out["reference_elevation"] <= 90.0
