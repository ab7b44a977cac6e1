"""The official 3DiFACE release (github bala1144/3DiFACE) timed end to end on CPU, with random weights.

    .venv/bin/python benchmarks/official_release.py --official DIR [--lengths 2,4] [--steps 500]
        [--threads 2] [--frames cover|script] [--rounds 1] [--offset 0] [--json]

Nothing of the release is vendored: its modules are imported at run time from DIR, and one call runs
the path of its ``evaluate/complete_face_animation/complete_syn_w_sty.py`` in generate mode (that script
itself is not imported: it needs omegaconf, librosa, pyrender, FLAME and the MPI-licensed files):

1. the audio normalised by ``Wav2Vec2FeatureExtractor`` (its ``Wav2Vec2Processor``), resampled to 16 kHz
   if needed (its ``librosa.load``);
2. the face model's ``p_sample_loop`` through ``ClassifierFreeSampleModel`` at s = 0.5 (``comp_syn.yaml``),
   shape ``[1, frames, 15069]``; the face model re-runs wav2vec2 inside every call, twice a step;
3. the 64-wide audio features from the generalized face model (``encode_audio``), as the script does;
4. the head model's ``p_sample_loop``, shape ``[1, frames, 3]``.

Left out (output only, a few numbers a frame): the head pose de-standardisation, FLAME's neck rotation,
rendering and ``.npy`` dumps. The tqdm progress bar is off.

The release's ``args.yml`` (network sizes, schedule, noise sampler) ship only with the weights, so they are
chosen here; where the code allows a choice the cheaper one is taken, so the official figure is if anything
too fast (the ratio too low):

* wav2vec2: ``Wav2Vec2Config()`` defaults (the wav2vec2-base shape of facebook/wav2vec2-base-960h: 7 conv
  layers of 512, 12 transformer layers of 768, FFN 3072), random init, no download; eager attention,
  because the release's forward sets ``output_attentions`` (transformers 5 refuses that under SDPA; the
  4.31 it pins had only eager attention for wav2vec2). This dominates the cost.
* face (``unet_w_cond_mask``, and the same for the audio-feature model): 15069 in and out, ch 64,
  ch_multi [1, 2]: its infusion convs fit only when channels double per level (audio is reshaped
  [B, C, T] to [B, 2C, T/2]) and its 30-frame training windows allow one level; swish, no norm, reflect
  padding, 8 identities, cond_mask_prob 0.1.
* head (``in_to_motion_unet_w_audio_cond_with_cond_mask``): 4 in (pose + frame flag), 3 out, ch 64 (forced:
  it takes the face model's 64-wide audio features at width ch), ch_multi [1]*5: four stride-2 levels. The
  script's 32-frame rounding ("to accommodate the convolutional compression") allows up to five, but five
  fail on the script's own 32-frame case (a 2 s line: reflect padding of a 1-frame tensor); all ones is
  the cheapest width. No identity map.
* diffusion: the face ``motiondiffuse_w_cust_noise_losses`` and head ``masked_head_diffuse_w_cust_noise_losses
  _noclamp`` classes, linear schedule of ``steps`` (>= 20) steps, START_X, FIXED_SMALL, ``pred_disp`` (face) and
  frame flags (head). Noise: ``random_Noise`` (``rand_like``), the release's cheapest sampler; its
  ``Disp_Noise`` would add a 15069 x 15069 matrix product per frame and step.
* Their training-only ``loss_helpers`` (FLAME_masks.pkl and the training losses) is overridden with a
  no-op in a subclass: sampling never reads what it builds. No import is stubbed.

Frames: ``cover`` (default) pads the line with silence up to the next multiple of 32 frames, so the whole
line is animated, and divides by the seconds animated (frames / 30). ``script`` cuts as the script does
(whole seconds, then down to a multiple of 32 frames: a 2 s line gets 32 frames, 1.07 s) and divides by the
line's length, as a user of the script would see it.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

FPS, SR, N_VERTS3 = 30, 16_000, 15069
GUIDANCE = 0.5
MIN_STEPS = 20                  # 1000 / steps * 0.02, their last linear beta, must stay <= 1
SUBJECTS = " ".join(f"subject{i}" for i in range(8))     # only their count (8 one-hot classes) matters
FACE_FILE = "face_animation_model/model/cond_model_for_win30/diffnoise_2_motion_concat_w_audio_cond.py"
REQUIRED = (FACE_FILE, "face_animation_model/model/conv_head_model/conv_concat_w_audio_cond_skip.py",
            "face_animation_model/model/cfg_sampler.py", "face_animation_model/model/wav2vec.py",
            "face_animation_model/diffusion/motiondiffuse_w_cust_noise_losses.py",
            "face_animation_model/diffusion/masked_head_diffuse_w_cust_noise_losses_noclamp.py",
            "face_animation_model/diffusion/Disp_noise_sampler.py",
            "face_animation_model/evaluate/complete_face_animation/complete_syn_w_sty.py")
FACE_NET = dict(in_channel=N_VERTS3, out_channel=N_VERTS3, ch=64, ch_multi=[1, 2], activation="swish", norm=None,
                padding_type="reflect", dec_model="decoder_2layer_block_w_audio_new_layers", num_identity_classes=8,
                cond_mask_prob=0.1, cond_mode="audio", train_subjects=SUBJECTS, dataset="vocaset")
HEAD_NET = dict(in_channel=4, out_channel=3, ch=64, ch_multi=[1] * 5, activation="swish", norm=None,
                padding_type="reflect", num_identity_classes=8, use_identity=False, cond_mask_prob=0.0,
                cond_mode="audio", train_subjects=SUBJECTS, dataset="vocaset")
NOISE = {"target": "face_animation_model.diffusion.Disp_noise_sampler.random_Noise", "params": {"std_scale": 0.02}}


class NotACheckout(SystemExit):
    """DIR is not a checkout of the official 3DiFACE release."""


def check_checkout(root: str | Path) -> Path:
    """``root`` resolved, or ``NotACheckout`` naming what is missing."""
    path = Path(root).expanduser().resolve()
    missing = [f for f in REQUIRED if not (path / f).is_file()]
    if missing:
        raise NotACheckout(f"--official {root}: not a checkout of the official 3DiFACE release "
                           f"(github bala1144/3DiFACE): {len(missing)} of its files missing, e.g. {missing[0]}")
    return path


@contextlib.contextmanager
def _random_wav2vec2(module):
    """Their ``create_audio_encoder`` calls ``Wav2Vec2Model.from_pretrained`` (a download); build the
    same class from the base config with random weights instead, for as long as the models are built."""
    from transformers import Wav2Vec2Config

    cls = module.Wav2Vec2Model
    saved = cls.__dict__.get("from_pretrained")
    cls.from_pretrained = classmethod(lambda c, *a, **k: c(Wav2Vec2Config(attn_implementation="eager")))
    try:
        yield
    finally:
        if saved is None:
            del cls.from_pretrained
        else:
            cls.from_pretrained = saved


def _sampling_only(diffusion_cls):
    """Their diffusion class without the training-only ``loss_helpers`` (it loads FLAME_masks.pkl)."""
    return type(f"SamplingOnly{diffusion_cls.__name__}", (diffusion_cls,),
                {"loss_helpers": lambda self, loss_terms: None})


def _diffusion(module, steps: int, **extra):
    cls = _sampling_only(module.GaussianDiffusion)
    if steps < MIN_STEPS:
        raise ValueError(f"{steps} steps: their linear schedule needs >= {MIN_STEPS} (its betas pass 1 below)")
    with contextlib.redirect_stdout(sys.stderr):      # they print the noise config
        return cls(noise_schedule="linear", scale_beta=1.0, diffusion_steps=steps, model_mean_type="START_X",
                   model_var_type="FIXED_SMALL", loss_type="MSE", noise_cfg=NOISE, **extra)


@dataclass
class OfficialPipeline:
    """The release's models, built once and held (as a batch worker would)."""
    face: torch.nn.Module           # ClassifierFreeSampleModel around the face model
    audio_features: torch.nn.Module  # the generalized face model, for the head's audio features
    head: torch.nn.Module
    face_diffusions: dict
    head_diffusions: dict
    normalise: object               # Wav2Vec2FeatureExtractor
    modules: dict

    def diffusions(self, steps: int):
        """(face, head) diffusion of ``steps`` steps (their p_sample_loop runs every step it has)."""
        if steps not in self.face_diffusions:
            self.face_diffusions[steps] = _diffusion(self.modules["face_diffusion"], steps, pred_disp=True)
            self.head_diffusions[steps] = _diffusion(self.modules["head_diffusion"], steps, pred_type="head",
                                                     enable_frame_flag=True)
        return self.face_diffusions[steps], self.head_diffusions[steps]


