"""The network store: runs and reference points in one SQLite file, with R*Tree spatial indexes.

File format (schema version ``SCHEMA_VERSION``), all little-endian:

- ``PRAGMA application_id`` = ``APPLICATION_ID`` marks a vcrn network, ``PRAGMA user_version``
  holds the schema version; both are checked on open.
- ``runs``: one row per session, its link ``T_w1_w2`` and how it was found.
- ``reference_points``: one row per PR1/PR2 with its fixed-size fields. 4x4 transforms are
  128-byte blobs of row-major float64; the WCS1 position and the rough position are also plain
  columns, the exact values the box queries filter on.
- ``point_arrays``: the variable-size arrays of a point (features, footprint) as raw bytes with
  their dtype (numpy's ``dtype.str``) and shape (a JSON list) beside them. Never pickle.
- ``stereo_pairs``: the optional PNG-compressed stereo pair of a point.
- ``w1_index`` / ``rough_index``: R*Tree indexes over the WCS1 and rough positions. R*Tree keeps
  32-bit floats rounded outwards, so a query narrows with the index and then filters on the
  exact float64 columns.

Consistency: rollback journal with ``synchronous=FULL`` and every write in one transaction, so a
process killed at any moment leaves either the old or the new state; SQLite rolls back the
interrupted transaction (the ``-journal`` file beside the network) at the next writable open.
At rest a network is exactly one file.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.errors import InputError
from vcrn.network.points import (
    FilmingParameters,
    FrameFeatures,
    PointSummary,
    ReferencePoint,
    Run,
    StereoPairPng,
    rigid_mask,
)

SCHEMA_VERSION = 1
APPLICATION_ID = 0x5643524E  # "VCRN"
SQLITE_MAGIC = b"SQLite format 3\x00"
_TRANSFORM_DTYPE = np.dtype("<f8")
_MMAP_BYTES = 256 * 2**20
_STORED_DTYPES = ("<f4", "<f8", "|u1")
_POINT_ARRAYS = ("keypoints", "descriptors", "points_cam", "footprint_xy")

_SCHEMA = """
CREATE TABLE runs (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL CHECK (kind IN ('survey', 'inspection')),
    T_w1_w2 BLOB CHECK (T_w1_w2 IS NULL OR length(T_w1_w2) = 128),
    link_method TEXT,
    link_position_index INTEGER,
    link_point_id INTEGER REFERENCES reference_points(id)
);
CREATE UNIQUE INDEX one_survey_run ON runs(kind) WHERE kind = 'survey';
CREATE TABLE reference_points (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('PR1', 'PR2')),
    run_id INTEGER NOT NULL REFERENCES runs(id),
    position_index INTEGER NOT NULL,
    timestamp REAL NOT NULL,
    T_w1_pr BLOB NOT NULL CHECK (length(T_w1_pr) = 128),
    x REAL NOT NULL,
    y REAL NOT NULL,
    z REAL NOT NULL,
    sigma_m REAL NOT NULL,
    rough_x REAL,
    rough_y REAL,
    rough_z REAL,
    fx REAL NOT NULL,
    fy REAL NOT NULL,
    cx REAL NOT NULL,
    cy REAL NOT NULL,
    baseline REAL NOT NULL,
    width INTEGER NOT NULL,
    height INTEGER NOT NULL,
    altitude_m REAL,
    T_w1_plane BLOB NOT NULL CHECK (length(T_w1_plane) = 128),
    object_id TEXT,
    T_obj_pr BLOB CHECK (T_obj_pr IS NULL OR length(T_obj_pr) = 128)
);
CREATE INDEX reference_points_by_run ON reference_points(run_id, kind);
CREATE TABLE point_arrays (
    point_id INTEGER NOT NULL REFERENCES reference_points(id),
    name TEXT NOT NULL,
    dtype TEXT NOT NULL,
    shape TEXT NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (point_id, name)
);
CREATE TABLE stereo_pairs (
    point_id INTEGER PRIMARY KEY REFERENCES reference_points(id),
    left_png BLOB NOT NULL,
    right_png BLOB NOT NULL
);
CREATE VIRTUAL TABLE w1_index USING rtree(id, xmin, xmax, ymin, ymax, zmin, zmax);
CREATE VIRTUAL TABLE rough_index USING rtree(id, xmin, xmax, ymin, ymax, zmin, zmax);
"""
_TABLES = ("runs", "reference_points", "point_arrays", "stereo_pairs", "w1_index", "rough_index")

_POINT_COLUMNS = (
    "id, kind, run_id, position_index, timestamp, T_w1_pr, sigma_m, rough_x, rough_y, rough_z, "
    "fx, fy, cx, cy, baseline, width, height, altitude_m, T_w1_plane, object_id, T_obj_pr"
)
_RUN_COLUMNS = "id, name, kind, T_w1_w2, link_method, link_position_index, link_point_id"


class NetworkFileError(InputError):
    """A network file that cannot be used; the message names the file and the problem."""


def _transform_bytes(T: np.ndarray | None) -> bytes | None:
    return None if T is None else np.ascontiguousarray(T, dtype=_TRANSFORM_DTYPE).tobytes()


def _transform(data: bytes | None) -> np.ndarray | None:
    if data is None:
        return None
    if not isinstance(data, bytes) or len(data) != 16 * _TRANSFORM_DTYPE.itemsize:
        raise ValueError("a stored transform is not 128 bytes")
    return np.frombuffer(data, dtype=_TRANSFORM_DTYPE).reshape(4, 4)


def _encode_array(a: np.ndarray) -> tuple[str, str, bytes]:
    """``(dtype, shape, raw bytes)`` of an array, little-endian, C order."""
    a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
    return a.dtype.str, json.dumps(list(a.shape)), a.tobytes()


def _decode_array(dtype: str, shape_text: str, data: bytes, name: str) -> np.ndarray:
    """The read-only array stored by ``_encode_array``; ``ValueError`` for an inconsistent row."""
    if dtype not in _STORED_DTYPES:
        raise ValueError(f"array {name!r} has unsupported dtype {dtype!r}")
    if not isinstance(shape_text, str):
        raise ValueError(f"array {name!r} has a malformed shape {shape_text!r}")
    shape = json.loads(shape_text)
    if not (isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise ValueError(f"array {name!r} has a malformed shape {shape_text!r}")
    if not isinstance(data, bytes):
        raise ValueError(f"array {name!r} is not stored as bytes")
    expected = math.prod(shape) * np.dtype(dtype).itemsize
    if len(data) != expected:
        raise ValueError(f"array {name!r} holds {len(data)} bytes, its dtype and shape need {expected}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _check_box(bounds: tuple[float, ...]) -> None:
    if any(math.isnan(b) for b in bounds):
        raise ValueError(f"box bounds must not be NaN, got {bounds}")
    for lo, hi in zip(bounds[::2], bounds[1::2], strict=True):
        if lo > hi:
            raise ValueError(f"box bounds must come as min <= max pairs, got {bounds}")


def _check_header(path: Path) -> None:
    """Refuse a file that is not SQLite or is shorter than its header says (truncated)."""
    size = path.stat().st_size
    with path.open("rb") as f:
        header = f.read(100)
    if not header.startswith(SQLITE_MAGIC):
        raise NetworkFileError(f"{path}: not a vcrn network (not an SQLite database)")
    if len(header) < 100:
        raise NetworkFileError(f"{path}: truncated network file ({size} bytes)")
    page_size = int.from_bytes(header[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    if page_size < 512 or page_size & (page_size - 1):
        raise NetworkFileError(f"{path}: corrupt network (page size {page_size} in its header)")
    pages = int.from_bytes(header[28:32], "big")
    header_size_valid = header[24:28] == header[92:96]
    if size % page_size or (header_size_valid and size < pages * page_size):
        raise NetworkFileError(
            f"{path}: truncated network file ({size} bytes; its header says "
            f"{pages} pages of {page_size} bytes)"
        )


class NetworkStore:
    """The virtual coordinate reference network of one site, in one SQLite file.

    Use ``NetworkStore.create(path)`` for a new network and ``NetworkStore.open(path)`` for an
    existing one, preferably as a context manager. Ids are assigned by the store: ``add_run`` and
    ``add_reference_point`` return them. Box queries return the matching point ids (ascending);
    ``get_reference_point`` loads a point. Bad files raise ``NetworkFileError`` (an
    ``InputError``) naming the file; wrong arguments raise ``ValueError`` or ``KeyError``.
    """

    def __init__(self, path: Path, connection: sqlite3.Connection, readonly: bool) -> None:
        """Use ``create`` or ``open``."""
        self.path = path
        self.readonly = readonly
        self._connection = connection

    @classmethod
    def create(cls, path: str | Path) -> NetworkStore:
        """A new, empty network at ``path``; refuses an existing file.

        The schema is written into a hidden file beside ``path`` and linked to ``path`` only when
        complete, which fails if ``path`` exists meanwhile: a killed creation leaves no network
        file, and of two processes creating the same network one wins and the other is refused,
        never deleting the winner's file.
        """
        path = Path(path)
        if path.exists():
            raise NetworkFileError(f"{path}: already exists; refusing to overwrite a network")
        if not path.parent.is_dir():
            raise NetworkFileError(f"{path}: directory {path.parent} does not exist")
        try:
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.creating-", dir=path.parent)
        except OSError as exc:
            raise NetworkFileError(f"{path}: cannot create the network ({exc.strerror})") from exc
        os.close(fd)
        staged = Path(name)
        try:
            connection = cls._connect(staged, "rw")
            try:
                store = cls(staged, connection, readonly=False)
                store._set_durable_writes()
                with store._transaction("create the network"):
                    for statement in _SCHEMA.split(";"):
                        if statement.strip():
                            connection.execute(statement)
                    connection.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                    connection.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            finally:
                connection.close()
            try:
                os.link(staged, path)
            except FileExistsError:
                raise NetworkFileError(f"{path}: already exists; refusing to overwrite a network") from None
            except OSError as exc:
                raise NetworkFileError(f"{path}: cannot create the network ({exc.strerror})") from exc
        finally:
            staged.unlink(missing_ok=True)
        return cls.open(path, verify=False)

    @classmethod
    def open(cls, path: str | Path, *, readonly: bool = False, verify: bool = True) -> NetworkStore:
        """An existing network. ``readonly`` never writes the file (or creates one beside it).

        The file must be a vcrn network of this schema version. With ``verify`` (the default) its
        structure is checked too (SQLite's ``quick_check``, both R*Trees, one index entry per
        point): this reads the whole file, so skip it only for huge networks opened often. A
        writable open first rolls back a transaction left by a killed process.
        """
        path = Path(path)
        if not path.is_file():
            raise NetworkFileError(f"{path}: network file not found")
        if path.stat().st_size == 0:
            if path.with_name(path.name + "-journal").exists():
                raise NetworkFileError(
                    f"{path}: an empty file left by a network creation that was stopped; delete it and "
                    f"{path.name}-journal, then run the survey again"
                )
            raise NetworkFileError(f"{path}: not a vcrn network (empty file)")
        connection = cls._connect(path, "ro" if readonly else "rw")
        try:
            store = cls(path, connection, readonly)
            store._check_format(verify)
            store._set_durable_writes()
        except BaseException:
            connection.close()
            raise
        return store

    @staticmethod
    def _connect(path: Path, mode: str) -> sqlite3.Connection:
        uri = f"{path.resolve().as_uri()}?mode={mode}"
        connection = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=10.0)
        connection.execute("PRAGMA foreign_keys = ON")
        # reads through a memory map: the navigator's per-position look-ups skip a read() per page
        connection.execute(f"PRAGMA mmap_size = {_MMAP_BYTES}")
        return connection

    def _set_durable_writes(self) -> None:
        """Rollback journal, synced at every commit (set only once the file is known to be ours)."""
        if not self.readonly:
            self._connection.execute("PRAGMA journal_mode = DELETE")
            self._connection.execute("PRAGMA synchronous = FULL")

    def _check_format(self, verify: bool) -> None:
        path = self.path
        journal = path.with_name(path.name + "-journal")
        if not journal.exists():
            _check_header(path)
        try:
            # The first read rolls back a hot journal (writable) or fails on it (read-only).
            application_id = self._connection.execute("PRAGMA application_id").fetchone()[0]
        except sqlite3.OperationalError as exc:
            if self.readonly and journal.exists():
                raise NetworkFileError(
                    f"{path}: a killed writer left {journal.name}; open it writable once to "
                    "roll back its unfinished transaction"
                ) from exc
            raise NetworkFileError(f"{path}: cannot read the network ({exc})") from exc
        except sqlite3.DatabaseError as exc:
            _check_header(path)
            raise NetworkFileError(f"{path}: corrupt network ({exc})") from exc
        _check_header(path)
        if application_id != APPLICATION_ID:
            raise NetworkFileError(f"{path}: not a vcrn network (an SQLite file of another kind)")
        version = self._connection.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise NetworkFileError(
                f"{path}: network schema version {version} is newer than this vcrn reads "
                f"({SCHEMA_VERSION}); upgrade vcrn"
            )
        if version != SCHEMA_VERSION:
            raise NetworkFileError(
                f"{path}: network schema version {version} is not supported "
                f"(this vcrn reads {SCHEMA_VERSION})"
            )
        try:
            tables = {row[0] for row in self._connection.execute("SELECT name FROM sqlite_schema")}
            missing = [t for t in _TABLES if t not in tables]
            if missing:
                raise NetworkFileError(f"{path}: corrupt network (missing {', '.join(missing)})")
            if verify:
                self._verify()
        except sqlite3.DatabaseError as exc:
            raise NetworkFileError(f"{path}: corrupt network ({exc})") from exc

    def _verify(self) -> None:
        problems = [row[0] for row in self._connection.execute("PRAGMA quick_check")]
        for index in ("w1_index", "rough_index"):
            problems += self._connection.execute(f"SELECT rtreecheck('{index}')").fetchone()
        problems = [p for p in problems if p != "ok"]
        points, indexed = self._connection.execute(
            "SELECT (SELECT count(*) FROM reference_points), (SELECT count(*) FROM w1_index)"
        ).fetchone()
        if points != indexed:
            problems.append(f"{points} points but {indexed} entries in the WCS1 index")
        if problems:
            first = problems[0].splitlines()[0]
            raise NetworkFileError(f"{self.path}: corrupt network ({first})")

    def close(self) -> None:
        """Close the file; the store cannot be used afterwards."""
        self._connection.close()

    def __enter__(self) -> NetworkStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @contextmanager
    def _file_errors(self, action: str) -> Iterator[None]:
        """Turn SQLite's errors into a one-line ``NetworkFileError`` naming the file."""
        try:
            yield
        except sqlite3.DatabaseError as exc:
            raise NetworkFileError(f"{self.path}: cannot {action} ({exc})") from exc

    @contextmanager
    def _transaction(self, action: str) -> Iterator[sqlite3.Connection]:
        """One write: committed whole, or rolled back on any error. Inside ``transaction`` it is
        a savepoint of that transaction instead, committed only with it."""
        if self.readonly:
            raise NetworkFileError(f"{self.path}: opened read-only, cannot {action}")
        nested = self._connection.in_transaction
        begin, commit, undo = (
            ("SAVEPOINT write", "RELEASE write", ("ROLLBACK TO write", "RELEASE write"))
            if nested
            else ("BEGIN IMMEDIATE", "COMMIT", ("ROLLBACK",))
        )
        with self._file_errors(action):
            self._connection.execute(begin)
            try:
                yield self._connection
            except BaseException:
                if self._connection.in_transaction:
                    for statement in undo:
                        self._connection.execute(statement)
                raise
            self._connection.execute(commit)

    @contextmanager
    def transaction(self, action: str) -> Iterator[None]:
        """Everything written inside is one transaction: stored together when the block ends, or
        not at all when it raises or the process dies (the network is then as it was). A run is
        written this way, so that a failed or stopped run leaves no trace."""
        if self.readonly:
            raise NetworkFileError(f"{self.path}: opened read-only, cannot {action}")
        if self._connection.in_transaction:
            raise RuntimeError(f"{self.path}: a transaction is open already")
        with self._file_errors(action):
            self._connection.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            if self._connection.in_transaction:
                self._connection.execute("ROLLBACK")
            raise
        with self._file_errors(action):
            self._connection.execute("COMMIT")

    # Runs

    def add_run(self, run: Run) -> int:
        """Store a new run and return its id. Names are unique; there is one survey run."""
        if run.id is not None:
            raise ValueError(f"run {run.name!r} already has id {run.id}; add_run stores new runs")
        with self._transaction(f"add run {run.name!r}") as db:
            if db.execute("SELECT 1 FROM runs WHERE name = ?", (run.name,)).fetchone():
                raise ValueError(f"{self.path}: a run named {run.name!r} exists already")
            if run.kind == "survey" and db.execute("SELECT 1 FROM runs WHERE kind = 'survey'").fetchone():
                raise ValueError(f"{self.path}: the network has its survey run already")
            cursor = db.execute(
                f"INSERT INTO runs ({_RUN_COLUMNS}) VALUES (NULL, ?, ?, ?, ?, ?, ?)",
                (
                    run.name,
                    run.kind,
                    _transform_bytes(run.T_w1_w2),
                    run.link_method,
                    run.link_position_index,
                    run.link_point_id,
                ),
            )
            return int(cursor.lastrowid)

    def update_run_link(
        self,
        run_id: int,
        T_w1_w2: np.ndarray,
        method: str,
        *,
        position_index: int | None = None,
        point_id: int | None = None,
    ) -> None:
        """Set (or refine) how an inspection run's frame WCS2 maps into WCS1."""
        run = replace(
            self.get_run(run_id),
            T_w1_w2=T_w1_w2,
            link_method=method,
            link_position_index=position_index,
            link_point_id=point_id,
        )
        with self._transaction(f"link run {run_id}") as db:
            if (
                point_id is not None
                and not db.execute("SELECT 1 FROM reference_points WHERE id = ?", (point_id,)).fetchone()
            ):
                raise KeyError(f"{self.path}: no reference point {point_id}")
            db.execute(
                "UPDATE runs SET T_w1_w2 = ?, link_method = ?, link_position_index = ?, "
                "link_point_id = ? WHERE id = ?",
                (_transform_bytes(run.T_w1_w2), method, position_index, point_id, run_id),
            )

    def get_run(self, run_id: int) -> Run:
        """The run with this id; ``KeyError`` if there is none."""
        with self._file_errors(f"read run {run_id}"):
            row = self._connection.execute(
                f"SELECT {_RUN_COLUMNS} FROM runs WHERE id = ?", (run_id,)
            ).fetchone()
        if row is None:
            raise KeyError(f"{self.path}: no run {run_id}")
        return self._run_from_row(row)

    def runs(self) -> list[Run]:
        """All runs in the order they were added."""
        with self._file_errors("read the runs"):
            rows = self._connection.execute(f"SELECT {_RUN_COLUMNS} FROM runs ORDER BY id").fetchall()
        return [self._run_from_row(row) for row in rows]

    def remove_run(self, name: str) -> int:
        """Delete the run ``name`` and every point it formed, in one transaction; returns how many
        points went. The survey goes only as the last run (the others live in its frame), and a
        run goes only while no other run is linked to WCS1 at one of its points."""
        with self._transaction(f"remove run {name!r}") as db:
            row = db.execute("SELECT id, kind FROM runs WHERE name = ?", (name,)).fetchone()
            if row is None:
                known = ", ".join(r[0] for r in db.execute("SELECT name FROM runs ORDER BY id")) or "none"
                raise NetworkFileError(f"{self.path}: no run named {name!r} (runs: {known})")
            run_id, kind = row
            others = [r[0] for r in db.execute("SELECT name FROM runs WHERE id != ? ORDER BY id", (run_id,))]
            if kind == "survey" and others:
                raise NetworkFileError(
                    f"{self.path}: {name!r} is the survey that {len(others)} other runs are linked to; "
                    f"remove them first ({', '.join(others)})"
                )
            linked = [
                r[0]
                for r in db.execute(
                    "SELECT name FROM runs WHERE id != ? AND link_point_id IN "
                    "(SELECT id FROM reference_points WHERE run_id = ?)",
                    (run_id, run_id),
                )
            ]
            if linked:
                raise NetworkFileError(
                    f"{self.path}: run {', '.join(map(repr, linked))} is linked at a point of {name!r}; "
                    "remove it first"
                )
            points = "SELECT id FROM reference_points WHERE run_id = ?"
            for table, column in (
                ("point_arrays", "point_id"),
                ("stereo_pairs", "point_id"),
                ("w1_index", "id"),
                ("rough_index", "id"),
            ):
                db.execute(f"DELETE FROM {table} WHERE {column} IN ({points})", (run_id,))
            db.execute("UPDATE runs SET link_point_id = NULL WHERE id = ?", (run_id,))
            removed = db.execute("DELETE FROM reference_points WHERE run_id = ?", (run_id,)).rowcount
            db.execute("DELETE FROM runs WHERE id = ?", (run_id,))
            return int(removed)

    def _run_from_row(self, row: tuple) -> Run:
        run_id, name, kind, T_w1_w2, method, position_index, point_id = row
        try:
            return Run(name, kind, _transform(T_w1_w2), method, position_index, point_id, run_id)
        except (ValueError, TypeError) as exc:
            raise NetworkFileError(f"{self.path}: corrupt run {run_id} ({exc})") from exc

    # Reference points

    def add_reference_point(self, point: ReferencePoint) -> int:
        """Store a new PR1/PR2 (all its parts in one transaction) and return its id."""
        if point.id is not None:
            raise ValueError(f"point has id {point.id} already; this stores new points only")
        camera = point.filming.camera
        rough = (None, None, None) if point.rough_position is None else point.rough_position
        x, y, z = (float(v) for v in point.position_w1)
        arrays = {
            "keypoints": point.features.keypoints,
            "descriptors": point.features.descriptors,
            "points_cam": point.features.points_cam,
            "footprint_xy": point.filming.footprint_xy,
        }
        encoded = [(name, *_encode_array(a)) for name, a in arrays.items()]
        with self._transaction(f"add a {point.kind}") as db:
            if not db.execute("SELECT 1 FROM runs WHERE id = ?", (point.run_id,)).fetchone():
                raise KeyError(f"{self.path}: no run {point.run_id}")
            point_id = db.execute(
                f"INSERT INTO reference_points ({_POINT_COLUMNS}, x, y, z) VALUES (NULL{', ?' * 23})",
                (
                    point.kind,
                    point.run_id,
                    point.position_index,
                    float(point.timestamp),
                    _transform_bytes(point.T_w1_pr),
                    float(point.sigma_m),
                    *(None if v is None else float(v) for v in rough),
                    camera.fx,
                    camera.fy,
                    camera.cx,
                    camera.cy,
                    camera.baseline,
                    camera.width,
                    camera.height,
                    None if point.filming.altitude_m is None else float(point.filming.altitude_m),
                    _transform_bytes(point.filming.T_w1_plane),
                    point.object_id,
                    _transform_bytes(point.T_obj_pr),
                    x,
                    y,
                    z,
                ),
            ).lastrowid
            db.executemany(
                "INSERT INTO point_arrays (point_id, name, dtype, shape, data) VALUES (?, ?, ?, ?, ?)",
                [(point_id, *row) for row in encoded],
            )
            db.execute("INSERT INTO w1_index VALUES (?, ?, ?, ?, ?, ?, ?)", (point_id, x, x, y, y, z, z))
            if point.rough_position is not None:
                rx, ry, rz = (float(v) for v in point.rough_position)
                db.execute(
                    "INSERT INTO rough_index VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (point_id, rx, rx, ry, ry, rz, rz),
                )
            if point.stereo_pair is not None:
                db.execute(
                    "INSERT INTO stereo_pairs (point_id, left_png, right_png) VALUES (?, ?, ?)",
                    (point_id, point.stereo_pair.left_png, point.stereo_pair.right_png),
                )
        return int(point_id)

    def get_reference_point(self, point_id: int, *, with_stereo_pair: bool = False) -> ReferencePoint:
        """The point with this id; ``KeyError`` if there is none.

        Its stereo pair (large, and not needed to reference to it) is loaded only with
        ``with_stereo_pair``; otherwise ``stereo_pair`` is ``None``.
        """
        with self._file_errors(f"read reference point {point_id}"):
            row = self._connection.execute(
                f"SELECT {_POINT_COLUMNS} FROM reference_points WHERE id = ?", (point_id,)
            ).fetchone()
            if row is None:
                raise KeyError(f"{self.path}: no reference point {point_id}")
            array_rows = self._connection.execute(
                "SELECT name, dtype, shape, data FROM point_arrays WHERE point_id = ?", (point_id,)
            ).fetchall()
            pair = None
            if with_stereo_pair:
                pair = self._connection.execute(
                    "SELECT left_png, right_png FROM stereo_pairs WHERE point_id = ?", (point_id,)
                ).fetchone()
        try:
            return self._point_from_rows(row, array_rows, pair)
        except (ValueError, TypeError) as exc:  # wrong values or types in the stored rows
            raise NetworkFileError(f"{self.path}: corrupt reference point {point_id} ({exc})") from exc

    @staticmethod
    def _point_from_rows(row: tuple, rows: list[tuple], pair: tuple | None) -> ReferencePoint:
        (point_id, kind, run_id, position_index, timestamp, T_w1_pr, sigma_m, rx, ry, rz,
         fx, fy, cx, cy, baseline, width, height, altitude_m, T_w1_plane, object_id,
         T_obj_pr) = row  # fmt: skip
        arrays = {r[0]: _decode_array(r[1], r[2], r[3], r[0]) for r in rows}
        missing = [name for name in _POINT_ARRAYS if name not in arrays]
        if missing:
            raise ValueError(f"missing arrays {', '.join(missing)}")
        filming = FilmingParameters(
            camera=StereoCamera(fx, fy, cx, cy, baseline, width, height),
            altitude_m=altitude_m,
            T_w1_plane=_transform(T_w1_plane),
            footprint_xy=arrays["footprint_xy"],
        )
        features = FrameFeatures(arrays["keypoints"], arrays["descriptors"], arrays["points_cam"])
        return ReferencePoint(
            kind=kind,
            run_id=run_id,
            position_index=position_index,
            timestamp=timestamp,
            T_w1_pr=_transform(T_w1_pr),
            sigma_m=sigma_m,
            rough_position=None if rx is None else np.array([rx, ry, rz]),
            filming=filming,
            features=features,
            stereo_pair=None if pair is None else StereoPairPng(*pair),
            object_id=object_id,
            T_obj_pr=_transform(T_obj_pr),
            id=point_id,
        )

    def point_summaries(self, point_ids: list[int]) -> list[PointSummary]:
        """Summaries of these points (kind, run, sigma, rough position, footprint) in one query,
        ascending by id, without the feature payload; ``KeyError`` if an id is not stored."""
        if not point_ids:
            return []
        marks = ", ".join("?" * len(point_ids))
        with self._file_errors("read reference point summaries"):
            rows = self._connection.execute(
                "SELECT p.id, p.kind, p.run_id, p.position_index, p.sigma_m, p.rough_x, p.rough_y, "
                "p.rough_z, p.T_w1_plane, a.dtype, a.shape, a.data FROM reference_points AS p "
                "JOIN point_arrays AS a ON a.point_id = p.id AND a.name = 'footprint_xy' "
                f"WHERE p.id IN ({marks}) ORDER BY p.id",
                [int(i) for i in point_ids],
            ).fetchall()
        if len(rows) != len(set(point_ids)):
            missing = sorted(set(point_ids) - {row[0] for row in rows})
            raise KeyError(f"{self.path}: no reference point (or footprint) {missing[0]}")
        planes = self._summary_planes(rows)
        return [self._summary_from_row(row, T) for row, T in zip(rows, planes, strict=True)]

    def _summary_planes(self, rows: list[tuple]) -> np.ndarray:
        """The rows' ``T_w1_plane`` as (N, 4, 4), checked rigid all at once (a summary is read
        for every point near the vehicle, so per-point checks would dominate the search)."""
        planes = []
        for row in rows:
            try:
                if row[8] is None:
                    raise ValueError("T_w1_plane is missing")
                planes.append(_transform(row[8]))
            except ValueError as exc:
                raise NetworkFileError(f"{self.path}: corrupt reference point {row[0]} ({exc})") from exc
        T = np.stack(planes)
        rigid = rigid_mask(T)
        if not rigid.all():
            point_id = rows[int(np.argmin(rigid))][0]
            raise NetworkFileError(
                f"{self.path}: corrupt reference point {point_id} (T_w1_plane is not a rigid transform)"
            )
        return T

    def _summary_from_row(self, row: tuple, T_w1_plane: np.ndarray) -> PointSummary:
        point_id, kind, run_id, position_index, sigma_m, rx, ry, rz, _, *array = row
        try:
            footprint = _decode_array(*array, "footprint_xy")
            if footprint.ndim != 2 or footprint.shape[1] != 2 or len(footprint) < 3:
                raise ValueError(f"footprint_xy must have shape (M >= 3, 2), got {footprint.shape}")
            hull = cv2.convexHull(footprint.astype(np.float32))[:, 0]
            if not np.isfinite(hull).all() or cv2.contourArea(hull) <= 0:
                raise ValueError("footprint_xy holds NaN or infinite values or has no area")
        except (ValueError, TypeError) as exc:
            raise NetworkFileError(f"{self.path}: corrupt reference point {point_id} ({exc})") from exc
        return PointSummary(
            id=point_id,
            kind=kind,
            run_id=run_id,
            position_index=position_index,
            sigma_m=float(sigma_m),
            rough_position=None if rx is None else np.array([rx, ry, rz], dtype=float),
            T_w1_plane=T_w1_plane,
            footprint_hull=hull,
        )

    def reference_point_ids(self, run_id: int | None = None, kind: str | None = None) -> list[int]:
        """Ids of the stored points, ascending; optionally only one run's and/or one kind."""
        with self._file_errors("list the reference points"):
            rows = self._connection.execute(
                "SELECT id FROM reference_points WHERE (?1 IS NULL OR run_id = ?1) "
                "AND (?2 IS NULL OR kind = ?2) ORDER BY id",
                (run_id, kind),
            ).fetchall()
        return [row[0] for row in rows]

    def reference_points(
        self, run_id: int | None = None, kind: str | None = None
    ) -> Iterator[ReferencePoint]:
        """The stored points (without stereo pairs), one at a time, ascending by id."""
        for point_id in self.reference_point_ids(run_id, kind):
            yield self.get_reference_point(point_id)

    def query_w1_box(
        self,
        xmin: float,
        xmax: float,
        ymin: float,
        ymax: float,
        zmin: float = -math.inf,
        zmax: float = math.inf,
        *,
        kind: str | None = None,
    ) -> list[int]:
        """Ids of the points whose WCS1 position lies in the box (bounds included), ascending."""
        bounds = (xmin, xmax, ymin, ymax, zmin, zmax)
        return self._query_box("w1_index", ("x", "y", "z"), bounds, kind)

    def query_rough_box(
        self,
        xmin: float,
        xmax: float,
        ymin: float,
        ymax: float,
        zmin: float = -math.inf,
        zmax: float = math.inf,
        *,
        kind: str | None = None,
    ) -> list[int]:
        """Ids of the points whose rough (coarse-navigation, external-frame) position lies in the
        box (bounds included), ascending. Points stored without a rough position never match."""
        bounds = (xmin, xmax, ymin, ymax, zmin, zmax)
        return self._query_box("rough_index", ("rough_x", "rough_y", "rough_z"), bounds, kind)

    def _query_box(
        self, index: str, columns: tuple[str, str, str], bounds: tuple[float, ...], kind: str | None
    ) -> list[int]:
        bounds = tuple(float(b) for b in bounds)
        _check_box(bounds)
        x, y, z = columns
        sql = (
            f"SELECT p.id FROM {index} AS i JOIN reference_points AS p ON p.id = i.id "
            "WHERE i.xmax >= ?1 AND i.xmin <= ?2 AND i.ymax >= ?3 AND i.ymin <= ?4 "
            "AND i.zmax >= ?5 AND i.zmin <= ?6 "
            f"AND p.{x} BETWEEN ?1 AND ?2 AND p.{y} BETWEEN ?3 AND ?4 AND p.{z} BETWEEN ?5 AND ?6 "
            "AND (?7 IS NULL OR p.kind = ?7) ORDER BY p.id"
        )
        with self._file_errors("query the network"):
            rows = self._connection.execute(sql, (*bounds, kind)).fetchall()
        return [row[0] for row in rows]

    # Summaries used to check a mission and an SPS model against the network

    def cameras(self) -> list[StereoCamera]:
        """The distinct cameras the stored points were filmed with."""
        with self._file_errors("read the cameras"):
            rows = self._connection.execute(
                "SELECT DISTINCT fx, fy, cx, cy, baseline, width, height FROM reference_points"
            ).fetchall()
        return [StereoCamera(*row) for row in rows]

    def object_ids(self) -> list[str]:
        """The SPS object ids the stored PR2s refer to, sorted."""
        with self._file_errors("read the object ids"):
            rows = self._connection.execute(
                "SELECT DISTINCT object_id FROM reference_points WHERE kind = 'PR2' ORDER BY 1"
            ).fetchall()
        return [row[0] for row in rows]
