"""An output folder that holds one run's files, all of them or none.

Replacing each file atomically is not enough: a run killed after its first file leaves it
beside the previous run's report and plots, which then read as its results. A
:class:`RunFolder` writes the run's files into a staging folder beside the target and swaps the
two folders in one step at the end (``renameat2(RENAME_EXCHANGE)`` on Linux; two renames
elsewhere). Files of earlier runs that this run does not write go with the old folder; entries
that sketchmotion never writes (a user's notes, a ``mocap/`` folder) are carried over. A
run killed before the swap leaves the target as it was; its staging folder, named
``.NAME.sm-*``, is removed by the next run.

Everything that can be checked before the work is checked in the constructor, and nothing is
created until :meth:`RunFolder.path` is first called.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
import shutil
import uuid
from pathlib import Path

from ..errors import SketchmotionError

#: every name ``sketchmotion synthesize`` writes into its output folder
RUN_FILES = ("motion.bvh", "report.json", "momentum.png", "poses.png", "motion.mp4")
_STAGING = ".{}.sm-"


class OutputFolderError(SketchmotionError, OSError):
    """The output folder cannot take this run's files (found before the run does its work)."""


class RunFolder:
    """The output folder ``target`` for a run that writes ``names`` (a subset of ``owned``)."""

    def __init__(self, target: str | os.PathLike, names, owned=RUN_FILES):
        self.target = Path(target).absolute()
        self.names = tuple(names)
        self.owned = set(owned) | set(self.names)
        self._stage: Path | None = None
        t = self.target
        if t.exists() and not t.is_dir():
            raise OutputFolderError(f"{target}: exists and is not a folder; give a folder for the output files")
        for n in self.names:
            if (t / n).is_dir():
                raise OutputFolderError(f"{t / n}: is a folder; sketchmotion writes its {n} there "
                                        "(move the folder away or pick another -o)")
        base = t.parent
        while not base.exists():
            base = base.parent
        if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
            raise OutputFolderError(f"{target}: cannot create files in {base} (no permission)")
        if t.exists() and not os.access(t, os.R_OK | os.W_OK | os.X_OK):
            raise OutputFolderError(f"{target}: no permission to replace this folder's files")

    def path(self, name: str) -> Path:
        """Where to write ``name`` (one of ``names``) for this run."""
        if name not in self.names:
            raise ValueError(f"{name!r} is not one of this run's files {self.names}")
        if self._stage is None:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            for old in self.target.parent.glob(_STAGING.format(self.target.name) + "*"):
                shutil.rmtree(old, ignore_errors=True)     # a killed run's staging
            self._stage = self.target.parent / (_STAGING.format(self.target.name) + uuid.uuid4().hex[:12])
            self._stage.mkdir()
        return self._stage / name

    def commit(self) -> None:
        """Swap the staged files in for the target's (the target then holds this run's files,
        and the entries not sketchmotion's)."""
        stage = self._stage
        if stage is None:
            return
        if self.target.is_dir():
            for entry in self.target.iterdir():
                if entry.name not in self.owned and not (stage / entry.name).exists():
                    os.rename(entry, stage / entry.name)
            _exchange(stage, self.target)
            shutil.rmtree(stage)             # now the previous run's folder
        else:
            os.rename(stage, self.target)
        self._stage = None

    def abort(self) -> None:
        """Remove the staged files; the target stays as it was."""
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        if kind is None:
            self.commit()
        else:
            self.abort()
        return False


def _exchange(a: Path, b: Path) -> None:
    """Swap two folders' names atomically where the system can, else with two renames."""
    libc = _libc()
    if libc is not None:
        at_fdcwd, rename_exchange = -100, 2
        if libc.renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
            return
    aside = b.with_name(_STAGING.format(b.name) + "old")
    os.rename(b, aside)
    os.rename(a, b)
    os.rename(aside, a)


def _libc():
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name, use_errno=True) if name else None
        return libc if libc is not None and hasattr(libc, "renameat2") else None
    except OSError:
        return None
