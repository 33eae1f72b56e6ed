"""The run's output helpers: the input's SHA-256 fed by the chunk reader."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from replay.pipeline.output import FedFileHash, file_sha256


def _file(tmp_path: Path, size: int) -> tuple[Path, bytes]:
    data = os.urandom(size)
    p = tmp_path / "in.bin"
    p.write_bytes(data)
    return p, data


@pytest.mark.parametrize("seed", range(12))
def test_fed_hash_is_the_files_sha256_whatever_is_fed(tmp_path: Path, seed: int) -> None:
    """Ranges fed in order with gaps, out of order, overlapping, repeated, or none at all."""
    rng = np.random.default_rng(seed)
    size = int(rng.integers(0, 3 * (1 << 22)))  # up to 12 MB: reads of several pieces
    path, data = _file(tmp_path, size)
    cuts = np.sort(rng.integers(0, size + 1, size=int(rng.integers(0, 20)))).tolist()
    ranges = [(a, b) for a, b in zip([0, *cuts], [*cuts, size], strict=True) if b > a]
    fed = [r for r in ranges if rng.random() < 0.6]  # the rest is read by the hash itself
    if seed % 3 == 1:
        rng.shuffle(fed)  # a reader whose order is not the file's
    if seed % 3 == 2 and fed:
        a, b = fed[0]
        fed += [(a, b), (max(0, a - 7), min(size, b + 11))]  # repeats and overlaps
    h = FedFileHash(path)
    for a, b in fed:
        h.feed(a, data[a:b])
    want = hashlib.sha256(data).hexdigest()
    assert h.result() == want == file_sha256([path])


def test_fed_hash_hashes_the_fed_bytes(tmp_path: Path) -> None:
    """A fed range is not read again: the bytes handed over are the ones hashed."""
    path, data = _file(tmp_path, 1000)
    h = FedFileHash(path)
    h.feed(100, b"x" * 200)
    assert h.result() == hashlib.sha256(data[:100] + b"x" * 200 + data[300:]).hexdigest()


def test_fed_hash_cancel_and_errors(tmp_path: Path) -> None:
    path, _ = _file(tmp_path, 1 << 20)
    h = FedFileHash(path)
    h.feed(0, b"\0" * 10)
    h.cancel()  # returns: the worker stopped
    missing = FedFileHash(tmp_path / "gone.bin")
    with pytest.raises(FileNotFoundError):
        missing.result()
