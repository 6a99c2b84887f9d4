"""A persistent store of transition examples in SQLite (WAL mode).

Each :meth:`PoseStore.add` is one ``BEGIN IMMEDIATE ... COMMIT`` transaction with
``synchronous=FULL``: an add that returned survives a crash of the process (SIGKILL included),
and a crash mid-add leaves no half row. Several processes may add at once (SQLite serializes
the writers; ``busy_timeout`` makes them wait instead of failing).

The file is recognised by ``PRAGMA application_id`` and its schema by ``PRAGMA user_version``;
another program's database or a damaged file raises :class:`StoreError` and is left alone. An
older schema is migrated on a copy that replaces the file only once the copy is complete and
checked, so a failed migration never touches the original.
"""
from __future__ import annotations

import json
import os
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .features import N_FEATURES, OUTPUT_SHAPE, feature_vector, mass_points

APPLICATION_ID = 0x534D5050          # 'SMPP': sketchmotion pose prior
SCHEMA_VERSION = 1
SOURCES = ("mocap", "user", "synthesized")
EXPORT_FORMAT = "sketchmotion-pose-prior"

_SCHEMA = """
CREATE TABLE examples (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    created REAL NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('mocap', 'user', 'synthesized')),
    label TEXT NOT NULL DEFAULT '',
    features BLOB NOT NULL,
    mass_points BLOB NOT NULL,
    skeleton TEXT,
    takeoff_pose BLOB,
    landing_pose BLOB,
    meta TEXT NOT NULL DEFAULT '{}'
);
"""


class StoreError(RuntimeError):
    """The pose store cannot be opened or written: foreign or damaged file, bad example."""


class StoreUnavailable(StoreError):
    """The store's file cannot be created or opened at all (a folder that cannot be made, no
    permission): unlike a damaged or foreign file, nothing is there to protect."""


@dataclass(frozen=True)
class Example:
    """One transition: features (11,), mass points (2, 3, 3), where it came from, and an optional
    pose payload (the takeoff and landing DOF vectors of skeleton ``skeleton``)."""

    features: np.ndarray
    mass_points: np.ndarray
    source: str = "user"
    label: str = ""
    skeleton: str | None = None
    takeoff_pose: np.ndarray | None = None
    landing_pose: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    id: int | None = None
    created: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "features", feature_vector(self.features))
        object.__setattr__(self, "mass_points", mass_points(self.mass_points))
        if self.source not in SOURCES:
            raise StoreError(f"example source must be one of {SOURCES}, got {self.source!r}")
        for name in ("takeoff_pose", "landing_pose"):
            v = getattr(self, name)
            if v is not None:
                v = np.asarray(v, dtype=np.float64)
                if v.ndim != 1 or not np.all(np.isfinite(v)):
                    raise StoreError(f"{name} must be a finite 1-D DOF vector")
                if self.skeleton is None:
                    raise StoreError(f"{name} needs the skeleton id it belongs to")
                object.__setattr__(self, name, v)
        json.dumps(self.meta)   # meta must be JSON


def default_path() -> Path:
    """The per-user store: ``<user data dir>/sketchmotion/pose_prior.sqlite``."""
    import platformdirs
    return Path(platformdirs.user_data_dir("sketchmotion", appauthor=False)) / "pose_prior.sqlite"


def _blob(a) -> bytes | None:
    return None if a is None else np.ascontiguousarray(a, dtype="<f8").tobytes()


def _array(b, shape=None):
    if b is None:
        return None
    a = np.frombuffer(b, dtype="<f8").copy()
    return a.reshape(shape) if shape else a


