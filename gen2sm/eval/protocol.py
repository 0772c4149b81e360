r"""Evaluation protocols: what ``gen2sm eval --protocol NAME`` sets besides the estimator's preset.

gen2sm's default evaluation (no ``--protocol``) gives every view its ground-truth elevation where
the dataset knows it, loads each image with its own intrinsics and uses the preset as composed. The
**paper** protocol reproduces the authors' evaluation of Tables 1–2 (the released Gen2SM/E2VG code,
read, not run) as closely as gen2sm can. A protocol's settings are of three kinds, each stated once:

* **the estimator's fixed settings**: the config ``gen2sm/configs/protocol/NAME.yaml`` (for
  ``paper``, One-2-3-45 at the official settings), composed as ``+protocol=NAME`` before the user's
  overrides, which win (:attr:`Protocol.overrides`);
* **what depends on the dataset**: the One-2-3-45 repeats by dataset kind (:data:`ONE2345_REPEATS`,
  ``elevation.repeats``; the kind detected from the dataset's layout unless given);
* **what belongs to the runner**: whether the views get their ground-truth elevations
  (:attr:`Protocol.known_elevations`: not under ``paper``), which intrinsics the query is loaded with
  (:attr:`Protocol.intrinsics`: the reference's under ``paper``), and the elevation matcher when a
  LoFTR weights file is given (LoFTR at One-2-3-45's settings; else the config's SIFT).

:data:`PAPER_PROTOCOL_TABLE` lists every setting the authors' evaluation touches: as the paper states
it, as the released code does it, under ``--protocol paper`` and gen2sm's default (the documentation
renders it); :data:`PAPER_DEPARTURES` are the places where the protocol cannot do what the released
code does, recorded in the results header.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

__all__ = ["PROTOCOLS", "PROTOCOL_CONFIGS", "ONE2345_REPEATS", "ONE2345_LOFTR", "PAPER_DEPARTURES", "PAPER_PROTOCOL_TABLE",
           "Protocol", "get_protocol", "protocol_table_markdown"]

#: the folder of the protocols' configs (the ``protocol`` config group)
PROTOCOL_CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "protocol"

#: the protocols ``gen2sm eval --protocol`` knows: the options of the ``protocol`` config group
PROTOCOLS = tuple(sorted(p.stem for p in PROTOCOL_CONFIGS.glob("*.yaml")))

#: One-2-3-45 repeats of the official code by dataset kind (``confs.elev_bsz.BSZ``: GSO 10, NAVI 5, custom 8):
#: ``elevation.repeats`` under every protocol
ONE2345_REPEATS = {"gso": 10, "navi": 5, "other": 8}

#: the LoFTR settings of One-2-3-45's elevation code, with a LoFTR weights file (``elevation.matcher_options``)
ONE2345_LOFTR = "{variant:indoor_new,size:480}"

#: what ``--protocol paper`` cannot do as the released code does, and why (the matcher's only without a LoFTR weights file)
PAPER_DEPARTURES = (
    "query starting elevation: One-2-3-45 (the paper's words), not E2VG's Gen6D selector (the released code's), "
    "whose pretrained weights gen2sm does not have",
    "elevation error of a hypothesis: the capped Sampson distance of the matches, not the released code's "
    "triangulation of view pairs reprojected into the third view",
    "matcher: SIFT unless a LoFTR weights file is given (the official indoor_ds_new.ckpt is not downloadable here)",
)

#: (setting, the paper, the released code, ``--protocol paper``, gen2sm's default, why the default departs)
PAPER_PROTOCOL_TABLE: tuple[tuple[str, str, str, str, str, str], ...] = (
    ("pairs", "1 reference + 20 queries per object (GSO 23, NAVI 27 objects)", "E2VG's sampling: Q0, 20 shuffled queries, seed 0",
     "same", "same", "—"),
    ("ground-truth elevations", "not used", "not used (a placeholder 0; forcing needs a code edit)", "hidden from the estimator",
     "given where the dataset knows them (GSO, folder)", "isolates the pose search from elevation errors; --protocol paper for the paper's setting"),
    ("reference elevation", "One-2-3-45", "One-2-3-45 on 4 Zero123 views at ±10°", "One-2-3-45 (elevation=one2345)",
     "the ground truth", "as above"),
    ("query starting elevation", "One-2-3-45", "E2VG's Gen6D selector (its pose's elevation)", "One-2-3-45 (departure)",
     "the ground truth", "the Gen6D selector's weights are not available"),
    ("elevation candidates", "—", "polar 11..81 by 10, i.e. elevations 79..9", "same (search=official)",
     "0..80 by 10", "a symmetric grid that includes 0° and 80°"),
    ("elevation fine window", "—", "polar c−10..c+9 by 1 without polar 10: elevations best−9..best+10, never 80",
     "same", "best ± 10 by 1 within 0..89", "symmetric, and 80° is not special"),
    ("elevation views' sampler", "—", "DDIM \"75\" of the LDM sampler: 77 steps (every 13th timestep), guidance 3, η 1",
     "same (steps=75, step_spacing=ldm)", "50 steps of the scheduler, guidance 3, η 1", "50 steps cost less and divide 1000 (LDM and diffusers agree)"),
    ("elevation repeats", "—", "10 on GSO, 5 on NAVI, 8 on custom data", "same, by dataset kind", "4",
     "a cost choice: 4 × 4 generations per image instead of up to 40"),
    ("elevation matcher", "— (One-2-3-45's predictor, which matches with LoFTR)", "LoFTR indoor_ds_new, 480 px, both ends in the foreground", "SIFT, or LoFTR with a weights file",
     "SIFT", "no weights to download; LoFTR with elevation.matcher=loftr elevation.matcher_weights=FILE"),
    ("elevation error", "—", "triangulate each view pair, reproject into the others (no cap)", "capped Sampson distance (departure)",
     "capped Sampson distance, translation fitted, the image itself matched too", "robust to a few wrong matches; cameras moved by the look-at warp"),
    ("elevation views matched", "—", "the 4 generated views", "same (use_image=false)", "the 4 views and the image itself",
     "the image adds pairs with a known relation"),
    ("few matches", "—", "a repeat with a pair without matches is dropped", "same (drop=repeats, min_matches=1)",
     "a pair with < 5 matches is dropped, a repeat with < 2 informative pairs", "one bad pair does not discard a repeat"),
    ("elevation intrinsics", "—", "Zero123's nominal f = 280 px at 256 px", "same (focal=280/256)",
     "the backbone's K when it reports one, else the nominal", "exact for the oracle"),
    ("nothing matches", "—", "45°", "45°", "45°", "—"),
    ("intrinsics of the query", "—", "the reference's, for both images", "the reference's", "each image's own",
     "photos from different cameras (or zooms) need their own"),
    ("intermediate views, score, search, refinement", "N = 64, M = 4, t ∈ [0.4, 0.43), coarse-to-fine, 3 iterations",
     "as the paper (see the paper preset)", "the paper preset", "the paper preset", "—"),
    ("metric", "rotation error (axis angle of R_gtᵀ R_pr), acc@15/30 per object then averaged",
     "same, plus a translation error (the angle between translations)", "rotation only", "rotation only",
     "the paper reports rotation only; the translation of a relative pose from one view has no scale"),
    ("viewpoint change δ (Table 2)", "not defined", "not defined", "both recorded; split by the relative-rotation angle",
     "same", "--delta camera splits by the angle between the cameras' optical axes"),
)


@dataclasses.dataclass(frozen=True)
class Protocol:
    """What an evaluation protocol sets (module docstring).

    Attributes:
        name: the protocol's name (recorded in the results header, checked on resume).
        known_elevations: whether the views get their ground-truth elevations.
        intrinsics: ``"own"`` (each image's) or ``"reference"`` (the reference's for the query too).
        overrides: configuration overrides applied before the user's (which win): the protocol's
            config (``+protocol=NAME``), then the dataset's and the runner's settings.
        dataset_kind: the kind the settings were chosen for (``gso``, ``navi`` or ``other``).
        departures: where the protocol cannot do what the authors' code does.
    """

    name: str
    known_elevations: bool
    intrinsics: str
    overrides: tuple[str, ...]
    dataset_kind: str
    departures: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """The header's ``protocol`` entry (JSON-friendly)."""
        return {"name": self.name, "known_elevations": self.known_elevations, "intrinsics": self.intrinsics,
                "overrides": list(self.overrides), "dataset_kind": self.dataset_kind, "departures": list(self.departures)}


