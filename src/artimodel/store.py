"""Model store: articulated-object models kept in a database (SQLite through the standard library).

The store is addressed by a URL so that another database can follow without changing callers:

=======================================  ===================================================
``sqlite:///models.db``                  ``models.db`` relative to the working directory
``sqlite:////abs/path/models.db``        absolute path (SQLAlchemy's convention)
``sqlite:///:memory:`` or ``sqlite://``  in-memory store (as long as the ``ModelStore`` lives)
``models.db``, ``/abs/models.db``        a plain path means SQLite
=======================================  ===================================================

Each model is kept as the JSON of :meth:`artimodel.types.ArticulatedModel.to_dict` (the same dict as
``model.json``) plus indexed columns: the name (unique), created/updated times (UTC, ISO 8601),
the number of joints, their types, and the skeleton descriptor that recognition compares against
(:mod:`artimodel.recognition`).

Durability and concurrency (SQLite backend)
-------------------------------------------
- Every write runs in one transaction opened with ``BEGIN IMMEDIATE`` (the write lock is taken at
  the start, so two writers never deadlock on a lock upgrade), and commits or rolls back as a whole.
  A writer killed in the middle (even by SIGKILL) leaves the store as it was before that write.
- The database runs in WAL mode (readers do not block the writer) with ``busy_timeout`` (a writer
  waits for another one instead of failing); several processes may write at once and nothing is
  lost.
- The schema carries a version (table ``schema_version``); opening an older store migrates it in one
  transaction, opening a store written by a newer artimodel raises :class:`StoreError`.

Adding a backend: subclass :class:`StoreBackend` and register its URL scheme in ``_BACKENDS``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import sqlite3
import threading
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from .errors import ModelFormatError, StoreError
from .types import ArticulatedModel

__all__ = [
    "STORE_SCHEMA_VERSION",
    "ModelStore",
    "ModelSummary",
    "ModelRecord",
    "StoreBackend",
    "SQLiteBackend",
    "parse_store_url",
    "open_store",
]

#: Version of the store's table layout. Bump it and append a migration to ``_SQLITE_MIGRATIONS``.
STORE_SCHEMA_VERSION = 2

#: How long a writer waits for another writer's lock before giving up [ms].
BUSY_TIMEOUT_MS = 60_000

_SQLITE_MAGIC = b"SQLite format 3\x00"


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


@dataclass(frozen=True)
class ModelSummary:
    """One row of :meth:`ModelStore.list`: what is known about a stored model without loading it.

    Attributes
    ----------
    name : str
        Unique name in the store.
    created, updated : str
        UTC times (ISO 8601, ``...Z``) of the first and the latest write of this name.
    n_joints : int
    joint_types : tuple of str, length n_joints
        ``"revolute"``, ``"prismatic"`` or ``"rigid"``, in joint order.
    has_skeleton : bool
        Whether the model carries a skeleton (only those take part in recognition).
    size_bytes : int
        Length of the stored model JSON.
    """

    name: str
    created: str
    updated: str
    n_joints: int
    joint_types: tuple[str, ...]
    has_skeleton: bool
    size_bytes: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "created": self.created,
            "updated": self.updated,
            "n_joints": self.n_joints,
            "joint_types": list(self.joint_types),
            "has_skeleton": self.has_skeleton,
            "size_bytes": self.size_bytes,
        }


@dataclass(frozen=True)
class ModelRecord:
    """What a backend stores for one model (plain types only).

    Attributes
    ----------
    name : str
    model_json : str
        JSON of ``ArticulatedModel.to_dict()``.
    n_joints : int
    joint_types : tuple of str
    descriptor_json : str or None
        JSON of ``SkeletonDescriptor.to_dict()``; None when the model has no skeleton.
    descriptor_version : int
        ``artimodel.recognition.DESCRIPTOR_VERSION`` the descriptor was computed with (0: none).
    """

    name: str
    model_json: str
    n_joints: int
    joint_types: tuple[str, ...]
    descriptor_json: str | None
    descriptor_version: int


class StoreBackend(ABC):
    """Interface of a storage backend. Each method is one atomic operation.

    A backend deals in :class:`ModelRecord` rows and plain strings; :class:`ModelStore` turns them
    into models and descriptors. Missing names are reported by returning ``None`` / ``False``, not
    by raising, so that the message listing the existing names is written once, in ``ModelStore``.
    """

    url: str

    @abstractmethod
    def put(self, record: ModelRecord, overwrite: bool) -> bool:
        """Insert or replace ``record``; return False (and change nothing) when the name exists
        and ``overwrite`` is False."""

    @abstractmethod
    def get(self, name: str) -> str | None:
        """Model JSON of ``name``, or None."""

    @abstractmethod
    def delete(self, name: str) -> bool:
        """Remove ``name``; return whether it existed."""

    @abstractmethod
    def names(self) -> list[str]:
        """All names, sorted."""

    @abstractmethod
    def summaries(self, name: str | None = None) -> list[ModelSummary]:
        """One summary per model, sorted by name (only ``name``'s, when given)."""

    @abstractmethod
    def descriptor_rows(self) -> list[tuple[str, str | None, int]]:
        """``(name, descriptor_json, descriptor_version)`` per model, sorted by name."""

    @abstractmethod
    def update_descriptor(self, name: str, descriptor_json: str | None, version: int) -> None:
        """Replace a stale stored descriptor (leaves the model and its times unchanged)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release connections."""


# --------------------------------------------------------------------------------------- URLs


def parse_store_url(url: str | os.PathLike[str]) -> tuple[str, str]:
    """Split a store URL into ``(scheme, location)``.

    Parameters
    ----------
    url : str or path-like
        ``sqlite:///relative.db``, ``sqlite:////absolute.db``, ``sqlite:///:memory:``,
        ``sqlite://`` (memory), or a plain file path (SQLite).

    Returns
    -------
    scheme : str
        ``"sqlite"`` (the only backend so far).
    location : str
        File path, or ``":memory:"``.

    Raises
    ------
    StoreError
        An empty URL or an unsupported scheme.
    """
    s = os.fspath(url)
    if not isinstance(s, str) or not s.strip():
        raise StoreError(
            f"Expected a store URL such as sqlite:///models.db or a file path, got {url!r}"
        )
    if "://" not in s:
        return "sqlite", s
    scheme, rest = s.split("://", 1)
    scheme = scheme.lower()
    if scheme not in _BACKENDS:
        raise StoreError(
            f"Expected a store URL with scheme one of {sorted(_BACKENDS)}, got {scheme!r} in "
            f"{s!r}; other databases are not supported yet: use sqlite:///path.db"
        )
    if scheme == "sqlite":
        if rest in ("", "/", "/:memory:", ":memory:"):
            return "sqlite", ":memory:"
        if not rest.startswith("/"):
            raise StoreError(
                f"Expected sqlite:///PATH (three slashes, no host), got {s!r}; "
                "for an absolute path write sqlite:////abs/path.db"
            )
        return "sqlite", unquote(rest[1:].split("?", 1)[0])
    return scheme, rest  # pragma: no cover - future backends


# ---------------------------------------------------------------------------- SQLite backend


def _migrate_1(conn: sqlite3.Connection) -> None:
    """Version 1: the models table (name, times, joint summary, model JSON)."""
    conn.execute(
        """CREATE TABLE models (
            name TEXT PRIMARY KEY NOT NULL,
            created TEXT NOT NULL,
            updated TEXT NOT NULL,
            n_joints INTEGER NOT NULL,
            joint_types TEXT NOT NULL,
            model_json TEXT NOT NULL
        )"""
    )
    conn.execute("CREATE INDEX models_n_joints ON models (n_joints)")


def _migrate_2(conn: sqlite3.Connection) -> None:
    """Version 2: skeleton descriptor columns for recognition, filled from the stored models."""
    from .recognition import DESCRIPTOR_VERSION

    conn.execute("ALTER TABLE models ADD COLUMN descriptor_json TEXT")
    conn.execute("ALTER TABLE models ADD COLUMN descriptor_version INTEGER NOT NULL DEFAULT 0")
    rows = conn.execute("SELECT name, model_json FROM models").fetchall()
    for name, model_json in rows:
        desc = _descriptor_json_from_model_json(model_json)
        conn.execute(
            "UPDATE models SET descriptor_json = ?, descriptor_version = ? WHERE name = ?",
            (desc, DESCRIPTOR_VERSION if desc is not None else 0, name),
        )


#: ``_SQLITE_MIGRATIONS[k]`` brings a store from version k to version k + 1.
_SQLITE_MIGRATIONS = {0: _migrate_1, 1: _migrate_2}
assert len(_SQLITE_MIGRATIONS) == STORE_SCHEMA_VERSION


def _descriptor_json_from_model_json(model_json: str) -> str | None:
    from .recognition import model_descriptor

    model = ArticulatedModel.from_dict(json.loads(model_json))
    if model.skeleton is None:
        return None
    return json.dumps(model_descriptor(model).to_dict())


class SQLiteBackend(StoreBackend):
    """SQLite backend (standard-library ``sqlite3``): WAL, ``BEGIN IMMEDIATE`` writes, migrations.

    Parameters
    ----------
    path : str
        Database file, or ``":memory:"``.
    create : bool
        Create the file when it does not exist (otherwise raise :class:`StoreError`).
    url : str
        The URL it was opened with (for messages).
    """

    def __init__(self, path: str, create: bool = True, url: str | None = None) -> None:
        self.path = path
        self.url = url or path
        self._lock = threading.RLock()
        self._memory = path == ":memory:"
        if not self._memory:
            p = Path(path)
            if p.is_dir():
                raise StoreError(f"Expected a store file, got the folder {path}; name a file in it")
            if p.exists():
                self._check_sqlite_file(p)
            elif not create:
                raise StoreError(
                    f"No model store at {path}: the file does not exist; create one by storing a "
                    "model (`artimodel model RECORDING --out model.json --store DB --name NAME`)"
                )
            elif not p.parent.exists() and str(p.parent):
                raise StoreError(
                    f"Cannot create the store {path}: its folder {p.parent} does not exist"
                )
        try:
            self._conn = sqlite3.connect(
                path,
                timeout=BUSY_TIMEOUT_MS / 1000.0,
                isolation_level=None,
                check_same_thread=False,
            )
        except sqlite3.Error as exc:
            raise StoreError(f"Cannot open the store {path}: {exc}") from exc
        try:
            self._conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_MS)}")
            if not self._memory:
                mode = self._conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
                if str(mode).lower() != "wal":  # pragma: no cover - e.g. a network file system
                    self._conn.execute("PRAGMA journal_mode = DELETE")
            self._conn.execute("PRAGMA synchronous = FULL")
            self._migrate()
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise StoreError(
                f"Cannot use {path} as a model store: {exc}; is it a SQLite file written by "
                "artimodel? Choose another --store"
            ) from exc
        except BaseException:
            self._conn.close()
            raise

    @staticmethod
    def _check_sqlite_file(p: Path) -> None:
        try:
            with open(p, "rb") as f:
                head = f.read(len(_SQLITE_MAGIC))
        except OSError as exc:
            raise StoreError(f"Cannot read the store {p}: {exc}") from exc
        if head and head != _SQLITE_MAGIC:
            raise StoreError(
                f"Expected a SQLite database at {p}, got a file that is not one (it starts with "
                f"{head[:8]!r}); choose another --store or remove that file"
            )

    # ----------------------------------------------------------------------- transactions

    @contextlib.contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: ``BEGIN IMMEDIATE`` ... ``COMMIT`` (``ROLLBACK`` on any error)."""
        with self._lock:
            try:
                self._conn.execute("BEGIN IMMEDIATE")
            except sqlite3.OperationalError as exc:
                raise StoreError(
                    f"The store {self.path} is locked by another writer for more than "
                    f"{BUSY_TIMEOUT_MS / 1000:.0f} s ({exc}); try again"
                ) from exc
            try:
                yield self._conn
                self._conn.execute("COMMIT")
            except sqlite3.Error as exc:
                with contextlib.suppress(sqlite3.Error):
                    self._conn.execute("ROLLBACK")
                raise StoreError(
                    f"Writing to the store {self.path} failed and was rolled back: {exc}; check "
                    "that the file and its folder are writable and the disk is not full"
                ) from exc
            except BaseException:
                with contextlib.suppress(sqlite3.Error):
                    self._conn.execute("ROLLBACK")
                raise

    def _read(self, sql: str, params: tuple = ()) -> list[tuple]:
        with self._lock:
            try:
                return self._conn.execute(sql, params).fetchall()
            except sqlite3.DatabaseError as exc:
                raise StoreError(
                    f"Reading the store {self.path} failed: {exc}; the file may be damaged"
                ) from exc

    def _version(self) -> int:
        tables = {r[0] for r in self._read("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if "schema_version" not in tables:
            if tables - {"sqlite_sequence"}:
                raise StoreError(
                    f"Expected an artimodel model store at {self.path}, got a SQLite database with "
                    f"other tables ({sorted(tables)}); choose another --store"
                )
            return 0
        rows = self._read("SELECT version FROM schema_version")
        if len(rows) != 1:
            raise StoreError(
                f"The store {self.path} is damaged: expected one row in schema_version, got "
                f"{len(rows)}"
            )
        return int(rows[0][0])

    def _migrate(self) -> None:
        if self._version() == STORE_SCHEMA_VERSION:
            return
        with self._transaction() as conn:
            version = self._version()  # again, under the write lock: another process may have won
            if version > STORE_SCHEMA_VERSION:
                raise StoreError(
                    f"The store {self.path} has schema version {version}, newer than this "
                    f"artimodel understands ({STORE_SCHEMA_VERSION}); upgrade artimodel"
                )
            if version == 0:
                conn.execute("CREATE TABLE schema_version (version INTEGER NOT NULL)")
                conn.execute("INSERT INTO schema_version (version) VALUES (0)")
            while version < STORE_SCHEMA_VERSION:
                _SQLITE_MIGRATIONS[version](conn)
                version += 1
            conn.execute("UPDATE schema_version SET version = ?", (version,))

    @property
    def schema_version(self) -> int:
        """Schema version of the open database."""
        return self._version()

    # ----------------------------------------------------------------------------- operations

    def put(self, record: ModelRecord, overwrite: bool) -> bool:
        now = _utc_now()
        with self._transaction() as conn:
            row = conn.execute(
                "SELECT created FROM models WHERE name = ?", (record.name,)
            ).fetchone()
            if row is not None and not overwrite:
                return False
            created = now if row is None else row[0]
            conn.execute(
                """INSERT OR REPLACE INTO models (name, created, updated, n_joints, joint_types,
                       model_json, descriptor_json, descriptor_version)
                   VALUES (?, ?, ?, ?, ?, ?, ?, ?)""",
                (
                    record.name,
                    created,
                    now,
                    record.n_joints,
                    json.dumps(list(record.joint_types)),
                    record.model_json,
                    record.descriptor_json,
                    record.descriptor_version,
                ),
            )
        return True

    def get(self, name: str) -> str | None:
        rows = self._read("SELECT model_json FROM models WHERE name = ?", (name,))
        return rows[0][0] if rows else None

    def delete(self, name: str) -> bool:
        with self._transaction() as conn:
            cur = conn.execute("DELETE FROM models WHERE name = ?", (name,))
            return cur.rowcount > 0

    def names(self) -> list[str]:
        return [r[0] for r in self._read("SELECT name FROM models ORDER BY name")]

    def summaries(self, name: str | None = None) -> list[ModelSummary]:
        sql = """SELECT name, created, updated, n_joints, joint_types, descriptor_json IS NOT NULL,
                        length(model_json) FROM models"""
        rows = (
            self._read(sql + " ORDER BY name")
            if name is None
            else self._read(sql + " WHERE name = ?", (name,))
        )
        return [
            ModelSummary(
                name=r[0],
                created=r[1],
                updated=r[2],
                n_joints=int(r[3]),
                joint_types=tuple(json.loads(r[4])),
                has_skeleton=bool(r[5]),
                size_bytes=int(r[6]),
            )
            for r in rows
        ]

    def descriptor_rows(self) -> list[tuple[str, str | None, int]]:
        return [
            (r[0], r[1], int(r[2]))
            for r in self._read(
                "SELECT name, descriptor_json, descriptor_version FROM models ORDER BY name"
            )
        ]

    def update_descriptor(self, name: str, descriptor_json: str | None, version: int) -> None:
        with self._transaction() as conn:
            conn.execute(
                "UPDATE models SET descriptor_json = ?, descriptor_version = ? WHERE name = ?",
                (descriptor_json, version, name),
            )

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check`` result (``"ok"`` when the file is sound)."""
        return str(self._read("PRAGMA integrity_check")[0][0])

    def close(self) -> None:
        with self._lock:
            self._conn.close()


