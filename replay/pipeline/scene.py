"""A prediction time's scene and the batch it is predicted in: what the prediction stage
(:mod:`replay.pipeline.stage`) and its runners (:mod:`replay.pipeline.worker`) share.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from replay.encode.score_values import AgentScore
from tracking.types import AgentHistory, EgoPose

FloatArray = npt.NDArray[np.float64]


@dataclass
class Scene:
    """One prediction time and everything known about it.

    Attributes:
        t_ns: prediction time (header-stamp clock).
        log_time_ns: log time to write its messages at (stamp + the log's stamp offset).
        histories: confirmed tracks alive at ``t_ns`` (valid current step).
        ego: ego pose at ``t_ns``, if known.
        xy_map: [N, M, F, 2] predicted futures, once predicted.
        probs: [N, M] mode probabilities, once predicted.
        scores: scored agents, once scored.
        existence: track id -> the track's existence probability at ``t_ns``.
    """

    t_ns: int
    log_time_ns: int
    histories: list[AgentHistory]
    ego: EgoPose | None
    xy_map: FloatArray | None = None
    probs: FloatArray | None = None
    scores: list[AgentScore] = field(default_factory=list)
    job: Job | None = None
    existence: dict[int, float] | None = None

    def predicted(self) -> bool:
        """True when the prediction is in (or its worker has finished)."""
        return self.xy_map is not None or (self.job is not None and self.job.future.done())

    def resolve(self) -> None:
        """Wait for this scene's batch (if it runs in the background); re-raises its error."""
        if self.xy_map is None and self.job is not None:
            self.job.assign()


Prediction = tuple[FloatArray, FloatArray]
"""One scene's predicted futures: xy_map [N, M, F, 2] and probs [N, M]."""
PredictFn = Callable[[Sequence[Scene]], list[Prediction]]


@dataclass
class Job:
    """One batch whose forward pass runs in the background worker."""

    scenes: list[Scene]
    future: Future[list[Prediction]]

    def assign(self) -> None:
        """Wait for the result and hand every scene of the batch its arrays."""
        for scene, (xy, pr) in zip(self.scenes, self.future.result(), strict=True):
            scene.xy_map, scene.probs, scene.job = xy, pr, None
