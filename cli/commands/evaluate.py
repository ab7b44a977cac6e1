"""``difface eval``: metrics of a model on a dataset split (definitions in docs/metrics.md)."""
from __future__ import annotations

import json

import click

from difface_cli.commands.process import SAMPLERS
from difface_cli.numbers import Finite


def _scales(text: str | None) -> list[float] | None:
    if not text:
        return None
    try:
        return [Finite(0.0).convert(s, None, None) for s in text.split(",") if s.strip()]
    except click.BadParameter as exc:
        raise click.BadParameter(f"expected comma-separated finite numbers >= 0, got {text!r} ({exc.message})",
                                 param_hint="--guidance-sweep") from None


@click.command(name="eval", help="Compute metrics for a model on a dataset split.")
@click.option("--model", "model", type=click.Path(exists=True), default=None,
              help="Model folder (face.*/head.*) or one .safetensors; default: the shipped models.")
@click.option("--data", "data", required=True, type=click.Path(),
              help="Dataset folder: our corpus (manifest.json), VOCASet or HDTF layout.")
@click.option("--split", default="test", show_default=True, help="train, val, test or all.")
@click.option("--guidance", type=Finite(0.0), default=None, help="Guidance scale s (default: the model's).")
@click.option("--guidance-sweep", "sweep", default=None,
              help="Comma-separated scales, e.g. 0,0.25,0.5,1: one row of metrics per scale.")
@click.option("--samples", type=click.IntRange(min=1), default=1, show_default=True,
              help="Samples per clip (Div^L / Div^H need at least 2).")
@click.option("--steps", type=click.IntRange(min=1), default=None, help="Sampling steps (default: the model's).")
@click.option("--sampler", type=SAMPLERS, default=None, help="Default: the model's.")
@click.option("--seed", type=int, default=0, show_default=True, help="Clip i uses seed + i.")
@click.option("--regions", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Lip regions (.json/.npz: lips, lip_upper_mid, lip_lower_mid) for a topology other "
                   "than the default head's.")
@click.option("--limit", type=click.IntRange(min=1), default=None, help="Evaluate only the first N clips.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (per clip and summary) and no progress.")
def command(model, data, split, guidance, sweep, samples, steps, sampler, seed, regions, limit, as_json) -> None:
    from difface_usd.datasets import open_dataset
    from difface_usd.engine.api import load_models
    from difface_usd.evaluation import evaluate, load_regions

    scales = _scales(sweep)
    if scales is not None and guidance is not None:
        raise click.UsageError("give --guidance or --guidance-sweep, not both")
    dataset = open_dataset(data, split=split)
    if len(dataset) == 0:
        raise click.ClickException(f"{data}: split {split!r} has no clips")
    models = load_models(model)
    options = dict(samples=samples, steps=steps, sampler=sampler, seed=seed, limit=limit,
                   regions=load_regions(regions) if regions else None)
    runs = scales if scales is not None else [guidance]
    reports = []
    for s in runs:
        label = "model default" if s is None else f"s = {s:g}"
        if as_json:
            reports.append(evaluate(models, dataset, guidance=s, **options))
            continue
        from rich.progress import Progress

        with Progress(transient=True) as bar:
            task = bar.add_task(f"eval {label}", total=None)
            reports.append(evaluate(models, dataset, guidance=s, **options,
                                    progress=lambda done, total: bar.update(task, completed=done, total=total)))
    if as_json:
        payload = {"data": str(data), "split": split, "model": model, "samples": samples,
                   "runs": [r.as_dict() for r in reports]}
        click.echo(json.dumps(payload, sort_keys=True, allow_nan=False, default=str))
        return
    _print_table(reports, data, split)


def _print_table(reports, data, split) -> None:
    from rich.console import Console
    from rich.table import Table

    from difface_usd.evaluation import METRICS

    keys = [k for k in METRICS if any(k in r.summary() for r in reports)]
    table = Table(title=f"{data} ({split}, {reports[0].as_dict()['n_clips']} clips)")
    table.add_column("guidance")
    for key in keys:
        label, unit = METRICS[key]
        table.add_column(f"{label} [{unit}]", justify="right")
    for r in reports:
        summary = r.summary()
        table.add_row("default" if r.guidance is None else f"{r.guidance:g}",
                      *(f"{summary[k]:.4g}" if k in summary else "-" for k in keys))
    Console().print(table)
    for r in reports:
        if "head_mean_turn" in r.summary():
            Console().print(_head_table(r))


def _head_table(report):
    """Head rotation statistics per axis, each beside the ground truth's (degrees; drift per minute)."""
    from rich.table import Table

    from difface_usd.evaluation import HEAD_STATS
    from difface_usd.metrics import HEAD_AXES

    summary = report.summary()
    label = "default" if report.guidance is None else f"{report.guidance:g}"
    table = Table(title=f"head rotation, guidance {label} (degrees; GT = ground truth)")
    table.add_column("axis")
    for name in HEAD_STATS.values():
        table.add_column(name, justify="right")
        table.add_column("GT", justify="right")
    for axis in HEAD_AXES:
        table.add_row(axis, *(f"{summary[f'head_{stat}_{axis}{gt}']:+.2f}" for stat in HEAD_STATS for gt in ("", "_gt")))
    return table
