"""The predictor a run uses: loading it (a checkpoint or the constant-velocity baseline) and
where its forward passes run (a worker process forked to load it, a thread, or inline;
:mod:`replay.pipeline.worker`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from replay import ReplayError
from replay.pipeline.config import RunConfig
from replay.pipeline.stage import predictor_fn
from replay.pipeline.worker import Loaded, ProcessRunner, fork_available, fork_runner
from silm.cv import ConstantVelocityPredictor
from silm.scene import SceneInput


class ModelLoadError(ReplayError):
    """The predictor (checkpoint) could not be loaded."""


def load_predictor(cfg: RunConfig) -> Any:
    """The predictor a run uses: the CV baseline (``silm.cv``, no torch) or a checkpoint.

    Raises:
        ModelLoadError: the checkpoint is missing or unreadable.
    """
    if cfg.model == "cv":  # no torch (silm.cv)
        return ConstantVelocityPredictor()
    from silm.predictor import Predictor  # deferred: it imports torch, the CV baseline none

    if cfg.checkpoint is not None and not cfg.checkpoint.exists():
        raise ModelLoadError(f"{cfg.checkpoint}: checkpoint not found")
    try:
        return Predictor.from_checkpoint(cfg.checkpoint)
    except Exception as err:  # silm raises SILMError, torch raises RuntimeError/pickle errors
        where = cfg.checkpoint or "bundled checkpoint"
        raise ModelLoadError(f"{where}: could not load the model: {err}") from None


@dataclass(frozen=True)
class PredictorInfo:
    """What a run needs to know of a predictor that lives in the worker process."""

    name: str
    history_steps: int
    dt_s: float
    future_steps: int
    num_modes: int
    checkpoint_sha256: str
    config: dict[str, Any]

    @classmethod
    def of(cls, predictor: Any, model: str) -> PredictorInfo:
        return cls(
            getattr(predictor, "name", model),
            int(predictor.history_steps),
            float(predictor.dt_s),
            int(predictor.future_steps),
            int(predictor.num_modes),
            getattr(predictor, "checkpoint_sha256", "") or "",
            config_dict(predictor),
        )

    def config_dict(self) -> dict[str, Any]:
        return dict(self.config)


def load_in_worker(cfg: RunConfig) -> Loaded:
    """In the worker process: the predictor, its batch function, set-up and info."""
    predictor = load_predictor(cfg)
    return (
        predictor_fn(predictor, SceneInput),
        predictor.prepare,
        PredictorInfo.of(predictor, cfg.model),
    )


def fork_worker(cfg: RunConfig) -> tuple[ProcessRunner | None, str]:
    """The worker process, forked now to load the model while this process reads the log's
    definitions (None where the forward passes run elsewhere), and the stage's worker kind."""
    kind = worker_kind(cfg)
    if kind != "process":
        return None, kind
    runner = fork_runner(functools.partial(load_in_worker, cfg), one_torch_thread)
    return runner, "process" if runner is not None else "thread"


SWITCH_S = 0.0005
"""GIL switch interval while the forward passes run in a worker thread (Python's: 5 ms)."""


def worker_kind(cfg: RunConfig) -> str:
    """Where the forward passes run (``RunConfig.predict_worker``; CV inline)."""
    if cfg.model == "cv":
        return "none"
    if cfg.predict_worker == "auto":
        return "process" if fork_available() else "thread"
    return cfg.predict_worker


def one_torch_thread() -> None:
    """A worker process's torch set-up: one intra-op thread (the main thread has a core)."""
    torch_threads(1)


def torch_threads(n: int | None) -> int | None:
    """Set torch's intra-op threads to ``n`` (None: leave them); returns the previous count.

    With the forward passes in a background thread the main thread keeps one core
    busy; a second torch thread would only contend with it (on a loaded machine
    torch's spinning threads make a forward several times slower).
    """
    if n is None:
        return None
    import torch

    before = int(torch.get_num_threads())
    torch.set_num_threads(n)
    return before


def config_dict(predictor: Any) -> dict[str, Any]:
    """A predictor's configuration (empty when it has none it can give)."""
    fn = getattr(predictor, "config_dict", None)
    try:
        return dict(fn()) if callable(fn) else {}
    except Exception:  # a model without a serialisable config
        return {}
