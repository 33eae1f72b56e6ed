"""Dataset names -> window loaders and their timing (history, future, dt)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from silm import SILMError
from silm.features import SceneArrays


@dataclass(frozen=True)
class DatasetSpec:
    """Timing of a dataset's windows (becomes part of the model config)."""

    history_steps: int
    future_steps: int
    dt_s: float


SPECS: dict[str, DatasetSpec] = {
    "apolloscape": DatasetSpec(history_steps=5, future_steps=6, dt_s=0.5),
    "ethucy": DatasetSpec(history_steps=8, future_steps=12, dt_s=0.4),
    "generated": DatasetSpec(history_steps=5, future_steps=6, dt_s=0.5),
    "kitti": DatasetSpec(history_steps=5, future_steps=6, dt_s=0.5),
}
# each dataset's folder under a data root such as ../shared/data
FOLDERS: dict[str, str] = {
    "apolloscape": "apolloscape",
    "ethucy": "ethucy",
    "kitti": "kitti_tracking",
}


def spec(name: str) -> DatasetSpec:
    if name not in SPECS:
        raise SILMError(f"unknown dataset {name!r} (known: {', '.join(SPECS)})")
    return SPECS[name]


def resolve_data_dir(name: str, data: Path) -> Path:
    """``data`` itself, or its subfolder for ``name`` when ``data`` is a root holding it."""
    sub = Path(data) / FOLDERS.get(name, name)
    return sub if sub.is_dir() else Path(data)


def load_windows(
    name: str, data_dir: Path, split: str, test_scene: str | None = None
) -> list[SceneArrays]:
    """Windows of ``split`` (train, val, all) of dataset ``name`` under ``data_dir``."""
    spec(name)
    data_dir = resolve_data_dir(name, data_dir)
    if name == "apolloscape":
        from silm.datasets import apolloscape  # deferred: each reader (pyarrow, csv)

        return apolloscape.load_split(Path(data_dir), split)
    if name == "ethucy":
        from silm.datasets import ethucy  # deferred: each reader (pyarrow, csv)

        return ethucy.load_split(Path(data_dir), split, test_scene=test_scene)
    if name == "kitti":
        from silm.datasets import kitti  # deferred: each reader (pyarrow, csv)

        return kitti.load_split(Path(data_dir), split)
    from silm.datasets import generated  # deferred: each reader (pyarrow, csv)

    return generated.load_split(Path(data_dir), split)
