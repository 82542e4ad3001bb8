"""Atomic file writes and JSON helpers shared by every package.

Writers put the data in a temporary file in the destination folder (``.<name>.<random>.tmp``)
and ``os.replace`` it onto the destination, so a reader sees the old file or the new one and
never a half-written one; the temporary file is removed on any failure. Readers turn a
missing or malformed file into an :class:`~robots.errors.Oct6dInputError` (or a subclass)
naming the input, the path and the fix.
"""
from __future__ import annotations

import contextlib
import glob
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .errors import Oct6dInputError, bad_input
from .typing import PathLike

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_path", "atomic_directory",
           "to_jsonable", "read_json", "read_structured"]


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def default_mode() -> int:
    """Permission bits an ordinary ``open(path, "w")`` would give: 0o666 minus the umask."""
    return 0o666 & ~_umask()


def _remove(tmp: PathLike) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def _temporary(path: Path, suffix: str) -> tuple[int, str]:
    """``mkstemp`` beside ``path`` as ``.NAME.pidPID.XXXX<suffix>``, after removing the temporary files
    that processes no longer alive (killed mid-write, e.g. by ``kill -9``) left for the same ``path``."""
    with contextlib.suppress(OSError):
        for old in path.parent.glob(f".{glob.escape(path.name)}.pid*"):
            pid = old.name[len(path.name) + 5:].split(".", 1)[0]
            if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
                _remove(old)
    return tempfile.mkstemp(prefix=f".{path.name}.pid{os.getpid()}.", suffix=suffix, dir=path.parent)


def atomic_write_bytes(path: PathLike, data: bytes, *, fsync: bool = False, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        Destination; missing parent folders are created.
    data : bytes
        The whole file content.
    fsync : bool
        Flush the data to disk before the rename (durable across a power loss).
    mode : int, optional
        Permission bits of the new file (default: 0o666 minus the umask, as for any new file;
        ``tempfile.mkstemp``'s 0o600 would hide plans and reports from the rest of a lab).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary(path, ".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, default_mode() if mode is None else mode)
        os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise
    return path


def atomic_write_text(path: PathLike, text: str, *, fsync: bool = False, mode: int | None = None) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically; see :func:`atomic_write_bytes`.

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync, mode=mode)


@contextlib.contextmanager
def atomic_path(path: PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Temporary path for a library that writes the file itself (matplotlib ``savefig``, mesh export).

    Parameters
    ----------
    path : str or Path
        Destination; missing parent folders are created.
    suffix : str, optional
        Suffix of the temporary file (default: ``path``'s, so format-by-extension writers work).

    Yields
    ------
    Path
        A temporary file in ``path``'s folder. When the block ends without an exception it is
        moved onto ``path`` with ``os.replace``; otherwise it is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary(path, path.suffix if suffix is None else suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, default_mode())
        os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise


def _hidden(path: Path) -> str:
    return path.name if path.name.startswith(".") else f".{path.name}"


def _left_by_dead(path: Path, kind: str) -> list[Path]:
    """``.NAME.<kind>-PID...`` entries beside ``path`` whose process PID is no longer alive, newest first."""
    start = f"{_hidden(path)}.{kind}-"
    found = []
    with contextlib.suppress(OSError):
        for p in path.parent.glob(f"{glob.escape(start)}*"):
            pid = p.name[len(start):].split("-", 1)[0]
            if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
                found.append(p)
    return sorted(found, key=lambda p: p.lstat().st_ctime, reverse=True)


def _recover(path: Path) -> None:
    """Undo or finish what a killed :func:`atomic_directory` left beside ``path``.

    A folder it was replacing (``.NAME.old-PID``) is put back when ``path`` is missing (killed
    between the two renames) and removed once the new ``path`` is in place; its staging folders
    (``.NAME.tmp-PID-...``) are removed. Entries of live processes are left alone.
    """
    for old in _left_by_dead(path, "old"):
        if not path.exists() and not path.is_symlink():
            os.replace(old, path)
        else:
            shutil.rmtree(old, ignore_errors=True)
    for staging in _left_by_dead(path, "tmp"):
        shutil.rmtree(staging, ignore_errors=True)


def _swap_in(staging: Path, path: Path, replace: bool) -> None:
    """Rename the finished ``staging`` folder to ``path``; an old ``path`` is removed only once the new one is there."""
    if not path.exists():
        os.replace(staging, path)
        return
    if not path.is_dir() or path.is_symlink():
        raise bad_input(Oct6dInputError, "output folder", str(path), "it is a file or a link; give a folder")
    if not any(path.iterdir()):
        os.replace(staging, path)  # rename(2) replaces an empty folder
        return
    if not replace:
        raise bad_input(Oct6dInputError, "output folder", str(path), "it already holds files; choose a new folder "
                        "(or let the command replace it, e.g. --force)")
    old = path.with_name(f"{_hidden(path)}.old-{os.getpid()}")
    os.replace(path, old)
    try:
        os.replace(staging, path)
    except BaseException:
        os.replace(old, path)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_directory(path: PathLike, *, replace: bool = False) -> Iterator[Path]:
    """A folder written as a whole: files go into a temporary folder that becomes ``path`` at the end.

    Parameters
    ----------
    path : str or Path
        The folder to create. An empty existing folder is replaced; one holding files is refused
        unless ``replace`` (then it is replaced as a whole, after the new one is complete).
    replace : bool
        Replace an existing non-empty ``path``.

    Yields
    ------
    Path
        The temporary folder (``.<name>.tmp-<pid>-<random>`` next to ``path``, permissions of an
        ordinary folder). When the block ends without an exception it is renamed to ``path``;
        otherwise it is removed and ``path`` is untouched. A run killed at any point (``kill -9``)
        loses neither: between the two renames the old folder waits as ``.<name>.old-<pid>``, and
        the next call puts it back (``path`` missing) or removes it (the new ``path`` in place).
    """
    path = Path(path)
    _recover(path)
    if path.exists() and (not path.is_dir() or (any(path.iterdir()) and not replace)):
        _swap_in(path, path, replace)  # raises the refusal before anything is written
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f"{_hidden(path)}.tmp-{os.getpid()}-", dir=path.parent))
    except OSError as e:
        raise bad_input(Oct6dInputError, "output folder", str(path),
                        f"its parent folder cannot be written ({e.strerror or e}); choose a writable location") from None
    try:
        os.chmod(staging, 0o777 & ~_umask())  # mkdtemp's 0o700 would hide the results from the lab
        yield staging
        _swap_in(staging, path, replace)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def to_jsonable(x: Any, *, keep_nonfinite: bool = False) -> Any:
    """Convert numpy values inside dicts / lists / tuples to plain JSON types.

    Parameters
    ----------
    x : object
        Dicts (keys become ``str``), lists, tuples, numpy arrays and scalars, ``Path`` (to ``str``);
        anything else is returned unchanged (``json`` then decides).
    keep_nonfinite : bool
        Keep NaN / inf floats (written by ``json`` as ``NaN`` / ``Infinity``) instead of turning
        them into ``None`` (``null``, strict JSON).

    Returns
    -------
    object
        The converted value.
    """
    if isinstance(x, dict):
        return {str(k): to_jsonable(v, keep_nonfinite=keep_nonfinite) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v, keep_nonfinite=keep_nonfinite) for v in x]
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "biu" or (x.dtype.kind == "f" and (keep_nonfinite or bool(np.isfinite(x).all()))):
            return x.tolist()  # plain Python numbers already: no per-element pass
        return to_jsonable(x.tolist(), keep_nonfinite=keep_nonfinite)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if keep_nonfinite or np.isfinite(v) else None
    if isinstance(x, Path):
        return str(x)
    return x


