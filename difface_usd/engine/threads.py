"""How many CPU threads the denoising loops use: one, unless ``$DIFFACE_SAMPLING_THREADS`` says more.

A denoising step is a few dozen small matrix products (64-256 channels over a few hundred rows).
Split over threads, each pays the wake-up and hand-off of the thread pool, which costs more than
the arithmetic it shares. ``benchmarks/bench_threads.py`` on a 2-core Xeon (shipped models,
DDPM-500, CFG 0.5, face + head loops, load average 3.5): a 2 s line 0.87 s at 1 thread and 1.81 s
at 2; a 60 s line 17.9 s and 22.2 s. At the default a result does not depend on the process's
thread count (``tests/test_engine_threads.py``); an override may move the last bit on some CPUs
(an AMD EPYC: up to 6e-8). The audio encoder (large products) keeps the process's setting.

The loops of one call do not depend on each other (a line's face and head, a batch's buckets), so
a caller with more threads than one loop uses runs them side by side (``run_loops``): each loop
is the same single-threaded arithmetic wherever it runs, so the bits do not change. More cores
beyond that are used by more processes, one line or batch each (``difface batch`` starts one per
CPU at one thread each; ``--executor dask --workers N`` starts N single-threaded workers; their
loops run one after another; docs/farm.md).
"""
from __future__ import annotations

import contextlib
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import torch

ENV = "DIFFACE_SAMPLING_THREADS"
DEFAULT = 1


def sampling_threads() -> int:
    """The thread count of the denoising loops (``$DIFFACE_SAMPLING_THREADS``, default 1)."""
    raw = os.environ.get(ENV, "").strip()
    if not raw:
        return DEFAULT
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value < 1:
        from difface_usd.errors import DiffaceError

        raise DiffaceError(f"${ENV} must be a whole number >= 1, got {raw!r}")
    return value


@contextlib.contextmanager
def threads_for_sampling():
    """Run the block with ``sampling_threads()`` intra-op threads, then restore the caller's count.

    torch's count is per calling thread under OpenMP, so shot threads of ``difface batch`` that
    wait meanwhile are not affected."""
    before, wanted = torch.get_num_threads(), sampling_threads()
    if wanted == before:
        yield
        return
    torch.set_num_threads(wanted)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def loops_at_once(n_loops: int) -> int:
    """How many of ``n_loops`` run side by side: the caller's thread count shared out at the
    sampling count (a 2-thread ``difface process`` runs a line's face and head loops together; a
    1-thread batch worker runs them in turn)."""
    return max(1, min(n_loops, torch.get_num_threads() // sampling_threads()))


def run_loops(loops: list[Callable[[], None]]) -> None:
    """Run every loop, each at ``sampling_threads()``, ``loops_at_once`` of them at a time (in the
    order given: put the costliest first); the first error is raised after the others finish."""
    def run(loop: Callable[[], None]) -> None:
        with threads_for_sampling():
            loop()

    width = loops_at_once(len(loops))
    if width == 1:
        for loop in loops:
            run(loop)
        return
    with ThreadPoolExecutor(max_workers=width, thread_name_prefix="difface-loop") as pool:
        futures = [pool.submit(run, loop) for loop in loops]
    for future in futures:
        future.result()
