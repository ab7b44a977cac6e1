"""``difface demo --out DIR``: the bundled line, three takes, a preview render, and where it all is."""
from __future__ import annotations

import json
import time
from pathlib import Path

import click

from difface_cli.commands.process import step_progress

DEMO_SAMPLES = 3


def _render(shot: Path, out: Path, quiet: bool) -> dict | None:
    """Render with hydra_preview when it is installed; None otherwise."""
    try:
        from hydra_preview import render
    except ImportError:
        return None
    with step_progress(not quiet, verb="rendering") as progress:
        report = render(str(shot), str(out), variants="all", movie=True,
                        progress=(lambda done, total: progress(shot.name, done, total)) if progress else None)
    return {"backend": report.backend, "frames": len(report.frames), "exrs": len(report.exrs),
            "proxies": report.proxies[:1], "movies": report.movies, "contactSheets": report.contact_sheets,
            "seconds": round(report.seconds, 3), "folder": str(out)}


def _character(out: Path, audio: Path, model, force: bool, quiet: bool, render: bool) -> dict:
    """A second character talking: the stylised test head (other topology, Z-up, 10x) bound to the
    model with `difface bind`, processed with one take through its binding."""
    from difface_usd.characters.make import stylised
    from difface_usd.stage.binding import bind_prim
    from difface_usd.stage.character_asset import MESH, write_character_asset
    from difface_usd.synth import synth_shot

    asset = write_character_asset(out / "character.usda", stylised())
    binding, overlay = bind_prim(asset, MESH)
    with step_progress(not quiet) as progress:
        summary = synth_shot(str(audio), str(out / "character_shot.usda"), head_asset=str(overlay), model=model,
                             samples=1, force=force, progress=progress)
    preview = _render(out / "character_shot.usda", out / "character_preview", quiet) if render else None
    return {"asset": str(asset), "binding": str(overlay), "shot": str(out / "character_shot.usda"),
            "points": binding.vertex_count, "residualsMm": binding.residuals_mm, "process": summary.as_dict(),
            "preview": preview}


@click.command(name="demo")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Folder to create.")
@click.option("--model", type=click.Path(exists=True), help="Model folder or .safetensors (default: shipped).")
@click.option("--no-render", is_flag=True, help="Skip the preview render.")
@click.option("--force", is_flag=True, help="Replace an earlier demo in DIR.")
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary.")
def command(out_dir, model, no_render, force, as_json):
    """Synthesize, process and render the bundled clip with three samples."""
    from difface_usd.errors import AudioError
    from difface_usd.shipped import DEMO_AUDIO as audio
    from difface_usd.stage.shot import head_asset_path
    from difface_usd.synth import synth_shot

    if not audio.is_file():
        raise AudioError(f"{audio}: the bundled demo clip is missing from this install")
    out = Path(out_dir).absolute()
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with step_progress(not as_json) as progress:
        summary = synth_shot(str(audio), str(out / "shot.usda"), model=model, samples=DEMO_SAMPLES, force=force,
                             progress=progress)
    preview = None if no_render else _render(out / "shot.usda", out / "preview", as_json)
    character = _character(out, audio, model, force, as_json, render=not no_render)
    report = {"shot": str(out / "shot.usda"), "headAsset": str(head_asset_path(out / "shot.usda")), "audio": str(audio),
              "process": summary.as_dict(), "preview": preview, "character": character,
              "seconds": round(time.perf_counter() - started, 3)}
    if as_json:
        click.echo(json.dumps(report, indent=2, sort_keys=True))
        return
    click.echo(f"shot:          {report['shot']}  (open it in any USD viewer; variants diffaceSample/sample0..2)")
    click.echo(f"head asset:    {report['headAsset']}")
    click.echo(f"result layer:  {summary.output}  ({'written' if summary.written else 'unchanged'})")
    if preview:
        click.echo(f"preview:       {preview['folder']}  ({preview['frames']} frames x {DEMO_SAMPLES} takes, "
                   f"{preview['backend']})")
        for movie in preview["movies"]:
            click.echo(f"movie:         {movie}")
    elif not no_render:
        click.echo("preview:       hydra_preview is not installed; skipped")
    click.echo(f"character:     {character['shot']}  (a stylised head of another topology, bound by "
               f"`difface bind`: {character['binding']})")
    for movie in (character["preview"] or {}).get("movies", []):
        click.echo(f"movie:         {movie}")
