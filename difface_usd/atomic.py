"""Replace a file atomically: readers see the old file or the whole new one, never a torn write,
and a failed write leaves nothing behind. Every writer in the package goes through ``replacing``."""
from __future__ import annotations

import contextlib
import os
import re
import secrets
import time
from pathlib import Path
from typing import Iterator

from difface_usd.errors import OutputError


TOKEN_BYTES = 6
# A temp this old was left by a killed run (a live writer touches its temp within seconds); a
# younger one may belong to another process writing the same file right now, so it is kept.
STALE_AFTER_S = 10 * 60


def stale_temps(dest: Path, *, older_than: float = STALE_AFTER_S) -> list[Path]:
    """Our own temporaries for ``dest`` (``.<stem>.<12 hex>.tmp<suffix>``) untouched for ``older_than`` s."""
    pattern = re.compile(rf"\.{re.escape(dest.stem)}\.[0-9a-f]{{{2 * TOKEN_BYTES}}}\.tmp{re.escape(dest.suffix)}")
    now, found = time.time(), []
    with contextlib.suppress(OSError):
        for entry in os.scandir(dest.parent):
            if pattern.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
                with contextlib.suppress(OSError):
                    if now - entry.stat(follow_symlinks=False).st_mtime > older_than:
                        found.append(Path(entry.path))
    return found


def remove_stale_temps(dest: Path) -> None:
    """Remove what a killed writer of ``dest`` left behind (the result itself is never torn)."""
    for path in stale_temps(dest):
        with contextlib.suppress(OSError):
            path.unlink()


def _cannot(dest: Path, exc: OSError) -> OutputError:
    return OutputError(f"{dest}: cannot write ({exc.strerror or exc})")


@contextlib.contextmanager
def replacing(dest: str | os.PathLike, *, make_parents: bool = False) -> Iterator[Path]:
    """Yield a new, empty temporary path beside ``dest`` for the block to write; when the block
    ends normally, rename it over ``dest``; on any error remove it and let the error through.

    The temporary name keeps ``dest``'s suffix (USD, OpenImageIO and others pick the format from
    it) and lives in the same folder (a rename is atomic only within one file system). It is
    created exclusively, so nothing someone else put there is written through. The result gets
    ``dest``'s mode when ``dest`` exists, else 0666 less the umask: farm and DCC users must read
    it (``mkstemp`` would give 0600, and writers such as safetensors recreate files 0600).
    """
    dest = Path(dest).absolute()
    tmp = dest.with_name(f".{dest.stem}.{secrets.token_hex(TOKEN_BYTES)}.tmp{dest.suffix}")
    try:
        if make_parents:
            dest.parent.mkdir(parents=True, exist_ok=True)
        elif not dest.parent.is_dir():
            raise OutputError(f"{dest}: folder {dest.parent} does not exist")
        remove_stale_temps(dest)
        os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
        mode = (dest if dest.exists() else tmp).stat().st_mode & 0o777
    except OSError as exc:
        raise _cannot(dest, exc) from None
    try:
        yield tmp
        try:
            os.chmod(tmp, mode)
            os.replace(tmp, dest)
        except OSError as exc:
            raise _cannot(dest, exc) from exc
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)          # already gone after a successful rename


def write_bytes(dest: str | os.PathLike, data: bytes, *, make_parents: bool = False) -> Path:
    with replacing(dest, make_parents=make_parents) as tmp:
        tmp.write_bytes(data)
    return Path(dest)


def write_text(dest: str | os.PathLike, text: str, *, make_parents: bool = False) -> Path:
    return write_bytes(dest, text.encode("utf-8"), make_parents=make_parents)
