"""``difface batch``: many shots, each one idempotent task, on this machine or a Dask cluster.

A task carries paths and settings only (``ShotTask``); whoever runs it (this process, a Dask
worker, an OpenJD session) calls ``process_stage``, which writes the result layer atomically and
skips the work when the layer's request hash already matches, so a rerun only does what changed
and a task killed mid-way leaves the old layer or none, never part of one. A failing shot is a
``ShotResult`` with its error; it never stops the others.

Locally, shots run in threads that hand their lines to one ``BatchingEngine``: once every running
shot waits on the engine, all their lines are denoised in one ``synthesize_many`` loop (results
bit-identical to processing each shot alone). With ``processes > 1`` the shots are shared out over
that many spawned worker processes, each batching its own share.
"""
from __future__ import annotations

import hashlib
import json
import os
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from difface_usd.atomic import write_text
from difface_usd.cpus import available_cpus, set_point_threads
from difface_usd.errors import DiffaceError

OVERRIDES = ("model", "samples", "seed", "steps", "sampler", "guidance")
# Each worker process holds its own models and features (~0.5 GB), so a big node does not get one
# per core unless asked (--processes).
MAX_DEFAULT_PROCESSES = 8


def default_processes() -> int:
    """Local worker processes when none are asked for: one per CPU, at most MAX_DEFAULT_PROCESSES."""
    return max(1, min(available_cpus(), MAX_DEFAULT_PROCESSES))


