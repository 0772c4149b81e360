r"""``gen2sm train CONFIG [KEY=VALUE ...]``: train gen2sm's small model with a curriculum, on Lightning.

The configuration (``configs/train/zero123_tiny.yaml``; ``KEY=VALUE`` overrides in OmegaConf dot
notation) names the data, model, optimiser, curriculum and trainer settings. The run:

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
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["main", "load_config", "build_banks", "Curriculum"]


def load_config(path: str | os.PathLike, overrides: list[str] | None = None) -> Any:
    """The training configuration: a YAML file plus OmegaConf dot-list overrides."""
    from omegaconf import OmegaConf

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"training config {p} does not exist (e.g. configs/train/zero123_tiny.yaml)")
    cfg = OmegaConf.load(p)
    for o in overrides or []:
        if "=" not in o:
            raise ValueError(f"override {o!r} must be KEY=VALUE (e.g. trainer.max_steps=100)")
        key = o.split("=", 1)[0]
        if not key.startswith("model.") and OmegaConf.select(cfg, key, default="__missing__") == "__missing__":
            raise ValueError(f"unknown training config key {key!r}")
    cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides or [])))
    return cfg


def _bank_spec(spec: Any) -> tuple[list[str], int, int]:
    objs = [f"procedural:{int(spec.first_seed) + i}" for i in range(int(spec.objects))]
    return objs, int(spec.views), int(spec.seed)


def build_banks(cfg: Any, progress: bool = True) -> dict[str, Any]:
    """Render or read the four view banks named in ``cfg.data`` (cached as safetensors)."""
    from gen2sm.training.data import ViewBank, render_view_bank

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


def _make_curriculum_class():
    import lightning as L

    class Curriculum(L.Callback):
        """Stage switching, diagnostics, samples and exports (see the module docstring)."""

        def __init__(self, cfg: Any, banks: dict[str, Any], sampler: Any, n_core: int, run_dir: Path) -> None:
            from gen2sm.eval.diagnose import bank_pairs

            self.cfg, self.banks, self.sampler, self.n_core, self.run_dir = cfg, banks, sampler, n_core, run_dir
            self.stage = 1
            self.history: list[dict] = []
            c = cfg.curriculum
            self.pairs = {
                "core_heldout": bank_pairs(banks["core_heldout"], int(c.diagnose_pairs), seed=0),
                "heldout_objects": bank_pairs(banks["heldout_objects"], int(c.diagnose_pairs), seed=1),
                "core_near": self._near_pairs(banks["core_heldout"], float(c.get("near_angle", 60.0))),
            }
            self.banks = {**banks, "core_near": banks["core_heldout"]}
            self._apply_stage()

        @staticmethod
        def _near_pairs(bank: Any, angle: float) -> tuple[torch.Tensor, torch.Tensor]:
            """Every ordered pair of held-out views of one object at most ``angle`` degrees apart."""
            from gen2sm.training.data import PairSampler

            near = PairSampler(bank, near_fraction=1.0, near_angle=angle)._near
            ci = [r for r in range(len(bank)) for _ in near[r]]
            ti = [int(t) for r in range(len(bank)) for t in near[r]]
            ci, ti = torch.as_tensor(ci, dtype=torch.int64), torch.as_tensor(ti, dtype=torch.int64)
            keep = torch.randperm(ci.numel(), generator=torch.Generator().manual_seed(0))[:64].sort().values
            return ci[keep], ti[keep]

        def _apply_stage(self) -> None:
            n_obj = len(self.sampler.bank.objects)
            w = np.zeros(n_obj)
            if self.stage == 1:
                w[: self.n_core] = 1.0
            else:
                share = float(self.cfg.curriculum.core_share)
                w[: self.n_core] = share / self.n_core
                w[self.n_core :] = (1.0 - share) / max(1, n_obj - self.n_core)
            self.sampler.set_object_weights(w)

        def state_dict(self) -> dict:
            return {"stage": self.stage, "history": self.history}

        def load_state_dict(self, state: dict) -> None:
            self.stage = int(state.get("stage", 1))
            self.history = list(state.get("history", []))
            self._apply_stage()

        def diagnose(self, module: Any) -> dict:
            from gen2sm.eval.diagnose import pose_sensitivity

            backbone = module.backbone()
            out: dict[str, Any] = {"step": int(module.global_step), "stage": self.stage, "time": time.time()}
            for name, (ci, ti) in self.pairs.items():
                bank = self.banks[name]
                if ci.numel() == 0:
                    continue
                d_el = torch.deg2rad(bank.elevation[ti] - bank.elevation[ci])
                d_az = torch.deg2rad(bank.azimuth[ti] - bank.azimuth[ci])
                res = pose_sensitivity(backbone, bank.images[ci].float(), bank.images[ti].float(), d_el, d_az,
                                       cond_elevation=torch.deg2rad(bank.elevation[ci]),
                                       timesteps=tuple(self.cfg.curriculum.timesteps))
                out[name] = res.to_dict()
            return out

        def _samples(self, module: Any, step: int) -> None:
            from gen2sm.training.report import sample_grid

            bank = self.banks["core_heldout"]
            ci, ti = self.pairs["core_heldout"]
            sample_grid(module.backbone(), bank, ci[:6], ti[:6], self.run_dir / "samples" / f"step{step:06d}.png")

        def _export(self, module: Any, folder: Path, extra: dict | None = None) -> None:
            from gen2sm.backbones.zero123_tiny import save_tiny

            info = {
                "training": {
                    "steps": int(module.global_step), "stage": self.stage,
                    "data": {k: dict(self.cfg.data[k]) for k in ("core", "wide")},
                    "batch_size": int(self.cfg.optim.batch_size),
                },
                "diagnostics": self.history[-1] if self.history else None,
                **(extra or {}),
            }
            save_tiny(folder, module.ema, info, dtype=torch.float16)

        def on_train_batch_end(self, trainer: Any, module: Any, outputs: Any, batch: Any, batch_idx: int) -> None:
            step = int(trainer.global_step)
            c = self.cfg.curriculum
            if step == 0 or step % int(c.diagnose_every):
                return
            d = self.diagnose(module)
            self.history.append(d)
            gaps = {k: d[k]["gap"][d[k]["timesteps"].index(400)] for k in self.pairs if k in d}
            gap_core = gaps["core_heldout"]
            module.log_dict({**{f"gap400/{k}": v for k, v in gaps.items()}, "stage": float(self.stage)}, on_step=True)
            with open(self.run_dir / "diagnostics.jsonl", "a") as f:
                f.write(json.dumps(d) + "\n")
            print(f"[step {step}] stage {self.stage}: gap@400 " + ", ".join(f"{k} {100 * v:.1f}%" for k, v in gaps.items()), flush=True)
            self._samples(module, step)
            self._export(module, self.run_dir / "model")
            if self.stage == 1 and step >= int(c.stage1_min_steps) and (gap_core >= float(c.target_gap) or step >= int(c.stage1_max_steps)):
                self.stage = 2
                self._apply_stage()
                print(f"[step {step}] curriculum: stage 2 (wide set)", flush=True)

    return Curriculum


Curriculum = None  # the class is built lazily (Lightning is imported only when training)


def main(config: str | os.PathLike, overrides: list[str] | None = None) -> Path:
    """Run the training described by ``config``; returns the exported model folder."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint
    from lightning.pytorch.loggers import CSVLogger

    from gen2sm.training.data import PairSampler, ViewBank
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
    )
    curriculum = _make_curriculum_class()(cfg, banks, sampler, len(banks["core"].objects), run_dir)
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
    curriculum._export(module, out, {"training_seconds_this_session": round(time.time() - started, 1)})
    from gen2sm.training.report import loss_curve

    loss_curve(run_dir, out / "training.png")
    print(f"exported the EMA weights to {out}")
    return out
