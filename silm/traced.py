"""SILM inference traced to TorchScript, and a cache of traced models.

A traced call runs in C++ without holding the GIL, so a forward pass in a worker
thread does not wait for a busy Python thread between its operations, and it skips
Python's per-operation overhead; the outputs are the eager model's (a test checks
several shapes). Tracing takes about 0.2 s of Python, which in a replay competes
with the main thread for the GIL; loading a traced model takes a few hundredths of
a second. :func:`load_or_trace` therefore keeps each traced model in a cache
directory, keyed by the checkpoint's SHA-256, the network's source files and the
torch version, and traces only on a miss.

The cache: ``$SILM_CACHE_DIR`` if set (empty: no cache), else
``$XDG_CACHE_HOME/silm-replay/traced`` (``~/.cache`` by default). A file that
cannot be read or written there is traced again, never fatal.

Legend: B scenes, N agents, T history steps, K keypoints.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import torch
from torch import nn

from silm import SILMError
from silm.config import SILMConfig
from silm.features import SceneBatch
from silm.model import SILM
from silm.modules.decoder import ModelOutput

# TorchScript is deprecated in torch 2.x in favour of torch.compile/export, which here
# compile for tens of seconds (export alone still runs Python per operation). Filtered
# once, by message, rather than per call: warnings.catch_warnings is not thread-safe
# and tracing runs in the prediction thread.
warnings.filterwarnings(
    "ignore", message=r"`torch\.jit\.\w+` is deprecated", category=DeprecationWarning
)

_SILM_DIR = Path(__file__).resolve().parent
_KEY_FILE = "silm_trace_key"
"""Name of the extra file in a saved trace that holds its cache key."""


class _TensorInputs(nn.Module):
    """SILM over the plain tensors of a :class:`SceneBatch` that inference reads (to trace).

    Models with SI are traced as three methods: ``batch_pose`` (the SI module on a
    batch), ``pose_rows`` (on single rows, :meth:`SILM.pose_rows`) and
    ``forward_with_pose`` (the network given the SI output); models without, as ``forward``.
    """

    def __init__(self, model: SILM) -> None:
        super().__init__()
        self.model = model

    def forward(
        self,
        agent_class: torch.Tensor,  # [B, N] long
        xy: torch.Tensor,  # [B, N, T, 2]
        vel: torch.Tensor,  # [B, N, T, 2]
        yaw: torch.Tensor,  # [B, N, T]
        valid: torch.Tensor,  # [B, N, T] bool
        kp_xyz: torch.Tensor,  # [B, N, T, K, 3]
        kp_conf: torch.Tensor,  # [B, N, T, K]
        agent_mask: torch.Tensor,  # [B, N] bool
    ) -> tuple[torch.Tensor, ...]:
        batch = _batch(agent_class, xy, vel, yaw, valid, kp_xyz, kp_conf, agent_mask)
        return _flat(self.model(batch))

    def forward_with_pose(
        self,
        agent_class: torch.Tensor,
        xy: torch.Tensor,
        vel: torch.Tensor,
        yaw: torch.Tensor,
        valid: torch.Tensor,
        kp_xyz: torch.Tensor,
        kp_conf: torch.Tensor,
        agent_mask: torch.Tensor,
        z_pose: torch.Tensor,  # [B, N, T, D]
    ) -> tuple[torch.Tensor, ...]:
        batch = _batch(agent_class, xy, vel, yaw, valid, kp_xyz, kp_conf, agent_mask)
        return _flat(self.model(batch, z_pose))

    def batch_pose(
        self,
        agent_class: torch.Tensor,
        xy: torch.Tensor,
        yaw: torch.Tensor,
        valid: torch.Tensor,
        kp_xyz: torch.Tensor,
        kp_conf: torch.Tensor,
        agent_mask: torch.Tensor,
    ) -> torch.Tensor:
        vel = xy  # not read by the SI module
        batch = _batch(agent_class, xy, vel, yaw, valid, kp_xyz, kp_conf, agent_mask)
        return self.model.batch_pose(batch)  # [B, N, T, D]

    def pose_rows(
        self,
        xy: torch.Tensor,  # [R, 2] float64
        yaw: torch.Tensor,  # [R] float64
        kp_xyz: torch.Tensor,  # [R, K, 3] float64
        kp_conf: torch.Tensor,  # [R, K] float64
        agent_class: torch.Tensor,  # [R] long
    ) -> torch.Tensor:
        return self.model.pose_rows(xy, yaw, kp_xyz, kp_conf, agent_class)  # [R, D]


def _batch(
    agent_class: torch.Tensor,
    xy: torch.Tensor,
    vel: torch.Tensor,
    yaw: torch.Tensor,
    valid: torch.Tensor,
    kp_xyz: torch.Tensor,
    kp_conf: torch.Tensor,
    agent_mask: torch.Tensor,
) -> SceneBatch:
    none = agent_mask[:, :, None].expand(-1, -1, 0)  # [B, N, 0]: no future in inference
    return SceneBatch(
        agent_class=agent_class,
        xy=xy,
        vel=vel,
        yaw=yaw,
        valid=valid,
        kp_xyz=kp_xyz,
        kp_conf=kp_conf,
        fut_xy=none[..., None].expand(-1, -1, -1, 2).to(xy.dtype),
        fut_valid=none,
        scored=agent_mask,
        agent_mask=agent_mask,
    )


def _flat(out: ModelOutput) -> tuple[torch.Tensor, ...]:
    if out.scale_yaw is None:
        return out.loc, out.scale, out.logits
    return out.loc, out.scale, out.logits, out.scale_yaw


def _example_batch(cfg: SILMConfig, b: int = 2, n: int = 3) -> SceneBatch:
    """A small random batch of the model's shapes (some steps and one agent invalid)."""
    g = torch.Generator().manual_seed(0)
    t, k = cfg.history_steps, cfg.num_keypoints
    valid = torch.ones(b, n, t, dtype=torch.bool)
    valid[0, 0, 0] = False
    mask = torch.ones(b, n, dtype=torch.bool)
    mask[-1, -1] = False
    return SceneBatch(
        agent_class=torch.arange(b * n).remainder(cfg.num_classes).view(b, n),
        xy=torch.randn(b, n, t, 2, generator=g) * 10.0,
        vel=torch.randn(b, n, t, 2, generator=g),
        yaw=torch.randn(b, n, t, generator=g),
        valid=valid,
        kp_xyz=torch.randn(b, n, t, k, 3, generator=g),
        kp_conf=torch.rand(b, n, t, k, generator=g),
        fut_xy=torch.zeros(b, n, cfg.future_steps, 2),
        fut_valid=torch.zeros(b, n, cfg.future_steps, dtype=torch.bool),
        scored=mask,
        agent_mask=mask,
    )


