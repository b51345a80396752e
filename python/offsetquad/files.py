"""Writing files safely: the one implementation every writer of offsetquad uses.

* :func:`atomic_write` / :func:`atomic_path`: the new file is written under a temporary
  name in the same directory, flushed, fsynced and renamed over the target
  (``os.replace``). A reader sees the old file or the whole new one; on an error the
  temporary file is removed and the target is untouched. The rename replaces a symlink at
  the target by the new file, so a write never follows a link onto another file. The file
  gets the permissions of a plain ``open(path, "w")``: ``0o666`` less the user's umask.
* :func:`inside`: a file name given by the user (a sweep's ``[[plot]] file``) joined to an
  output folder, refused (ValueError) unless it stays inside that folder.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from typing import Any, Callable, Iterator, Union

__all__ = ["atomic_write", "atomic_path", "inside", "check_out_dir", "save_figure",
           "figure_path"]

PathLike = Union[str, "os.PathLike[str]"]

_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    with _UMASK_LOCK:               # os.umask can only be read by setting it
        mask = os.umask(0o22)
        os.umask(mask)
    return mask


def _fsync_dir(folder: str) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - directories cannot be opened on some systems
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: PathLike) -> Iterator[str]:
    """A temporary file name next to ``path`` (same extension, so writers that pick the
    format by extension, such as ``savefig`` or a video writer, work); the body writes it,
    and on a clean exit it is fsynced and renamed over ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    ext = os.path.splitext(base)[1]
    tmp = ""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=".tmp" + ext, dir=folder)
        os.close(fd)
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        # The error names the file the caller asked for, not the temporary one beside it.
        if exc.filename is not None and os.path.basename(str(exc.filename)).startswith(f".{base}."):
            exc.filename = path
        raise
    finally:
        if tmp and os.path.lexists(tmp):
            os.unlink(tmp)
    _fsync_dir(folder)


def atomic_write(path: PathLike, write: Callable[[Any], Any]) -> None:
    """Writes ``path`` atomically: ``write(fh)`` fills a temporary file opened in binary
    mode (see the module doc for the guarantees)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()


def inside(folder: PathLike, name: Any, what: str = "file") -> str:
    """``folder/name``, refused with ValueError (naming ``what`` and the value) when
    ``name`` is not a relative path that stays inside ``folder``: absolute, with ``..``,
    empty, ending in ``.`` (a folder, not a file), or through a symlinked directory that leads out."""
    if not isinstance(name, str):
        raise TypeError(f"{what} must be a file name (a string), got {name!r}")
    parts = name.replace("\\", "/").split("/")
    if (not name or os.path.isabs(name) or name.startswith(("/", "\\")) or ".." in parts
            or parts[-1] == "."
            or "\x00" in name or os.path.splitdrive(name)[0] or name.endswith(("/", "\\"))):
        raise ValueError(f"{what} must be a relative file name inside the output folder "
                         f"(no '..', not absolute), got {name!r}")
    folder = os.fspath(folder)
    path = os.path.join(folder, name)
    real_folder = os.path.realpath(folder)
    real_parent = os.path.realpath(os.path.dirname(path))
    if os.path.commonpath([real_folder, real_parent]) != real_folder:
        raise ValueError(f"{what} {name!r} leads out of the output folder {folder!r} "
                         "(through a symlink)")
    return path


def check_out_dir(out: PathLike, what: str = "--out") -> str:
    """``out`` as a string, refused (ValueError) when it names something that is not a
    directory; the caller creates it."""
    out = os.fspath(out)
    if not out:
        raise ValueError(f"{what} must name a directory, got ''")
    if os.path.lexists(out) and not os.path.isdir(out):
        raise ValueError(f"{what} {out!r} exists and is not a directory")
    return out


def make_out_dir(folder: PathLike) -> Union[str, None]:
    """Creates ``folder`` (and its parents) unless it exists; the reason it cannot, or None.
    The commands call it before any work, so that an output folder that cannot exist is
    one line and exit 2, not a traceback after the runs."""
    if os.path.exists(folder):         # a folder, or a file the command's own check refuses
        return None
    try:
        os.makedirs(os.fspath(folder), exist_ok=True)
    except OSError as exc:
        return f"{exc.strerror or exc}: {os.fspath(folder)!r}"
    return None


def figure_path(path: PathLike) -> str:
    """The file :func:`save_figure` writes for ``path``: ``path`` itself when it has an
    extension, else ``path`` + ``.`` + matplotlib's ``savefig.format`` (as ``savefig`` does)."""
    import matplotlib

    path = os.fspath(path)
    if not os.path.splitext(path)[1][1:]:
        path = f"{path}.{matplotlib.rcParams['savefig.format']}"
    return path


def save_figure(fig: Any, path: PathLike, **kwargs: Any) -> str:
    """``fig.savefig`` through :func:`atomic_path`; the format comes from the extension
    (none: matplotlib's default format, whose extension is appended, as ``savefig`` does).
    Returns the path written."""
    path = figure_path(path)
    ext = os.path.splitext(path)[1][1:].lower()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=ext, **kwargs)
    return path
