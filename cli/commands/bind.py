"""``difface bind ASSET --prim MESH``: fit the model's template to a character mesh, store the binding."""
from __future__ import annotations

import json
import time

import click


@click.command(name="bind")
@click.argument("asset", type=click.Path(exists=True, dir_okay=False))
@click.option("--prim", "prim", required=True, help="The character's head Mesh prim.")
@click.option("--landmarks", type=click.Path(exists=True, dir_okay=False),
              help="JSON of named vertex ids (nose_tip, chin, mouth_corner_left/right, eye_outer_left/right).")
@click.option("--out", type=click.Path(dir_okay=False), help="Overlay layer to write (default: ASSET.binding.usda).")
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
def command(asset, prim, landmarks, out, as_json):
    """Bind a character head mesh of any topology to the face model, once per asset.

    Writes an overlay layer that sublayers ASSET and applies DiffaceBindingAPI to the mesh;
    reference it in your shots instead of ASSET (or sublayer it), then `difface process` as usual.
    """
    from difface_usd.stage.binding import bind_prim, read_landmarks, torn_points_of

    started = time.perf_counter()
    if not as_json:
        click.echo(f"binding {prim} of {asset} ...", err=True)
    binding, path = bind_prim(asset, prim, landmarks=read_landmarks(landmarks) if landmarks else None, out=out)
    report = {"asset": asset, "prim": prim, "binding": str(path), "vertexCount": binding.vertex_count,
              "meshHash": binding.mesh_hash, "scale": binding.similarity.scale, "residualsMm": binding.residuals_mm,
              "regions": {k: len(v) for k, v in binding.regions.items()},
              "moving": int((binding.weights > 0).sum()),
              "blinkRepairVertices": len(binding.blink_repair.vertices) if binding.blink_repair else 0,
              "tornPoints": len(torn_points_of(asset, prim, binding)),
              "creaseBlendVertices": len(binding.crease_blend.vertices) if binding.crease_blend else 0,
              "seconds": round(time.perf_counter() - started, 3)}
    if as_json:
        click.echo(json.dumps(report, indent=2, sort_keys=True))
        return
    r = binding.residuals_mm
    click.echo(f"wrote: {path}")
    click.echo(f"  {binding.vertex_count} points, {report['moving']} follow the face; fit residual (template mm) "
               f"face {r['faceMedian']:.2f} median / {r['faceP95']:.2f} p95, lips {r['lipsMedian']:.2f} / "
               f"{r['lipsP95']:.2f}, jaw {r['jawMedian']:.2f} / {r['jawP95']:.2f}")
    if report["blinkRepairVertices"]:
        click.echo(f"  blink repair: {report['blinkRepairVertices']} points around the eyes keep their triangles "
                   f"from folding as the lids close")
    if report["tornPoints"]:
        click.echo(f"  crease blend: {report['tornPoints']} points are bound across a fold of the template (the mesh "
                   f"is finer there); {report['creaseBlendVertices']} points around them move with their neighbours, "
                   "so the strip does not tear as the mouth opens (docs/characters.md)")
    click.echo(f"  reference {path.name} in shots instead of the asset, then `difface process SHOT`")
