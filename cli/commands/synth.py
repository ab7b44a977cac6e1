"""``difface synth AUDIO -o OUT.usda``: a new shot with the default head, processed and attached."""
from __future__ import annotations

import click

from difface_cli.commands.process import print_summary, sampling_options, step_progress
from difface_cli.numbers import Finite


@click.command(name="synth")
@click.argument("audio", type=click.Path(dir_okay=False))
@click.option("--output", "-o", "out", required=True, type=click.Path(dir_okay=False), help="Shot to create.")
@click.option("--tcps", type=click.Choice(["24", "25", "30", "48", "60"]), default="24", show_default=True,
              help="The shot's timeCodesPerSecond.")
@click.option("--start", type=Finite(), default=1.0, show_default=True, help="First frame of the shot.")
@click.option("--head-asset", type=click.Path(exists=True, dir_okay=False),
              help="Reference this head asset (a DiffaceFaceAPI mesh under its defaultPrim) instead of the default head.")
@click.option("--output-mode", help="difface:output of the mesh: points (default), blendShapes or both "
              "(the default head is rigged for them).")
@sampling_options
@click.option("--force", is_flag=True, help="Replace an existing shot of that name.")
def command(audio, out, tcps, start, head_asset, output_mode, model, samples, seed, steps, sampler, guidance,
            as_json, force):
    """Make a new shot for AUDIO (default head, audio prim, APIs applied) and process it."""
    from difface_usd.synth import synth_shot

    if output_mode is not None:
        from difface_usd.stage.skel import check_output_mode

        check_output_mode(output_mode, "--output-mode")
    with step_progress(not as_json) as progress:
        summary = synth_shot(audio, out, tcps=float(tcps), start=start, head_asset=head_asset, force=force,
                             progress=progress, output_mode=output_mode,
                             model=model, samples=samples, seed=seed, steps=steps, sampler=sampler,
                             guidance=guidance)
    print_summary(summary, as_json)