@dataclass(frozen=True)
class ShotTask:
    """One shot to process: its stage, optional output layer and per-run overrides (paths absolute)."""

    stage: str
    output: str | None = None
    overrides: tuple = ()        # sorted (name, value) pairs of process_stage's overrides
    force: bool = False

    @property
    def key(self) -> str:
        """Stable task name: the same shot with the same settings is the same task."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str)
        return f"difface-{Path(self.stage).stem}-{hashlib.sha256(blob.encode()).hexdigest()[:16]}"

    def kwargs(self) -> dict:
        return {"output": self.output, "force": self.force, **dict(self.overrides)}


@dataclass
class ShotResult:
    stage: str
    status: str                   # "written", "unchanged" or "failed"
    output: str | None = None
    error: str | None = None
    seconds: float = 0.0
    worker: str = ""
    summary: dict = field(default_factory=dict)


def make_tasks(stages: list[str], *, output: str | None = None, force: bool = False, **overrides) -> list[ShotTask]:
    """Tasks for ``stages`` (duplicates dropped). ``output`` is for a single shot only."""
    if output is not None and len(stages) != 1:
        raise DiffaceError("--output names one result layer; give it with a single shot only")
    chosen = tuple(sorted((k, os.path.abspath(v) if k == "model" else v)
                          for k, v in overrides.items() if k in OVERRIDES and v is not None))
    seen, tasks = set(), []
    for stage in stages:
        path = os.path.abspath(stage)
        if path not in seen:
            seen.add(path)
            tasks.append(ShotTask(path, output and os.path.abspath(output), chosen, force))
    return tasks


def shot_list(shots, manifest: str | os.PathLike | None) -> list[str]:
    """The shots named on a command line followed by those of ``manifest``; at least one."""
    stages = list(shots) + (read_manifest(manifest) if manifest else [])
    if not stages:
        raise DiffaceError("name shots, or a --manifest")
    return stages


def read_manifest(path: str | os.PathLike) -> list[str]:
    """Stage paths from a manifest: JSON (a list of paths, or ``{"shots": [...]}``) or text, one
    path a line (``#`` comments). Relative paths are relative to the manifest."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DiffaceError(f"{path}: cannot read manifest ({exc.strerror or exc})") from None
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DiffaceError(f"{path}: not valid JSON ({exc})") from None
        shots = data.get("shots") if isinstance(data, dict) else data
        if not isinstance(shots, list) or not all(isinstance(s, str) for s in shots):
            raise DiffaceError(f"{path}: expected a list of stage paths or {{\"shots\": [...]}}")
    else:
        shots = [line.split("#", 1)[0].strip() for line in text.splitlines()]
        shots = [s for s in shots if s]
    if not shots:
        raise DiffaceError(f"{path}: names no shots")
    return [str(path.parent / s) for s in shots]


def run_shot(task: ShotTask, *, synthesizer=None, progress=None) -> ShotResult:
    """Process one shot; any error becomes the result's ``error`` (one line, naming the file)."""
    from difface_usd.pipeline import process_stage

    clock = time.perf_counter()
    try:
        summary = process_stage(task.stage, synthesizer=synthesizer, progress=progress, **task.kwargs())
    except Exception as exc:  # noqa: BLE001 - a shot's failure is its result, whatever it is
        message = str(exc) if isinstance(exc, DiffaceError) else f"{type(exc).__name__}: {exc}"
        return ShotResult(task.stage, "failed", task.output, error=message.splitlines()[0] if message else repr(exc),
                          seconds=time.perf_counter() - clock, worker=_worker(),
                          summary={"traceback": traceback.format_exc()})
    return ShotResult(task.stage, "written" if summary.written else "unchanged", summary.output,
                      seconds=time.perf_counter() - clock, worker=_worker(), summary=summary.as_dict())


def _worker() -> str:
    return f"{os.uname().nodename}:{os.getpid()}"


class BatchingEngine:
    """Stands in for ``synthesize`` in many shot threads and denoises their lines together.

    Each running shot holds a slot (``enter`` / ``leave``). A call waits until every
    thread inside a shot is waiting here (or done), then one thread runs all waiting lines
    through ``synthesize_many``; if that fails, each line runs alone so the error stays with its shot.
    """

    def __init__(self):
        self._cv = threading.Condition()
        self._active = 0
        self._waiting: list[dict] = []

    def enter(self) -> None:
        with self._cv:
            self._active += 1

    def leave(self) -> None:
        with self._cv:
            self._active -= 1
        self._run_if_ready()

    def __call__(self, audio, *, model, progress=None, **settings):
        from difface_usd.engine.api import Line

        slot = {"line": Line(audio, **settings), "model": model, "done": False}
        with self._cv:
            self._waiting.append(slot)
        self._run_if_ready()
        with self._cv:
            self._cv.wait_for(lambda: slot["done"])
        if "error" in slot:
            raise slot["error"]
        return slot["result"]

    def _run_if_ready(self) -> None:
        with self._cv:
            if not self._waiting or len(self._waiting) < self._active:
                return
            batch, self._waiting = self._waiting, []
        self._run(batch)
        with self._cv:
            for slot in batch:
                slot["done"] = True
            self._cv.notify_all()

    @staticmethod
    def _run(batch: list[dict]) -> None:
        from difface_usd.engine.api import synthesize_many

        by_model: dict[int, list[dict]] = {}
        for slot in batch:
            by_model.setdefault(id(slot["model"]), []).append(slot)
        for slots in by_model.values():
            try:
                results = synthesize_many([s["line"] for s in slots], model=slots[0]["model"])
            except Exception:  # noqa: BLE001 - find the line at fault: each alone
                results = None
            for i, slot in enumerate(slots):
                try:
                    slot["result"] = results[i] if results is not None else \
                        synthesize_many([slot["line"]], model=slot["model"])[0]
                except Exception as exc:  # noqa: BLE001 - raised in the shot's own thread
                    slot["error"] = exc


def run_local(tasks: list[ShotTask], *, workers: int = 8, processes: int = 1,
              on_done: Callable[[ShotResult], None] | None = None) -> list[ShotResult]:
    """Run ``tasks`` on this machine, ``workers`` shots at a time per process, their lines batched.

    ``processes > 1`` splits the shots over that many worker processes (each loads the models once
    and batches its own shots' lines): the denoising loops run on one thread each
    (engine/threads.py), so more cores take more processes. Results are the same bytes either way.
    """
    processes = max(1, min(processes, len(tasks)))
    if processes == 1:
        return _run_in_threads(tasks, workers=workers, on_done=on_done)
    return _run_in_processes(tasks, workers=workers, processes=processes, on_done=on_done)


def _run_in_threads(tasks: list[ShotTask], *, workers: int,
                    on_done: Callable[[ShotResult], None] | None) -> list[ShotResult]:
    engine = BatchingEngine()
    # The slots are entered before any thread starts: a shot thread that entered on its own start
    # could find the others not yet entered and denoise its lines alone. A finished shot keeps its
    # slot for the next task while there are more unfinished tasks than slots.
    slots = min(max(1, workers), len(tasks))
    for _ in range(slots):
        engine.enter()
    unfinished = [len(tasks)]
    lock = threading.Lock()

    def one(task: ShotTask) -> ShotResult:
        try:
            result = run_shot(task, synthesizer=engine)
        finally:
            with lock:
                unfinished[0] -= 1
                release = unfinished[0] < slots
            if release:
                engine.leave()
        if on_done:
            on_done(result)
        return result

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        return list(pool.map(one, tasks))


def _process_share(tasks: list[ShotTask], workers: int, threads: int, events) -> None:
    """One worker process's shots; ``events`` gets each result as it is done."""
    import torch

    torch.set_num_threads(threads)
    set_point_threads(threads)
    _run_in_threads(tasks, workers=workers, on_done=events.put)


def _run_in_processes(tasks: list[ShotTask], *, workers: int, processes: int,
                      on_done: Callable[[ShotResult], None] | None) -> list[ShotResult]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # spawn, not fork: a forked child of a process whose OpenMP pool has started can hang in it
    context = multiprocessing.get_context("spawn")
    shares = [tasks[i::processes] for i in range(processes)]        # round robin keeps lengths mixed
    threads = max(1, available_cpus() // processes)
    seen: dict[str, ShotResult] = {}
    lost = None
    with context.Manager() as manager, ProcessPoolExecutor(processes, mp_context=context) as pool:
        events = manager.Queue()
        relay = threading.Thread(target=_relay, args=(events, seen, on_done), daemon=True)
        relay.start()
        futures = [pool.submit(_process_share, share, workers, threads, events) for share in shares]
        for future in futures:
            try:
                future.result()
            except Exception as exc:  # noqa: BLE001 - a worker process died: its unfinished shots fail
                lost = f"worker process failed ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        events.put(None)
        relay.join()
    for task in tasks:
        if task.stage not in seen:
            seen[task.stage] = _failed(task, lost or "worker process returned no result")
            if on_done:
                on_done(seen[task.stage])
    return [seen[t.stage] for t in tasks]


def _relay(events, seen: dict, on_done: Callable[[ShotResult], None] | None) -> None:
    """Results from the worker processes, as they come, until the None that ends them."""
    while (result := events.get()) is not None:
        seen[result.stage] = result
        if on_done:
            on_done(result)


def write_logs(results: list[ShotResult], folder: str | os.PathLike) -> None:
    """One JSON log per shot (its summary, or its error and traceback), named after the shot."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for r in results:
        name = f"{Path(r.stage).stem}-{hashlib.sha256(r.stage.encode()).hexdigest()[:8]}.log.json"
        write_text(folder / name, json.dumps(asdict(r), indent=2, sort_keys=True, default=str) + "\n")


def summary(results: list[ShotResult], seconds: float) -> dict:
    """The ``--json`` output of a batch."""
    counts = {s: sum(r.status == s for r in results) for s in ("written", "unchanged", "failed")}
    return {"shots": len(results), **counts, "seconds": round(seconds, 3),
            "results": [{k: v for k, v in asdict(r).items() if k != "summary"} for r in results]}


def _dask_task(task: ShotTask) -> ShotResult:
    """What a Dask worker runs: one shot, models cached in the worker process (``load_models``)."""
    return run_shot(task)


def _failed(task: ShotTask, message: str) -> ShotResult:
    return ShotResult(task.stage, "failed", task.output, message)


def run_dask(tasks: list[ShotTask], *, scheduler: str | None = None, workers: int = 2, retries: int = 1,
             on_done: Callable[[ShotResult], None] | None = None, runner: Callable = _dask_task) -> list[ShotResult]:
    """Run ``tasks`` on a Dask cluster: an existing ``scheduler`` address, or a ``LocalCluster`` of
    ``workers`` single-threaded worker processes. A worker that dies mid-task loses nothing (the
    layer is written atomically) and Dask reruns the task on another worker."""
    import logging

    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise DiffaceError("the dask executor needs the `distributed` package (pip install distributed)") from None
    cluster = client = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                msg = f"Dask scheduler {scheduler} unreachable ({type(exc).__name__}: {str(exc).splitlines()[0][:120]})"
                results = [_failed(t, msg) for t in tasks]
                for r in results:
                    on_done and on_done(r)
                return results
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        futures = {client.submit(runner, t, key=t.key, pure=False, retries=retries): t for t in tasks}
        done: dict[str, ShotResult] = {}
        for future in as_completed(futures):
            task = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker after repeated crashes, and the like
                result = _failed(task, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
            done[task.key] = result
            if on_done:
                on_done(result)
        return [done[t.key] for t in tasks]
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
