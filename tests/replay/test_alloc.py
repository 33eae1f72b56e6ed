"""The allocator settings of a replay (replay.pipeline.alloc)."""

from __future__ import annotations

import ctypes
import subprocess
import sys

import pytest

from replay.pipeline import alloc


class _Mallinfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def _glibc() -> ctypes.CDLL | None:
    if alloc._mallopt() is None:
        return None
    libc = ctypes.CDLL("libc.so.6")
    if not hasattr(libc, "mallinfo2"):  # glibc < 2.33
        return None
    libc.mallinfo2.restype = _Mallinfo2
    libc.malloc.restype = ctypes.c_void_p
    libc.malloc.argtypes = (ctypes.c_size_t,)
    libc.free.argtypes = (ctypes.c_void_p,)
    return libc


_PROBE = """
import ctypes, sys
sys.path.insert(0, {root!r})
from tests.replay.test_alloc import _glibc
from replay.pipeline import alloc
libc = _glibc()
if {tune}:
    assert alloc.keep_freed_memory()
before = libc.mallinfo2().hblks
p = libc.malloc(8 * 1024 * 1024)  # above glibc's default mmap threshold (128 KB)
print(libc.mallinfo2().hblks - before)
libc.free(p)
"""


@pytest.mark.skipif(_glibc() is None, reason="needs glibc >= 2.33 (mallopt, mallinfo2)")
@pytest.mark.parametrize("tune, mmapped", [(False, 1), (True, 0)])
def test_big_blocks_come_from_the_heap_once_tuned(tune: bool, mmapped: int) -> None:
    # a fresh interpreter: the settings are per process and stay set
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(root=root, tune=tune)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert int(out.stdout.strip()) == mmapped


def test_applied_once_and_reported() -> None:
    first = alloc.keep_freed_memory()
    assert alloc.keep_freed_memory() is first
    assert first == (alloc._mallopt() is not None)
