"""``difface rig ASSET.usda``: an overlay layer that makes the asset's face mesh an ARKit blendshape rig."""
from __future__ import annotations

import json

import click


@click.command(name="rig")
@click.argument("asset", type=click.Path(dir_okay=False))
@click.option("--output", "-o", type=click.Path(dir_okay=False), help="Overlay layer (default: ASSET.rig.usdc).")
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
def command(asset, output, as_json):
    """Write the 52 ARKit targets of ASSET's DiffaceFaceAPI mesh as UsdSkel BlendShape prims into an
    overlay layer that sublayers ASSET (which is never written). Reference the overlay from shots."""
    from difface_usd.stage.rig import write_rig_layer

    summary = write_rig_layer(asset, output)
    if as_json:
        click.echo(json.dumps(summary.as_dict(), indent=2, sort_keys=True))
        return
    click.echo(f"wrote: {summary.layer}")
    click.echo(f"  {summary.mesh}: {summary.targets} blendshape targets, skeleton {summary.skeleton}, "
               f"SkelRoot {summary.skel_root}")
    click.echo(f"reference {summary.layer} instead of {summary.asset} in shots (difface synth --head-asset)")