def _example_rows(ex: SceneBatch) -> tuple[torch.Tensor, ...]:
    """The valid (agent, step) rows of ``ex`` as :meth:`SILM.pose_rows` takes them (float64)."""
    keep = (ex.valid & ex.agent_mask[:, :, None]).reshape(-1)
    b, n, t = ex.valid.shape
    cls = ex.agent_class[:, :, None].expand(b, n, t).reshape(-1)
    return (
        ex.xy.reshape(-1, 2)[keep].double(),
        ex.yaw.reshape(-1)[keep].double(),
        ex.kp_xyz.reshape(b * n * t, -1, 3)[keep].double(),
        ex.kp_conf.reshape(b * n * t, -1)[keep].double(),
        cls[keep],
    )


class TracedSILM:
    """A traced inference model called like :class:`SILM`: ``model(batch)``,
    ``model(batch, z_pose)`` and ``model.pose_rows(...)`` (where the model has SI).

    It runs without TorchScript's profiling executor, whose first calls per shape are
    slow and which gains nothing here (no fusion on CPU).
    """

    def __init__(self, module: torch.jit.ScriptModule) -> None:
        self._module = module
        self.has_pose = hasattr(module, "forward_with_pose")

    def __call__(self, batch: SceneBatch, z_pose: torch.Tensor | None = None) -> ModelOutput:
        args = (
            batch.agent_class,
            batch.xy,
            batch.vel,
            batch.yaw,
            batch.valid,
            batch.kp_xyz,
            batch.kp_conf,
            batch.agent_mask,
        )
        with torch.inference_mode(), torch.jit.optimized_execution(False):
            if not self.has_pose:
                out = self._module(*args)
            else:
                if z_pose is None:
                    z_pose = self._module.batch_pose(
                        batch.agent_class,
                        batch.xy,
                        batch.yaw,
                        batch.valid,
                        batch.kp_xyz,
                        batch.kp_conf,
                        batch.agent_mask,
                    )
                out = self._module.forward_with_pose(*args, z_pose)
        return ModelOutput(*out)

    def pose_rows(
        self,
        xy: torch.Tensor,
        yaw: torch.Tensor,
        kp_xyz: torch.Tensor,
        kp_conf: torch.Tensor,
        agent_class: torch.Tensor,
    ) -> torch.Tensor:
        """:meth:`SILM.pose_rows`, traced (for float64 rows)."""
        if not self.has_pose:
            raise SILMError("this model has no subjective intent module (use_si=False)")
        with torch.inference_mode(), torch.jit.optimized_execution(False):
            out: torch.Tensor = self._module.pose_rows(xy, yaw, kp_xyz, kp_conf, agent_class)
        return out


