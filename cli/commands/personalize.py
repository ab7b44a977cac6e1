"""``difface personalize TAKE.usda ... --out MODEL_DIR``: fine-tune the models on an actor's takes."""
from __future__ import annotations

import json

import click

from difface_cli.commands.train import _train_bar
from difface_usd.engine.checkpoints import PARTS
from difface_usd.engine.training import TUNE_MODES
from difface_usd.personalize import HEAD_MODES


@click.command(name="personalize")
@click.argument("takes", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--prim", metavar="PATH", help="The tracked face mesh in each take (default: the only animated mesh).")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Model folder to write (or resume).")
@click.option("--name", default="actor", show_default=True, help="Style name a shot selects with difface:style.")
@click.option("--steps", type=click.IntRange(min=1), default=300, show_default=True, help="Fine-tuning steps.")
@click.option("--mode", type=click.Choice(list(TUNE_MODES)), default="style+decoder",
              show_default=True, help="What of the face trains: the new style vector, plus the decoder, or everything.")
@click.option("--part", "parts", multiple=True, type=click.Choice(PARTS),
              help="Fine-tune this part (repeat for both). Default: the face, and the head (whole) when every "
                   "take has head motion (an animated ancestor of the mesh, or one with DiffaceHeadAPI).")
@click.option("--head-mode", type=click.Choice(list(HEAD_MODES)), default="gain", show_default=True,
              help="How the head is personalised: its spread per axis fitted to the takes (seconds), or the whole "
                   "head model fine-tuned (--steps).")
@click.option("--model", "base", type=click.Path(exists=True), help="Model folder to start from (default: shipped).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable summary, no progress.")
def command(takes, prim, out, name, steps, mode, parts, head_mode, base, seed, as_json):
    """Fine-tune the models on TAKES (USD files: time-sampled points, the recorded line, head motion)."""
    from difface_usd.personalize import PersonalizeRequest, model_folder_hint, personalize

    request = PersonalizeRequest(takes=list(takes), out=out, prim=prim, name=name, steps=steps, mode=mode,
                                 base=base, seed=seed, parts=tuple(parts) or None, head_mode=head_mode)
    head_only = tuple(parts) == ("head",)
    trains = not (head_only and head_mode == "gain")           # a fitted gain has no training steps to show
    with _train_bar(not as_json and trains, "head" if head_only else f"face ({name})") as progress:   # difface train's bar
        summary = personalize(request, progress=progress)
    if as_json:
        click.echo(json.dumps(summary.as_dict(), indent=2, sort_keys=True))
        return
    tuned = ", ".join(f"{p} (style {summary.style!r})" if p == "face" else
                      f"head (gain {', '.join(f'{g:.2f}' for g in summary.head_gain)})" if summary.head_gain else p
                      for p in summary.parts)
    losses = ", ".join(f"{p} {v:.4f}" for p, v in summary.val_loss.items() if v is not None)
    click.echo(f"wrote {summary.model}: personalised {tuned}; {summary.train_seconds:.1f} s trained, "
               f"{summary.val_seconds:.1f} s held out" + (f", val loss {losses}" if losses else ""))
    for which, figures in summary.validation.items():
        click.echo(f"  {which}: " + ", ".join(f"{k} {v:.3f}" for k, v in sorted(figures.items())))
    click.echo(model_folder_hint(summary))
