"""``difface export SHOT --format arkit-csv|json``: a take's ARKit curves for engines and DCCs."""
from __future__ import annotations

import json
from pathlib import Path

import click

# format -> file suffix; the writers live in difface_usd.blendshapes.exports
FORMATS = {"arkit-csv": ".arkit.csv", "json": ".arkit.json"}


@click.command(name="export")
@click.argument("stage", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(sorted(FORMATS)), required=True, help="What to write.")
@click.option("--take", type=click.IntRange(min=0), help="Take (variant sampleN) to export (default: the selected).")
@click.option("--prim", help="The DiffaceFaceAPI mesh, when the stage has several.")
@click.option("--output", "-o", type=click.Path(dir_okay=False), help="File (default: beside STAGE).")
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
def command(stage, fmt, take, prim, output, as_json):
    """Write a Live Link Face style CSV or a JSON of named curves from STAGE's composed animation."""
    from difface_usd.atomic import write_text
    from difface_usd.blendshapes.exports import curves_json, livelink_csv
    from difface_usd.stage.export import export_curves
    from difface_usd.stage.stage_io import open_stage

    result = export_curves(open_stage(stage), prim=prim, take=take)
    shot = Path(stage).absolute()
    suffix = FORMATS[fmt] if take is None else f".take{result.take}{FORMATS[fmt]}"
    out = Path(output).absolute() if output else shot.with_name(shot.stem + suffix)
    if fmt == "arkit-csv":
        text = livelink_csv(result.curves)
    else:
        source = {"stage": shot.name, "prim": result.mesh, "take": result.take, "from": result.source}
        text = json.dumps(curves_json(result.curves, source)) + "\n"
    write_text(out, text)
    summary = {"output": str(out), "format": fmt, "prim": result.mesh, "take": result.take, "from": result.source,
               "frames": len(result.curves.times), "fps": result.curves.fps,
               "head": result.curves.head_ypr is not None}
    if as_json:
        click.echo(json.dumps(summary, indent=2, sort_keys=True))
    else:
        click.echo(f"wrote: {out}  ({summary['frames']} frames at {summary['fps']:g} fps, take {result.take}, "
                   f"weights from the {'animation' if result.source == 'animation' else 'points, solved'})")
