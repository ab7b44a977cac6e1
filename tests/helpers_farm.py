"""Dask task runners for the farm tests (importable by worker processes via PYTHONPATH)."""
import os
from pathlib import Path

from difface_usd.batch import run_shot


def die_once_mid_task(task):
    """Kill this worker process in the middle of the shot's first denoising, the first time only."""
    marker = Path(task.stage).with_suffix(".killed")

    def progress(prim, done, total):
        if done == 2 and not marker.exists():
            marker.write_text(str(os.getpid()))
            os._exit(139)             # as a native crash would

    return run_shot(task, progress=progress)
