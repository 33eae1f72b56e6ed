"""glibc malloc settings for a replay: freed buffers are reused, not handed back to the kernel.

A replay allocates and frees the same large buffers over and over: decompressed
chunks (~4 MB each), the forward passes' activations, the output's message
blocks. glibc serves blocks above its mmap threshold (128 KB, raised
adaptively up to 32 MB) with fresh ``mmap`` calls and returns heap tops above
its trim threshold to the kernel, so the same memory is faulted in again and
again; a first-touch page fault is slow on a virtual machine. Here the
thresholds are set once for the process: blocks up to 32 MB come from the
heap, and up to 256 MB of freed heap top is kept for reuse.

This changes how the process's memory is managed from then on (it is a
per-process setting); peak memory is unchanged, as the freed memory is reused
at the same high-water mark (Protocol E measures it). Where the C library is
not glibc, nothing is done.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
import threading
from collections.abc import Callable

M_TRIM_THRESHOLD = -1
"""``mallopt`` parameter: heap top kept before it is returned to the kernel (bytes)."""
M_MMAP_THRESHOLD = -3
"""``mallopt`` parameter: smallest block served by its own ``mmap`` (bytes; glibc's maximum is
32 MB on 64-bit)."""

MMAP_THRESHOLD_B = 32 * 1024 * 1024
TRIM_THRESHOLD_B = 256 * 1024 * 1024

_lock = threading.Lock()
_applied: list[bool] = []


def _mallopt() -> Callable[[int, int], int] | None:
    """glibc's ``mallopt``, or None (another C library, or none found)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        gnu_get_libc_version = libc.gnu_get_libc_version  # glibc only
        fn = libc.mallopt
    except (OSError, AttributeError):
        return None
    gnu_get_libc_version.restype = ctypes.c_char_p
    fn.argtypes = (ctypes.c_int, ctypes.c_int)
    fn.restype = ctypes.c_int
    return fn


def keep_freed_memory() -> bool:
    """Set the thresholds (see the module doc) once per process; True when they are set."""
    with _lock:
        if not _applied:
            fn = _mallopt()
            ok = (
                fn is not None
                and bool(fn(M_MMAP_THRESHOLD, MMAP_THRESHOLD_B))
                and bool(fn(M_TRIM_THRESHOLD, TRIM_THRESHOLD_B))
            )
            _applied.append(ok)
        return _applied[0]
