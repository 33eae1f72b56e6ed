"""Session set-up for every test: traced SILM models are cached in a temporary directory."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest


@pytest.fixture(autouse=True, scope="session")
def _silm_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Keep :mod:`silm.traced`'s cache out of the user's home (subprocesses inherit it)."""
    before = os.environ.get("SILM_CACHE_DIR")
    os.environ["SILM_CACHE_DIR"] = str(tmp_path_factory.mktemp("silm-cache"))
    yield
    if before is None:
        os.environ.pop("SILM_CACHE_DIR", None)
    else:
        os.environ["SILM_CACHE_DIR"] = before
