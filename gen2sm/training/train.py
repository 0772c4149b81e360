r"""``gen2sm train CONFIG [KEY=VALUE ...]``: train gen2sm's small model with a curriculum, on Lightning.

The configuration — a recipe shipped in the package (:data:`RECIPE_DIR`: ``shipped``, the shipped
model's; ``shipped_warp``, the from-scratch one; :func:`recipes` lists them) or a YAML file of the
user's, plus ``KEY=VALUE`` overrides in OmegaConf dot notation — names the data, model, optimiser,
curriculum and trainer settings. A recipe names files of the installed package with
``${gen2sm.package:RELATIVE/PATH}`` (e.g. the shipped model as a warm start); its other paths
(``run_dir``, ``data.cache``, ``output``) are relative to the working directory. The run:

1. renders (or reads from ``data.cache``) four view banks: the **core** objects (few objects, many
   views), unseen views of the core objects (**core_heldout**), the **wide** set (many objects, few
   views) and **heldout_objects** (never trained on);
2. **stage 1** trains on the core objects only, diagnosing the pose-sensitivity gap
   (:mod:`gen2sm.eval.diagnose`) on unseen views of them every ``curriculum.diagnose_every`` steps,
   until the gap at ``t = 400`` reaches ``curriculum.target_gap`` (after at least
   ``stage1_min_steps``) or ``stage1_max_steps`` pass;
3. **stage 2** widens the draws to the wide set (the core objects keep ``core_share`` of them), and
   keeps diagnosing on both held-out sets;
4. at every diagnosis it writes a sample grid (condition | truth | generated) and exports the EMA
   weights as a loadable model folder (``RUN_DIR/model``), so an interrupted run loses nothing; at the
   end it exports to ``output`` (fp16 safetensors) with the measured gaps in ``gen2sm.json``.

Lightning checkpoints (``RUN_DIR/checkpoints/last.ckpt``, every ``trainer.checkpoint_every`` steps)
make the run resumable: the same command continues where it stopped. The curriculum stage is part
of the checkpoint. Training uses bf16 autocast on the CPU (``trainer.precision``).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import torch

__all__ = ["RECIPE_DIR", "main", "load_config", "build_banks", "recipes", "package_path"]

#: the training recipes shipped in the package (``gen2sm train NAME`` for ``RECIPE_DIR/NAME.yaml``)
RECIPE_DIR = Path(__file__).resolve().parent / "recipes"


def package_path(relative: str) -> str:
    """The absolute path of ``relative`` inside the installed ``gen2sm`` package (``${gen2sm.package:...}``).

    Example: ``package_path("assets/shipped")`` is the shipped model's folder.

    Raises:
        ValueError: an absolute path, or one that leaves the package (``..``).
    """
    root = Path(__file__).resolve().parent.parent
    rel = Path(str(relative))
    target = (root / rel).resolve()
    if rel.is_absolute() or root not in (target, *target.parents):
        raise ValueError(f"${{gen2sm.package:{relative}}} must name a path inside the gen2sm package")
    return str(target)


def _register_resolver() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("gen2sm.package"):
        OmegaConf.register_new_resolver("gen2sm.package", package_path)


def recipes() -> list[str]:
    """Names of the training recipes shipped in the package (``gen2sm train NAME``)."""
    return sorted(p.stem for p in RECIPE_DIR.glob("*.yaml"))


def _recipe_file(config: str | os.PathLike) -> Path:
    """The YAML file of ``config``: a recipe name (:func:`recipes`) or a path."""
    p = Path(config)
    if p.is_file():
        return p
    if str(config) in recipes():
        return RECIPE_DIR / f"{config}.yaml"
    raise ValueError(f"training config {str(config)!r} is neither a recipe ({', '.join(recipes())}) nor an existing "
                     "YAML file; e.g. gen2sm train shipped_warp")


def load_config(config: str | os.PathLike, overrides: list[str] | None = None) -> Any:
    """The training configuration: a recipe name or a YAML file, plus OmegaConf dot-list overrides, resolved.

    Args:
        config: a recipe shipped in the package (:func:`recipes`, e.g. ``"shipped_warp"``) or a YAML file.
        overrides: ``KEY=VALUE`` strings, e.g. ``["trainer.max_steps=100"]``; a key must exist in the
            recipe (``model.*`` keys excepted: they override the UNet's architecture).

    Raises:
        ValueError: an unknown recipe or missing file, a malformed override or an unknown key.
    """
    from omegaconf import OmegaConf

    _register_resolver()
    cfg = OmegaConf.load(_recipe_file(config))
    for o in overrides or []:
        if "=" not in o:
            raise ValueError(f"override {o!r} must be KEY=VALUE (e.g. trainer.max_steps=100)")
        key = o.split("=", 1)[0]
        if not key.startswith("model.") and OmegaConf.select(cfg, key, default="__missing__") == "__missing__":
            raise ValueError(f"unknown training config key {key!r}")
    cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides or [])))
    OmegaConf.resolve(cfg)
    return cfg


def _bank_spec(spec: Any) -> tuple[list[str], int, int]:
    objs = [f"procedural:{int(spec.first_seed) + i}" for i in range(int(spec.objects))]
    return objs, int(spec.views), int(spec.seed)


def build_banks(cfg: Any, progress: bool = True) -> dict[str, Any]:
    """Render or read the four view banks named in ``cfg.data`` (cached as safetensors)."""
    from gen2sm.data.view_bank import ViewBank, render_view_bank

    cache = Path(str(cfg.data.cache))
    banks = {}
    for name in ("core", "core_heldout", "wide", "heldout_objects"):
        objs, views, seed = _bank_spec(cfg.data[name])
        path = cache / f"{name}-{objs[0].split(':')[1]}+{len(objs)}x{views}-s{seed}.safetensors"
        if path.is_file():
            banks[name] = ViewBank.load(path)
        else:
            banks[name] = render_view_bank(objs, views, seed=seed, progress=progress)
            banks[name].save(path)
    return banks


class _PairStream(torch.utils.data.IterableDataset):
    """Endless batches from a :class:`~gen2sm.training.data.PairSampler`."""

    def __init__(self, sampler: Any, batch_size: int) -> None:
        super().__init__()
        self.sampler, self.batch_size = sampler, int(batch_size)

    def __iter__(self):
        while True:
            yield self.sampler.sample(self.batch_size)


def main(config: str | os.PathLike, overrides: list[str] | None = None) -> Path:
    """Run the training described by ``config`` (a recipe name or a YAML file, :func:`load_config`);
    returns the exported model folder."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger

    from gen2sm.data.view_bank import ViewBank
    from gen2sm.training.curriculum import Curriculum
    from gen2sm.training.data import PairSampler
    from gen2sm.training.module import NovelViewModule

    cfg = load_config(config, overrides)
    torch.set_num_threads(int(cfg.get("threads", 2)))
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    run_dir = Path(str(cfg.run_dir))
    run_dir.mkdir(parents=True, exist_ok=True)
    from omegaconf import OmegaConf

    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    banks = build_banks(cfg)
    train_bank = ViewBank.cat([banks["core"], banks["wide"]])
    sampler = PairSampler(train_bank, generation_framing=float(cfg.data.generation_framing), seed=int(cfg.seed),
                          near_fraction=float(cfg.data.get("near_fraction", 0.0)), near_angle=float(cfg.data.get("near_angle", 50.0)))
    o, d = cfg.optim, cfg.diffusion
    module = NovelViewModule(
        unet_overrides=OmegaConf.to_container(cfg.model) if cfg.model else {}, lr=float(o.lr), warmup_steps=int(o.warmup_steps),
        weight_decay=float(o.weight_decay), ema_decay=float(o.ema_decay), p_uncond=float(d.p_uncond),
        t_focus=tuple(d.t_focus), focus_fraction=float(d.focus_fraction), seed=int(cfg.seed),
        init_from=str(cfg.init_from) if cfg.get("init_from") else None,
        pathways=tuple(cfg.pathways) if cfg.get("pathways") else None,
        depth_net=str(cfg.depth_net) if cfg.get("depth_net") else None, depth_lr=float(o.get("depth_lr", 1e-4)),
    )
    curriculum = Curriculum(cfg, banks, sampler, len(banks["core"].objects), run_dir)
    t = cfg.trainer
    ckpt = ModelCheckpoint(dirpath=str(run_dir / "checkpoints"), save_last=True, every_n_train_steps=int(t.checkpoint_every),
                           save_top_k=0)
    trainer = L.Trainer(
        accelerator=str(t.get("accelerator", "cpu")), devices=1, precision=str(t.precision), max_steps=int(t.max_steps),
        max_time=str(t.max_time) if t.get("max_time") else None, log_every_n_steps=int(t.log_every_n_steps),
        logger=CSVLogger(str(run_dir), name="logs"), callbacks=[curriculum, ckpt],  # a new version per session: resuming keeps the old logs
        enable_checkpointing=True, enable_model_summary=False, num_sanity_val_steps=0,
        limit_val_batches=0, enable_progress_bar=bool(t.get("progress_bar", True)),
    )
    loader = torch.utils.data.DataLoader(_PairStream(sampler, int(o.batch_size)), batch_size=None, num_workers=0)
    last = run_dir / "checkpoints" / "last.ckpt"
    started = time.time()
    trainer.fit(module, loader, ckpt_path=str(last) if last.is_file() else None)
    trainer.save_checkpoint(str(last))  # the exact end, whatever the checkpoint interval
    final = curriculum.diagnose(module)
    curriculum.history.append(final)
    with open(run_dir / "diagnostics.jsonl", "a") as f:
        f.write(json.dumps(final) + "\n")
    out = Path(str(cfg.output))
    curriculum.export(module, out, {"training_seconds_this_session": round(time.time() - started, 1)})
    from gen2sm.training.report import loss_curve

    loss_curve(run_dir, out / "training.png")
    print(f"exported the EMA weights to {out}")
    return out
