"""Protocol A/B evaluation: every method on the same windows, one scene per call.

Legend: B scenes (1 here), N agents, M modes, F future steps, A scored agents.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from silm.baselines import constant_velocity, kalman_cv, multimodal_constant_velocity
from silm.features import SceneArrays, SceneBatch, collate
from silm.metrics import APOLLO_CLASS_WEIGHTS, MISS_THRESHOLD_M, min_ade, min_fde, weighted_score
from silm.model import SILM
from tracking.types import AgentClass

Method = Callable[
    [SceneBatch], tuple[torch.Tensor, torch.Tensor]
]  # -> loc [B,N,M,F,2], probs [B,N,M]
CLASS_NAMES = {
    int(AgentClass.VEHICLE): "vehicle",
    int(AgentClass.PEDESTRIAN): "pedestrian",
    int(AgentClass.CYCLIST): "cyclist",
    int(AgentClass.UNKNOWN): "other",
}


def model_method(model: SILM) -> Method:
    """Wrap a network as a method (eval mode, probabilities from the mode logits)."""
    model.eval()

    def run(batch: SceneBatch) -> tuple[torch.Tensor, torch.Tensor]:
        out = model(batch)
        return out.loc, torch.softmax(out.logits, dim=-1)

    return run


def baseline_methods(future_steps: int, dt_s: float, num_modes: int) -> dict[str, Method]:
    """The three baselines of the Table II rows."""
    return {
        "constant velocity": lambda b: constant_velocity(b, future_steps, dt_s),
        f"multimodal CV ({min(num_modes, 6)} modes)": lambda b: multimodal_constant_velocity(
            b, future_steps, dt_s, min(num_modes, 6)
        ),
        "Kalman CV": lambda b: kalman_cv(b, future_steps, dt_s),
    }


@dataclass
class _Collected:
    ade: list[np.ndarray]
    fde: list[np.ndarray]
    cls: list[np.ndarray]
    seconds: float = 0.0


def _top_k(loc: torch.Tensor, probs: torch.Tensor, k: int) -> torch.Tensor:
    # loc [A, M, F, 2], probs [A, M] -> [A, min(k, M), F, 2] most probable modes
    k = min(k, loc.shape[1])
    idx = probs.topk(k, dim=-1).indices
    return torch.gather(loc, 1, idx[:, :, None, None].expand(-1, -1, *loc.shape[2:]))


@torch.inference_mode()
def evaluate(
    scenes: Sequence[SceneArrays],
    methods: Mapping[str, Method],
    k: int,
    class_weights: Mapping[str, float] | None = APOLLO_CLASS_WEIGHTS,
) -> dict[str, Any]:
    """Per method: totals, per-class figures, scored-agent counts and ms per scene."""
    results: dict[str, Any] = {}
    batches = [collate([s]) for s in scenes]
    for name, method in methods.items():
        acc = _Collected([], [], [])
        for batch in batches:
            t0 = time.perf_counter()
            loc, probs = method(batch)
            acc.seconds += time.perf_counter() - t0
            keep = batch.scored & batch.agent_mask & batch.fut_valid.all(-1)
            if not bool(keep.any()):
                continue
            cur = batch.xy[:, :, -1][keep]  # [A, 2]
            pred = _top_k(loc[keep], probs[keep], k) + cur[:, None, None]
            gt = batch.fut_xy[keep].numpy()
            acc.ade.append(min_ade(pred.numpy(), gt))
            acc.fde.append(min_fde(pred.numpy(), gt))
            acc.cls.append(batch.agent_class[keep].numpy())
        results[name] = summarise(acc, len(batches), class_weights)
    return results


def summarise(
    acc: _Collected, num_scenes: int, class_weights: Mapping[str, float] | None
) -> dict[str, Any]:
    ade = np.concatenate(acc.ade) if acc.ade else np.zeros(0)
    fde = np.concatenate(acc.fde) if acc.fde else np.zeros(0)
    cls = np.concatenate(acc.cls) if acc.cls else np.zeros(0, dtype=np.int64)
    per_class: dict[str, dict[str, float]] = {}
    for c, cname in CLASS_NAMES.items():
        sel = cls == c
        if sel.any():
            per_class[cname] = {
                "minADE": float(ade[sel].mean()),
                "minFDE": float(fde[sel].mean()),
                "MR": float((fde[sel] > MISS_THRESHOLD_M).mean()),
                "count": int(sel.sum()),
            }
    row: dict[str, Any] = {
        "minADE": float(ade.mean()) if ade.size else float("nan"),
        "minFDE": float(fde.mean()) if fde.size else float("nan"),
        "MR": float((fde > MISS_THRESHOLD_M).mean()) if fde.size else float("nan"),
        "median_minFDE": float(np.median(fde)) if fde.size else float("nan"),
        "count": int(ade.size),
        "scenes": num_scenes,
        "ms_per_scene": 1e3 * acc.seconds / max(num_scenes, 1),
        "per_class": per_class,
    }
    if class_weights is not None:
        row["WSADE"] = weighted_score({k: v["minADE"] for k, v in per_class.items()}, class_weights)
        row["WSFDE"] = weighted_score({k: v["minFDE"] for k, v in per_class.items()}, class_weights)
    return row


def format_table(results: Mapping[str, Any], k: int) -> str:
    """Markdown tables: totals (Table II columns) and per class."""
    head = f"| method | minADE{k} | minFDE{k} | WSADE | WSFDE | MR | ms/scene | agents |"
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['minADE']:.3f} | {r['minFDE']:.3f} "
            f"| {r.get('WSADE', float('nan')):.3f} "
            f"| {r.get('WSFDE', float('nan')):.3f} | {r['MR']:.3f} | {r['ms_per_scene']:.2f} "
            f"| {r['count']} |"
        )
    lines += [
        "",
        f"| method | class | minADE{k} | minFDE{k} | MR | agents |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        for cname, c in r["per_class"].items():
            lines.append(
                f"| {name} | {cname} | {c['minADE']:.3f} | {c['minFDE']:.3f} | {c['MR']:.3f} "
                f"| {c['count']} |"
            )
    return "\n".join(lines)
