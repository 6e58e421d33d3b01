r"""Process-level settings that make CPU inference faster without changing what it computes.

Large tensors (a 1280x960 float map is 4.9 MB) are allocated with ``mmap`` by glibc and handed back to the kernel
when freed, so every call page-faults its feature maps in again: on the 2-core VM of docs/benchmarks.md a 3x3
convolution of a 1280x960 image spends 31 ms instead of 8.5 ms that way, 19,000 page faults per call.
:func:`tune_malloc` keeps freed memory in the process instead (what jemalloc / tcmalloc do, and what Intel's
PyTorch CPU tuning guide recommends); it is opt-in because it changes the whole process, not just this package.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["tune_malloc"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def tune_malloc(mmap_threshold: int = 1 << 30, trim_threshold: int = (1 << 31) - 1) -> bool:
    """Raise glibc's mmap and trim thresholds (``mallopt``) so freed tensors are reused, not page-faulted again.

    The process keeps up to ``trim_threshold`` bytes of freed memory for later allocations (its peak RSS does not
    shrink back). Equivalent to starting Python with
    ``GLIBC_TUNABLES=glibc.malloc.mmap_threshold=...:glibc.malloc.trim_threshold=...``.

    Returns:
        True when both settings were applied, False where the C library is not glibc (macOS, Windows, musl).

    Example:
        >>> from kornia_sobelnet.perf import tune_malloc
        >>> tune_malloc() in (True, False)
        True
    """
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold))) and bool(mallopt(_M_TRIM_THRESHOLD,
                                                                                   int(trim_threshold)))
