"""End-to-end speed as users see it: ``synthesize()``, ``difface batch`` vs ``difface process``, Dask.

    .venv/bin/python benchmarks/bench_e2e.py [--only lines,batch,dask] [--rounds 3] [--repeats 5] [--threads 2]
        [--lengths 2,4,10,60] [--batch-lines 20] [--dask-shots 8] [--against /work/main]
        [--official DIR [--official-steps 500] [--official-frames cover|script]]

* ``lines``: seconds of compute per second of audio of ``synthesize()`` with warm models (loaded
  once, as a batch worker holds them; the audio-feature cache is cleared before every call, so
  Whisper runs each time), shipped models, DDPM-500 at s = 0.5 and DDIM-50, speech input. Each
  round is a fresh process timing each setting as the median of ``--repeats`` calls (other speech
  each); rounds interleave every setting (and, with ``--against DIR``, this
  checkout with another, e.g. the code before a change); medians are printed.
* ``--official DIR`` (with ``lines``): also the official 3DiFACE release from a checkout of it
  (github bala1144/3DiFACE; imported from DIR at run time, never vendored), random weights, its own
  sampling path (wav2vec2, face DDPM at s = 0.5 through its ClassifierFreeSampleModel, head DDPM), built
  once per round in a fresh process and warmed (see benchmarks/official_release.py for the network
  sizes chosen and the frame rounding); its rounds interleave with ours (which goes first alternates),
  and a table of official s/s, ours at DDPM-500 and DDIM-50 and the ratios (official / ours), medians,
  is printed. ``--official-steps`` lowers the official step count for a smoke run: the table then says
  what ran and extrapolates nothing. ``--lengths`` defaults to 2,4 with ``--official`` (an official
  call costs minutes).
* ``batch``: ``--batch-lines`` lines of 1-6 s (shots with the default head): one ``difface process``
  per shot (a new process each, as a farm wrapper runs it) against one ``difface batch`` call
  (models loaded once, lines denoised together), in lines per minute; model defaults (DDPM-500).
* ``dask``: ``--dask-shots`` shots of 2 s on a LocalCluster of 1 and of 2 single-threaded workers
  (workers started, models and Whisper loaded before the clock starts), model defaults (DDPM-500).

Every figure is measured when the script runs; nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if "--child-root" in sys.argv:      # time another checkout's code (``--against``): import it first
    sys.path.insert(0, sys.argv[sys.argv.index("--child-root") + 1])
else:
    sys.path.insert(0, str(ROOT))
SPEECH = sorted((ROOT / "tests" / "data" / "corpus_sample" / "audio").glob("*.wav"))


def speech(seconds: float, offset: int = 0) -> tuple[np.ndarray, int]:
    """``seconds`` of recorded TTS speech (the corpus sample, tiled), starting ``offset`` seconds in."""
    from difface_usd.audio_io import load_audio

    parts = [load_audio(p) for p in SPEECH]
    sr = parts[0][1]
    wav = np.concatenate([p[0] for p in parts])
    start = (offset * sr) % len(wav)
    need = int(seconds * sr)
    reps = -(-(start + need) // len(wav))
    return np.tile(wav, reps)[start:start + need].astype(np.float32), sr


SETTINGS = [("ddpm", 500), ("ddim", 50)]
MODEL_ENV = "DIFFACE_BENCH_MODEL"   # --model, handed to the round processes


def time_lines(lengths: list[float], rnd: int, model: str | None = None, repeats: int = 1) -> dict[str, float]:
    """One round: s compute per s audio of ``synthesize()`` for every length and setting, the
    median of ``repeats`` calls (each on other speech, the feature cache cleared): a call of a
    fraction of a second catches the machine's moment, an official call of minutes averages it."""
    from difface_usd.engine.api import load_models, synthesize
    from difface_usd.engine.audio import clear_memory_cache

    models = load_models(model)
    synthesize(speech(1.0), model=models, steps=2)            # warm: weights, Whisper, allocator
    out = {}
    for sec in lengths:
        for sampler, steps in SETTINGS:
            calls = []
            for k in range(repeats):
                audio = speech(sec, offset=rnd * repeats + k)
                clear_memory_cache()
                t0 = time.perf_counter()
                synthesize(audio, model=models, sampler=sampler, steps=steps, guidance=0.5, seed=rnd * repeats + k)
                calls.append((time.perf_counter() - t0) / sec)
            out[f"{sec:g}/{sampler}/{steps}"] = statistics.median(calls)
    return out


