"""``difface preview``: render the composed stage to EXR frames, proxies and a movie."""
from __future__ import annotations

import click

from hydra_preview.preview import BACKENDS


def _resolution(ctx, param, value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"'{value}' is not WxH, e.g. 512x512") from None
    return w, h


@click.command(name="preview", help="Render the composed stage to EXR frames, proxies and a movie.")
@click.argument("stage", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for name.####.exr, name.####.jpg, the contact sheet and movies.")
@click.option("--frames", default=None, metavar="A:B", help="Stage frames to render, inclusive (default: the shot).")
@click.option("--resolution", default="512x512", callback=_resolution, metavar="WxH", show_default=True)
@click.option("--camera", default=None, metavar="PATH", help="A UsdGeom.Camera prim (default: automatic framing).")
@click.option("--backend", type=click.Choice(BACKENDS), default="auto", show_default=True,
              help="auto = VTK off-screen if it renders here, else the numpy rasterizer.")
@click.option("--variants", default="selected", show_default=True, metavar="selected|all|/PRIM{SET}",
              help="Render the selected variant, or every variant of a variant set (plus a side-by-side movie).")
@click.option("--highlight", multiple=True, metavar="REGION",
              help="Tint a region (lips, jaw, eyelids, face, ...) on every mesh that has it; a bound character's "
                   "regions come from its binding. Repeat for several.")
@click.option("--movie", is_flag=True, help="Also write an H.264 mp4 with the shot's audio.")
@click.option("--workers", type=int, default=None, help="Render processes (default: one per core).")
@click.option("--json", "as_json", is_flag=True, help="Print the render report as JSON, no progress bar.")
def command(stage, out_dir, frames, resolution, camera, backend, variants, highlight, movie, workers,
            as_json) -> None:
    from hydra_preview import render

    kwargs = dict(frames=frames, resolution=resolution, camera=camera, backend=backend, variants=variants,
                  movie=movie, workers=workers, highlight=highlight)
    if as_json:
        click.echo(render(stage, out_dir, **kwargs).to_json())
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), transient=True) as bar:
        task = bar.add_task("rendering", total=None)
        report = render(stage, out_dir, progress=lambda done, total: bar.update(task, completed=done, total=total),
                        **kwargs)
    fallback = f" ({report.fallback_reason})" if report.fallback_reason else ""
    click.echo(f"rendered {len(report.exrs)} frames with {report.renderer}{fallback} at {report.fps:.1f} fps")
    click.echo(f"  EXR:     {report.exrs[0]} .. {report.exrs[-1]}")
    for path in report.contact_sheets + report.movies:
        click.echo(f"  review:  {path}")
