"""``synth_shot()``: a new shot for an audio file, processed: what ``difface synth`` and ``difface
demo`` run (``difface_usd.pipeline.process_stage`` does the processing).

It writes the shot, its head asset (the default head, unless one is given to reference) and the
result layer, named as ``stage.shot.head_asset_path`` and ``stage.output.result_layer_path``
name them; on any error the files this call created are removed again.
"""
from __future__ import annotations

import os
from pathlib import Path

from difface_usd.errors import OutputError


def synth_shot(audio: str | os.PathLike, out: str | os.PathLike, *, tcps: float = 24.0, start: float = 1.0,
               head_asset: str | os.PathLike | None = None, force: bool = False, progress=None,
               output_mode: str | None = None, **overrides):
    """Write ``out`` (the shot) and its head asset, process it into its result layer and attach
    that; returns the ``process_stage`` summary. ``overrides``: ``process_stage``'s sampling
    settings (model, samples, seed, steps, sampler, guidance). ``output_mode`` authors
    ``difface:output``; other than points, the default head is rigged first (its ``rig`` overlay,
    ``stage.rig.default_rig_path``, is what the shot references)."""
    from difface_usd.assets import default_head
    from difface_usd.audio_io import load_audio
    from difface_usd.limits import check_overrides
    from difface_usd.pipeline import process_stage
    from difface_usd.stage.output import USD_SUFFIXES, result_layer_path
    from difface_usd.stage.rig import default_rig_path, write_rig_layer
    from difface_usd.stage.shot import head_asset_path, write_head_asset, write_shot

    check_overrides(**overrides)                           # bad flags fail before anything is written
    out_path = Path(out).absolute()
    if out_path.suffix not in USD_SUFFIXES:
        raise OutputError(f"{out_path}: the shot must be a {', '.join(USD_SUFFIXES)} file")
    asset_path = Path(head_asset).absolute() if head_asset else head_asset_path(out_path)
    result_path = result_layer_path(out_path)
    rig_path = default_rig_path(asset_path) if output_mode not in (None, "points") and not head_asset else None
    mine = [out_path, result_path] + ([] if head_asset else [asset_path]) + ([rig_path] if rig_path else [])
    existing = [p for p in mine if p.exists()]
    if existing and not force:
        raise OutputError(f"{existing[0]}: exists (use --force to replace the shot)")
    samples, rate = load_audio(audio)                      # fail on bad audio before writing anything
    try:
        if not head_asset:
            head = default_head()
            write_head_asset(asset_path, head.points, head.faces, head.pivot)
            if rig_path:
                asset_path = Path(write_rig_layer(asset_path, rig_path).layer)
        write_shot(out_path, asset_path, audio=os.path.abspath(audio), tcps=tcps, start=start,
                   duration=len(samples) / rate, output=output_mode)
        return process_stage(out_path, output=str(result_path), attach=True, force=force, progress=progress,
                             **overrides)
    except BaseException:
        for path in mine:
            if path not in existing and path.exists():
                path.unlink()
        raise