def _trace(model: SILM) -> torch.jit.ScriptModule:
    fast = model.for_inference()
    ex = _example_batch(model.cfg)
    args = (ex.agent_class, ex.xy, ex.vel, ex.yaw, ex.valid, ex.kp_xyz, ex.kp_conf, ex.agent_mask)
    # with SI, only the methods the callers use are traced (each one's graph adds to the
    # time a cached trace takes to load): SI on a batch or on rows, the network given it
    methods: dict[str, tuple[torch.Tensor, ...]] = {} if fast.si is not None else {"forward": args}
    with torch.inference_mode(), torch.jit.optimized_execution(False):
        if fast.si is not None:
            rows = _example_rows(ex)
            z_pose = fast.batch_pose(ex)
            methods["forward_with_pose"] = (*args, z_pose)
            methods["pose_rows"] = rows
            methods["batch_pose"] = (
                ex.agent_class,
                ex.xy,
                ex.yaw,
                ex.valid,
                ex.kp_xyz,
                ex.kp_conf,
                ex.agent_mask,
            )
        traced: torch.jit.ScriptModule = torch.jit.trace_module(
            _TensorInputs(fast), methods, check_trace=False
        )
    return traced


def trace_for_inference(model: SILM) -> TracedSILM:
    """``model`` (its :meth:`SILM.for_inference` copy) traced to TorchScript (see the module
    doc); the same outputs as the eager model for any number of scenes and agents.

    A model whose weights change must be traced again.

    Raises:
        RuntimeError: (or another torch error) where this torch build cannot trace.
    """
    return TracedSILM(_trace(model))


def source_digest() -> str:
    """SHA-256 of the network's source files (everything under ``silm/`` a forward pass runs)."""
    h = hashlib.sha256(torch.__version__.encode())
    files = [_SILM_DIR / n for n in ("config.py", "features.py", "model.py", "traced.py")]
    files += sorted((_SILM_DIR / "modules").glob("*.py")) + sorted(
        (_SILM_DIR / "layers").glob("*.py")
    )
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def cache_dir() -> Path | None:
    """Where traced models are kept (see the module doc); None: no cache."""
    env = os.environ.get("SILM_CACHE_DIR")
    if env is not None:
        return Path(env) if env else None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "silm-replay" / "traced"


def load_or_trace(model: SILM, checkpoint_sha256: str) -> TracedSILM:
    """The traced inference model of a checkpoint: from the cache, or traced (and cached).

    Args:
        model: the checkpoint's model.
        checkpoint_sha256: SHA-256 of the checkpoint file ``model`` was loaded from.

    Raises:
        RuntimeError: (or another torch error) where this torch build cannot trace.
    """
    key = hashlib.sha256(f"{checkpoint_sha256}:{source_digest()}".encode()).hexdigest()
    where = cache_dir()
    path = where / f"{key[:32]}.pt" if where is not None else None
    if path is not None and path.exists():
        extra = {_KEY_FILE: ""}
        try:
            loaded = torch.jit.load(str(path), _extra_files=extra)
            stored = extra[_KEY_FILE]
            if (stored.decode() if isinstance(stored, bytes) else stored) == key:
                return TracedSILM(loaded)
        except Exception:  # unreadable or from another torch: traced again below
            pass
    traced = _trace(model)
    if path is not None:
        _save(traced, path, key)
    return TracedSILM(traced)


def _save(traced: torch.jit.ScriptModule, path: Path, key: str) -> None:
    """Write ``traced`` to ``path`` through a temporary file; a failure only skips the cache."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        try:
            torch.jit.save(traced, tmp, _extra_files={_KEY_FILE: key})
            os.replace(tmp, path)
        finally:
            Path(tmp).unlink(missing_ok=True)
    except (OSError, RuntimeError):
        pass
