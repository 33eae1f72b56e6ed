"""The run's output helpers: the input's SHA-256, hashed in a thread of its own."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest

from replay.pipeline.output import BackgroundHash, file_sha256


@pytest.mark.parametrize("size", [0, 1000, 3 * (1 << 22) + 17])
def test_background_hash_is_the_files_sha256(tmp_path: Path, size: int) -> None:
    data = os.urandom(size)
    path = tmp_path / "in.bin"
    path.write_bytes(data)
    assert (
        BackgroundHash([path]).result() == hashlib.sha256(data).hexdigest() == file_sha256([path])
    )


def test_background_hash_cancel_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "in.bin"
    path.write_bytes(os.urandom(1 << 20))
    BackgroundHash([path]).cancel()  # returns: the worker stopped
    with pytest.raises(FileNotFoundError):
        BackgroundHash([tmp_path / "gone.bin"]).result()
