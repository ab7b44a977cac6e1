"""``difface process STAGE``: synthesize the stage's difface prims into a result layer."""
from __future__ import annotations

import json
from contextlib import contextmanager

import click

from difface_usd.engine.diffusion import SCHEDULERS   # numpy only: no torch for --help

SAMPLERS = click.Choice(sorted(SCHEDULERS))


def sampling_options(func):
    """The per-run overrides shared by process and synth (authored values stay untouched)."""
    options = [
        click.option("--model", type=click.Path(exists=True), help="Model folder or .safetensors (default: shipped)."),
        click.option("--samples", type=click.IntRange(min=1), help="Takes to generate (variants)."),
        click.option("--seed", type=int, help="Random seed."),
        click.option("--steps", type=click.IntRange(min=1), help="Denoising steps."),
        click.option("--sampler", type=SAMPLERS, help="Sampler."),
        click.option("--guidance", type=float, help="Classifier-free guidance scale."),
        click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary, no progress."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


@contextmanager
def step_progress(enabled: bool, verb: str = "denoising"):
    """A ``progress(what, done, total)`` callback drawing one rich bar per ``what`` (None when quiet)."""
    if not enabled:
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    tasks = {}
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  transient=False) as bar:
        def report(prim: str, done: int, total: int) -> None:
            if prim not in tasks:
                tasks[prim] = bar.add_task(f"{verb} {prim}", total=total)
            bar.update(tasks[prim], completed=done, total=total)

        yield report


def print_summary(summary, as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps(summary.as_dict(), indent=2, sort_keys=True))
        return
    state = "wrote" if summary.written else "unchanged (request hash matches; --force to redo)"
    click.echo(f"{state}: {summary.output}")
    for prim, frames in summary.frames.items():
        click.echo(f"  {prim}: frames {frames['start']:g}-{frames['end']:g} ({frames['count']} at "
                   f"{frames['timeCodesPerSecond']:g} tcps), {summary.samples} sample(s)")
    for edit in summary.edits:
        click.echo(f"  applied edit {edit}")
    for warning in summary.warnings:
        click.echo(f"  warning: {warning}", err=True)
    if summary.attached_to:
        click.echo(f"attached to {summary.attached_to}")
    else:
        click.echo(summary.attach_hint)


@click.command(name="process")
@click.argument("stage", type=click.Path(dir_okay=False))
@click.option("--prim", "prims", multiple=True, metavar="PATH", help="Only this prim's target (repeatable).")
@click.option("--output", "-o", type=click.Path(dir_okay=False), help="Result layer (default: STAGE.difface.usdc).")
@sampling_options
@click.option("--attach", is_flag=True, help="Insert the result into the root layer's subLayers.")
@click.option("--attach-to", type=click.Path(dir_okay=False), help="Insert it into this edit layer instead.")
@click.option("--force", is_flag=True, help="Synthesize even when the request hash is unchanged.")
@click.option("--output-root", "output_roots", multiple=True, type=click.Path(file_okay=False), metavar="DIR",
              help="Also allow an authored difface:outputLayer below DIR (repeatable; see DIFFACE_OUTPUT_ROOTS).")
def command(stage, prims, output, model, samples, seed, steps, sampler, guidance, as_json, attach, attach_to, force,
            output_roots):
    """Run face and head diffusion on STAGE and write a non-destructive result layer."""
    from difface_usd.pipeline import process_stage

    with step_progress(not as_json) as progress:
        summary = process_stage(stage, prims=list(prims) or None, output=output, model=model, samples=samples,
                                seed=seed, steps=steps, sampler=sampler, guidance=guidance, attach=attach,
                                attach_to=attach_to, force=force, output_roots=output_roots, progress=progress)
    print_summary(summary, as_json)
