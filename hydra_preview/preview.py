"""`render()`: the composed stage -> EXR frames, sRGB proxies, a contact sheet and review movies.

Frames are cut into contiguous chunks and spread over worker processes (spawned, each with its
own opened stage and its own VTK window); the parent does the framing before and the sheet and
movies after. Everything a run writes goes through a temporary file and a rename.
"""
from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import NamedTuple

import numpy as np
import soundfile

from difface_usd.errors import DiffaceError, OutputError, StageError
from difface_usd.stage.names import VARIANT_SET as SAMPLES_VARIANT_SET  # the result layer's samples

from .camera import ViewCamera
from .exr import frame_path, write_exr
from .review import contact_sheet, display_image, encode_movie, pick_evenly, write_image
from .scene import PreviewShot, auto_camera

BACKENDS = ("auto", "vtk", "raster")
CHUNK = 8                    # frames per task: big enough to amortise a task, small for balance
FRAMES_PER_WORKER = 24       # a spawned worker imports pxr, VTK and OIIO first: not worth it for a few frames
CONTACT_FRAMES = 12


@dataclass
class RenderReport:
    stage: str
    backend: str                       # "vtk" or "raster": what actually drew
    renderer: str                      # backend with version and GL window class
    fallback_reason: str | None        # why "auto" did not use VTK
    frames: list[int]
    resolution: tuple[int, int]
    camera: str
    variants: list[str]                # "" for the selected variant
    exrs: list[str] = field(default_factory=list)
    proxies: list[str] = field(default_factory=list)
    contact_sheets: list[str] = field(default_factory=list)
    movies: list[str] = field(default_factory=list)
    seconds: float = 0.0               # wall time of the whole call
    fps: float = 0.0                   # frames written (all variants) per second, first frame started
                                       # to last written, over all workers (start-up not included)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)


@dataclass(frozen=True)
class _Job:
    """What a worker needs to render one chunk; plain data so it pickles."""
    stage_path: str
    selection: tuple                   # ((prim_path, set_name), variant) or ()
    variant: str
    name: str
    frames: tuple[int, ...]
    out_dir: str
    resolution: tuple[int, int]
    camera: ViewCamera                 # the automatic framing, or the USD camera at the first frame
    camera_path: str | None            # a USD camera is re-read at every frame (it may be animated)
    backend: str
    metadata: tuple                    # ((key, value), ...) shared by every frame
    highlight: tuple = ()              # region names tinted on every mesh that has them


class WrittenFrame(NamedTuple):
    """One frame a worker wrote."""
    variant: str
    frame: int
    exr: str
    proxy: str
    renderer: str                      # what drew it (RenderReport.renderer)
    began: float                       # wall clock (comparable across workers) when it started
    ended: float                       # ... and when both its files were written


def parse_frames(frames, shot: PreviewShot) -> list[int]:
    """None -> the stage's range; (a, b) or "A:B" -> a..b inclusive, inside the stage's range."""
    first, last = shot.frame_range()
    if frames is None:
        return list(range(first, last + 1))
    if isinstance(frames, str):
        try:
            a, b = (int(x) for x in frames.split(":"))
        except ValueError:
            raise StageError(f"{shot.path}: --frames '{frames}' is not A:B (two whole frame numbers)") from None
    else:
        a, b = (int(x) for x in frames)
    if a > b or a < first or b > last:
        raise StageError(f"{shot.path}: frames {a}:{b} are not inside the shot's frames {first}:{last}")
    return list(range(a, b + 1))


def variant_selections(shot: PreviewShot, variants: str) -> list[tuple[tuple, str]]:
    """[(selection, label)]: the selected variant only, or every variant of one variant set.
    `variants` is "selected", "all" (the diffaceSample set, else the stage's only variant set)
    or "/Prim{set}" to name the set."""
    if variants == "selected":
        return [((), "")]
    sets = shot.variant_sets(always=(SAMPLES_VARIANT_SET,))
    if variants == "all":
        preferred = [s for s in sets if s[1] == SAMPLES_VARIANT_SET]
        chosen = preferred or sets
        if len(chosen) != 1:
            listing = ", ".join(f"{p}{{{n}}}" for p, n, _ in chosen) or "none"
            raise StageError(f"{shot.path}: --variants all needs exactly one diffaceSample set or other variant set with 2+ variants, "
                             f"found {listing}; name one as /Prim{{set}}")
        prim_path, set_name, names = chosen[0]
    else:
        prim_path, _, rest = variants.partition("{")
        set_name = rest.rstrip("}")
        names = list(shot.variant_set(prim_path, set_name).GetVariantNames())
    return [((((prim_path, set_name), name),), name) for name in names]


