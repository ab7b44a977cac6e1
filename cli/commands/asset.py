"""``difface asset``: build the default head asset from anny's CC0 data."""
from __future__ import annotations

import json

import click


@click.group(name="asset", help="Build the default head asset from anny's CC0 data.")
def command() -> None:
    pass


@command.command("build")
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False),
              help="Where to write the .npz (written to a temp file, then renamed).")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary.")
def build(out: str, as_json: bool) -> None:
    """Cut the head and neck from the MakeHuman mesh, attach the 52 Face Units, write the npz."""
    from difface_usd.assets.build import build_head_asset
    from difface_usd.assets.head import DEFAULT_HEAD_PATH, load_head_asset

    path = build_head_asset(out)
    asset = load_head_asset(path)
    shipped = load_head_asset(DEFAULT_HEAD_PATH).sha256 if DEFAULT_HEAD_PATH.is_file() else None
    summary = {
        "path": str(path), "sha256": asset.sha256, "vertices": int(len(asset.points)),
        "triangles": int(len(asset.faces)), "blendshapes": len(asset.blendshapes),
        "regions": {name: int(len(ids)) for name, ids in asset.regions.items()},
        "matches_shipped": asset.sha256 == shipped,
    }
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True))
    else:
        click.echo(f"wrote {path}: {summary['vertices']} vertices, {summary['triangles']} triangles, "
                   f"{summary['blendshapes']} blendshapes, sha256 {asset.sha256[:12]}"
                   f" ({'identical to' if summary['matches_shipped'] else 'differs from'} the shipped asset)")
