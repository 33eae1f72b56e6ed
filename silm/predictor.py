"""The predictor API the replay pipeline codes against: histories in map -> predictions in map.

A scene comes as its agents' histories (:class:`SceneInput`) or as their arrays stacked
(:class:`~silm.scene.SceneColumns`, one row an agent); both give the same predictions.

Legend: N agents, T history steps, M modes, F future steps.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from silm.checkpoint import default_checkpoint_path, file_sha256, load_checkpoint
from silm.cv import ConstantVelocityPredictor
from silm.features import SceneArrays, SceneBatch, collate
from silm.model import SILM
from silm.pose_rows import distinct_pose_rows_of, scene_pose
from silm.scene import (
    SceneColumns,
    SceneInput,
    ScenePrediction,
    aligned_columns,
    empty_prediction,
    scene_from_columns,
    scene_prediction,
)
from silm.traced import TracedSILM, load_or_trace

__all__ = ["Predictor", "SceneColumns", "SceneInput", "ScenePrediction"]

Method = Callable[[SceneBatch, torch.Tensor | None], tuple[torch.Tensor, ...]]
"""A batch (and its ``z_pose``, where the predictor encodes pose rows) -> (loc, probs)."""
PoseFn = Callable[..., torch.Tensor]
"""``pose_rows(xy, yaw, kp_xyz, kp_conf, agent_class)`` -> [R, D] (:meth:`SILM.pose_rows`)."""


def _traced_or_eager(model: SILM, checkpoint_sha256: str) -> TracedSILM | SILM:
    """The traced inference model (same outputs, faster, no GIL held; cached, see
    :mod:`silm.traced`), or, where this torch cannot trace it, the eager inference copy."""
    try:
        return load_or_trace(model, checkpoint_sha256)
    except Exception as err:  # torch raises several kinds; the eager copy gives the same outputs
        warnings.warn(
            f"SILM runs eagerly: tracing failed ({type(err).__name__}: {err})",
            RuntimeWarning,
            stacklevel=2,
        )
        return model.for_inference()


GROUP_SLACK = 1.05
"""Padding slack of a SILM checkpoint's forward passes (see :class:`Predictor`): on the
batches of a 60 s Protocol E replay, traced, one thread, 0.92x the time of one pass a
batch (slacks 1.0 to 1.2 all within 0.94x)."""


PAIR_BUDGET = 32 * 50 * 50
"""Most scenes x agents² of one forward pass: the attention tensors are [B, T, H, N, N], so
a batch of 32 scenes of 140 agents would hold several of ~50 MB each (the worker's memory
grew with the objects a frame); a group over the budget is split (one scene at least).
A batch of 32 scenes of up to 50 agents (Protocol E's) is one pass, as before; on the dense
Protocol E log (131 objects a frame) the worker's private memory went from 504 to 344 MB."""


class Predictor:
    """A batched predictor (SILM checkpoint or constant-velocity fallback) over scenes
    (SceneInputs or SceneColumns).

    ``group_slack``: scenes of one :meth:`predict` call are padded to a common agent
    count; with a slack, they are sorted by agent count and split into groups whose
    padded size (scenes x largest count) stays within ``group_slack`` x their real
    agent count, one forward pass a group (None: one forward pass for all).

    ``pose_rows``: the model's SI module on single rows (:meth:`SILM.pose_rows`); with it,
    every distinct (agent, step) row of one :meth:`predict` call is encoded once, not
    once per scene it is in (:mod:`silm.pose_rows`), and handed to ``method``.
    """

    def __init__(
        self,
        *,
        name: str,
        method: Method,
        history_steps: int,
        dt_s: float,
        future_steps: int,
        num_modes: int,
        checkpoint_sha256: str | None = None,
        config: dict[str, Any] | None = None,
        group_slack: float | None = None,
        prepare: Callable[[], None] | None = None,
        pose_rows: PoseFn | None = None,
    ) -> None:
        self.name = name
        self._pose_rows = pose_rows
        self.group_slack = group_slack
        self._prepare = prepare
        self.history_steps = history_steps
        self.dt_s = dt_s
        self.future_steps = future_steps
        self.num_modes = num_modes
        self.checkpoint_sha256 = checkpoint_sha256
        self._method = method
        self._config = dict(config or {})

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None) -> Predictor:
        """SILM from ``path`` (None: the bundled ApolloScape checkpoint)."""
        p = default_checkpoint_path() if path is None else Path(path)
        trained, meta = load_checkpoint(p)
        cfg, sha = trained.cfg, file_sha256(p)
        lock = threading.Lock()
        traced: list[TracedSILM | SILM] = []

        def prepare() -> None:
            with lock:  # traced once, on first use or by prepare(): off the load path
                if not traced:
                    traced.append(_traced_or_eager(trained, sha))

        def run(batch: SceneBatch, z_pose: torch.Tensor | None) -> tuple[torch.Tensor, ...]:
            prepare()
            out = traced[0](batch, z_pose)
            return out.loc, torch.softmax(out.logits, dim=-1)

        def pose_rows(*rows: torch.Tensor) -> torch.Tensor:
            prepare()
            return traced[0].pose_rows(*rows)

        name = "silm" if cfg.use_si else "silm-no-si"
        return cls(
            name=name,
            method=run,
            history_steps=cfg.history_steps,
            dt_s=cfg.dt_s,
            future_steps=cfg.future_steps,
            num_modes=cfg.num_modes,
            checkpoint_sha256=sha,
            config={**cfg.to_dict(), "checkpoint": str(p), "meta": meta},
            prepare=prepare,
            group_slack=GROUP_SLACK,
            pose_rows=pose_rows if cfg.use_si else None,
        )

    @staticmethod
    def constant_velocity(
        history_steps: int = 5, dt_s: float = 0.5, future_steps: int = 6, num_modes: int = 6
    ) -> ConstantVelocityPredictor:
        """The multimodal constant-velocity baseline (mode 0 is plain CV); no weights, no
        torch (:class:`silm.cv.ConstantVelocityPredictor`)."""
        return ConstantVelocityPredictor(history_steps, dt_s, future_steps, num_modes)

    def prepare(self) -> None:
        """Do the one-time set-up (tracing the network) now; else the first predict does it.

        A caller that predicts in a worker thread can run this there first, while it
        reads the log.
        """
        if self._prepare is not None:
            self._prepare()

    def config_dict(self) -> dict[str, Any]:
        return {"name": self.name, "checkpoint_sha256": self.checkpoint_sha256, **self._config}

    @torch.inference_mode()
    def predict(self, scenes: Sequence[SceneInput | SceneColumns]) -> list[ScenePrediction]:
        """Predict every scene jointly (batched forward passes over the non-empty scenes).

        A scene may be given as histories or as columns (a call may mix them); the
        predictions of one are those of the other, bit for bit.
        """
        cols = [aligned_columns(s, self.history_steps, self.dt_s) for s in scenes]
        arrays = [scene_from_columns(c) if c is not None else None for c in cols]
        real = [a for a in arrays if a is not None]
        encode = self._pose_encoder([c for c in cols if c is not None], real)
        done: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id(arrays) -> (loc, probs)
        for group in self._groups(real):
            batch = collate(group, future_steps=self.future_steps)
            loc, probs = self._method(batch, encode(group, batch) if encode else None)
            # numpy from here (the same float64 values): an eager torch op in the prediction
            # thread lets go of the GIL and must wait to get it back
            loc_np, probs_np = loc.numpy().astype(np.float64), probs.numpy().astype(np.float64)
            for j, g in enumerate(group):
                done[id(g)] = (loc_np[j, : g.num_agents], probs_np[j, : g.num_agents])
        out = []
        for s, a in zip(scenes, arrays, strict=True):
            if a is None:
                out.append(empty_prediction(s, self.num_modes, self.future_steps, self.dt_s))
            else:
                loc_a, p = done[id(a)]
                out.append(scene_prediction(a, loc_a, p, self.dt_s))
        return out

    def _pose_encoder(
        self, cols: list[SceneColumns], real: list[SceneArrays]
    ) -> Callable[[list[SceneArrays], SceneBatch], torch.Tensor] | None:
        """A group -> ``z_pose`` function over the distinct rows of all ``real`` scenes
        (their aligned columns ``cols``), encoded at once; None without ``pose_rows``."""
        if self._pose_rows is None or not real:
            return None

        def cat(name: str) -> np.ndarray:  # [H, ...]: the agents of all scenes, in order
            return np.concatenate([getattr(c, name) for c in cols])

        rows = distinct_pose_rows_of(
            xy=cat("xy_m"),
            yaw=cat("yaw_rad"),
            valid=cat("valid"),
            kp_xyz=cat("keypoints_xyz_m"),
            kp_conf=cat("keypoints_conf"),
            agent_class=cat("agent_class"),
        )
        z_rows = self._pose_rows(*rows.inputs()).numpy()  # [U, D]
        starts: dict[int, tuple[int, int]] = {}  # id(scene arrays) -> (first history, agents)
        first = 0
        for a in real:
            starts[id(a)] = (first, a.num_agents)
            first += a.num_agents

        def encode(group: list[SceneArrays], batch: SceneBatch) -> torch.Tensor:
            n = int(batch.valid.shape[1])
            return scene_pose(z_rows, rows.index, [starts[id(a)] for a in group], n)

        return encode

    def _groups(self, scenes: list[SceneArrays]) -> list[list[SceneArrays]]:
        """The forward passes of one call (see the class doc)."""
        return [part for g in self._slack_groups(scenes) for part in _within_budget(g)]

    def _slack_groups(self, scenes: list[SceneArrays]) -> list[list[SceneArrays]]:
        if self.group_slack is None or len(scenes) < 2:
            return [scenes] if scenes else []
        groups: list[list[SceneArrays]] = []
        cur: list[SceneArrays] = []
        agents = 0
        for a in sorted(scenes, key=lambda x: x.num_agents):  # stable: equal counts keep order
            n = a.num_agents
            if cur and (len(cur) + 1) * n > self.group_slack * (agents + n):
                groups.append(cur)
                cur, agents = [], 0
            cur.append(a)
            agents += n
        groups.append(cur)
        return groups


def _within_budget(group: list[SceneArrays]) -> list[list[SceneArrays]]:
    """``group`` (in order) cut into runs whose scenes x (largest agent count)² stay within
    :data:`PAIR_BUDGET`."""
    out: list[list[SceneArrays]] = []
    cur: list[SceneArrays] = []
    top = 0
    for a in group:
        n = max(top, a.num_agents)
        if cur and (len(cur) + 1) * n * n > PAIR_BUDGET:
            out.append(cur)
            cur, n = [], a.num_agents
        cur.append(a)
        top = n
    if cur:
        out.append(cur)
    return out
