"""`gen2sm eval --protocol paper`: the official settings (written out here from the authors' code), the
protocol table, δ both ways, the published rows, and a protocol run on fake GSO and NAVI trees."""

import csv
import importlib.util
import json
import pickle
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from gen2sm import geometry
from gen2sm.cli import main
from gen2sm.config import compose
from gen2sm.data.pose_pairs import PosePair
from gen2sm.eval.protocol import PAPER_PROTOCOL_TABLE, get_protocol, protocol_table_markdown
from gen2sm.eval.runner import run_eval

#: cheap search settings for the oracle runs (the protocol's own settings are what is tested)
TINY = ["backbone=oracle", "score=one_side", "search=grid", "backbone.render_size=64", "backbone.resolution=16",
        "elevation.repeats=1"]


def _elevation_estimator(protocol):
    from hydra.utils import instantiate

    return instantiate(compose("paper", list(protocol.overrides)).elevation)


@pytest.mark.parametrize("kind, repeats", [("gso", 10), ("navi", 5), ("folder", 8)])
def test_paper_protocol_sets_the_official_elevation_settings(kind, repeats):
    """The values of the authors' code: E2VG/Gen2SM confs.elev_bsz.BSZ (GSO 10, NAVI 5, custom 8);
    polar arange(11, 90, 10) then arange(c1 - 10, c1 + 10) without 10; DDIM "75" (77 steps), cfg 3,
    eta 1, offsets ±10°, K = [[280, 0, 128], [0, 280, 128]] at 256 px, polar 45 when nothing matches."""
    p = get_protocol("paper", kind=kind)
    assert p.name == "paper" and not p.known_elevations and p.intrinsics == "reference" and p.departures
    est = _elevation_estimator(p)
    assert type(est).__name__ == "One2345Elevation"
    assert est.repeats == repeats
    assert est.coarse_candidates() == [79.0, 69.0, 59.0, 49.0, 39.0, 29.0, 19.0, 9.0]
    assert est.fine_candidates(69.0) == [79.0, 78.0, 77.0, 76.0, 75.0, 74.0, 73.0, 72.0, 71.0, 70.0,
                                         69.0, 68.0, 67.0, 66.0, 65.0, 64.0, 63.0, 62.0, 61.0, 60.0]
    assert 80.0 not in est.fine_candidates(79.0)
    assert est.steps == 75 and est.step_spacing == "ldm" and est.guidance == 3.0 and est.eta == 1.0
    assert est.offset == 10.0 and est.fallback == 45.0 and est.focal * 256 == 280.0
    assert est.drop == "repeats" and est.min_matches == 1 and est.translation == "hypothesis" and not est.use_image
    assert est.matcher.name == "sift" and est.reference_input == "generation"


def test_the_protocol_picks_repeats_by_the_detected_layout_and_takes_loftr_weights(tmp_path):
    gso = tmp_path / "gso" / "GSO_chicken"
    gso.mkdir(parents=True)
    assert get_protocol("paper", tmp_path / "gso").dataset_kind == "gso"
    navi = tmp_path / "navi" / "chicken_racer" / "multiview_12_pixel_5"
    navi.mkdir(parents=True)
    (navi / "annotations.json").write_text("[]")
    assert get_protocol("paper", tmp_path / "navi").dataset_kind == "navi"
    assert get_protocol("paper", tmp_path / "pairs.jsonl").dataset_kind == "other"
    weights = tmp_path / "indoor_ds_new.ckpt"
    weights.write_bytes(b"x")
    p = get_protocol("paper", kind="gso", loftr_weights=weights)
    assert "elevation.matcher=loftr" in p.overrides and f"elevation.matcher_weights={weights.resolve()}" in p.overrides
    assert not any(d.startswith("matcher:") for d in p.departures)
    with pytest.raises(ValueError, match="does not exist"):
        get_protocol("paper", kind="gso", loftr_weights=tmp_path / "none.ckpt")
    with pytest.raises(ValueError, match="unknown protocol 'e2vg'"):
        get_protocol("e2vg")
    from gen2sm.config import available
    from gen2sm.eval.protocol import PROTOCOLS

    assert PROTOCOLS == tuple(available("protocol")) == ("paper",)


