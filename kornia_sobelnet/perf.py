r"""Process-level settings that make CPU inference faster without changing what it computes.

Large tensors (a 1280x960 float map is 4.9 MB) are allocated with ``mmap`` by glibc and handed back to the kernel
when freed, so every call page-faults its feature maps in again: on the 2-core VM of docs/benchmarks.md a 3x3
convolution of a 1280x960 image spends 31 ms instead of 8.5 ms that way, 19,000 page faults per call.
:func:`warm_malloc` (called once by ``SobelNetDesNet(realtime=True)``) moves glibc's own dynamic threshold to
its 32 MiB ceiling, so blocks up to that size are reused; SobelNet's row strips keep its maps below it.
:func:`tune_malloc` sets fixed thresholds instead and keeps all freed memory in the process (what jemalloc /
tcmalloc do, and what Intel's PyTorch CPU tuning guide recommends); it is opt-in because it changes the whole
process's policy, not just this package's.
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import ctypes.util
import platform
import statistics
import threading
import time

__all__ = ["ThreadPolicy", "tune_malloc", "warm_malloc"]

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
    64 MiB of freed memory in the process and is a no-op after the first call. ``SobelNetDesNet(realtime=True)``
    calls it (the command line does); a library user's process is left as it is otherwise.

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


class _Arms:
    """The thread-count choice for one image-size bucket (see :class:`ThreadPolicy`)."""

    def __init__(self, window: int = 8, explore_every: int = 24, max_interval: int = 384) -> None:
        self.window = int(window)
        self.explore_every = int(explore_every)
        self.max_interval = int(max_interval)
        self._interval = self.explore_every
        self._next = self.explore_every
        self._explored: tuple[int, int] | None = None  # (explored count, best before the try)
        self._best: int | None = None  # the last choice
        self._times: dict[int, collections.deque] = {}
        self._calls = 0
        self._tries = 0

    @staticmethod
    def candidates(n: int) -> list[int]:
        return sorted({n, max(1, n // 2), 1}, reverse=True)

    def _median(self, k: int) -> float:
        return statistics.median(self._times[k])

    def choose(self, n: int) -> int:
        """The thread count for the next call when the user's setting is ``n``."""
        cands = self.candidates(n)
        for k in cands:
            self._times.setdefault(k, collections.deque(maxlen=self.window))
        if len(self._times[n]) < 3:  # the user's count first: its first 3 timings (a cold first call among them)
            return n
        self._calls += 1
        known = [k for k in cands if self._times[k]]
        best = min(known, key=self._score)
        recheck = max(2, self.explore_every // 8)
        if self._explored is not None:  # the last call was a try: was it faster than the choice's median?
            k_try, before = self._explored
            promising = best != before or (self._times[k_try] and self._times[k_try][-1] < self._score(before))
            self._interval = self.explore_every if promising else min(2 * self._interval, self.max_interval)
            if promising and self._stalls(before):  # left a stalled count: the load may have been a burst
                self._interval = recheck
            self._next = self._calls + self._interval
            self._explored = None
        elif self._best is not None and best != self._best and self._stalls(self._best):
            self._interval = recheck  # the choice moved off a count that stalls: look back at it soon
            self._next = self._calls + recheck
        self._best = best
        untried = [k for k in cands if not self._times[k]]
        if len(cands) > 1 and (untried or self._calls >= self._next or self._stalls(best)):
            others = [k for k in cands if k != best]
            k = untried[0] if untried else others[self._tries % len(others)]
            self._tries += 1
            self._explored = (k, best)
            return k
        return best

    def _score(self, k: int) -> float:
        """Count ``k``'s recent median; a stalling count's is that of its last 3 calls (its older, fast ones no
        longer describe the machine)."""
        return statistics.median(list(self._times[k])[-3:]) if self._stalls(k) else self._median(k)

    def _stalls(self, k: int) -> bool:
        """Whether count ``k``'s last 3 calls all took over twice its fastest recent one: another process has
        taken a core (idle jitter stays well below that; a stalled parallel region costs 5-10x)."""
        t = self._times[k]
        return len(t) >= 3 and min(list(t)[-3:]) > 2.0 * min(t)

    def record(self, k: int, ms_per_mpx: float) -> None:
        self._times.setdefault(k, collections.deque(maxlen=self.window)).append(ms_per_mpx)


class ThreadPolicy:
    r"""Picks the intra-op thread count of each CPU call by measurement, so a busy machine does not stall it.

    Why: with 2 threads on 2 cores and one core taken by another process, every one of the ~100 short parallel
    regions of an extraction waits for the thread that the scheduler has parked behind the other process (an
    OpenMP region ends only when all its threads arrive): docs/benchmarks.md measured the default extraction at
    p50 137-270 ms that way, against 20-25 ms idle and 30-40 ms on one thread. ``OMP_WAIT_POLICY=PASSIVE`` helps
    under load but doubles the idle time and must be set before torch starts, so instead each call runs with one
    of the candidate counts (1, half, all of ``torch.get_num_threads()``), timed per megapixel, and the policy
    keeps the one with the lowest recent median: all threads on an idle machine, fewer when other processes run.
    The chosen count's own timings move the choice as soon as it slows down; to notice that another count became
    faster, one call tries it after ``explore_every`` calls; the interval doubles (up to ``max_interval``) each
    time a try is slower than the current choice and falls back to ``explore_every`` when it is faster, so a steady
    machine pays for very few slow calls and a machine that became idle again is noticed within a few tries.
    The policy starts with the user's count: 3 calls, then one call of each other count (a machine loaded from the
    start switches after 4 calls, an idle one pays for one slower call per image size), and it tries another count
    at once when the chosen one stalls: its last 3 calls each took over twice its fastest recent call. A count left
    because it stalled is tried again after ``explore_every // 8`` calls (then at doubling intervals while it stays
    slow), so a burst of load costs a few calls on fewer threads, not ``explore_every``.
    The user's ``torch.get_num_threads()`` is restored after every call. Calls from several Python threads
    at once are safe: the thread count is process-wide, so one call at a time runs under the policy and the others
    run with the count as it is, unrecorded.

    Timings are kept per image size (pixel counts within a factor of 2 share them), since the best count depends
    on the size.

    Args:
        window: recent timings kept per candidate (the median of these decides).
        explore_every: calls between two tries of a non-best candidate.
    """

    def __init__(self, window: int = 8, explore_every: int = 24, max_interval: int = 384) -> None:
        self._args = (window, explore_every, max_interval)
        self._buckets: dict[int, _Arms] = {}
        self._lock = threading.Lock()

    @staticmethod
    def candidates(n: int) -> list[int]:
        """The thread counts tried when the user's setting is ``n``: all, half, one."""
        return _Arms.candidates(n)

    def _arms(self, pixels: int) -> _Arms:
        b = max(0, int(pixels)).bit_length()
        if b not in self._buckets:
            self._buckets[b] = _Arms(*self._args)
        return self._buckets[b]

    def choose(self, n: int, pixels: int = 0) -> int:
        """The thread count for the next call on ``pixels`` pixels when the user's setting is ``n``."""
        return self._arms(pixels).choose(n)

    def record(self, k: int, ms_per_mpx: float, pixels: int = 0) -> None:
        self._arms(pixels).record(k, ms_per_mpx)

    @property
    def _times(self) -> dict[int, collections.deque]:  # all buckets' timings (for inspection and tests)
        out: dict[int, collections.deque] = {}
        for arms in self._buckets.values():
            for k, d in arms._times.items():
                out.setdefault(k, collections.deque()).extend(d)
        return out

    @contextlib.contextmanager
    def __call__(self, pixels: int):
        """Run the block with the chosen thread count and record its time (nested blocks run as they are)."""
        import torch

        if not self._lock.acquire(blocking=False):  # nested, or another Python thread is in: run as it is
            yield
            return
        try:
            user = torch.get_num_threads()
            k = self.choose(user, pixels)
            if k != user:
                torch.set_num_threads(k)
            t0 = time.perf_counter()
            try:
                yield
            finally:
                dt = time.perf_counter() - t0
                if k != user:
                    torch.set_num_threads(user)
            self.record(k, 1e3 * dt / max(pixels / 1e6, 1e-3), pixels)
        finally:
            self._lock.release()
