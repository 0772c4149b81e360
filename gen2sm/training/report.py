"""Pictures of a training run: sample grids and the loss / pose-gap curves."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gen2sm.pixels import to_uint8

__all__ = ["sample_grid", "loss_curve", "upscale"]


def upscale(images: torch.Tensor, factor: int) -> np.ndarray:
    """``(B, 3, S, S)`` in [0, 1] → ``(B, S f, S f, 3)`` uint8, nearest-neighbour (pixels stay visible)."""
    a = to_uint8(images.detach().float().cpu().numpy()).transpose(0, 2, 3, 1)
    return a.repeat(factor, axis=1).repeat(factor, axis=2)


@torch.no_grad()
def sample_grid(backbone: Any, bank: Any, cond_index: torch.Tensor, target_index: torch.Tensor, path: str | os.PathLike,
                steps: int = 25, guidance: float = 2.0, seed: int = 0, factor: int = 4) -> Path:
    """Rows of condition | true target | generated target (at the true delta), written as a PNG."""
    from PIL import Image

    cond = bank.images[cond_index].float()
    d_el = torch.deg2rad(bank.elevation[target_index] - bank.elevation[cond_index])
    d_az = torch.deg2rad(bank.azimuth[target_index] - bank.azimuth[cond_index])
    out = backbone.generate(backbone.encode(cond.to(backbone.device)), d_el.to(backbone.device), d_az.to(backbone.device),
                            torch.zeros_like(d_el).to(backbone.device), steps=steps, guidance=guidance,
                            cond_elevation=torch.deg2rad(bank.elevation[cond_index]).to(backbone.device),
                            generator=torch.Generator().manual_seed(seed))
    gen = torch.nn.functional.interpolate(out.images, size=cond.shape[-2:], mode="bilinear", antialias=True, align_corners=False)
    rows = [np.concatenate(list(upscale(torch.stack([c, t, g]), factor)), axis=1)
            for c, t, g in zip(cond, bank.images[target_index].float(), gen)]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(rows, axis=0)).save(path)
    return path


def _read_metrics(run_dir: Path) -> tuple[list[int], list[float]]:
    """The logged losses of every session of a run (``logs/version_*/metrics.csv``), by step."""
    by_step: dict[int, float] = {}
    for f in sorted((run_dir / "logs").glob("version_*/metrics.csv")):
        with open(f) as fh:
            for row in csv.DictReader(fh):
                if row.get("train/loss"):
                    by_step[int(row["step"])] = float(row["train/loss"])
    steps = sorted(by_step)
    return steps, [by_step[s] for s in steps]


def loss_curve(run_dir: str | os.PathLike, path: str | os.PathLike) -> Path | None:
    """Plot the training loss and the pose-sensitivity gap at t = 400 of a run; ``None`` without logs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    steps, losses = _read_metrics(run_dir)
    diag = []
    if (run_dir / "diagnostics.jsonl").is_file():
        diag = [json.loads(line) for line in (run_dir / "diagnostics.jsonl").read_text().splitlines() if line.strip()]
    if not steps and not diag:
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    if steps:
        k = max(1, len(losses) // 50)
        smooth = np.convolve(losses, np.ones(k) / k, mode="valid")
        a.plot(steps, losses, color="0.8", lw=0.8, label="per step")
        a.plot(steps[k - 1 :], smooth, color="C0", label=f"mean of {k}")
        a.set_yscale("log")
        a.set_xlabel("step")
        a.set_ylabel("v-prediction MSE")
        a.legend()
    for name, color in (("core_heldout", "C1"), ("heldout_objects", "C2")):
        pts = [(d["step"], 100 * d[name]["gap"][d[name]["timesteps"].index(400)]) for d in diag if name in d]
        if pts:
            x, y = zip(*pts)
            b.plot(x, y, "o-", color=color, label=name.replace("_", " "))
    stage2 = [d["step"] for d in diag if d.get("stage") == 2]
    if stage2:
        for ax in (a, b):
            ax.axvline(min(stage2), color="0.5", ls="--", lw=0.8)
    b.axhline(10, color="r", ls=":", lw=0.8, label="target 10%")
    b.set_xlabel("step")
    b.set_ylabel("pose-sensitivity gap at t=400 (%)")
    b.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def model_card(folder: str | os.PathLike, diagnosis: dict[str, Any], extra: str = "") -> Path:
    """Write ``README.md`` (the model card) of an exported tiny-model folder.

    Args:
        folder: the exported folder (``gen2sm.json`` holds the training record).
        diagnosis: ``{name: PoseSensitivity.to_dict()}`` measured on the exported weights.
        extra: more Markdown appended at the end (e.g. how the run went).
    """
    folder = Path(folder)
    info = json.loads((folder / "gen2sm.json").read_text())
    tr = info.get("training", {})
    size = sum(f.stat().st_size for f in folder.rglob("*.safetensors"))
    lines = [
        "# gen2sm shipped model — model card",
        "",
        "A small Zero123-style novel-view diffusion model trained by gen2sm on its own procedural renders, so that the",
        "whole pipeline runs on a CPU. **It is a toy prior**: 32 × 32 pixels, about 10 M parameters, trained for minutes",
        "on a CPU; it is not a substitute for Zero123 on real images.",
        "",
        "| | |",
        "|---|---|",
        "| architecture | diffusers `UNet2DConditionModel`, blocks (64, 128, 256), self-attention at 8², pixel space 32², "
        "input = noisy target + condition image + Plücker ray maps + the condition warped through a proxy sphere and "
        "its mask (16 channels), camera FiLM (class embedding of Zero123's [-Δel, sin Δaz, cos Δaz, Δr]); "
        "pose signature relative + condition elevation |",
        "| schedule | scaled-linear betas rescaled to zero terminal SNR, v-prediction, DDIM trailing |",
        f"| weights | `unet/diffusion_pytorch_model.safetensors`, float16, {size / 1e6:.1f} MB |",
        f"| training steps | {tr.get('steps')} (batch {tr.get('batch_size')}), bf16 autocast on a 2-core CPU |",
        f"| data | stage 1: {tr.get('data', {}).get('core')}; stage 2 adds {tr.get('data', {}).get('wide')} "
        "(procedural objects of `gen2sm.data.synthetic`, 128-px lit renders prepared by `load_view`) |",
        f"| licence | {info.get('license')} |",
        "",
        "## Pose sensitivity (measured on the export; `gen2sm diagnose` measures it again)",
        "",
        "The relative drop of the noise-prediction error at the true relative pose against poses rotated by",
        "45…315° in azimuth (0 = pose-blind), and the rank-1 rate (true pose best of 8; chance 0.125):",
        "",
        "| pairs | t | gap | rank-1 |",
        "|---|---|---|---|",
    ]
    for name, d in diagnosis.items():
        for t, g, r in zip(d["timesteps"], d["gap"], d["rank1"]):
            lines.append(f"| {name} ({d['pairs']}) | {t} | {100 * g:.1f}% | {r:.2f} |")
    lines += ["", "## Training curves", "", "![loss and gap](training.png)", "", extra]
    path = folder / "README.md"
    path.write_text("\n".join(lines) + "\n")
    return path