#: the overrides ``--protocol paper`` composed its estimator from while its fixed settings were written as override
#: strings (the known answer: its config, gen2sm/configs/protocol/paper.yaml, must compose the same)
KNOWN_PAPER_OVERRIDES = [
    "elevation=one2345", "elevation.search=official", "elevation.steps=75", "elevation.step_spacing=ldm",
    "elevation.guidance=3.0", "elevation.eta=1.0", "elevation.repeats={repeats}", "elevation.offset=10.0",
    "elevation.drop=repeats", "elevation.min_matches=1", "elevation.translation=hypothesis", "elevation.use_image=false",
    "elevation.focal=1.09375", "elevation.fallback=45.0",
]
KNOWN_SIFT = ["elevation.matcher=sift"]
KNOWN_LOFTR = ["elevation.matcher=loftr", "elevation.matcher_weights={weights}", "elevation.matcher_options={{variant:indoor_new,size:480}}"]


@pytest.mark.parametrize("preset, kind, repeats, loftr", [("paper", "gso", 10, False), ("paper", "navi", 5, True),
                                                          ("paper", "other", 8, False), ("light", "gso", 10, True)])
def test_the_protocol_config_composes_what_the_override_strings_composed(tmp_path, preset, kind, repeats, loftr):
    from omegaconf import OmegaConf

    weights = tmp_path / "indoor_ds_new.ckpt"
    weights.write_bytes(b"x")
    p = get_protocol("paper", kind=kind, loftr_weights=weights if loftr else None)
    assert p.overrides[:2] == ("+protocol=paper", f"elevation.repeats={repeats}")  # the config, then the dataset's repeats
    known = [o.format(repeats=repeats, weights=weights.resolve()) for o in KNOWN_PAPER_OVERRIDES + (KNOWN_LOFTR if loftr else KNOWN_SIFT)]
    for user in ([], ["elevation.repeats=1", "elevation.fallback=30.0", "backbone=tiny_random"]):  # the user's win, as before
        now, before = compose(preset, [*p.overrides, *user]), compose(preset, [*known, *user])
        assert OmegaConf.to_container(now) == OmegaConf.to_container(before)
        assert OmegaConf.to_yaml(now.elevation) == OmegaConf.to_yaml(before.elevation)


def test_the_protocol_table_covers_every_setting_the_authors_evaluation_touches():
    settings = [row[0] for row in PAPER_PROTOCOL_TABLE]
    for needed in ("ground-truth elevations", "reference elevation", "query starting elevation", "elevation candidates",
                   "elevation fine window", "elevation views' sampler", "elevation repeats", "elevation matcher",
                   "few matches", "intrinsics of the query", "metric", "viewpoint change δ (Table 2)"):
        assert needed in settings
    assert all(len(row) == 6 and all(cell.strip() for cell in row) for row in PAPER_PROTOCOL_TABLE)
    md = protocol_table_markdown()
    assert md.count("\n") == len(PAPER_PROTOCOL_TABLE) + 2 and "| intrinsics of the query |" in md


def _docs_hook():
    """The documentation site's MkDocs hook (``docs/_hooks/gen2sm_docs.py``), loaded from its file."""
    path = Path(__file__).resolve().parents[2] / "docs" / "_hooks" / "gen2sm_docs.py"
    spec = importlib.util.spec_from_file_location("gen2sm_docs_hook", path)
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    return hook


