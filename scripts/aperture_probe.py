"""Where the shipped face model's lip-sync errors come from: aperture level vs aperture timing.

    .venv/bin/python scripts/aperture_probe.py --data /work/corpus [--model DIR] [--clips 0,17,45]

Prints (1) the mean ground-truth lip aperture of each actor (every 5th clip), and (2) for a few
test clips, the generated aperture's mean, its correlation with the ground truth and its DTW
Lip-Sync, at s = 0 and s = 1, with DDIM-50 and DDPM-500. The figures quoted in the model card's
"Known limits" come from this script.
"""
from __future__ import annotations

import argparse
import collections

import numpy as np

from difface_usd import metrics
from difface_usd.assets import default_head
from difface_usd.datasets import open_dataset


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--model", default=None)
    ap.add_argument("--clips", default="0,17,45", help="test-split clip indices")
    args = ap.parse_args(argv)

    from difface_usd.engine.api import load_models, synthesize

    head = default_head()
    up, lo = head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    everything = open_dataset(args.data, split="all")
    per_actor = collections.defaultdict(list)
    for i in range(0, len(everything), 5):
        clip = everything[i]
        per_actor[(clip.meta["split"], clip.subject)].append(metrics.lip_aperture(clip.vertices, up, lo).mean())
    print("mean ground-truth lip aperture (mm) per actor:")
    for (split, actor), values in sorted(per_actor.items()):
        print(f"  {split:13s} {actor}: {np.mean(values):.2f}")

    models = load_models(args.model)
    test = open_dataset(args.data, split="test")
    for index in (int(i) for i in args.clips.split(",")):
        clip = test[index]
        gt = metrics.lip_aperture(clip.vertices, up, lo)
        print(f"{clip.id}: ground truth mean {gt.mean():.2f} mm")
        for s in (0.0, 1.0):
            for sampler, steps in (("ddim", 50), ("ddpm", 500)):
                out = synthesize((clip.audio, clip.sample_rate), model=models, seed=1, guidance=s, steps=steps,
                                 sampler=sampler, parts=("face",))
                n = min(len(gt), out.face.shape[1])
                a = metrics.lip_aperture(out.face[0][:n], up, lo)
                dtw = metrics.lip_sync_dtw(clip.vertices[:n], out.face[0][:n], up, lo)
                print(f"  s={s:.0f} {sampler}-{steps}: mean {a.mean():5.2f} mm  corr {np.corrcoef(a, gt[:n])[0, 1]:+.3f}"
                      f"  Lip-Sync {dtw:.3f} mm")


if __name__ == "__main__":
    main()