def _child_round(root: str, lengths: list[float], rnd: int, threads: int, repeats: int) -> dict[str, float]:
    """A round in a fresh process importing ``root``'s difface (its own venv when it has one)."""
    python = Path(root) / ".venv" / "bin" / "python"
    cmd = [str(python if python.is_file() else sys.executable), __file__, "--child-root", root, "--threads",
           str(threads), "--lengths", ",".join(f"{x:g}" for x in lengths), "--child-round", str(rnd),
           "--repeats", str(repeats)]
    if os.environ.get(MODEL_ENV):
        cmd += ["--model", os.environ[MODEL_ENV]]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
    if out.returncode != 0:
        raise SystemExit(f"round in {root} failed: {out.stderr[-800:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _official_round(rnd: int, *, lengths: list[float], threads: int, official: dict) -> dict[str, dict]:
    """A round of the official release in a fresh process (benchmarks/official_release.py)."""
    cmd = [sys.executable, str(Path(__file__).with_name("official_release.py")), "--official", official["dir"],
           "--lengths", ",".join(f"{x:g}" for x in lengths), "--steps", str(official["steps"]),
           "--frames", official["frames"], "--threads", str(threads), "--offset", str(rnd), "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise SystemExit(f"official round failed: {out.stderr[-800:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_lines(lengths: list[float], rounds: int, threads: int, against: str | None, *,
                official: dict | None = None, repeats: int = 1) -> None:
    """Rounds interleave every length and setting (and, with ``against``, the two checkouts; with
    ``official``, the official release, going first in odd rounds)."""
    roots = [str(ROOT)] + ([against] if against else [])
    times: dict[str, dict[str, list[float]]] = {r: {} for r in roots}
    runs: list[dict[str, dict]] = []
    for rnd in range(rounds):
        order = roots + (["official"] if official else [])
        for who in (order[::-1] if rnd % 2 else order):
            if who == "official":
                runs.append(_official_round(rnd, lengths=lengths, threads=threads, official=official))
                continue
            for key, value in _child_round(who, lengths, rnd, threads, repeats).items():
                times[who].setdefault(key, []).append(value)
    print(f"synthesize(), warm {os.environ.get(MODEL_ENV) or 'shipped'} models, s = 0.5, speech, median of {rounds} interleaved rounds "
          f"of the median of {repeats} calls (s compute per s audio; Whisper + face + head):")
    head = " ".join(f"{f'{s.upper()}-{n}':>12}" for s, n in SETTINGS)
    print(f"{'audio':>7} {head}" + (f"   | {against}: {head}   | speed-up" if against else ""))
    for sec in lengths:
        row = []
        for root in roots:
            row.append([statistics.median(times[root][f"{sec:g}/{s}/{n}"]) for s, n in SETTINGS])
        line = f"{sec:>6g}s " + " ".join(f"{v:>12.4f}" for v in row[0])
        if against:
            line += "   | " + " ".join(f"{v:>12.4f}" for v in row[1]) + "   | " + " ".join(
                f"{b / a:>5.2f}x" for a, b in zip(row[0], row[1]))
        print(line)
    if official:
        print_official(lengths, ours=times[str(ROOT)], runs=runs, official=official)


def print_official(lengths: list[float], *, ours: dict[str, list[float]], runs: list[dict[str, dict]],
                   official: dict) -> None:
    """The official release beside this checkout's ``synthesize()``: medians over the rounds."""
    steps, frames = official["steps"], {f"{s:g}": runs[0][f"{s:g}"]["frames"] for s in lengths}
    print(f"official 3DiFACE release ({official['dir']}), random weights, DDPM-{steps} face at s = 0.5 + head DDPM-"
          f"{steps}, frames {official['frames']!r} ({', '.join(f'{k} s: {v}' for k, v in frames.items())}), "
          f"vs synthesize() above, median of {len(runs)} interleaved rounds (s compute per s audio; ratio = "
          "official / difface):")
    if steps != 500:
        print(f"  (smoke run: the official release ran DDPM-{steps}, not the paper's 500; the ratios are against "
              f"that DDPM-{steps} as run, nothing extrapolated)")
    print(f"{'audio':>7} {f'official DDPM-{steps}':>20} {'difface DDPM-500':>17} {'ratio':>9} "
          f"{'difface DDIM-50':>16} {'ratio':>9}")
    for sec in lengths:
        theirs = statistics.median(r[f"{sec:g}"]["s_per_s"] for r in runs)
        ddpm, ddim = (statistics.median(ours[f"{sec:g}/{s}/{n}"]) for s, n in SETTINGS)
        print(f"{sec:>6g}s {theirs:>20.2f} {ddpm:>17.4f} {theirs / ddpm:>8.1f}x {ddim:>16.4f} {theirs / ddim:>8.1f}x")


def make_shots(folder: Path, lengths: list[float]) -> list[Path]:
    """Shots with the default head and speech lines of ``lengths`` seconds."""
    import soundfile as sf

    from difface_usd.assets import default_head
    from difface_usd.stage.shot import write_head_asset, write_shot

    head = default_head()
    asset = write_head_asset(folder / "head.usda", head.points, head.faces, head.pivot)
    shots = []
    for i, sec in enumerate(lengths):
        wav, sr = speech(sec, offset=3 * i)
        sf.write(str(folder / f"line{i:03d}.wav"), wav, sr, subtype="PCM_16")
        shots.append(write_shot(folder / f"sh{i:03d}.usda", asset, audio=str(folder / f"line{i:03d}.wav"),
                                duration=sec, seed=i))
    return shots


def _difface(*args) -> None:
    out = subprocess.run([sys.executable, "-m", "difface_cli.main", *map(str, args)], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"difface {' '.join(map(str, args[:2]))} failed: {out.stderr[-500:]}")


def bench_batch(n_lines: int, threads: int) -> None:
    lengths = list(np.random.default_rng(0).uniform(1.0, 6.0, n_lines).round(2))
    with tempfile.TemporaryDirectory() as tmp:
        shots = make_shots(Path(tmp), lengths)
        env_threads = {"OMP_NUM_THREADS": str(threads)}
        os.environ.update(env_threads)
        t0 = time.perf_counter()
        for shot in shots:
            _difface("process", shot, "--json", "--force")
        one_by_one = time.perf_counter() - t0
        batched = {}
        from difface_usd.batch import default_processes

        for processes in (1, default_processes()):
            t0 = time.perf_counter()
            _difface("batch", *shots, "--json", "--force", "--log-dir", Path(tmp) / "logs",
                     "--processes", str(processes))
            batched[processes] = time.perf_counter() - t0
    print(f"{n_lines} lines of 1-6 s ({sum(lengths):.1f} s of audio), model defaults (DDPM-500), {threads} threads:")
    print(f"  one difface process per shot: {one_by_one:7.1f} s = {60 * n_lines / one_by_one:6.1f} lines/min")
    for processes, seconds in batched.items():
        print(f"  one difface batch call, {processes} process(es): {seconds:7.1f} s = "
              f"{60 * n_lines / seconds:6.1f} lines/min ({one_by_one / seconds:.2f}x)")


def _warm_worker() -> int:
    """Load the models and Whisper, and run torch's first calls, before the clock starts."""
    from difface_usd.engine.api import synthesize

    synthesize(speech(1.0), steps=2)
    return os.getpid()


def _burn(_=None) -> float:
    t0, x = time.perf_counter(), 0
    for i in range(15_000_000):
        x += i
    return time.perf_counter() - t0


def machine_ceiling(rounds: int) -> float:
    """Throughput of 2 processes over 1 on the same pure-Python work, here and now: what any
    2-worker speed-up can reach (on a shared machine whose scheduler shares CPU per session, ~1)."""
    import multiprocessing as mp

    ratios = []
    for _ in range(rounds):
        walls = {}
        for n in (1, 2):
            with mp.get_context("spawn").Pool(n) as pool:
                pool.map(_burn, range(n))                       # start-up outside the clock
                t0 = time.perf_counter()
                pool.map(_burn, range(2 * n))
                walls[n] = time.perf_counter() - t0
        ratios.append(2 * walls[1] / walls[2])
    return statistics.median(ratios)


def bench_dask(n_shots: int, rounds: int) -> None:
    """Rounds alternate 1 and 2 workers (a fresh cluster each); medians are printed."""
    import logging

    from distributed import Client, LocalCluster, wait

    from difface_usd.batch import _dask_task, make_tasks

    wall: dict[int, list[float]] = {1: [], 2: []}
    task_s: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        shots = make_shots(Path(tmp), [2.0] * n_shots)
        tasks = make_tasks([str(s) for s in shots], force=True)
        for _ in range(rounds):
            for workers in (1, 2):
                with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
                    client.run(_warm_worker)
                    t0 = time.perf_counter()
                    futures = [client.submit(_dask_task, t, pure=False) for t in tasks]
                    wait(futures)
                    wall[workers].append(time.perf_counter() - t0)
                    results = [f.result() for f in futures]
                failed = [r.error for r in results if r.status == "failed"]
                if failed:
                    raise SystemExit(f"dask shots failed: {failed[:2]}")
                if workers == 2 and len({r.worker for r in results}) != 2:
                    print("  (warning: one worker ran every task)")
                task_s[workers].append(statistics.median(r.seconds for r in results))
    w1, w2 = statistics.median(wall[1]), statistics.median(wall[2])
    print(f"Dask LocalCluster, {n_shots} shots of 2 s, model defaults (DDPM-500), single-threaded workers (warm), "
          f"median of {rounds} alternating rounds:")
    print(f"  1 worker {w1:6.1f} s, 2 workers {w2:6.1f} s: {w1 / w2:.2f}x; median task "
          f"{statistics.median(task_s[1]):.1f} s vs {statistics.median(task_s[2]):.1f} s "
          "(a task slower with 2 workers means the second found no free core)")
    print(f"  control: 2 processes over 1 on pure-Python work in this session now: {machine_ceiling(rounds):.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="lines,batch,dask")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5, help="lines: calls per setting in a round (their median)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--lengths", help="seconds, comma-separated (default 2,4,10,60; 2,4 with --official)")
    ap.add_argument("--batch-lines", type=int, default=20)
    ap.add_argument("--dask-shots", type=int, default=8)
    ap.add_argument("--against", metavar="DIR", help="also time another difface checkout (e.g. the main branch)")
    ap.add_argument("--official", metavar="DIR", help="also time the official 3DiFACE release from a checkout of it")
    ap.add_argument("--official-steps", type=int, default=500, help="its DDPM steps (lower only for a smoke run)")
    ap.add_argument("--official-frames", choices=("cover", "script"), default="cover",
                    help="cover: the whole line, padded to 32-frame multiples; script: its script's cut")
    ap.add_argument("--model", metavar="DIR", help="time this model folder instead of the shipped models "
                    "(e.g. a copy whose audio_encoder config says precision: bfloat16); lines only")
    ap.add_argument("--child-root", help=argparse.SUPPRESS)
    ap.add_argument("--child-round", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.lengths = args.lengths or ("2,4" if args.official else "2,4,10,60")
    if args.model and not args.child_root:
        os.environ[MODEL_ENV] = os.path.abspath(args.model)
    import torch

    torch.set_num_threads(args.threads)
    if args.child_root:
        print(json.dumps(time_lines([float(x) for x in args.lengths.split(",")], args.child_round, args.model,
                                    args.repeats)))
        return
    only = set(args.only.split(","))
    official = None
    if args.official:
        from official_release import MIN_STEPS, check_checkout

        if "lines" not in only or args.official_steps < MIN_STEPS:
            raise SystemExit(f"--official needs --only to include lines and --official-steps >= {MIN_STEPS}")
        official = {"dir": str(check_checkout(args.official)), "steps": args.official_steps,
                    "frames": args.official_frames}
    print(f"difface end-to-end benchmark: torch {torch.__version__}, {args.threads} threads, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")
    if "lines" in only:
        bench_lines([float(x) for x in args.lengths.split(",")], args.rounds, args.threads, args.against,
                    official=official, repeats=args.repeats)
    if "batch" in only:
        bench_batch(args.batch_lines, args.threads)
    if "dask" in only:
        bench_dask(args.dask_shots, args.rounds)
    print(f"load average {os.getloadavg()[0]:.1f} at end (the machine is shared: figures are noisy)")


if __name__ == "__main__":
    main()