def _kind_of(dataset: str | os.PathLike | None, kind: str) -> str:
    """``gso``, ``navi`` or ``other`` for a dataset (its ``--kind``, else the layout detected, else ``other``)."""
    if kind in ("gso", "navi"):
        return kind
    if kind == "auto" and dataset is not None and Path(dataset).is_dir():
        from gen2sm.data.datasets import detect_kind

        try:
            found = detect_kind(dataset)
        except ValueError:
            return "other"
        return found if found in ("gso", "navi") else "other"
    return "other"


def get_protocol(name: str, dataset: str | os.PathLike | None = None, kind: str = "auto",
                 loftr_weights: str | os.PathLike | None = None) -> Protocol:
    """The protocol ``name`` for a dataset (module docstring): its config and the dataset's and runner's settings.

    Args:
        name: ``"paper"``.
        dataset: the dataset folder (its layout picks the elevation repeats) or ``None``.
        kind: the dataset kind if known (``gso``, ``navi``, ``folder``; ``auto``: detected from ``dataset``).
        loftr_weights: a LoFTR weights file (One-2-3-45's ``indoor_ds_new.ckpt``): the elevation
            estimator then matches with LoFTR, as the authors' code does; else SIFT.

    Raises:
        ValueError: an unknown protocol, or a weights file that does not exist.
    """
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)} (or none: gen2sm's default evaluation)")
    dataset_kind = _kind_of(dataset, kind)
    overrides = [f"+protocol={name}", f"elevation.repeats={ONE2345_REPEATS[dataset_kind]}"]
    departures = list(PAPER_DEPARTURES)
    if loftr_weights is not None:
        if not Path(loftr_weights).is_file():
            raise ValueError(f"the LoFTR weights file {loftr_weights} does not exist")
        overrides += ["elevation.matcher=loftr", f"elevation.matcher_weights={Path(loftr_weights).resolve()}",
                      f"elevation.matcher_options={ONE2345_LOFTR}"]
        departures = [d for d in departures if not d.startswith("matcher:")]
    return Protocol(name, known_elevations=False, intrinsics="reference", overrides=tuple(overrides),
                    dataset_kind=dataset_kind, departures=tuple(departures))


def protocol_table_markdown() -> str:
    """:data:`PAPER_PROTOCOL_TABLE` as a markdown table (the documentation's)."""
    head = ("setting", "the paper", "the released code", "--protocol paper", "gen2sm's default", "why the default departs")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in PAPER_PROTOCOL_TABLE]
    return "\n".join(lines) + "\n"