class PoseStore:
    """Examples in an SQLite file (created if missing). Use as a context manager or close()."""

    def __init__(self, path: str | os.PathLike | None = None, timeout: float = 30.0):
        self.path = Path(path) if path is not None else default_path()
        if self.path.is_dir():
            raise StoreError(f"{self.path}: a folder, not a pose store file (give the file's path)")
        self._timeout = timeout
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fresh = not self.path.exists() or self.path.stat().st_size == 0
            self._con = self._connect()
        except (OSError, sqlite3.OperationalError) as e:
            raise StoreUnavailable(f"{self.path}: cannot create or open the pose store: {e}") from None
        try:
            if fresh:
                self._create()
            else:
                self._check_and_migrate()
        except BaseException:
            self._con.close()
            raise

    # ----- opening --------------------------------------------------------------------------
    def _connect(self, path=None) -> sqlite3.Connection:
        con = sqlite3.connect(str(path or self.path), timeout=self._timeout, isolation_level=None)
        con.execute(f"PRAGMA busy_timeout = {int(self._timeout * 1000)}")
        return con

    def _create(self) -> None:
        con = self._con
        con.execute("BEGIN IMMEDIATE")
        if con.execute("PRAGMA application_id").fetchone()[0] == 0 and not self._tables(con):
            con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            con.execute(_SCHEMA)
        con.execute("COMMIT")
        self._pragmas()

    @staticmethod
    def _tables(con) -> list[str]:
        return [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]

    def _pragmas(self) -> None:
        self._con.execute("PRAGMA journal_mode = WAL")
        self._con.execute("PRAGMA synchronous = FULL")

    def _identify(self, con) -> int:
        try:
            app = con.execute("PRAGMA application_id").fetchone()[0]
            version = con.execute("PRAGMA user_version").fetchone()[0]
            tables = self._tables(con)
            have = {r[1] for r in con.execute("PRAGMA table_info(examples)")}
        except sqlite3.DatabaseError as e:
            raise StoreError(f"{self.path}: not a pose store (damaged or not an SQLite file: {e})") from None
        if app != APPLICATION_ID:
            raise StoreError(f"{self.path}: not a sketchmotion pose store (application id {app:#x}"
                             f"{', tables ' + ', '.join(tables) if tables else ''}); refusing to touch it")
        if version > SCHEMA_VERSION:
            raise StoreError(f"{self.path}: written by a newer sketchmotion (schema {version} > {SCHEMA_VERSION})")
        if have != _COLUMNS[version]:
            what = (f"has columns {', '.join(sorted(have))}" if have else "has no examples table")
            fits = [v for v, cols in _COLUMNS.items() if cols == have]
            raise StoreError(f"{self.path}: inconsistent pose store: it says schema {version} but its examples table "
                             f"{what}" + (f" (those of schema {fits[0]})" if fits else "")
                             + "; refusing to migrate or touch it (restore a backup, or rebuild it with "
                               "'sketchmotion prior build')")
        return version

    def _check_and_migrate(self) -> None:
        version = self._identify(self._con)
        if version < SCHEMA_VERSION:
            self._con.close()
            _migrate_copy(self.path, version, self._connect)
            self._con = self._connect()
            self._identify(self._con)
        ok = self._con.execute("PRAGMA quick_check").fetchone()[0]
        if ok != "ok":
            raise StoreError(f"{self.path}: damaged pose store ({ok})")
        self._pragmas()

    # ----- writing ----------------------------------------------------------------------------
    def add(self, example: Example) -> int:
        """Store one example in one transaction; returns its id."""
        return self.add_many([example])[0]

    def add_many(self, examples) -> list[int]:
        """Store several examples in one transaction (all or none); returns their ids."""
        return self.replace_many((), examples)

    def replace_many(self, remove_ids, examples) -> list[int]:
        """Delete the examples ``remove_ids`` and store ``examples`` in one transaction (all or
        none); returns the new ids. (Open :class:`~pose_prior.PosePrior` indexes of this store do
        not see deletions: build a new one.)"""
        rows = [self._row(e) for e in examples]
        con = self._con
        con.execute("BEGIN IMMEDIATE")
        try:
            con.executemany("DELETE FROM examples WHERE id = ?", [(int(i),) for i in remove_ids])
            ids = [con.execute(
                "INSERT INTO examples (created, source, label, features, mass_points, skeleton, takeoff_pose,"
                " landing_pose, meta) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", r).lastrowid for r in rows]
            con.execute("COMMIT")
        except BaseException:
            con.execute("ROLLBACK")
            raise
        return ids

    @staticmethod
    def _row(e: Example) -> tuple:
        if not isinstance(e, Example):
            raise StoreError(f"expected an Example, got {type(e).__name__}")
        return (e.created or time.time(), e.source, e.label, _blob(e.features), _blob(e.mass_points), e.skeleton,
                _blob(e.takeoff_pose), _blob(e.landing_pose), json.dumps(e.meta))

    # ----- reading ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._con.execute("SELECT COUNT(*) FROM examples").fetchone()[0]

    def arrays_since(self, last_id: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids (m,), features (m, 11), mass points (m, 2, 3, 3)) of the examples with id > last_id."""
        rows = self._con.execute("SELECT id, features, mass_points FROM examples WHERE id > ? ORDER BY id",
                                 (last_id,)).fetchall()
        if not rows:
            return np.zeros(0, int), np.zeros((0, N_FEATURES)), np.zeros((0,) + OUTPUT_SHAPE)
        ids = np.array([r[0] for r in rows])
        return ids, np.stack([_array(r[1]) for r in rows]), np.stack([_array(r[2], OUTPUT_SHAPE) for r in rows])

    def defaults_since(self, last_id: int = 0) -> np.ndarray:
        """(m, 3, 3) default-pose mass points of each example's skeleton (``meta['default_mass_points']``;
        nan where unknown), for the examples with id > last_id."""
        rows = self._con.execute("SELECT meta FROM examples WHERE id > ? ORDER BY id", (last_id,)).fetchall()
        out = np.full((len(rows), 3, 3), np.nan)
        for k, (m,) in enumerate(rows):
            d = json.loads(m).get("default_mass_points")
            if d is not None:
                out[k] = np.asarray(d, dtype=np.float64).reshape(3, 3)
        return out

    def get(self, example_id: int) -> Example:
        r = self._con.execute("SELECT id, created, source, label, features, mass_points, skeleton, takeoff_pose,"
                              " landing_pose, meta FROM examples WHERE id = ?", (int(example_id),)).fetchone()
        if r is None:
            raise KeyError(f"no example {example_id} in {self.path}")
        return Example(_array(r[4]), _array(r[5], OUTPUT_SHAPE), r[2], r[3], r[6], _array(r[7]), _array(r[8]),
                       json.loads(r[9]), r[0], r[1])

    def examples(self) -> list[Example]:
        return [self.get(i) for (i,) in self._con.execute("SELECT id FROM examples ORDER BY id")]

    def counts(self) -> dict[str, int]:
        """Examples by source."""
        return dict(self._con.execute("SELECT source, COUNT(*) FROM examples GROUP BY source").fetchall())

    # ----- export / import --------------------------------------------------------------------
    def export_json(self, path: str | os.PathLike) -> int:
        """Write every example to a portable JSON file (atomically); returns the count."""
        exs = self.examples()
        doc = {"format": EXPORT_FORMAT, "version": SCHEMA_VERSION, "examples": [{
            "created": e.created, "source": e.source, "label": e.label, "features": e.features.tolist(),
            "mass_points": e.mass_points.tolist(), "skeleton": e.skeleton,
            "takeoff_pose": None if e.takeoff_pose is None else e.takeoff_pose.tolist(),
            "landing_pose": None if e.landing_pose is None else e.landing_pose.tolist(), "meta": e.meta}
            for e in exs]}
        path = Path(path)
        if not path.parent.is_dir():
            raise StoreError(f"{path}: its folder {path.parent} does not exist")
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc))
        os.replace(tmp, path)
        return len(exs)

    def import_json(self, path: str | os.PathLike) -> int:
        """Add the examples of an exported file in one transaction; returns the count."""
        try:
            doc = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise StoreError(f"{path}: not a pose-prior export: {e}") from None
        if not isinstance(doc, dict) or doc.get("format") != EXPORT_FORMAT:
            raise StoreError(f"{path}: not a pose-prior export (format {doc.get('format') if isinstance(doc, dict) else None!r})")
        try:
            exs = [Example(d["features"], d["mass_points"], d["source"], d.get("label", ""), d.get("skeleton"),
                           d.get("takeoff_pose"), d.get("landing_pose"), d.get("meta", {}), None, d.get("created"))
                   for d in doc["examples"]]
        except (KeyError, TypeError, ValueError) as e:
            raise StoreError(f"{path}: bad example in export: {e}") from None
        return len(self.add_many(exs))

    def close(self) -> None:
        self._con.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ----- migrations ------------------------------------------------------------------------------
def _migrate_0_to_1(con: sqlite3.Connection) -> None:
    """Schema 0 (features and mass points only) gains label, pose payload and meta columns."""
    for r in con.execute("SELECT id, features, mass_points FROM examples"):
        if len(r[1]) != 8 * N_FEATURES or len(r[2]) != 8 * int(np.prod(OUTPUT_SHAPE)):
            raise StoreError(f"example {r[0]} has malformed arrays; cannot migrate")
    for col in ("label TEXT NOT NULL DEFAULT ''", "skeleton TEXT", "takeoff_pose BLOB", "landing_pose BLOB",
                "meta TEXT NOT NULL DEFAULT '{}'"):
        con.execute(f"ALTER TABLE examples ADD COLUMN {col}")


_MIGRATIONS = {0: _migrate_0_to_1}
# each schema's columns of the examples table: a file whose table does not match its version is
# inconsistent (a half-applied migration by hand, a version pragma reset) and is refused
_COLUMNS = {0: {"id", "created", "source", "features", "mass_points"}}
_COLUMNS[1] = _COLUMNS[0] | {"label", "skeleton", "takeoff_pose", "landing_pose", "meta"}


def _migrate_copy(path: Path, version: int, connect) -> None:
    """Migrate ``path`` from ``version`` on a copy; replace the file only when the copy is good."""
    tmp = path.with_name(path.name + ".migrating")
    tmp.unlink(missing_ok=True)
    try:
        src = connect(path)
        dst = connect(tmp)
        src.backup(dst)
        src.close()
        dst.execute("BEGIN IMMEDIATE")
        while version < SCHEMA_VERSION:
            _MIGRATIONS[version](dst)
            version += 1
        dst.execute(f"PRAGMA user_version = {version}")
        dst.execute("COMMIT")
        if dst.execute("PRAGMA integrity_check").fetchone()[0] != "ok":
            raise StoreError("integrity check failed after migration")
        dst.execute("PRAGMA journal_mode = DELETE")   # one self-contained file before the swap
        dst.close()
        for suffix in ("-wal", "-shm"):
            Path(str(path) + suffix).unlink(missing_ok=True)
        os.replace(tmp, path)
    except BaseException as e:
        for p in (tmp, Path(str(tmp) + "-wal"), Path(str(tmp) + "-shm")):
            p.unlink(missing_ok=True)
        if isinstance(e, (StoreError, sqlite3.Error)):
            raise StoreError(f"{path}: migration from schema {version} failed, file left as it was: {e}") from None
        raise