def _import_release(root: Path) -> dict:
    import importlib

    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    names = {"wav2vec": "face_animation_model.model.wav2vec",
             "face": "face_animation_model.model.cond_model_for_win30.diffnoise_2_motion_concat_w_audio_cond",
             "head": "face_animation_model.model.conv_head_model.conv_concat_w_audio_cond_skip",
             "cfg": "face_animation_model.model.cfg_sampler",
             "face_diffusion": "face_animation_model.diffusion.motiondiffuse_w_cust_noise_losses",
             "head_diffusion": "face_animation_model.diffusion.masked_head_diffuse_w_cust_noise_losses_noclamp"}
    modules = {key: importlib.import_module(name) for key, name in names.items()}
    origin = Path(modules["face"].__file__).resolve()
    if origin != (root / FACE_FILE).resolve():
        raise NotACheckout(f"face_animation_model was imported from {origin}, not from {root}")
    return modules


def build(root: str | Path, *, steps: int = 500, seed: int = 0) -> OfficialPipeline:
    """The official pipeline from the checkout at ``root``, random weights, warmed by one short call."""
    from transformers import Wav2Vec2FeatureExtractor

    path = check_checkout(root)
    os.environ["HF_HUB_OFFLINE"] = "1"                # random weights: nothing may be fetched
    modules = _import_release(path)
    torch.manual_seed(seed)
    with _random_wav2vec2(modules["wav2vec"]):
        face = modules["face"].unet_w_cond_mask(**FACE_NET).eval()
        audio_features = modules["face"].unet_w_cond_mask(**FACE_NET).eval()
    head = modules["head"].in_to_motion_unet_w_audio_cond_with_cond_mask(**HEAD_NET).eval()
    pipe = OfficialPipeline(face=modules["cfg"].ClassifierFreeSampleModel(face, GUIDANCE),
                            audio_features=audio_features, head=head, face_diffusions={}, head_diffusions={},
                            normalise=Wav2Vec2FeatureExtractor(), modules=modules)
    pipe.diffusions(steps)
    run(pipe, np.zeros(SR, np.float32), SR, steps=MIN_STEPS, frames=32)     # warm: allocator, first calls
    return pipe


