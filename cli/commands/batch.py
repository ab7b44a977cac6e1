"""``difface batch SHOTS... | --manifest FILE``: process many shots, here or on a Dask cluster."""
from __future__ import annotations

import json
import sys
import time

import click

from difface_cli.commands.process import sampling_options


def _failure_table(results) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="failed shots", show_lines=False)
    table.add_column("shot")
    table.add_column("error")
    for r in results:
        if r.status == "failed":
            table.add_row(r.stage, r.error or "")
    Console(stderr=True, width=200).print(table)


@click.command(name="batch")
@click.argument("shots", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--manifest", type=click.Path(dir_okay=False), help="File naming the shots (JSON list or one per line).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local", show_default=True,
              help="local: this process, lines batched; dask: a Dask cluster.")
@click.option("--scheduler", metavar="ADDR", help="Existing Dask scheduler (default: a LocalCluster).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Shots at a time per process (local, default 8) or LocalCluster workers (dask, default 2).")
@click.option("--processes", type=click.IntRange(min=1), default=None,
              help="local: worker processes sharing the shots (default: one per CPU, at most 8).")
@click.option("--log-dir", type=click.Path(file_okay=False), default="difface-batch-logs", show_default=True,
              help="One JSON log per shot.")
@click.option("--output", "-o", type=click.Path(dir_okay=False), help="Result layer (a single shot only).")
@sampling_options
@click.option("--force", is_flag=True, help="Synthesize even when the request hash is unchanged.")
def command(shots, manifest, executor, scheduler, workers, processes, log_dir, output, model, samples, seed, steps,
            sampler, guidance, as_json, force):
    """Process every shot as one idempotent task; a failing shot does not stop the others.

    Exit status 1 when any shot failed (the table on stderr names each file and error).
    """
    from difface_usd import batch
    from difface_usd.errors import DiffaceError

    stages = batch.shot_list(shots, manifest)
    if scheduler and executor != "dask":
        raise DiffaceError("--scheduler needs --executor dask")
    if processes and executor != "local":
        raise DiffaceError("--processes is for --executor local (Dask workers are --workers)")
    tasks = batch.make_tasks(stages, output=output, force=force, model=model, samples=samples, seed=seed,
                             steps=steps, sampler=sampler, guidance=guidance)
    clock = time.perf_counter()
    with _shot_progress(len(tasks), enabled=not as_json) as on_done:
        if executor == "dask":
            results = batch.run_dask(tasks, scheduler=scheduler, workers=workers or 2, on_done=on_done)
        else:
            results = batch.run_local(tasks, workers=workers or 8, on_done=on_done,
                                      processes=processes or batch.default_processes())
    batch.write_logs(results, log_dir)
    report = batch.summary(results, time.perf_counter() - clock)
    if as_json:
        click.echo(json.dumps(report, indent=2, sort_keys=True))
    else:
        click.echo(f"{report['shots']} shot(s): {report['written']} written, {report['unchanged']} unchanged, "
                   f"{report['failed']} failed in {report['seconds']:.1f} s; logs in {log_dir}")
    if report["failed"]:
        _failure_table(results)
        sys.exit(1)


class _shot_progress:
    """A rich bar over shots (``on_done(result)`` advances it); None when quiet."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.bar = total, enabled, None

    def __enter__(self):
        if not self.enabled:
            return None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.bar = Progress(TextColumn("shots"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        self.bar.start()
        task = self.bar.add_task("shots", total=self.total)
        return lambda result: self.bar.advance(task)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
