"""The training curriculum of gen2sm's small model: stages, diagnoses, sample grids and exports.

A Lightning callback (:class:`Curriculum`) that :func:`gen2sm.training.train.main` installs; the
stages are described there. Its state (the stage and the diagnosis history) is part of the
Lightning checkpoint, so a resumed run continues in the stage it stopped in.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch

from gen2sm.backbones.shipped import save_shipped
from gen2sm.eval.diagnose import bank_pairs, bank_sensitivity, best_timestep_range
from gen2sm.training.data import PairSampler
from gen2sm.training.report import sample_grid

__all__ = ["Curriculum"]


class Curriculum(L.Callback):
    """Stage switching, diagnostics, samples and exports (see the module docstring)."""

    def __init__(self, cfg: Any, banks: dict[str, Any], sampler: Any, n_core: int, run_dir: Path) -> None:
        self.cfg, self.banks, self.sampler, self.n_core, self.run_dir = cfg, banks, sampler, n_core, run_dir
        c = cfg.curriculum
        self.stage = int(c.get("start_stage", 1))  # 2: a warm-started model goes straight to the wide set
        self.history: list[dict] = []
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
        backbone = module.backbone()
        out: dict[str, Any] = {"step": int(module.global_step), "stage": self.stage, "time": time.time()}
        for name, (ci, ti) in self.pairs.items():
            if ci.numel() == 0:
                continue
            res = bank_sensitivity(backbone, self.banks[name], ci, ti, timesteps=tuple(self.cfg.curriculum.timesteps))
            out[name] = res.to_dict()
        return out

    def _samples(self, module: Any, step: int) -> None:
        bank = self.banks["core_heldout"]
        ci, ti = self.pairs["core_heldout"]
        sample_grid(module.backbone(), bank, ci[:6], ti[:6], self.run_dir / "samples" / f"step{step:06d}.png")

    def export(self, module: Any, folder: Path, extra: dict | None = None) -> None:
        """Write the module's EMA weights as a shipped-model folder (:func:`gen2sm.backbones.shipped.save_shipped`,
        float16) with the training record, the last diagnostics, the score timestep range they give, and ``extra``."""
        info = {
            "training": {
                "steps": int(module.global_step), "stage": self.stage,
                "data": {k: dict(self.cfg.data[k]) for k in ("core", "wide")},
                "batch_size": int(self.cfg.optim.batch_size),
            },
            "diagnostics": self.history[-1] if self.history else None,
            # where the score should read this model: its highest diagnosed rank-1 (presets read it)
            "score_timestep_range": best_timestep_range(self.history[-1]) if self.history else None,
            "pathways": list(module.pathways),
            **(extra or {}),
        }
        save_shipped(folder, module.ema, info, dtype=torch.float16, depth_net=module.depth_ema)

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
        if "heldout_objects" in d:
            h = d["heldout_objects"]
            print(f"[step {step}] held-out objects: " + ", ".join(
                f"t{t} gap {100 * g:.1f}% rank-1 {r:.2f}" for t, g, r in zip(h["timesteps"], h["gap"], h["rank1"])), flush=True)
        self._samples(module, step)
        self.export(module, self.run_dir / "model")
        if self.stage == 1 and step >= int(c.stage1_min_steps) and (gap_core >= float(c.target_gap) or step >= int(c.stage1_max_steps)):
            self.stage = 2
            self._apply_stage()
            print(f"[step {step}] curriculum: stage 2 (wide set)", flush=True)
