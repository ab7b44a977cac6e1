"""The CPUs this process may use, and how many threads per-point work of a bound character uses.

A bound character's transfer and fold measure run after the denoising loops, over every frame of
hundreds of thousands of points: numpy's array operations release the GIL, so frames split over
threads run side by side (measured on the 110k-point benchmark head, demo line, 2-core EPYC:
transfer 1.1 -> 0.7 s, triangle measure 1.25 -> 0.94 s). Each chunk of frames is computed alone,
so the bits do not depend on the thread count. ``difface batch`` worker processes set their share
(``set_point_threads``) and ``$OMP_NUM_THREADS`` caps the count (a Dask worker's is 1), so that
one process per CPU does not oversubscribe.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Sequence, TypeVar

T = TypeVar("T")
_point_threads: int | None = None      # None: every CPU this process may use


def available_cpus() -> int:
    """CPUs this process may run on (its affinity where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:          # macOS, Windows
        return os.cpu_count() or 1


def set_point_threads(threads: int | None) -> None:
    """Threads for per-point work in this process (None: ``available_cpus()``)."""
    global _point_threads
    _point_threads = None if threads is None else max(1, int(threads))


def point_threads() -> int:
    """``set_point_threads``'s count, else every CPU this process may use, capped by
    ``$OMP_NUM_THREADS`` where a farm or a Dask worker sets it (Dask's nanny sets 1)."""
    if _point_threads:
        return _point_threads
    cap = os.environ.get("OMP_NUM_THREADS", "").strip()
    return max(1, min(available_cpus(), int(cap))) if cap.isdigit() and int(cap) > 0 else available_cpus()


def map_chunks(work: Callable[[int, int], T], total: int, chunk: int) -> list[T]:
    """``work(start, stop)`` for each chunk of ``range(total)``, in order, over ``point_threads()``."""
    spans: Sequence[tuple[int, int]] = [(s, min(s + chunk, total)) for s in range(0, total, max(1, chunk))]
    threads = min(point_threads(), len(spans))
    if threads <= 1:
        return [work(a, b) for a, b in spans]
    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="difface-points") as pool:
        return list(pool.map(lambda span: work(*span), spans))
