r"""Process-level settings that make CPU inference faster without changing what it computes.

Large tensors (a 1280x960 float map is 4.9 MB) are allocated with ``mmap`` by glibc and handed back to the kernel
when freed, so every call page-faults its feature maps in again: on the 2-core VM of docs/benchmarks.md a 3x3
convolution of a 1280x960 image spends 31 ms instead of 8.5 ms that way, 19,000 page faults per call.
:func:`warm_malloc` (called once by :class:`~kornia_sobelnet.SobelNetDesNet`) moves glibc's own dynamic threshold to
its 32 MiB ceiling, so blocks up to that size are reused; SobelNet's row strips keep its maps below it.
:func:`tune_malloc` sets fixed thresholds instead and keeps all freed memory in the process (what jemalloc /
tcmalloc do, and what Intel's PyTorch CPU tuning guide recommends); it is opt-in because it changes the whole
process's policy, not just this package's.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform

__all__ = ["tune_malloc", "warm_malloc"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_GLIBC_MMAP_THRESHOLD_MAX = 32 << 20  # DEFAULT_MMAP_THRESHOLD_MAX on 64-bit glibc
_warmed = False


def _libc():
    if platform.libc_ver()[0] != "glibc":
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c"))
    except (OSError, TypeError):
        return None


def warm_malloc() -> bool:
    """Raise glibc's *dynamic* mmap threshold to its 32 MiB ceiling, once per process.

    glibc serves blocks above its mmap threshold with ``mmap`` and returns them to the kernel when freed; the
    threshold starts at 128 KiB and rises to the size of the largest mmap-ed block the process has freed (up to
    32 MiB), the trim threshold to twice that. Until some large block has been freed, each call of the networks
    page-faults its feature maps in again: a 640x480 SobelNet ran 21 ms instead of 14 ms that way, depending on
    what the process had freed before (docs/benchmarks.md). Freeing one untouched 31 MiB block moves glibc's
    own heuristic to where it would end anyway; unlike :func:`tune_malloc` it sets no fixed policy, keeps at most
    64 MiB of freed memory in the process and is a no-op after the first call. :class:`SobelNetDesNet` calls it
    (``warm_malloc=False`` to opt out).

    Returns:
        True when the block was freed now, False after the first call and where the C library is not glibc.
    """
    global _warmed
    libc = None if _warmed else _libc()
    if libc is None:
        return False
    libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    libc.free(libc.malloc(_GLIBC_MMAP_THRESHOLD_MAX - (1 << 20)))  # untouched: no page is faulted in
    _warmed = True
    return True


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
    libc = _libc()
    mallopt = getattr(libc, "mallopt", None)
    if mallopt is None:
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold))) and bool(mallopt(_M_TRIM_THRESHOLD,
                                                                                   int(trim_threshold)))