def frames_for(seconds: float, mode: str = "cover") -> int:
    """Frames the release animates for a line of ``seconds`` (its convolutions need multiples of 32)."""
    if mode == "script":            # complete_syn_w_sty.prepare_batch: whole seconds, then down to 32s
        return int(seconds) * FPS // 32 * 32
    if mode == "cover":
        return -(-round(seconds * FPS) // 32) * 32
    raise ValueError(f"frames mode {mode!r}: expected 'cover' or 'script'")


def run(pipe: OfficialPipeline, wav: np.ndarray, sr: int, *, steps: int, frames: int | None = None):
    """One end-to-end call: (face vertices [frames, 5023, 3], head pose [1, frames, 3])."""
    if sr != SR:
        from scipy.signal import resample_poly

        wav = resample_poly(wav, SR, sr).astype(np.float32)
    frames = frames or frames_for(len(wav) / SR, "script")
    need = int(frames / FPS * SR)
    wav = np.pad(wav, (0, max(0, need - len(wav))))[:need]
    audio = torch.from_numpy(np.squeeze(pipe.normalise(wav, sampling_rate=SR).input_values)).float().view(1, -1)
    template, one_hot = torch.zeros(1, N_VERTS3), torch.zeros(1, 8)
    one_hot[0, 2] = 1                                      # comp_syn.yaml's condition_index
    face_diffusion, head_diffusion = pipe.diffusions(steps)
    batch = (audio, torch.zeros(1, frames, N_VERTS3), template, one_hot, "line.wav")
    with torch.no_grad():
        face = face_diffusion.p_sample_loop(pipe.face, (1, frames, N_VERTS3), progress=False, dump_steps=None,
                                            model_kwargs={"batch": batch})
        verts = face[-1].reshape(-1, 5023, 3)
        feats = pipe.audio_features.encode_audio(audio, frames)
        head_batch = (feats, torch.zeros(1, frames, 3), template, one_hot, "line.wav")
        pose = head_diffusion.p_sample_loop(pipe.head, (1, frames, 3), progress=False,
                                            model_kwargs={"batch": head_batch})
    return verts, pose


def time_call(pipe: OfficialPipeline, wav: np.ndarray, sr: int, *, steps: int = 500, mode: str = "cover",
              seed: int = 0) -> dict:
    """Seconds of compute per second of audio of one end-to-end call (see the module doc for ``mode``)."""
    seconds = len(wav) / sr
    frames = frames_for(seconds, mode)
    if frames < 32:
        raise ValueError(f"a {seconds:g} s line gives {frames} frames in {mode!r} mode (the release needs >= 32)")
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    run(pipe, wav, sr, steps=steps, frames=frames)
    wall = time.perf_counter() - t0
    per = frames / FPS if mode == "cover" else seconds
    return {"seconds": seconds, "frames": frames, "steps": steps, "wall_s": wall, "s_per_s": wall / per}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--official", metavar="DIR", required=True, help="a checkout of github bala1144/3DiFACE")
    ap.add_argument("--lengths", default="2,4")
    ap.add_argument("--steps", type=int, default=500, help="DDPM steps of face and head (the paper: 500)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", choices=("cover", "script"), default="cover")
    ap.add_argument("--rounds", type=int, default=1, help="calls per length (one build); medians are printed")
    ap.add_argument("--offset", type=int, default=0, help="where in the speech sample the lines start")
    ap.add_argument("--json", action="store_true", help="print one JSON line {length: s_per_s, ...} only")
    args = ap.parse_args(argv)
    check_checkout(args.official)
    torch.set_num_threads(args.threads)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_e2e import speech

    pipe = build(args.official, steps=args.steps)
    lengths = [float(x) for x in args.lengths.split(",")]
    results = {f"{sec:g}": [time_call(pipe, *speech(sec, offset=args.offset + r), steps=args.steps, mode=args.frames,
                                      seed=r) for r in range(args.rounds)] for sec in lengths}
    if args.json:
        print(json.dumps({k: {**v[0], "s_per_s": statistics.median(x["s_per_s"] for x in v)}
                          for k, v in results.items()}))
        return
    print(f"official 3DiFACE release at {args.official}, random weights, DDPM-{args.steps} face (s = {GUIDANCE}) + "
          f"head, {args.threads} threads, frames {args.frames!r}, load average {os.getloadavg()[0]:.1f}:")
    for key, v in results.items():
        print(f"  {key:>5} s line: {v[0]['frames']} frames, {statistics.median(x['wall_s'] for x in v):8.1f} s, "
              f"{statistics.median(x['s_per_s'] for x in v):8.2f} s per s (median of {len(v)})")


if __name__ == "__main__":
    main()
