"""``difface character KIND --out ASSET``: a test character made from the default head, reproducibly."""
from __future__ import annotations

import json

import click

from difface_usd.characters.make import KINDS


@click.command(name="character")
@click.argument("kind", type=click.Choice(sorted(KINDS)))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Asset layer to write (.usda/.usdc).")
@click.option("--reduction", type=click.FloatRange(0.0, 0.95), default=0.5, show_default=True,
              help="remeshed: fraction of triangles VTK's decimation removes.")
@click.option("--subdivide", type=click.IntRange(0, 3), default=1, show_default=True,
              help="remeshed: rounds of linear subdivision after decimating.")
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
def command(kind, out, reduction, subdivide, as_json):
    """Make a character from the shipped head: `remeshed` (another vertex count and order) or
    `stylised` (wider mouth, bigger eyes, longer jaw, 10x, Z-up, eyeballs and a shoulder piece)."""
    from difface_usd.characters.make import remeshed
    from difface_usd.stage.character_asset import MESH, write_character_asset

    character = remeshed(reduction=reduction, subdivide=subdivide) if kind == "remeshed" else KINDS[kind]()
    path = write_character_asset(out, character)
    report = {"asset": str(path), "prim": MESH, "name": character.name, "points": len(character.points),
              "triangles": len(character.faces), "upAxis": character.up_axis,
              "metersPerUnit": character.meters_per_unit}
    click.echo(json.dumps(report, indent=2, sort_keys=True) if as_json else
               f"wrote: {path}  ({report['points']} points, {report['triangles']} triangles, "
               f"{character.up_axis}-up; bind it with `difface bind {out} --prim {MESH}`)")
