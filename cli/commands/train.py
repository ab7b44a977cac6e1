"""``difface train face|head``: train, resume or fine-tune a denoiser on a dataset folder.

Every default is ``TrainConfig``'s (read from the dataclass, not repeated here).
"""
from __future__ import annotations

import json
from contextlib import contextmanager
from dataclasses import fields

import click

from difface_cli.commands.process import SAMPLERS
from difface_cli.numbers import Finite
from difface_usd.engine.checkpoints import PARTS
from difface_usd.engine.training import TrainConfig   # the engine first: it sets the OpenMP policy before torch

DEFAULTS = {f.name: f.default for f in fields(TrainConfig) if f.name != "part"}
FACE, HEAD = TrainConfig("face"), TrainConfig("head")   # the part-dependent defaults


def _channels(value: str | None):
    if not value:
        return None
    try:
        return [int(c) for c in value.split(",")]
    except ValueError:
        raise click.BadParameter("expected comma-separated integers, e.g. 64,128,256") from None


def _default(name: str, **kw):
    """A click option for the TrainConfig field ``name``, with its default."""
    return click.option(f"--{name.replace('_', '-')}", name, default=DEFAULTS[name], show_default=True, **kw)


@contextmanager
def _train_bar(enabled: bool, part: str):
    """A ``progress(TrainStep)`` callback drawing a rich bar (None when quiet). ``part`` labels it
    (e.g. "face (actor)"); a step of another part shows that part's name (personalize trains the
    face, then the head)."""
    if not enabled:
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("train {task.fields[part]}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeRemainingColumn()) as bar:
        task = bar.add_task("train", total=None, info="", part=part)

        def report(s) -> None:
            info = f"loss {s.loss:.4f}" + (f" val {s.val_loss:.4f}" if s.val_loss is not None else "")
            shown = part if part.split()[0] == s.part else s.part
            bar.update(task, completed=s.step, total=s.total, info=info, part=shown)

        yield report


@click.command(name="train", help="Train a face or head model.")
@click.argument("part", type=click.Choice(PARTS))
@click.option("--data", required=True, type=click.Path(exists=True, file_okay=False),
              help="Dataset folder: our corpus (manifest.json), VOCASet or HDTF layout.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="Output folder: <part>.safetensors/.json and a resumable <part>.train_state.")
@click.option("--init", type=click.Path(exists=True, dir_okay=False), help="Fine-tune from this checkpoint.")
@click.option("--new-style", help="With --init: add this style and train only style + decoder.")
@_default("steps", type=int, help="Total optimiser steps.")
@_default("batch_size", type=int)
@click.option("--window", type=int, help=f"Frames per window [default: {FACE.window} face, {HEAD.window} head].")
@_default("lr", type=Finite(0.0, low_open=True))
@_default("encoder", help="Audio encoder name.")
@click.option("--channels", help="Trunk channels per level, e.g. 64,128,256 [default: the part's].")
@click.option("--styles/--no-styles", default=DEFAULTS["styles"], help="One style vector per training subject.")
@_default("closure_weight", type=Finite(0.0),
          help="Face: loss weight of frames inside p/b/m phonemes (when the data has timings).")
@_default("audio_dropout", type=Finite(0.0, 1.0),
          help="Share of samples trained without audio (what classifier-free guidance needs).")
@_default("seed", type=int)
@_default("val_every", type=int)
@_default("save_every", type=int)
@_default("sampler", type=SAMPLERS, help="Default sampler written into the checkpoint.")
@_default("sample_steps", type=int)
@click.option("--guidance", type=Finite(0.0),
              help=f"Default guidance [default: {FACE.guidance} face, {HEAD.guidance} head].")
@click.option("--threads", type=int, default=2, show_default=True, help="torch CPU threads.")
@click.option("--json", "as_json", is_flag=True, help="No progress bar; print a JSON summary.")
def command(part, data, out, threads, as_json, channels, **settings):
    import torch

    from difface_usd.datasets import open_dataset
    from difface_usd.engine.training import read_config, train

    if settings["new_style"] and not settings["init"]:
        raise click.BadParameter("--new-style needs --init", param_hint="--new-style")
    torch.set_num_threads(threads)
    clips, val = open_dataset(data, "train"), open_dataset(data, "val")   # lazy: read clip by clip
    if not len(clips):   # no train split in this folder: split automatically
        clips, val = open_dataset(data, "all"), None
    elif not len(val):
        val = []
    cfg = TrainConfig(part, channels=_channels(channels), **settings)
    with _train_bar(not as_json, part) as progress:
        path = train(clips, out, cfg, val_clips=val, progress=progress, log=None if as_json else click.echo)
    config = read_config(path)
    summary = {"model": str(path), "part": part, "steps": config["training"]["completed_steps"],
               "val_loss": config["training"]["val_loss"], "styles": config["styles"],
               "audio_encoder": config["audio_encoder"]["name"]}
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True))
    else:
        click.echo(f"wrote {path} ({summary['steps']} steps, val loss {summary['val_loss']})")
