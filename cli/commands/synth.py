"""``difface synth AUDIO -o OUT.usda``: a new shot with the default head, processed and attached."""
from __future__ import annotations

import os
from pathlib import Path

import click

from difface_cli.commands.process import print_summary, sampling_options, step_progress
from difface_cli.numbers import Finite


def synth_shot(audio: str, out: str, *, tcps: float = 24.0, start: float = 1.0, head_asset: str | None = None,
               force: bool = False, progress=None, **overrides):
    """Write OUT (shot) + OUT.head.usda (the default head, unless ``head_asset`` is referenced
    instead), process into OUT.difface.usdc and attach it.

    On any error the files this call created are removed again.
    """
    from difface_usd.assets import default_head
    from difface_usd.audio_io import load_audio
    from difface_usd.errors import OutputError
    from difface_usd.pipeline import process_stage
    from difface_usd.limits import check_overrides
    from difface_usd.stage.shot import write_head_asset, write_shot

    check_overrides(**overrides)                           # bad flags fail before anything is written
    out_path = Path(out).absolute()
    if out_path.suffix not in (".usda", ".usd", ".usdc"):
        raise OutputError(f"{out_path}: the shot must be a .usda, .usd or .usdc file")
    asset_path = Path(head_asset).absolute() if head_asset else out_path.with_name(f"{out_path.stem}.head.usda")
    result_path = out_path.with_name(f"{out_path.stem}.difface.usdc")
    mine = [out_path, result_path] + ([] if head_asset else [asset_path])
    existing = [p for p in mine if p.exists()]
    if existing and not force:
        raise OutputError(f"{existing[0]}: exists (use --force to replace the shot)")
    samples, rate = load_audio(audio)                      # fail on bad audio before writing anything
    try:
        if not head_asset:
            head = default_head()
            write_head_asset(asset_path, head.points, head.faces, head.pivot)
        write_shot(out_path, asset_path, audio=os.path.abspath(audio), tcps=tcps, start=start,
                   duration=len(samples) / rate)
        return process_stage(out_path, output=str(result_path), attach=True, force=force, progress=progress,
                             **overrides)
    except BaseException:
        for path in mine:
            if path not in existing and path.exists():
                path.unlink()
        raise


@click.command(name="synth")
@click.argument("audio", type=click.Path(dir_okay=False))
@click.option("--output", "-o", "out", required=True, type=click.Path(dir_okay=False), help="Shot to create.")
@click.option("--tcps", type=click.Choice(["24", "25", "30", "48", "60"]), default="24", show_default=True,
              help="The shot's timeCodesPerSecond.")
@click.option("--start", type=Finite(), default=1.0, show_default=True, help="First frame of the shot.")
@click.option("--head-asset", type=click.Path(exists=True, dir_okay=False),
              help="Reference this head asset (a DiffaceFaceAPI mesh under its defaultPrim) instead of the default head.")
@sampling_options
@click.option("--force", is_flag=True, help="Replace an existing shot of that name.")
def command(audio, out, tcps, start, head_asset, model, samples, seed, steps, sampler, guidance, as_json, force):
    """Make a new shot for AUDIO (default head, audio prim, APIs applied) and process it."""
    with step_progress(not as_json) as progress:
        summary = synth_shot(audio, out, tcps=float(tcps), start=start, head_asset=head_asset, force=force,
                             progress=progress,
                             model=model, samples=samples, seed=seed, steps=steps, sampler=sampler,
                             guidance=guidance)
    print_summary(summary, as_json)
