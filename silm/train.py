"""Training loop: seeded, resumable, size-bucketed batches, best checkpoint by val minFDE.

Legend: B scenes, N agents, M modes, F future steps.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from silm import SILMError
from silm.checkpoint import load_payload, save_checkpoint
from silm.config import SILMConfig
from silm.datasets.mixture import Mixture
from silm.features import SceneArrays, SceneBatch, collate, rotate_batch
from silm.losses import silm_loss
from silm.metrics import APOLLO_CLASS_WEIGHTS, weighted_score
from silm.model import SILM
from tracking.types import AgentClass


@dataclass(frozen=True)
class TrainOptions:
    """How to run a training (not part of the model)."""

    out: Path  # best checkpoint; the resumable state goes to ``out`` + ".last"
    resume: bool = False
    reschedule: bool = False  # on resume, accept a new ``epochs`` and re-fit the cosine schedule
    threads: int = 1
    max_batches_per_epoch: int | None = None  # smoke tests
    log_jsonl: Path | None = None
    dataset: str = ""
    grad_clip: float = 5.0
    init_from: Path | None = None  # start from this checkpoint's weights (fine-tuning)
    select_by: str = "minFDE"  # validation figure that picks the best checkpoint (or "WSFDE")
    sources: tuple[dict[str, Any], ...] = ()  # a mixture's datasets, for the checkpoint's meta


def batches(
    scenes: Sequence[SceneArrays], batch_size: int, rng: np.random.Generator | None
) -> list[list[int]]:
    """Index batches of similar agent counts (little padding); shuffled when ``rng`` is given."""
    sizes = np.array([s.num_agents for s in scenes], dtype=np.float64)
    if rng is not None:
        sizes = sizes + rng.uniform(0.0, 3.0, size=sizes.shape)  # jitter the buckets
    order = np.argsort(sizes, kind="stable")
    out = [order[i : i + batch_size].tolist() for i in range(0, len(order), batch_size)]
    if rng is not None:
        rng.shuffle(out)
    return out


def targets(batch: SceneBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """(fut offsets from the current position [B, N, F, 2], loss mask [B, N])."""
    fut = batch.fut_xy - batch.xy[:, :, -1:, :]
    full = batch.fut_valid.all(dim=-1) & batch.agent_mask & batch.valid[:, :, -1]
    return fut, full


@torch.inference_mode()
def validate(model: SILM, scenes: Sequence[SceneArrays], batch_size: int = 64) -> dict[str, float]:
    """minADE_M / minFDE_M / MR over scored agents (Protocol A style, plain L2)."""
    model.eval()
    ade, fde, cls = [], [], []
    for idx in batches(scenes, batch_size, None):
        batch = collate([scenes[i] for i in idx])
        out = model(batch)
        fut, full = targets(batch)
        keep = full & batch.scored
        err = (out.loc[keep] - fut[keep].unsqueeze(1)).norm(dim=-1)  # [A, M, F]
        ade.append(err.mean(-1).min(-1).values)
        fde.append(err[..., -1].min(-1).values)
        cls.append(batch.agent_class[keep])
    a, f, c = torch.cat(ade), torch.cat(fde), torch.cat(cls)
    return {
        "minADE": float(a.mean()),
        "minFDE": float(f.mean()),
        "MR": float((f > 2.0).float().mean()),
        "WSFDE": _weighted_by_class(f, c),
        "agents": int(a.numel()),
    }


def _weighted_by_class(values: torch.Tensor, agent_class: torch.Tensor) -> float:
    """ApolloScape's class-weighted mean (WSFDE when ``values`` are FDEs); NaN without all three."""
    means = {}
    for name in APOLLO_CLASS_WEIGHTS:
        sel = agent_class == int(AgentClass[name.upper()])
        if bool(sel.any()):
            means[name] = float(values[sel].mean())
    return weighted_score(means)


def _train_epoch(
    model: SILM,
    opt: torch.optim.Optimizer,
    scenes: Sequence[SceneArrays],
    rng: np.random.Generator,
    opts: TrainOptions,
) -> float:
    model.train()
    cfg = model.cfg
    total, count = 0.0, 0
    for n_batch, idx in enumerate(batches(scenes, cfg.batch_size, rng)):
        if opts.max_batches_per_epoch is not None and n_batch >= opts.max_batches_per_epoch:
            break
        batch = collate([scenes[i] for i in idx])
        if cfg.rotate_augment:
            angle = torch.from_numpy(
                rng.uniform(-math.pi, math.pi, size=len(idx)).astype(np.float32)
            )
            batch = rotate_batch(batch, angle)
        fut, full = targets(batch)
        weight = None
        if cfg.loss_class_weights:
            weight = torch.tensor(cfg.loss_class_weights)[batch.agent_class]
        terms = silm_loss(model(batch), fut, full, weight)
        if terms.num_agents == 0:
            continue
        opt.zero_grad(set_to_none=True)
        terms.total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), opts.grad_clip)
        opt.step()
        total += float(terms.total.detach()) * terms.num_agents
        count += terms.num_agents
    return total / max(count, 1)