_BACKENDS: dict[str, type[StoreBackend]] = {"sqlite": SQLiteBackend}


# ----------------------------------------------------------------------------------- front end


class ModelStore:
    """A named collection of :class:`~artimodel.types.ArticulatedModel` in a database.

    Parameters
    ----------
    url : str or path-like
        ``sqlite:///models.db``, ``sqlite:////abs/models.db``, ``sqlite:///:memory:`` or a plain
        path (see the module docstring).
    create : bool, default True
        Create the store when it does not exist; with False a missing store raises
        :class:`~artimodel.errors.StoreError` (what ``artimodel store list`` wants).

    Raises
    ------
    StoreError
        The file is not SQLite, holds something else, has an unknown (newer) schema version, or
        cannot be created.

    Examples
    --------
    >>> store = ModelStore("sqlite:///:memory:")
    >>> store.put(model)                      # doctest: +SKIP
    >>> store.get("car_door").n_joints        # doctest: +SKIP
    1
    """

    def __init__(self, url: str | os.PathLike[str], create: bool = True) -> None:
        scheme, location = parse_store_url(url)
        self.url = os.fspath(url)
        self._backend: StoreBackend = _BACKENDS[scheme](location, create=create, url=self.url)

    # context manager / lifetime
    def __enter__(self) -> ModelStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection (the object is unusable afterwards)."""
        self._backend.close()

    def __repr__(self) -> str:
        return f"ModelStore({self.url!r})"

    @property
    def backend(self) -> StoreBackend:
        """The storage backend (for maintenance: ``integrity_check``, ``schema_version``)."""
        return self._backend

    # --------------------------------------------------------------------------------- writes

    def put(
        self, model: ArticulatedModel, name: str | None = None, overwrite: bool = True
    ) -> ModelSummary:
        """Store ``model`` under ``name`` (default ``model.name``) in one transaction.

        Parameters
        ----------
        model : ArticulatedModel
        name : str, optional
            Name in the store; when it differs from ``model.name`` the stored model is renamed
            (``get(name).name == name``).
        overwrite : bool, default True
            Replace an existing model of that name (its ``created`` time is kept). With False an
            existing name raises :class:`StoreError` and nothing changes.

        Returns
        -------
        summary : ModelSummary
        """
        from .recognition import DESCRIPTOR_VERSION, model_descriptor

        if not isinstance(model, ArticulatedModel):
            raise StoreError(
                f"Expected an ArticulatedModel to store, got {type(model).__name__}; load a "
                "model.json with ArticulatedModel.from_dict(json.load(f))"
            )
        name = model.name if name is None else name
        if not isinstance(name, str) or not name.strip():
            raise StoreError(f"Expected a non-empty model name, got {name!r}")
        d = model.to_dict()
        d["name"] = name
        desc = None if model.skeleton is None else model_descriptor(model).to_dict()
        record = ModelRecord(
            name=name,
            model_json=json.dumps(d, separators=(",", ":")),
            n_joints=model.n_joints,
            joint_types=tuple(j.type.value for j in model.joints),
            descriptor_json=None if desc is None else json.dumps(desc),
            descriptor_version=DESCRIPTOR_VERSION if desc is not None else 0,
        )
        if not self._backend.put(record, overwrite=overwrite):
            raise StoreError(
                f"A model named {name!r} is already in {self.url}; pass overwrite=True (or delete "
                "it first) to replace it, or choose another name"
            )
        summaries = self._backend.summaries(name)
        if summaries:
            return summaries[0]
        raise StoreError(f"Model {name!r} vanished right after it was written (deleted meanwhile?)")

    def delete(self, name: str) -> None:
        """Remove the model ``name``; raises :class:`StoreError` (listing the names) when absent."""
        if not self._backend.delete(name):
            raise self._missing(name)

    # ---------------------------------------------------------------------------------- reads

    def get(self, name: str) -> ArticulatedModel:
        """Load the model ``name``.

        Raises
        ------
        StoreError
            No such name (the message lists the names the store holds), or the stored JSON does not
            parse as a model of this artimodel version.
        """
        text = self._backend.get(name)
        if text is None:
            raise self._missing(name)
        try:
            return ArticulatedModel.from_dict(json.loads(text))
        except (ModelFormatError, json.JSONDecodeError) as exc:
            raise StoreError(
                f"The stored model {name!r} in {self.url} cannot be read: {exc}"
            ) from exc

    def get_dict(self, name: str) -> dict[str, Any]:
        """The stored ``to_dict()`` of ``name`` as plain JSON types (no validation)."""
        text = self._backend.get(name)
        if text is None:
            raise self._missing(name)
        return json.loads(text)

    def names(self) -> list[str]:
        """Names of the stored models, sorted."""
        return self._backend.names()

    def list(self) -> list[ModelSummary]:
        """One :class:`ModelSummary` per stored model, sorted by name."""
        return self._backend.summaries()

    def summary(self, name: str) -> ModelSummary:
        """The :class:`ModelSummary` of ``name`` (StoreError listing the names when absent)."""
        summaries = self._backend.summaries(name)
        if not summaries:
            raise self._missing(name)
        return summaries[0]

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._backend.get(name) is not None

    def __len__(self) -> int:
        return len(self._backend.names())

    def descriptors(self) -> list[tuple[str, Any]]:
        """Skeleton descriptors of the stored models that carry a skeleton, for recognition.

        Descriptors computed by an older ``artimodel.recognition.DESCRIPTOR_VERSION`` are
        recomputed from the stored skeleton (and written back).

        Returns
        -------
        descriptors : list of (str, SkeletonDescriptor)
            Sorted by name; pass straight to :func:`artimodel.recognition.recognize`.
        """
        from .recognition import DESCRIPTOR_VERSION, SkeletonDescriptor

        out: list[tuple[str, Any]] = []
        for name, desc_json, version in self._backend.descriptor_rows():
            if version != DESCRIPTOR_VERSION:
                text = self._backend.get(name)
                if text is None:  # deleted meanwhile
                    continue
                desc_json = _descriptor_json_from_model_json(text)
                self._backend.update_descriptor(
                    name, desc_json, DESCRIPTOR_VERSION if desc_json is not None else 0
                )
            if desc_json is not None:
                out.append((name, SkeletonDescriptor.from_dict(json.loads(desc_json))))
        return out

    def _missing(self, name: str) -> StoreError:
        names = self._backend.names()
        if not names:
            held = "it is empty"
        else:
            shown = ", ".join(repr(n) for n in names[:20])
            more = f" and {len(names) - 20} more" if len(names) > 20 else ""
            held = f"it holds {shown}{more}"
        return StoreError(
            f"No model named {name!r} in the store {self.url}; {held} "
            "(`artimodel store list --store DB` shows them)"
        )


def open_store(url: str | os.PathLike[str], create: bool = True) -> ModelStore:
    """Open a model store (same as ``ModelStore(url, create)``)."""
    return ModelStore(url, create=create)
