"""Checkpoints: the config inside, the model rebuilt from it. The only ``torch.load``."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch

from silm import SILMError
from silm.config import SILMConfig
from silm.model import SILM

FORMAT_VERSION = 1
DEFAULT_NAME = "silm_apolloscape.pt"


def default_checkpoint_path() -> Path:
    """The bundled ApolloScape checkpoint (``silm/checkpoints/silm_apolloscape.pt``)."""
    return Path(__file__).resolve().parent / "checkpoints" / DEFAULT_NAME


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_checkpoint(
    path: Path,
    model: SILM,
    *,
    meta: dict[str, Any] | None = None,
    train_state: dict[str, Any] | None = None,
) -> None:
    """Write the model weights, its config and metadata (plus optimiser state to resume)."""
    payload: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "config": model.cfg.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "meta": dict(meta or {}),
    }
    if train_state is not None:
        payload["train_state"] = train_state
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        torch.save(payload, tmp)
        tmp.replace(path)
    except OSError as err:
        raise SILMError(f"could not write checkpoint {path}: {err}") from None


def load_payload(path: Path) -> dict[str, Any]:
    """The raw checkpoint dictionary (weights only; no code is unpickled)."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError) as err:
        raise SILMError(f"could not read checkpoint {path}: {err}") from None
    if not isinstance(payload, dict) or payload.get("format_version") != FORMAT_VERSION:
        raise SILMError(f"{path}: not a SILM checkpoint of format {FORMAT_VERSION}")
    return payload


def load_checkpoint(path: Path | None = None) -> tuple[SILM, dict[str, Any]]:
    """(model in eval mode, metadata) from ``path`` (default: the bundled checkpoint)."""
    path = default_checkpoint_path() if path is None else Path(path)
    payload = load_payload(path)
    cfg = SILMConfig.from_dict(payload["config"])
    model = SILM(cfg)
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as err:
        raise SILMError(f"{path}: weights do not match the saved config: {err}") from None
    model.eval()
    return model, dict(payload.get("meta", {}))