def _refit_cosine(
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.CosineAnnealingLR,
    cfg: SILMConfig,
    epoch: int,
) -> None:
    """Put the optimiser on the closed-form cosine curve of ``cfg.epochs`` at ``epoch``."""
    sched.T_max = cfg.epochs
    lr = sched.eta_min + (cfg.lr - sched.eta_min) * (1 + math.cos(math.pi * epoch / cfg.epochs)) / 2
    for group in opt.param_groups:
        group["lr"] = lr
    sched.base_lrs = [cfg.lr for _ in opt.param_groups]
    sched.last_epoch = epoch
    sched._last_lr = [lr for _ in opt.param_groups]  # kept in sync for get_last_lr


def init_weights(model: SILM, state: dict[str, torch.Tensor]) -> list[str]:
    """Copy the tensors of ``state`` whose name and shape match into ``model``.

    Returns the names left at their fresh initialisation (e.g. an SI module of
    another width); raises when nothing matches (not a checkpoint of this model).
    """
    own = model.state_dict()
    match = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
    if not match:
        raise SILMError("--init: no weight of that checkpoint fits this model")
    model.load_state_dict({**own, **match})
    return sorted(k for k in own if k not in match)


def train(
    cfg: SILMConfig,
    train_scenes: Sequence[SceneArrays] | Mixture,
    val_scenes: Sequence[SceneArrays],
    opts: TrainOptions,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train ``cfg.epochs`` epochs; returns the best validation figures and timing.

    ``train_scenes`` is one dataset's windows, or a :class:`Mixture` drawn afresh
    each epoch (its own seeded stream, so the batch order's stream is untouched).
    """
    if not train_scenes or not val_scenes:
        raise SILMError("training needs non-empty train and validation windows")
    torch.set_num_threads(opts.threads)
    torch.manual_seed(cfg.seed)
    model = SILM(cfg)
    if opts.init_from is not None and not opts.resume:
        skipped = init_weights(model, load_payload(opts.init_from)["state_dict"])
        log(f"weights from {opts.init_from}" + (f"; new: {', '.join(skipped)}" if skipped else ""))
    if opts.select_by not in ("minFDE", "WSFDE"):
        raise SILMError(f"select_by must be minFDE or WSFDE, got {opts.select_by!r}")
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
    last_path = Path(str(opts.out) + ".last")
    start, best, history, elapsed = 0, math.inf, [], 0.0
    if opts.resume and last_path.exists():
        payload = load_payload(last_path)
        saved = SILMConfig.from_dict(payload["config"]).to_dict()  # fields added since: defaults
        if opts.reschedule:
            saved["epochs"] = cfg.epochs
        if saved != cfg.to_dict():
            raise SILMError(f"{last_path}: config differs from the requested one; cannot resume")
        model.load_state_dict(payload["state_dict"])
        st = payload["train_state"]
        opt.load_state_dict(st["optimizer"])
        sched.load_state_dict(st["scheduler"])
        start, best, history, elapsed = (
            st["epoch"],
            st["best_minFDE"],
            st["history"],
            st["elapsed_s"],
        )
        torch.set_rng_state(st["torch_rng"])
        if opts.reschedule and payload["config"]["epochs"] != cfg.epochs:
            _refit_cosine(opt, sched, cfg, start)
            old_epochs = payload["config"]["epochs"]
            history.append(
                {"rescheduled_at_epoch": start, "from_epochs": old_epochs, "to_epochs": cfg.epochs}
            )
            log(f"rescheduled: cosine over {cfg.epochs} epochs from epoch {start}")
        log(f"resumed from {last_path} at epoch {start}")
    for epoch in range(start, cfg.epochs):
        rng = np.random.default_rng([cfg.seed, epoch])
        t0 = time.perf_counter()
        scenes = (
            train_scenes.draw(np.random.default_rng([cfg.seed, epoch, 1]))
            if isinstance(train_scenes, Mixture)
            else train_scenes
        )
        loss = _train_epoch(model, opt, scenes, rng, opts)
        sched.step()
        val = validate(model, val_scenes)
        elapsed += time.perf_counter() - t0
        row = {
            "epoch": epoch + 1,
            "loss": loss,
            **{f"val_{k}": v for k, v in val.items()},
            "lr": sched.get_last_lr()[0],
            "elapsed_s": elapsed,
        }
        history.append(row)
        is_best = val[opts.select_by] < best  # NaN (a class missing) never wins
        if is_best:
            best = val[opts.select_by]
            save_checkpoint(
                opts.out,
                model,
                meta={
                    "dataset": opts.dataset,
                    "epoch": epoch + 1,
                    "val": val,
                    "train_time_s": elapsed,
                    **({"sources": list(opts.sources)} if opts.sources else {}),
                },
            )
        save_checkpoint(
            last_path,
            model,
            meta={"epoch": epoch + 1},
            train_state={
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "epoch": epoch + 1,
                "best_minFDE": best,
                "history": history,
                "elapsed_s": elapsed,
                "torch_rng": torch.get_rng_state(),
            },
        )
        log(
            f"epoch {epoch + 1}/{cfg.epochs} loss {loss:.4f} val minADE {val['minADE']:.3f} "
            f"minFDE {val['minFDE']:.3f} MR {val['MR']:.3f} ({elapsed:.0f} s)"
            f"{' *' if is_best else ''}"
        )
        if opts.log_jsonl is not None:
            with Path(opts.log_jsonl).open("a") as f:
                f.write(json.dumps(row) + "\n")
    return {"best_minFDE": best, "epochs": cfg.epochs, "train_time_s": elapsed, "history": history}
