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
from silm.metrics import (
    APOLLO_CLASS_WEIGHTS,
    MISS_THRESHOLD_M,
    min_ade,
    min_fde,
    moving_mask,
    weighted_score,
)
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
    moving: list[np.ndarray]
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
        acc = _Collected([], [], [], [])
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
            acc.moving.append(moving_mask(cur.numpy(), gt))
        results[name] = summarise(acc, len(batches), class_weights)
    return results


def _figures(ade: np.ndarray, fde: np.ndarray) -> dict[str, float]:
    """minADE / minFDE / MR / count of the agents given (NaN figures when none)."""
    if not ade.size:
        nan = float("nan")
        return {"minADE": nan, "minFDE": nan, "MR": nan, "count": 0}
    return {
        "minADE": float(ade.mean()),
        "minFDE": float(fde.mean()),
        "MR": float((fde > MISS_THRESHOLD_M).mean()),
        "count": int(ade.size),
    }


def _per_class(ade: np.ndarray, fde: np.ndarray, cls: np.ndarray) -> dict[str, dict[str, float]]:
    return {
        cname: _figures(ade[cls == c], fde[cls == c])
        for c, cname in CLASS_NAMES.items()
        if (cls == c).any()
    }


def summarise(
    acc: _Collected, num_scenes: int, class_weights: Mapping[str, float] | None
) -> dict[str, Any]:
    """Totals and per-class figures over all agents, and the same for moving and static ones."""
    ade = np.concatenate(acc.ade) if acc.ade else np.zeros(0)
    fde = np.concatenate(acc.fde) if acc.fde else np.zeros(0)
    cls = np.concatenate(acc.cls) if acc.cls else np.zeros(0, dtype=np.int64)
    moving = np.concatenate(acc.moving) if acc.moving else np.zeros(0, dtype=bool)
    per_class = _per_class(ade, fde, cls)
    row: dict[str, Any] = {
        **_figures(ade, fde),
        "median_minFDE": float(np.median(fde)) if fde.size else float("nan"),
        "scenes": num_scenes,
        "ms_per_scene": 1e3 * acc.seconds / max(num_scenes, 1),
        "per_class": per_class,
    }
    for name, sel in (("moving", moving), ("static", ~moving)):
        row[name] = {
            **_figures(ade[sel], fde[sel]),
            "per_class": _per_class(ade[sel], fde[sel], cls[sel]),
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
    return "\n".join([*lines, "", format_motion_table(results, k)])


def format_motion_table(results: Mapping[str, Any], k: int) -> str:
    """Markdown table: per class, all / moving (true future moves >= 1 m) / static agents."""
    lines = [
        f"| method | class | subset | minADE{k} | minFDE{k} | MR | agents |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        for cname, c in r["per_class"].items():
            for part, figs in (
                ("all", c),
                ("moving", r["moving"]["per_class"].get(cname)),
                ("static", r["static"]["per_class"].get(cname)),
            ):
                if figs is None:
                    continue
                lines.append(
                    f"| {name} | {cname} | {part} | {figs['minADE']:.3f} | {figs['minFDE']:.3f} "
                    f"| {figs['MR']:.3f} | {figs['count']} |"
                )
    return "\n".join(lines)
