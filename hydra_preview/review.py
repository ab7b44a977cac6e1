"""Review outputs through OpenImageIO and ffmpeg: sRGB proxies with burned-in frame numbers, a
contact sheet, and H.264 movies with the shot's dialogue in sync.

Display transform: OCIO's built-in config, `lin_rec709_scene` -> "sRGB - Display" with the
"Un-tone-mapped" view (the plain sRGB encoding; the ACES view would tone-map the skin darker).
"""
from __future__ import annotations

import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
from OpenImageIO import ImageBufAlgo as IBA

from difface_usd.atomic import replacing
from difface_usd.errors import OutputError

DISPLAY, VIEW, SCENE_SPACE = "sRGB - Display", "Un-tone-mapped", "lin_rec709_scene"
FONT = "DroidSans-Bold"


@lru_cache(maxsize=1)
def _display_lut() -> np.ndarray:
    """uint8 display value for every half-float bit pattern, computed once by OCIO.

    The "Un-tone-mapped" sRGB view of linear Rec.709 is the same curve on each channel, so
    running OCIO over all 65,536 half values gives the transform exactly for half pixels (what
    the EXR stores) at the cost of one table lookup per pixel."""
    halves = np.arange(65536, dtype=np.uint16).view(np.float16).astype(np.float32)
    halves = np.nan_to_num(halves, nan=0.0, posinf=65504.0, neginf=0.0)
    ramp = oiio.ImageBuf(np.ascontiguousarray(np.repeat(halves.reshape(256, 256, 1), 3, axis=2)))
    shown = IBA.ociodisplay(ramp, DISPLAY, VIEW, fromspace=SCENE_SPACE)
    if shown.has_error:
        raise RuntimeError(f"OCIO display transform failed: {shown.geterror()}")
    return shown.get_pixels(oiio.UINT8)[..., 0].reshape(-1).copy()


def display_image(rgb_linear: np.ndarray, label: str | None = None) -> np.ndarray:
    """Linear RGB [H, W, 3] -> sRGB display uint8 [H, W, 3], with `label` burned in top left."""
    bits = np.ascontiguousarray(rgb_linear, dtype=np.float16).view(np.uint16)
    pixels = _display_lut()[bits]
    if label:
        burn_in(pixels, label)
    return pixels


def burn_in(pixels: np.ndarray, label: str) -> None:
    """Draw `label` (yellow on a dark shadow) into the top-left corner of uint8 `pixels`, in place.
    Only the corner goes through OIIO, which keeps it cheap."""
    size = max(10, pixels.shape[0] // 24)
    corner = pixels[: 2 * size, : min(pixels.shape[1], size * (len(label) + 2))]
    buf = oiio.ImageBuf(np.ascontiguousarray(corner))
    IBA.render_text(buf, size // 2 + 1, size + size // 2 + 1, label, size, FONT, (0.0, 0.0, 0.0))
    IBA.render_text(buf, size // 2, size + size // 2, label, size, FONT, (1.0, 0.9, 0.3))
    corner[...] = buf.get_pixels(oiio.UINT8)


def write_image(path: Path, pixels_uint8: np.ndarray) -> None:
    """Write an 8-bit image (format from the suffix) through a temporary file and a rename."""
    path = Path(path)
    buf = oiio.ImageBuf(np.ascontiguousarray(pixels_uint8))
    if path.suffix.lower() in (".jpg", ".jpeg"):
        buf.specmod().attribute("Compression", "jpeg:92")
    with replacing(path) as tmp:
        if not buf.write(str(tmp), "uint8"):
            raise OutputError(f"{path}: cannot write image ({buf.geterror() or oiio.geterror()})")


def contact_sheet(images: list[np.ndarray], columns: int = 4, tile_width: int = 256) -> np.ndarray:
    """Tile display images (uint8 [H, W, 3], labels already burned in) into one sheet."""
    h, w = images[0].shape[:2]
    tile_h = max(1, round(h * tile_width / w))
    rows = -(-len(images) // columns)
    sheet = oiio.ImageBuf(oiio.ImageSpec(columns * tile_width, rows * tile_h, 3, oiio.UINT8))
    IBA.fill(sheet, (0.12, 0.12, 0.12))
    for i, img in enumerate(images):
        small = IBA.resize(oiio.ImageBuf(np.ascontiguousarray(img)), "box",
                           roi=oiio.ROI(0, tile_width, 0, tile_h, 0, 1, 0, 3))
        IBA.paste(sheet, (i % columns) * tile_width, (i // columns) * tile_h, 0, 0, small)
    return np.ascontiguousarray(sheet.get_pixels(oiio.UINT8)[..., :3])


def pick_evenly(items: list, count: int) -> list:
    if len(items) <= count:
        return list(items)
    return [items[round(i * (len(items) - 1) / (count - 1))] for i in range(count)]


def ffmpeg_exe() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def encode_movie(path: Path, frames, fps: float, size: tuple[int, int], audio_wav: Path | None = None) -> None:
    """H.264 mp4 from uint8 RGB frames (an iterable), with `audio_wav` (already cut to start at
    the first frame) muxed as AAC. Written to a temporary file, then renamed."""
    path = Path(path)
    width, height = size
    with replacing(path) as tmp:
        _run_ffmpeg(path, tmp, frames, fps=fps, size=size, audio_wav=audio_wav)


def _run_ffmpeg(path: Path, tmp: Path, frames, *, fps: float, size: tuple[int, int], audio_wav: Path | None) -> None:
    width, height = size
    cmd = [ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y",
           "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{fps:.6g}", "-i", "-"]
    if audio_wav is not None:
        cmd += ["-i", str(audio_wav), "-map", "0:v:0", "-map", "1:a:0", "-c:a", "aac", "-b:a", "160k"]
    cmd += ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-preset", "fast", "-crf", "18",
            "-pix_fmt", "yuv420p", "-threads", "2", "-map_metadata", "-1", "-fflags", "+bitexact",
            "-flags", "+bitexact", "-movflags", "+faststart", "-f", "mp4", str(tmp)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        for frame in frames:
            proc.stdin.write(np.ascontiguousarray(frame, dtype=np.uint8).tobytes())
        proc.stdin.close()
        err = proc.stderr.read().decode(errors="replace")
        if proc.wait() != 0:
            raise OutputError(f"{path}: ffmpeg failed: {err.strip()[-400:]}")
    except BrokenPipeError:
        proc.wait()
        raise OutputError(f"{path}: ffmpeg stopped early: {proc.stderr.read().decode(errors='replace')[-400:]}") from None
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def movie_audio(path: Path, rate: int = 48000) -> np.ndarray | None:
    """The movie's first audio stream decoded by ffmpeg to mono float32 at `rate`, or None."""
    run = subprocess.run([ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-i", str(path), "-map", "0:a:0",
                          "-f", "s16le", "-ac", "1", "-ar", str(rate), "-"], capture_output=True)
    if run.returncode != 0 or not run.stdout:
        return None
    return np.frombuffer(run.stdout, np.int16).astype(np.float32) / 32768.0


def probe_movie(path: Path) -> dict:
    """What ffmpeg decodes from a movie: video frame count, and the audio's length in seconds
    (None without an audio stream), both counted from decoded data rather than headers."""
    import imageio_ffmpeg

    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    audio = movie_audio(path)
    return {"frames": frames, "audio_seconds": None if audio is None else len(audio) / 48000}
