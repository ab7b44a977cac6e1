"""``difface farm openjd SHOTS... -o job.yaml``: job templates for render-farm managers."""
from __future__ import annotations

import click

from difface_cli.commands.process import sampling_options


@click.group(name="farm")
def command() -> None:
    """Write render-farm job templates for shots."""


@command.command(name="openjd")
@click.argument("shots", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--manifest", type=click.Path(dir_okay=False), help="File naming the shots (as for difface batch).")
@click.option("--output", "-o", required=True, type=click.Path(dir_okay=False), help="Job template (.yaml).")
@click.option("--chunk-size", type=click.IntRange(min=1), help="Shots per task (difface batch); default one per task.")
@sampling_options
def openjd(shots, manifest, output, chunk_size, model, samples, seed, steps, sampler, guidance, as_json):
    """Write an Open Job Description template: one task per shot (or per chunk of shots)."""
    import json

    from difface_cli.commands.env import launch_environment
    from difface_usd.batch import shot_list
    from difface_usd.farm_jobs import write_job

    stages = shot_list(shots, manifest)
    overrides = dict(model=model, samples=samples, seed=seed, steps=steps, sampler=sampler, guidance=guidance)
    path = write_job(output, stages, chunk_size=chunk_size, environment=launch_environment(), overrides=overrides)
    if as_json:
        click.echo(json.dumps({"template": str(path), "shots": len(stages)}))
    else:
        click.echo(f"wrote {path} ({len(stages)} shot(s)); run it locally with: openjd run {path} --step Process")
