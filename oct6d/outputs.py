"""Output folders of the oct6d commands: checked, locked, and with a manifest of what oct6d wrote.

Every command that writes a folder goes through :class:`OutputFolder`:

* the folder may not hold (or be) any of the command's inputs, may not be a file or a dangling
  symbolic link, and must be writable; all of this is checked before anything is written;
* a lock file (``.oct6d.lock``, ``fcntl.flock``) keeps two runs from writing into one folder at
  once; the kernel releases it when a process dies, even by ``kill -9``;
* ``.oct6d-manifest.json`` lists the files and folders oct6d wrote there. ``--force``
  replaces only those: the user's own files in the folder are never touched;
* staged writers (plan, simulate, check --report) write into ``.oct6d-staging-<pid>/`` inside
  the folder and move the finished files into place at the end; in-place writers (stitch, whose
  fusion resumes after an interruption) claim their file names in the manifest before writing.

A staged commit first writes the manifest as its journal (``"state": "committing"``: the earlier
entries, the new ones and the staging folder), then moves the earlier entries into the staging
folder, the new ones into the folder, and marks the manifest ``"complete"``. A run killed before
the journal leaves the earlier results as they were; one killed after it is finished by the next
run (or the next :class:`OutputFolder` on the folder, even a refused one), which moves the rest of
the new entries in: the folder holds the complete earlier results or the complete new ones, never
a mix. A run killed at any point leaves nothing outside the output folder; the next run into the
same folder removes its staging folder and, without ``--force``, continues or replaces an
interrupted in-place result (``"state": "running"``), but never a complete one.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

from robots.errors import Oct6dInputError, bad_input
from robots.files import atomic_write_json

MANIFEST = ".oct6d-manifest.json"
LOCK = ".oct6d.lock"
STAGING_PREFIX = ".oct6d-staging-"
REPLACED = ".oct6d-replaced"  # inside a staging folder: the earlier entries a commit moved aside
MANIFEST_SCHEMA = "oct6d.outputs/1"
_OWN = (MANIFEST, LOCK)


class OutputFolderError(Oct6dInputError):
    """An output folder cannot be used: it holds the inputs, is busy, foreign or not writable."""


def _holds(folder: Path, path: Path) -> bool:
    """True when ``path`` is ``folder`` or lies inside it (both resolved)."""
    return path == folder or folder in path.parents


def _oct6d_entry(name: str) -> bool:
    return name in _OWN or name.startswith(STAGING_PREFIX) or (name.startswith(f".{MANIFEST}.") and name.endswith(".tmp"))


def _safe_name(name) -> bool:
    return isinstance(name, str) and bool(name) and "/" not in name and name not in (".", "..")


def _journal(d: dict) -> dict | None:
    """A committing manifest's ``commit`` record, or None when it is malformed."""
    c = d.get("commit")
    if not isinstance(c, dict) or not _safe_name(c.get("staging")) or not c["staging"].startswith(STAGING_PREFIX):
        return None
    lists = [c.get(k) for k in ("old", "new")]
    if not all(isinstance(x, list) and all(_safe_name(n) for n in x) for x in lists):
        return None
    return {"staging": c["staging"], "old": lists[0], "new": lists[1]}


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