def test_the_docs_protocol_table_is_generated_from_the_package():
    """docs/evaluation.md holds only a marker; the site's hook puts protocol_table_markdown() there at
    build time, and the settings table beside it is get_protocol's overrides: no copy kept by hand."""
    hook = _docs_hook()
    root = Path(__file__).resolve().parents[2]
    md = protocol_table_markdown()
    assert hook.render("protocol-table") == md
    page = (root / "docs" / "evaluation.md").read_text(encoding="utf-8")
    assert "<!-- gen2sm:protocol-table -->" in page and "<!-- gen2sm:protocol-settings -->" in page
    built = hook.expand(page)
    assert md in built and hook.MARKER.search(built) is None
    for text in [(root / "README.md").read_text(encoding="utf-8"),
                 *(p.read_text(encoding="utf-8") for p in (root / "docs").rglob("*.md"))]:
        assert "| elevation fine window |" not in text, "a hand-kept copy of the protocol table: use the marker"
    settings = hook.render("protocol-settings")
    import yaml

    paper = yaml.safe_load((root / "gen2sm" / "configs" / "protocol" / "paper.yaml").read_text())
    for key in paper["elevation"]:  # every setting of the protocol's config, and the group it chooses
        assert f"| `elevation.{key}` |" in settings
    assert "| `elevation` | `given` | `one2345` | `one2345` | `one2345` |" in settings
    assert "| `elevation.search` | `grid` | `official` | `official` | `official` |" in settings
    assert "| `elevation.repeats` | `4` | `10` | `5` | `8` |" in settings  # one2345.yaml's default, then GSO, NAVI, other


def test_delta_both_ways_on_hand_built_pairs():
    """Known answers where the two readings of δ differ: a roll in place, and two cameras 60° up and
    180° apart in azimuth (180° of rotation about the vertical, 60° between the optical axes)."""
    def pair(R):
        return PosePair("x", "r.png", "q.png", 0, 1, np.asarray(R, dtype=np.float64))

    roll = pair(geometry.rotation_z(90.0).numpy())
    assert roll.viewpoint_change == pytest.approx(90.0) and roll.camera_direction_change == pytest.approx(0.0, abs=1e-6)
    Rr, Rq = (geometry.viewpoint_to_rotation(60.0, az).numpy() for az in (0.0, 180.0))
    across = pair(Rq @ Rr.T)
    assert across.viewpoint_change == pytest.approx(180.0, abs=1e-4) and across.camera_direction_change == pytest.approx(60.0)
    Rr, Rq = (geometry.viewpoint_to_rotation(0.0, az).numpy() for az in (0.0, 120.0))
    level = pair(Rq @ Rr.T)  # at the horizon the two agree
    assert level.viewpoint_change == pytest.approx(120.0) and level.camera_direction_change == pytest.approx(120.0)
    rng = np.random.default_rng(0)  # a rotation moves no direction by more than its angle
    for _ in range(50):
        q = rng.normal(size=4)
        w, x, y, z = q / np.linalg.norm(q)
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        assert pair(R).camera_direction_change <= pair(R).viewpoint_change + 1e-6


