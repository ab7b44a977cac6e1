"""``difface train face|head``: train, resume or fine-tune a denoiser on a dataset folder."""
from __future__ import annotations

import json

import click

from difface_cli.numbers import Finite


def _channels(value: str | None):
    if not value:
        return None
    try:
        return [int(c) for c in value.split(",")]
    except ValueError:
        raise click.BadParameter("expected comma-separated integers, e.g. 64,128,256") from None


@click.command(name="train", help="Train a face or head model.")
@click.argument("part", type=click.Choice(["face", "head"]))
@click.option("--data", required=True, type=click.Path(exists=True, file_okay=False),
              help="Dataset folder: our corpus (manifest.json), VOCASet or HDTF layout.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="Output folder: <part>.safetensors/.json and a resumable <part>.train_state.")
@click.option("--init", type=click.Path(exists=True, dir_okay=False), help="Fine-tune from this checkpoint.")
@click.option("--new-style", help="With --init: add this style and train only style + decoder.")
@click.option("--steps", type=int, default=2000, show_default=True, help="Total optimiser steps.")
@click.option("--batch-size", type=int, default=16, show_default=True)
@click.option("--window", type=int, help="Frames per window [default: 30 face, 288 head].")
@click.option("--lr", type=Finite(0.0, low_open=True), default=1e-4, show_default=True)
@click.option("--encoder", default="whisper-tiny.en", show_default=True, help="Audio encoder name.")
@click.option("--channels", help="Trunk channels per level, e.g. 64,128,256.")
@click.option("--styles/--no-styles", default=False, help="One style vector per training subject.")
@click.option("--closure-weight", type=Finite(0.0), default=5.0, show_default=True,
              help="Face: loss weight of frames inside p/b/m phonemes (when the data has timings).")
@click.option("--audio-dropout", type=Finite(0.0, 1.0), default=0.1, show_default=True,
              help="Share of samples trained without audio (what classifier-free guidance needs).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--val-every", type=int, default=100, show_default=True)
@click.option("--save-every", type=int, default=500, show_default=True)
@click.option("--sampler", type=click.Choice(["ddpm", "ddim"]), default="ddpm", show_default=True,
              help="Default sampler written into the checkpoint.")
@click.option("--sample-steps", type=int, default=500, show_default=True)
@click.option("--guidance", type=Finite(0.0), help="Default guidance [default: 0.5 face, 1.0 head].")
@click.option("--threads", type=int, default=2, show_default=True, help="torch CPU threads.")
@click.option("--json", "as_json", is_flag=True, help="No progress bar; print a JSON summary.")
def command(part, data, out, init, new_style, steps, batch_size, window, lr, encoder, channels, styles,
            closure_weight, audio_dropout, seed, val_every, save_every, sampler, sample_steps, guidance, threads, as_json):
    from difface_usd.engine.training import TrainConfig, read_config, train   # before torch: sets OpenMP policy

    import torch

    from difface_usd.datasets import open_dataset

    if new_style and not init:
        raise click.BadParameter("--new-style needs --init", param_hint="--new-style")
    torch.set_num_threads(threads)
    clips, val = open_dataset(data, "train"), open_dataset(data, "val")   # lazy: read clip by clip
    if not len(clips):   # no train split in this folder: split automatically
        clips, val = open_dataset(data, "all"), None
    elif not len(val):
        val = []
    cfg = TrainConfig(part, steps=steps, batch_size=batch_size, window=window, lr=lr, encoder=encoder,
                      channels=_channels(channels), styles=styles, closure_weight=closure_weight,
                      audio_dropout=audio_dropout, seed=seed, val_every=val_every,
                      save_every=save_every, sampler=sampler, sample_steps=sample_steps, guidance=guidance,
                      init=init, new_style=new_style)
    path = train(clips, out, cfg, val_clips=val, progress=not as_json,
                 log=None if as_json else click.echo)
    config = read_config(path)
    summary = {"model": str(path), "part": part, "steps": config["training"]["completed_steps"],
               "val_loss": config["training"]["val_loss"], "styles": config["styles"],
               "audio_encoder": config["audio_encoder"]["name"]}
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True))
    else:
        click.echo(f"wrote {path} ({summary['steps']} steps, val loss {summary['val_loss']})")
