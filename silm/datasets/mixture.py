"""Training windows of several datasets, drawn by weight: a fresh draw every epoch."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from silm import SILMError
from silm.features import SceneArrays


@dataclass(frozen=True)
class Source:
    """One dataset's training windows and its sampling weight."""

    name: str
    scenes: Sequence[SceneArrays]
    weight: float


class Mixture:
    """An epoch of ``epoch_size`` windows (default: all sources' windows), each source's
    share of it proportional to its weight; a source drawn beyond its size repeats windows
    (whole passes in a new order, then a partial one)."""

    def __init__(self, sources: Sequence[Source], epoch_size: int | None = None) -> None:
        if not sources:
            raise SILMError("a mixture needs at least one dataset")
        for s in sources:
            if not s.scenes:
                raise SILMError(f"dataset {s.name}: no training windows")
            if not (s.weight > 0 and np.isfinite(s.weight)):
                raise SILMError(f"dataset {s.name}: weight must be > 0, got {s.weight}")
        self.sources = tuple(sources)
        self.epoch_size = sum(len(s.scenes) for s in sources) if epoch_size is None else epoch_size
        if self.epoch_size < 1:
            raise SILMError(f"epoch size must be >= 1, got {self.epoch_size}")

    def __len__(self) -> int:
        return self.epoch_size

    def counts(self) -> list[int]:
        """Windows drawn from each source per epoch (largest remainder: they sum to the size)."""
        w = np.array([s.weight for s in self.sources], dtype=np.float64)
        exact = self.epoch_size * w / w.sum()
        out = np.floor(exact).astype(np.int64)
        short = self.epoch_size - int(out.sum())
        out[np.argsort(-(exact - out), kind="stable")[:short]] += 1
        return out.tolist()

    def draw(self, rng: np.random.Generator) -> list[SceneArrays]:
        """One epoch's windows, source by source (the batcher shuffles them)."""
        out: list[SceneArrays] = []
        for source, n in zip(self.sources, self.counts(), strict=True):
            size = len(source.scenes)
            whole, rest = divmod(n, size)
            idx = [rng.permutation(size) for _ in range(whole)]
            idx.append(rng.choice(size, size=rest, replace=False))
            out.extend(source.scenes[int(i)] for i in np.concatenate(idx))
        return out