def _results(path, rows, header=None):
    lines = [json.dumps({"kind": "header", "name": path.stem, **(header or {})})]
    lines += [json.dumps({"kind": "pair", "object": o, "reference_index": 0, "query_index": i, "rotation_error": e,
                          "viewpoint_change": d, **({} if c is None else {"viewpoint_change_camera": c})})
              for i, (o, e, d, c) in enumerate(rows)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_report_splits_by_either_delta_names_it_and_prints_the_published_rows(tmp_path, capsys):
    rows = [("a", 5.0, 170.0, 60.0), ("a", 50.0, 130.0, 125.0), ("b", 10.0, 20.0, 20.0)]
    res = _results(tmp_path / "run.jsonl", rows, {"settings": {"kind": "gso", "protocol": "paper"}})
    assert main(["report", str(res), "--out", str(tmp_path / "rot")]) == 0
    t2 = dict(zip(*list(csv.reader(open(tmp_path / "rot" / "table2.csv")))[:2]))
    assert t2["pairs δ_rot≥120°"] == "2" and t2["pairs δ_rot≥150°"] == "1"
    assert "relative rotation" in (tmp_path / "rot" / "table2.md").read_text()
    assert main(["report", str(res), "--out", str(tmp_path / "cam"), "--delta", "camera", "--paper-rows"]) == 0
    t2 = dict(zip(*list(csv.reader(open(tmp_path / "cam" / "table2.csv")))[:2]))
    assert t2["pairs δ_cam≥120°"] == "1" and t2["pairs δ_cam≥150°"] == "0" and "optical axes" in (tmp_path / "cam" / "table2.md").read_text()
    out = capsys.readouterr().out
    # the published rows, labelled, from the paper's Tables 1 and 2
    assert "| Gen2SM | published | 55.32 | 82.14 | 58.26 | 72.61 |" in out
    assert "| E2VG (N=128) | published | 43.16 | 66.47 | 40.43 | 57.61 |" in out
    assert "| E2VG | published | 19.51 | 34.14 | 16.36 | 32.73 |" in out
    # this run sits in the GSO columns: object a 1 of 2 within 15° and 30°, object b 1 of 1 -> 75% and 75%
    assert "| run | this run (paper protocol, 3 pairs) | – | – | 75.00 | 75.00 |" in out
    old = _results(tmp_path / "old.jsonl", [("a", 5.0, 170.0, None)])
    assert main(["report", str(old), "--out", str(tmp_path / "x"), "--delta", "camera"]) == 2
    assert "do not record viewpoint_change_camera" in capsys.readouterr().err


# -- a protocol run on fake E2VG trees -----------------------------------------------------------------------------

def _renders(mesh, viewpoints):
    from gen2sm.data.synthetic import Renderer, load_mesh

    with Renderer(load_mesh(mesh), size=64) as renderer:
        return [renderer.render(el, az) for el, az in viewpoints]


def _fake_gso(root, mesh, viewpoints):
    """E2VG's GSO layout: GSO_chicken/000.png … (renders carrying their viewpoints) and meta.pkl = (K, poses)."""
    from gen2sm.data.synthetic import save_render

    folder = root / "GSO_chicken"  # E2VG's Q0 of "chicken" is view 0
    folder.mkdir(parents=True)
    renders = _renders(mesh, viewpoints)
    for i, r in enumerate(renders):
        save_render(r, folder / f"{i:03d}.png")
    (folder / "meta.pkl").write_bytes(pickle.dumps((np.asarray(renders[0].K), [np.asarray(r.pose)[:3] for r in renders])))
    return root


def _quaternion(R):
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    return [w, float(np.copysign(x, R[2, 1] - R[1, 2])), float(np.copysign(y, R[0, 2] - R[2, 0])), float(np.copysign(z, R[1, 0] - R[0, 1]))]


def _fake_navi(root, mesh, viewpoints):
    """NAVI's layout: chicken_racer/multiview_12_pixel_5/{annotations.json, images/*.jpg, masks/*.png}."""
    from PIL import Image

    from gen2sm.data.synthetic import save_render

    folder = root / "chicken_racer" / "multiview_12_pixel_5"
    (folder / "images").mkdir(parents=True)
    (folder / "masks").mkdir()
    anns = []
    for i, r in enumerate(_renders(mesh, viewpoints)):
        save_render(r, folder / "images" / f"{i:03d}.png")  # the oracle reads the viewpoint the PNG carries
        shutil.move(folder / "images" / f"{i:03d}.png", folder / "images" / f"{i:03d}.jpg")
        Image.fromarray((np.asarray(r.mask) * 255).astype(np.uint8)).save(folder / "masks" / f"{i:03d}.png")
        P = np.asarray(r.pose, dtype=np.float64)
        anns.append({"camera": {"q": _quaternion(P[:3, :3]), "t": P[:3, 3].tolist(), "focal_length": float(r.K[0][0])},
                     "filename": f"{i:03d}.jpg", "image_size": [64, 64]})
    (folder / "annotations.json").write_text(json.dumps(anns))
    return root


@pytest.mark.parametrize("layout", ["gso", "navi"])
def test_protocol_run_estimates_elevations_records_itself_and_refuses_another_on_resume(tmp_path, layout, capsys):
    pytest.importorskip("pyrender")
    mesh = "procedural:200011"
    make = _fake_gso if layout == "gso" else _fake_navi
    data = make(tmp_path / layout, mesh, [(30.0, 0.0), (20.0, 70.0), (40.0, 300.0)])
    out = tmp_path / "paper.jsonl"
    args = ["eval", str(data), "--out", str(out), "--config", "light", "--protocol", "paper", "--quiet", *TINY,
            f"backbone.mesh={mesh}"]
    with warnings.catch_warnings():  # the oracle's 64-px views may match too little: the fallback warns
        warnings.simplefilter("ignore", RuntimeWarning)
        assert main(args) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    header, rows = lines[0], lines[1:]
    assert header["settings"]["protocol"] == "paper" and not header["settings"]["known_elevations"]
    assert header["protocol"]["dataset_kind"] == layout and header["protocol"]["intrinsics"] == "reference"
    assert header["config"]["elevation"]["search"] == "official" and header["config"]["elevation"]["repeats"] == 1  # TINY wins
    assert len(rows) == 3
    for row in rows:
        elevations = row["estimate"]["elevations"]
        assert elevations["reference"]["method"] == "one2345"  # estimated, not read
        assert elevations["query"]["method"] == "one2345"
        assert row["viewpoint_change_camera"] is not None and row["viewpoint_change"] >= row["viewpoint_change_camera"] - 1e-6
    if layout == "gso":  # a z-up frame: the truth is known to the report, never to the estimator
        assert all(r["reference_elevation_error"] is not None for r in rows)
    with pytest.raises(ValueError, match="another settings .*protocol"):  # the same estimator without the protocol
        run_eval(data, out, "light", [*get_protocol("paper", data).overrides, *TINY, f"backbone.mesh={mesh}"],
                 known_elevations=False, progress=False)
    assert main(["report", str(out), "--out", str(tmp_path / "rep"), "--paper-rows"]) == 0
    printed = capsys.readouterr().out
    assert "| Gen2SM | published |" in printed and "this run (paper protocol, 3 pairs)" in printed


def test_load_pair_view_gives_the_query_the_references_intrinsics_under_the_protocol(tmp_path):
    from gen2sm.data.datasets import load_pair_view
    from gen2sm.data.synthetic import save_render

    (r,) = _renders("procedural:200012", [(20.0, 40.0)])
    save_render(r, tmp_path / "v.png")
    K = np.asarray(r.K, dtype=np.float64)
    K_ref = K.copy()
    K_ref[0, 0] = K_ref[1, 1] = 1.2 * K[0, 0]
    pair = PosePair("x", tmp_path / "v.png", tmp_path / "v.png", 0, 0, np.eye(3), reference_K=K_ref, query_K=K)
    from gen2sm.images import load_view

    own = load_pair_view(pair, "query")
    ref = load_pair_view(pair, "query", intrinsics="reference")
    np.testing.assert_allclose(own.image_K.numpy(), load_view(tmp_path / "v.png", K=K).image_K.numpy())
    np.testing.assert_allclose(ref.image_K.numpy(), load_view(tmp_path / "v.png", K=K_ref).image_K.numpy())
    assert not np.allclose(own.image_K.numpy(), ref.image_K.numpy())  # the looked-at camera follows the K used
    assert load_pair_view(pair, "reference", intrinsics="reference").image_K.numpy() == pytest.approx(ref.image_K.numpy())
    with pytest.raises(ValueError, match="intrinsics must be"):
        load_pair_view(pair, "query", intrinsics="query")