class OutputFolder:
    """One command's output folder; use as a context manager (see the module docstring).

    Parameters
    ----------
    path : the folder (created when missing).
    flag : the command-line flag that named it, for messages (``--out``, ``--report``, ``OUT``).
    inputs : files and folders the command reads; the output folder may hold none of them.
    force : replace what an earlier oct6d run wrote there (only the manifest's entries).
    staged : write into :attr:`staging` and move into place at :meth:`commit` (else in place).
    force_flag : the command's name for ``force``, for messages.
    """

    def __init__(self, path, flag: str, inputs=(), force: bool = False, staged: bool = True,
                 force_flag: str = "--force"):
        self.path = Path(path)
        self.flag, self.force, self.staged, self.force_flag = flag, bool(force), bool(staged), force_flag
        self.inputs = [Path(p) for p in inputs if p is not None]
        self._lock_fd: int | None = None
        self._created = False
        self.staging: Path | None = None
        self._before_claim: dict | None = None  # the manifest a claim replaced (restored when the run is refused)
        self._committing = False  # a commit's journal is written and its moves are not all done

    # ------------------------------------------------------------------ checks
    def _refuse(self, fix: str, value=None) -> OutputFolderError:
        return bad_input(OutputFolderError, self.flag, str(self.path) if value is None else value, fix)

    def check(self) -> None:
        """Every refusal that can be decided before anything is written."""
        p = self.path
        if p.is_symlink() and not p.exists():
            raise self._refuse(f"it is a symbolic link to {os.readlink(p)!r}, which does not exist; "
                               "remove the link or give another folder")
        if p.exists() and not p.is_dir():
            raise self._refuse("it is a file, not a folder; give a folder")
        folder = p.resolve()
        for src in self.inputs:
            if src.exists() and _holds(folder, src.resolve()):
                raise self._refuse(f"it holds the input {str(src)!r}; write the results into another folder "
                                   "(oct6d never writes where its inputs are)")
        parent = next((a for a in [folder, *folder.parents] if a.exists()), None)
        if parent is None or not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise self._refuse(f"{parent} cannot be written (permissions or a read-only file system); "
                               "choose a writable folder")
        if (p / LOCK).exists() and self._lock_fd is None:  # oct6d wrote here: finish what a killed run left
            self._lock()
            try:
                self.recover()
            finally:
                self._unlock()
        if p.exists() and not self.force and self.staged:
            if self.manifest().get("state") in ("complete", "committing"):
                raise self._refuse("it already holds the results of an earlier oct6d run; choose a new folder "
                                   f"or rerun with {self.force_flag} (replaces only what oct6d wrote there)")
            foreign = self.foreign_entries()
            if foreign:
                raise self._refuse(f"it holds files oct6d did not write ({', '.join(sorted(foreign)[:3])}); choose "
                                   f"a new or empty folder, or rerun with {self.force_flag} to write beside them (kept as they are)")

    def foreign_entries(self) -> list[str]:
        """Entries of the folder that neither oct6d's manifest nor its bookkeeping account for."""
        if not self.path.is_dir():
            return []
        owned = set(self.manifest().get("files", []))
        return [n for n in os.listdir(self.path) if not _oct6d_entry(n) and n not in owned]

    def manifest(self) -> dict:
        """The folder's manifest (``{}`` when there is none or it is unreadable)."""
        try:
            d = json.loads((self.path / MANIFEST).read_text())
        except (OSError, ValueError):
            return {}
        if not isinstance(d, dict) or not isinstance(d.get("files"), list):
            return {}
        d["files"] = [f for f in d["files"] if _safe_name(f)]
        if d.get("state") == "committing":
            d["commit"] = _journal(d)
            if d["commit"] is None:
                d["state"] = "running"  # a journal that cannot be followed: an interrupted result, not a complete one
        return d

    # ------------------------------------------------------------------ life cycle
    def __enter__(self) -> OutputFolder:
        self.check()
        self._created = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        self._lock()
        self.recover()
        if self.staged:
            self.staging = self.path / f"{STAGING_PREFIX}{os.getpid()}"
            self.staging.mkdir()
        elif self.force:
            self.remove_owned()
        return self

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        try:
            if self.staging is not None and not self._committing:  # an unfinished commit's staging is its journal's
                shutil.rmtree(self.staging, ignore_errors=True)
            if isinstance(exc, Oct6dInputError) and self._before_claim is not None:
                self._restore_manifest(self._before_claim)  # refused before writing: the folder is as it was
            if exc_type is not None and self._created and set(os.listdir(self.path)) <= set(_OWN):
                shutil.rmtree(self.path, ignore_errors=True)  # a failed first run leaves no empty folder
        finally:
            self._unlock()
        return False

    def recover(self) -> None:
        """Finish a commit a killed run left (the manifest says ``committing``), then :meth:`remove_stale`.
        Only called under the lock."""
        m = self.manifest()
        if m.get("state") == "committing":
            self._roll_forward(m["commit"])
        self.remove_stale()

    def remove_stale(self) -> None:
        """Remove what killed runs left: staging folders, and the temporary files of interrupted
        atomic writes (``.NAME.*``) next to and inside oct6d's entries. Only called under the lock."""
        owned = self.manifest().get("files", [])
        for n in os.listdir(self.path):
            if n.startswith(STAGING_PREFIX):
                shutil.rmtree(self.path / n, ignore_errors=True)
            elif any(n.startswith(f".{o}.") for o in [*owned, MANIFEST]):
                _remove(self.path / n)
        for o in owned:
            if (self.path / o).is_dir():
                for dirpath, _, files in os.walk(self.path / o):
                    for f in files:
                        if f.startswith(".") and f.endswith(".tmp"):
                            os.unlink(os.path.join(dirpath, f))

    def _lock(self) -> None:
        try:
            fd = os.open(self.path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise self._refuse(f"it cannot be written ({e.strerror}); choose a writable folder") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise self._refuse("another oct6d run is writing into this folder; wait for it to finish "
                                   "or choose another folder") from None
            raise
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the flock
            self._lock_fd = None

    # ------------------------------------------------------------------ manifest
    def _write_manifest(self, files, state: str, commit: dict | None = None) -> None:
        d = {"schema": MANIFEST_SCHEMA, "state": state, "files": sorted(set(files))}
        atomic_write_json(self.path / MANIFEST, d if commit is None else {**d, "commit": commit}, fsync=True)

    def _restore_manifest(self, before: dict) -> None:
        if before:
            self._write_manifest(before["files"], str(before.get("state", "running")))
        else:
            (self.path / MANIFEST).unlink(missing_ok=True)

    def _refuse_clashes(self, names: Iterable[str]) -> None:
        clash = sorted(set(names) & set(self.foreign_entries()))
        if clash:
            raise self._refuse(f"it holds {', '.join(clash)}, which oct6d did not write and would replace; "
                               "move them away or choose another folder")

    def claim(self, names: Iterable[str]) -> None:
        """Record ``names`` (entries of the folder) as oct6d's before writing them.

        Refused (nothing written) when one of them exists and oct6d did not write it.
        """
        self._refuse_clashes(names)
        if self._before_claim is None:
            self._before_claim = self.manifest()
        self._write_manifest(set(self.manifest().get("files", [])) | set(names), "running")

    def remove_owned(self, keep: Iterable[str] = ()) -> None:
        """Delete the entries the manifest lists (all but ``keep``)."""
        for name in self.manifest().get("files", []):
            if name not in keep:
                _remove(self.path / name)

    def complete(self, names: Iterable[str]) -> None:
        """Mark the folder complete: its oct6d entries are exactly ``names``."""
        self._write_manifest(names, "complete")

    def commit(self, last: Iterable[str] = ()) -> list[str]:
        """Move the staged entries into the folder (replacing oct6d's earlier ones); returns their names.

        ``last``: entries moved after all others (a dataset's ``dataset.json``, which marks it complete).
        """
        if self.staging is None:
            raise RuntimeError("commit() needs a staged OutputFolder inside its with block")
        names = sorted(os.listdir(self.staging), key=lambda n: (n in last, n))
        self._refuse_clashes(names)
        old = self.manifest().get("files", [])
        journal = {"staging": self.staging.name, "old": old, "new": names}
        self._write_manifest([*old, *names], "committing", journal)  # from here on the new results win
        self._committing = True
        self._roll_forward(journal)
        self._committing = False
        return names

    def _roll_forward(self, journal: dict) -> None:
        """Move a commit's earlier entries aside and its new ones in, from wherever a killed run stopped;
        then mark the manifest complete. Moving again what is already moved is a no-op."""
        staging, new = self.path / journal["staging"], journal["new"]
        aside = staging / REPLACED
        aside.mkdir(parents=True, exist_ok=True)
        for n in [*(o for o in journal["old"] if o not in new), *new]:
            if n in new and not os.path.lexists(staging / n):
                continue  # the new entry is in place already
            if os.path.lexists(self.path / n):
                os.replace(self.path / n, aside / n)
            if n in new:
                os.replace(staging / n, self.path / n)
        self.complete(new)
        shutil.rmtree(aside, ignore_errors=True)
