"""Atomic output files: every output is written to a temporary file in its folder, then renamed
over the target (os.replace), so a reader or a killed run never sees a half-written file."""

from __future__ import annotations

import glob
import json
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO


def new_file_mode() -> int:
    """The mode open() gives a new file (0o666 less the umask); mkstemp's own 0o600 would hide
    outputs from the other users of a shared folder."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path`` for a writer that needs a file name; on success it
    replaces ``path``, on any failure it is removed. The folder must exist."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, new_file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def remove_temporaries(path: str | Path) -> None:
    """Remove what ``atomic_path(path)`` leaves when its writer is killed (SIGKILL: no ``except`` runs):
    the temporary files beside ``path``. For the process that killed the writer."""
    path = Path(path)
    for tmp in path.parent.glob(glob.escape(f".{path.name}.") + "*"):
        tmp.unlink(missing_ok=True)


def write_with(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Atomically write what ``write(file)`` writes into a binary file (flushed to disk before the
    rename): for outputs too large to build in memory first, written piece by piece, so that a stop
    signal is handled between pieces and not after one call of many seconds."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write data to path atomically (flushed to disk before the rename)."""
    return write_with(path, lambda f: f.write(data))


def write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 text to path atomically (no newline translation)."""
    return write_bytes(path, text.encode("utf-8"))


#: The list of what the last successful run wrote into its folder (names relative to the folder).
MANIFEST = ".msc-outputs.json"
#: Written last when a staged run is committed: its presence means the outputs beside it are whole.
COMMIT_LAST = ("summary.json", "calibration.json")


class StagedRun:
    """A run's outputs written into ``<out>/.staging-<id>/`` and moved into ``out`` only when it succeeds.

    ``commit()`` replaces the outputs the run wrote (renames only: the earlier ones are moved aside, then
    the new ones in, undone if a rename fails), removes the outputs the previous run listed in its
    manifest that this run did not write again, and writes the new manifest; summary.json (or
    calibration.json) and the manifest go last. ``abandon(keep)``
    leaves ``out`` as it was: the staged files are deleted, or (keep) moved to ``out/failed-<UTC time>/``
    so their logs still say which stage failed. Either way an earlier good run in ``out`` is untouched
    by a run that fails, is interrupted or finds the disk full. The folder ``out`` must be writable.
    """

    def __init__(self, out: str | Path, owned: Sequence[str] | None = None, last: Sequence[str] = COMMIT_LAST) -> None:
        """owned: the names this command's outputs have in ``out`` (for a command that shares its folder,
        as msc reconstruct shares it with the run: shapes.json, its overlays and logs): those replace
        the manifest, which is then neither read nor written. last: the names committed last."""
        self.owned = None if owned is None else [str(n) for n in owned]
        self.last = tuple(last)
        self.out = Path(out)
        self.made_out = not self.out.exists()
        self.out.mkdir(parents=True, exist_ok=True)
        self.recovered = self._recover_killed()
        self.path = self.out / f".staging-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.path.mkdir()
        self.done = False

    def final(self, path: str | Path) -> Path:
        """Where a path in the staging folder ends up when the run is committed (for messages); other paths
        as given."""
        path = Path(path)
        try:
            return self.out / path.relative_to(self.path)
        except ValueError:
            return path

    def _recover_killed(self) -> list[Path]:
        """Staging folders of runs that were killed (SIGKILL, power loss: nothing could clean up) become
        ``failed-<time>-killed/``: their logs say how far they got."""
        out = []
        for folder in self.out.glob(".staging-*"):
            try:
                pid = int(folder.name.split("-")[1])
            except (IndexError, ValueError):
                continue
            if pid == os.getpid() or _alive(pid):
                continue
            target = self.out / f"failed-{_stamp()}-killed-{pid}"
            try:
                os.replace(folder, target)
                out.append(target)
            except OSError:
                pass
        return out

    def _previous(self) -> list[str]:
        if self.owned is not None:
            return list(self.owned)
        try:
            names = json.loads((self.out / MANIFEST).read_text(encoding="utf-8")).get("outputs", [])
        except (OSError, ValueError, AttributeError):
            return []
        return [n for n in names if isinstance(n, str) and "/" not in n and n not in ("", ".", "..")]

    def commit(self) -> list[str]:
        """Move the staged outputs into ``out``; returns their names.

        Only renames, after the manifest is written: a full disk cannot stop it half-way. The earlier
        outputs are first moved aside (into ``.staging-<id>.old/``, removed at the end), so that a rename
        that fails (EIO, a folder that changed under the run) is undone: then ``out`` is as it was, the
        staged outputs are back in the staging folder, and the error is raised."""
        names = sorted(p.name for p in self.path.iterdir())
        stale = set(self._previous()) - set(names)
        last = list(self.last)
        if self.owned is None:
            write_text(self.path / MANIFEST, json.dumps({"outputs": names}, indent=1) + "\n")
            last.append(MANIFEST)
            names_now = names + [MANIFEST]
        else:
            names_now = names
        order = [n for n in names if n not in last] + [n for n in dict.fromkeys(last) if n in names_now]
        aside = self.path.with_name(self.path.name + ".old")
        aside.mkdir()
        moved: list[tuple[Path, Path]] = []  # (from, to) of every rename done, to undo them
        try:
            for name in order + sorted(stale):
                source, target = self.path / name, self.out / name
                if target.exists() or target.is_symlink():
                    os.replace(target, aside / name)
                    moved.append((target, aside / name))
                if name in stale:  # an output of the previous run that this one did not write again
                    continue
                os.replace(source, target)
                moved.append((source, target))
        except BaseException:
            for origin, now in reversed(moved):
                try:
                    os.replace(now, origin)
                except OSError:
                    pass
            if not any(aside.iterdir()):
                aside.rmdir()
            raise
        shutil.rmtree(aside, ignore_errors=True)
        self.path.rmdir()
        self.done = True
        return names

    def abandon(self, keep: bool = False) -> Path | None:
        """Leave ``out`` as it was; with keep, the staged files go to ``out/failed-<time>/`` (returned)."""
        if self.done:
            return None
        self.done = True
        kept = None
        if keep and any(self.path.iterdir()):
            stamp = _stamp()
            kept = self.out / f"failed-{stamp}"
            k = 1
            while kept.exists():
                kept, k = self.out / f"failed-{stamp}-{k}", k + 1
            try:
                os.replace(self.path, kept)
            except OSError:
                kept = None
        if kept is None:
            shutil.rmtree(self.path, ignore_errors=True)
        if self.made_out and kept is None:
            try:
                self.out.rmdir()
            except OSError:
                pass
        return kept


def _stamp() -> str:
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


def _alive(pid: int) -> bool:
    """Whether a process of this id runs (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):  # it exists, under another user (or the platform cannot tell)
        return True
    return True