def resolve_backend(backend: str) -> tuple[str, str | None]:
    """(backend to use, why VTK is not used under "auto")."""
    if backend not in BACKENDS:
        raise DiffaceError(f"unknown backend '{backend}' (choose from {', '.join(BACKENDS)})")
    if backend == "raster":
        return "raster", None
    from .vtk_backend import vtk_probe

    probe = vtk_probe()
    if probe == "ok":
        return "vtk", None
    if backend == "vtk":
        raise DiffaceError(f"VTK cannot render off-screen here ({probe}); install the Mesa GL packages "
                          "(libegl1 libgl1-mesa-dri or libosmesa6) or use --backend raster")
    return "raster", f"VTK unavailable: {probe}"


def _make_renderer(backend: str, width: int, height: int):
    if backend == "vtk":
        from .vtk_backend import VtkRenderer
        return VtkRenderer(width, height)
    from .raster import RasterRenderer
    return RasterRenderer(width, height)


_WORKER_STATE: dict = {}  # per process: opened shots by selection, and the one renderer


def _render_job(job: _Job) -> list[WrittenFrame]:
    """Render a chunk of frames."""
    shots = _WORKER_STATE.setdefault("shots", {})
    key = (job.stage_path, job.selection)
    if key not in shots:
        shots[key] = PreviewShot(job.stage_path, dict(job.selection), highlight=job.highlight)
    shot = shots[key]
    renderer_key = (job.backend, job.resolution)
    if _WORKER_STATE.get("renderer_key") != renderer_key:
        if "renderer" in _WORKER_STATE:
            _WORKER_STATE["renderer"].close()
        _WORKER_STATE["renderer"] = _make_renderer(job.backend, *job.resolution)
        _WORKER_STATE["renderer_key"] = renderer_key
    renderer = _WORKER_STATE["renderer"]
    out_dir = Path(job.out_dir)
    written = []
    for frame in job.frames:
        began = time.time()  # wall clock: comparable across the worker processes
        view = shot.usd_camera(job.camera_path, frame, job.resolution[0] / job.resolution[1]) \
            if job.camera_path else job.camera
        image = renderer.render(shot.meshes(frame), view)
        metadata = dict(job.metadata)
        metadata.update(frame=int(frame), timeCode=float(frame), renderer=renderer.describe())
        exr = frame_path(out_dir, job.name, frame, "exr")
        write_exr(exr, image, metadata)
        label = f"{job.variant}  {frame:04d}" if job.variant else f"{frame:04d}"
        proxy = frame_path(out_dir, job.name, frame, "jpg")
        write_image(proxy, display_image(image.rgba[..., :3], label))
        written.append(WrittenFrame(variant=job.variant, frame=frame, exr=str(exr), proxy=str(proxy),
                                    renderer=renderer.describe(), began=began, ended=time.time()))
    return written


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _init_worker(threads: int) -> None:
    # Mesa's llvmpipe starts one raster thread per core in every process; with one worker per
    # core that oversubscribes the machine, so give each worker its share (unless the user chose).
    os.environ.setdefault("LP_NUM_THREADS", str(threads))