def atomic_write_json(path: PathLike, obj: Any, indent: int | None = 1, *, keep_nonfinite: bool = False, fsync: bool = False,
                      mode: int | None = None) -> Path:
    """Write ``obj`` (numpy values allowed, see :func:`to_jsonable`) as JSON to ``path`` atomically.

    The text is built before any file is opened, so an object ``json`` cannot encode raises
    ``TypeError`` / ``ValueError`` and leaves ``path`` and its folder as they were.

    Returns
    -------
    Path
        ``path``.
    """
    text = json.dumps(to_jsonable(obj, keep_nonfinite=keep_nonfinite), indent=indent)
    return atomic_write_text(path, text, fsync=fsync, mode=mode)


def read_structured(path: PathLike, what: str, parse: Callable[[Any], Any], kind: str,
                    parse_errors: type[Exception] | tuple[type[Exception], ...], error: type[Oct6dInputError] = Oct6dInputError,
                    *, missing: str = "the file does not exist", binary: bool = False) -> Any:
    """Read and parse a file, turning every way it can be unreadable into ``error``.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is, for the message (e.g. ``"calibration file"``).
    parse : callable
        Text (or bytes with ``binary``) -> value, e.g. ``json.loads``.
    kind : str
        Format name for the message (``"JSON"``, ``"TOML"``, ``"XML"``).
    parse_errors : exception type or tuple of them
        What ``parse`` raises on malformed content.
    error : type
        The :class:`~robots.errors.Oct6dInputError` subclass to raise (built with ``bad_input``).
    missing : str
        The fix given when the file does not exist.
    binary : bool
        Hand ``parse`` the raw bytes instead of UTF-8 text.

    Raises
    ------
    error
        Missing file, a folder instead of a file, text that is not UTF-8 or malformed content;
        the message names ``what``, the path and the fix.
    """
    path = Path(path)
    try:
        raw = path.read_bytes() if binary else path.read_text(encoding="utf-8")
        return parse(raw)
    except (FileNotFoundError, NotADirectoryError):
        raise bad_input(error, what, str(path), missing) from None
    except IsADirectoryError:
        raise bad_input(error, what, str(path), "it is a folder, not a file; give the file's path") from None
    except UnicodeDecodeError as e:
        raise bad_input(error, what, str(path), f"not valid {kind} (not UTF-8 text: {e})") from None
    except parse_errors as e:
        raise bad_input(error, what, str(path), f"not valid {kind} ({e})") from None


def read_json(path: PathLike, what: str, error: type[Oct6dInputError] = Oct6dInputError, *,
              missing: str = "the file does not exist") -> Any:
    """Read a JSON file; see :func:`read_structured` for the errors (``error`` naming ``what`` and the path).

    Returns
    -------
    object
        The parsed JSON value.
    """
    return read_structured(path, what, json.loads, "JSON", json.JSONDecodeError, error, missing=missing)
