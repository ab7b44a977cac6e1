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


PREVIEW_POSES = (
    ("neutral", {}), ("jawOpen", {"jawOpen": 1.0}), ("jawOpen + mouthClose", {"jawOpen": 0.6, "mouthClose": 0.6}),
    ("mouthPucker", {"mouthPucker": 1.0}), ("mouthFunnel", {"mouthFunnel": 1.0, "jawOpen": 0.2}),
    ("eyeBlink", {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0}),
    ("f: rollLower + upperUp", {"mouthRollLower": 0.8, "mouthUpperUpLeft": 0.4, "mouthUpperUpRight": 0.4}),
    ("tongueOut", {"tongueOut": 1.0, "jawOpen": 0.4}),
)


@command.command("preview")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="PNG to write.")
@click.option("--asset", "asset_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Head asset .npz (default: the shipped one).")
@click.option("--size", default="1600x450", show_default=True, help="Image size WxH.")
def preview(out: str, asset_path: str | None, size: str) -> None:
    """Render a contact sheet of key poses off-screen (VTK), lips region highlighted on neutral."""

    import numpy as np
    import pyvista

    from difface_usd.assets import ARKIT_INDEX, default_head, load_head_asset
    from difface_usd.atomic import replacing

    head = load_head_asset(asset_path) if asset_path else default_head()
    width, height = (int(v) for v in size.lower().split("x"))
    cells = np.hstack([np.full((len(head.faces), 1), 3), head.faces]).ravel()
    plotter = pyvista.Plotter(off_screen=True, shape=(2, 4), window_size=(width, height))
    centre = head.points[head.regions["lips"]].mean(axis=0)
    for k, (title, named) in enumerate(PREVIEW_POSES):
        weights = np.zeros(len(head.blendshapes), np.float32)
        for name, value in named.items():
            weights[ARKIT_INDEX[name]] = value
        plotter.subplot(k // 4, k % 4)
        mesh = pyvista.PolyData(head.pose(weights), cells)
        if k == 0:
            marks = np.zeros(len(head.points))
            marks[head.regions["lips"]] = 1
            marks[head.regions["lip_upper_mid"]] = marks[head.regions["lip_lower_mid"]] = 2
            plotter.add_mesh(mesh, scalars=marks, cmap="viridis", smooth_shading=True, show_scalar_bar=False)
        else:
            plotter.add_mesh(mesh, color="tan", smooth_shading=True)
        plotter.add_text(title, font_size=9)
        plotter.camera_position = [tuple(centre + [0.09, 0.04, 0.30]), tuple(centre + [0, 0.03, 0]), (0, 1, 0)]
    with replacing(out) as tmp:
        plotter.screenshot(str(tmp))
    click.echo(f"wrote {out}")