def _worker_count(workers: int | None, n_frames: int, n_jobs: int) -> int:
    if workers is None:
        workers = min(_cores(), -(-n_frames // FRAMES_PER_WORKER))
    return max(1, min(workers, n_jobs))


def _run_jobs(jobs: list[_Job], workers: int, progress) -> list[WrittenFrame]:
    total = sum(len(j.frames) for j in jobs)
    done, results = 0, []
    if workers == 1:
        try:
            for job in jobs:
                results += _render_job(job)
                done += len(job.frames)
                if progress:
                    progress(done, total)
        finally:  # in the caller's process: give back the GL context and the opened stages
            if "renderer" in _WORKER_STATE:
                _WORKER_STATE["renderer"].close()
            _WORKER_STATE.clear()
        return results
    # spawn, not fork: pxr and VTK hold threads and GL state that must not be forked.
    cores = _cores()
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_init_worker,
                             initargs=(max(1, cores // workers),)) as pool:
        futures = [pool.submit(_render_job, job) for job in jobs]
        for future in as_completed(futures):
            part = future.result()
            results += part
            done += len(part)
            if progress:
                progress(done, total)
    return results


def _plan_jobs(shots: dict, selections, frame_list, *, stage_path, out: Path, size, view: ViewCamera,
               camera_path: str | None, backend: str, highlight: tuple = ()) -> list[_Job]:
    """Chunks of contiguous frames for every variant, with the metadata each frame carries."""
    stem = Path(stage_path).stem
    jobs = []
    for selection, label in selections:
        shot = shots[selection]
        metadata = (("stagePath", str(Path(stage_path).resolve())), ("provenance", shot.provenance()),
                    ("variant", shot.selected_variants()), ("camera", view.name),
                    ("framesPerSecond", float(shot.stage.GetFramesPerSecond())))
        name = f"{stem}_{label}" if label else stem
        for i in range(0, len(frame_list), CHUNK):
            jobs.append(_Job(stage_path=str(stage_path), selection=selection, variant=label, name=name,
                             frames=tuple(frame_list[i:i + CHUNK]), out_dir=str(out), resolution=size,
                             camera=view, camera_path=camera_path or None, backend=backend, metadata=metadata,
                             highlight=highlight))
    return jobs


def _write_movies(proxies: dict[str, list[str]], out: Path, stem: str, sound, fps: float) -> list[str]:
    """One movie per output name from its proxies, plus a side-by-side one when there are several
    (the variants), all with the dialogue `sound` = (samples, rate) or None."""
    wav = None
    if sound is not None:
        wav = out / f".{stem}.{os.getpid()}.audio.wav"
        soundfile.write(str(wav), sound[0], sound[1], subtype="PCM_16")
    movies = []
    try:
        for name, paths in proxies.items():
            first = _read_rgb8(paths[0])
            path = out / f"{name}.mp4"
            encode_movie(path, (_read_rgb8(p) for p in paths), fps, (first.shape[1], first.shape[0]), wav)
            movies.append(str(path))
        if len(proxies) > 1:
            path = out / f"{stem}_variants.mp4"
            firsts = [_read_rgb8(paths[0]) for paths in proxies.values()]
            size = (sum(f.shape[1] for f in firsts), firsts[0].shape[0])
            encode_movie(path, (np.hstack([_read_rgb8(p) for p in frame]) for frame in zip(*proxies.values())),
                         fps, size, wav)
            movies.append(str(path))
    finally:
        if wav is not None:
            wav.unlink(missing_ok=True)
    return movies


def _output_folder(out_dir) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create output folder ({exc.strerror})") from None
    if not os.access(out, os.W_OK):
        raise OutputError(f"{out}: output folder is not writable")
    return out


def _read_rgb8(path: str) -> np.ndarray:
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(path)
    return np.ascontiguousarray(buf.get_pixels(oiio.UINT8)[..., :3])


def render(stage_path, out_dir, *, frames=None, resolution=(512, 512), camera=None, backend="auto",
           variants="selected", movie=False, progress=None, workers=None, highlight=()) -> RenderReport:
    """Render the composed stage at `stage_path` into `out_dir`. See docs/preview.md.
    `highlight`: region names (lips, jaw, eyelids, ...) tinted teal on the meshes that have them,
    a bound character's regions read from its binding."""
    started = time.perf_counter()
    width, height = (int(v) for v in resolution)
    if width < 8 or height < 8:
        raise DiffaceError(f"resolution {width}x{height} is too small (8x8 at least)")
    highlight = tuple(highlight)
    shot = PreviewShot(stage_path, highlight=highlight)
    frame_list = parse_frames(frames, shot)
    shot.check_highlight(frame_list[0])
    selections = variant_selections(shot, variants)
    used, fallback = resolve_backend(backend)

    # One automatic framing for the whole shot and every variant, so frames and samples line up.
    shots = {sel: (shot if not sel else PreviewShot(stage_path, dict(sel), highlight=highlight)) for sel, _ in selections}
    if camera:
        view = shot.usd_camera(camera, frame_list[0], width / height)   # checks the prim up front
    else:
        view = auto_camera(list(shots.values()), frame_list, width / height)

    sound = shot.dialogue(frame_list) if movie else None   # before any frame: a bad clip fails early
    out = _output_folder(out_dir)
    jobs = _plan_jobs(shots, selections, frame_list, stage_path=stage_path, out=out, size=(width, height),
                      view=view, camera_path=camera, backend=used, highlight=highlight)
    results = _run_jobs(jobs, _worker_count(workers, sum(len(j.frames) for j in jobs), len(jobs)), progress)
    # Throughput from the first frame started to the last one written (worker start-up excluded).
    render_seconds = max(r.ended for r in results) - min(r.began for r in results)
    names = {job.variant: job.name for job in jobs}
    done: dict[str, dict[int, WrittenFrame]] = {label: {} for _, label in selections}
    for written in results:
        done[written.variant][written.frame] = written

    report = RenderReport(stage=str(Path(stage_path).resolve()), backend=used, renderer=results[0].renderer,
                          fallback_reason=fallback, frames=frame_list, resolution=(width, height),
                          camera=view.name, variants=[label for _, label in selections])
    for label, frames_done in done.items():
        report.exrs += [frames_done[f].exr for f in frame_list]
        report.proxies += [frames_done[f].proxy for f in frame_list]
        sheet_path = out / f"{names[label]}_contact.png"
        picked = pick_evenly(frame_list, CONTACT_FRAMES)
        write_image(sheet_path, contact_sheet([_read_rgb8(frames_done[f].proxy) for f in picked]))
        report.contact_sheets.append(str(sheet_path))
    if movie:
        proxies = {names[label]: [frames_done[f].proxy for f in frame_list] for label, frames_done in done.items()}
        report.movies = _write_movies(proxies, out, Path(stage_path).stem, sound, shot.time_codes_per_second)
    report.seconds = time.perf_counter() - started
    report.fps = len(results) / render_seconds if render_seconds > 0 else 0.0
    return report

