"""``difface corpus``: build the synthetic speech-to-motion corpus."""
from __future__ import annotations

import json

import click


@click.group(name="corpus", help="Build the synthetic speech-to-motion corpus.")
def command() -> None:
    pass


@command.command("build")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Corpus folder (outside git).")
@click.option("--seed", default=0, show_default=True, type=int, help="Same seed, same bytes.")
@click.option("--actors", default=12, show_default=True, type=click.IntRange(1), help="Actors with seen voices.")
@click.option("--sentences", default=40, show_default=True, type=click.IntRange(1), help="Sentences per actor.")
@click.option("--unseen-actors", default=1, show_default=True, type=click.IntRange(0),
              help="Actors speaking with the held-out voice (split 'unseen_voice').")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1), help="Worker processes.")
@click.option("--json", "as_json", is_flag=True, help="Print the manifest summary as JSON, no progress bar.")
def build(out, seed, actors, sentences, unseen_actors, workers, as_json) -> None:
    """Speak generated sentences with flite/festival/espeak-ng voices and derive the motion."""
    from difface_usd.corpus.build import build_corpus

    if as_json:
        manifest = build_corpus(out, seed=seed, actors=actors, sentences=sentences, unseen_actors=unseen_actors,
                                workers=workers)
        click.echo(json.dumps({**manifest["summary"], "build_seconds": manifest["build_seconds"]}, sort_keys=True))
        return
    from rich.progress import Progress

    with Progress() as bar:
        task = bar.add_task("clips", total=None)
        manifest = build_corpus(out, seed=seed, actors=actors, sentences=sentences, unseen_actors=unseen_actors,
                                workers=workers, progress=lambda done, total: bar.update(task, completed=done, total=total))
    summary = manifest["summary"]
    click.echo(f"{out}: {summary['clips']} clips, {summary['duration_s'] / 60:.1f} min of speech "
               f"in {manifest['build_seconds']:.0f} s")
    for split, stats in summary["splits"].items():
        click.echo(f"  {split:13s} {stats['clips']:4d} clips {stats['duration_s'] / 60:6.1f} min")
    for engine, check in summary["alignment"].items():
        click.echo(f"  pocketsphinx vs {engine:9s}: median start difference {check['median_start_diff_ms']:.1f} ms, "
                   f"{100 * check['within_30ms']:.0f}% within 30 ms")


@command.command("demo-clip")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Folder for line.wav/.json/.txt.")
def demo_clip(out) -> None:
    """Regenerate the bundled demo line (festival SLT voice) with its text and phone timings."""
    from difface_usd.corpus.demo_clip import make_demo_clip

    info = make_demo_clip(out)
    click.echo(f"{out}/line.wav: {info['duration']:.2f} s, {len(info['phonemes'])} phones, voice {info['voice']}")


@command.command("stats")
@click.option("--data", required=True, type=click.Path(exists=True, file_okay=False), help="A built corpus folder.")
def stats(data) -> None:
    """Print size, durations, timing agreement, ground-truth lip closures and the style-ambiguity
    Lip-Sync floor of the held-out splits (JSON)."""
    from difface_usd.corpus.stats import corpus_stats, style_ambiguity

    out = corpus_stats(data)
    held_out = sorted(s for s in out["summary"]["splits"] if s in ("test", "unseen_voice"))
    out["style_ambiguity"] = {split: style_ambiguity(data, split) for split in held_out}
    click.echo(json.dumps(out, indent=1, sort_keys=True))
