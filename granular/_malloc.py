"""Keep freed memory in the process: the per-block analysis then reuses its buffers.

Every call of the per-block analysis program (``analysis.block_program``) asks the C
allocator for its working memory, about 110 MB at N = 500 (a dozen fields of
N_Δ × N × d doubles), and frees it at the end. glibc's ``malloc`` serves a request
that large with a fresh ``mmap`` and returns it with ``munmap``, so every block
touched 27 000 new pages, each a page fault and a page of zeros from the kernel:
about a third of the block's time at N = 500 (docs/performance.md, "Analysis:
seconds per block"). XLA's worker threads allocate from glibc's per-thread arenas,
which cannot hold a request that large and fall back to ``mmap`` whatever the
thresholds.

:func:`keep_freed_memory` therefore sets, through ``mallopt(3)``:

* ``M_ARENA_MAX = 1``: one arena, the main heap, for every thread;
* ``M_MMAP_MAX = 0``: large requests come from the heap too, not from ``mmap``;
* ``M_TRIM_THRESHOLD`` = 2 GiB: freed memory at the top of the heap is kept (up to
  2 GiB) for the next request instead of being handed back to the kernel.

The process then keeps the memory of its largest block analysis for the rest of
the run, which it needs again at the next block anyway. It is called by
``granular/__init__.py`` before JAX is imported (JAX starts XLA's threads). Only
glibc has these options; elsewhere, or with ``GRANULAR_KEEP_MEMORY=0``, nothing is
changed. Results do not depend on it, only the time.

The peak memory of a block analysis stays as it was: 18.3 fields of N_Δ × N × d
doubles at N = 8000 with these settings, fresh blocks one after the other, against
18.1 for the earlier code with glibc's defaults (``streaming.BLOCK_PROGRAM_FIELDS``
= 19 holds). A run with the multiple-tau correlator, chosen where memory is short,
goes back to glibc's defaults (:func:`return_freed_memory`): its memory figures
were measured with them.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os

__all__ = ["keep_freed_memory", "return_freed_memory", "KEEP_MEMORY_ENV"]

#: Environment variable that turns the allocator settings off ("0", "off", "no", "false").
KEEP_MEMORY_ENV = "GRANULAR_KEEP_MEMORY"
_OFF = ("0", "off", "no", "false", "none")

# mallopt(3) parameter numbers of glibc's malloc.h
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_M_ARENA_MAX = -8
#: Free memory at the top of the heap kept for reuse, in bytes (mallopt takes a C int).
TRIM_THRESHOLD_BYTES = 2**31 - 1
#: glibc's own values (malloc.h: DEFAULT_MMAP_MAX, DEFAULT_TRIM_THRESHOLD), restored by return_freed_memory.
GLIBC_MMAP_MAX = 65536
GLIBC_TRIM_THRESHOLD_BYTES = 128 * 1024

_applied: bool | None = None


def keep_freed_memory() -> bool:
    """Set glibc's allocator to reuse freed memory (module docstring); return whether it is set.

    Idempotent. Returns False, changing nothing, where the C library is not glibc,
    or when ``$GRANULAR_KEEP_MEMORY`` turns it off.
    """
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if os.environ.get(KEEP_MEMORY_ENV, "1").strip().lower() in _OFF:
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # noqa: B018  (glibc only: raises AttributeError elsewhere)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = all(mallopt(param, value) == 1 for param, value in (
        (_M_ARENA_MAX, 1), (_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)))
    _applied = bool(ok)
    if _applied:
        _mallopt[:] = [mallopt]
    return _applied


_mallopt: list = []


def return_freed_memory() -> None:
    """Give large freed blocks back to the kernel again, as glibc does by default (mmap, trim).

    For the memory-bound runs (the multiple-tau correlator at large N). Does nothing
    where :func:`keep_freed_memory` changed nothing. The single arena stays.
    """
    global _applied
    if not _mallopt:
        return
    mallopt = _mallopt.pop()
    mallopt(_M_MMAP_MAX, GLIBC_MMAP_MAX)
    mallopt(_M_TRIM_THRESHOLD, GLIBC_TRIM_THRESHOLD_BYTES)
    _applied = False
