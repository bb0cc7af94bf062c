"""The results store of a study: one SQLite file, one row per evaluation.

A study directory holds one ``store.sqlite``. Each evaluation of a design is one
row of the table ``evaluations``, keyed by the content hash of everything that
determines its result (:func:`flexkin.design.evaluation.design_key`), written in
its own transaction as soon as it has finished. The store is written by one
process only -- the one that drives the study; Dask workers return their results
to it and never open the database (parallel SQLite writers are the classic
"database is locked" failure of study drivers).

Durability: the journal is SQLite's write-ahead log (``journal_mode=WAL``) with
``synchronous=NORMAL``. In WAL mode a committed transaction is in the log file
when ``commit`` returns, so it survives the writer being killed at any moment
(SIGKILL included); only an operating-system crash or a power loss can lose the
last transactions (``durable=True`` selects ``synchronous=FULL`` against that
too, at the cost of one ``fsync`` per row). A transaction interrupted by a kill
is rolled back when the file is next opened: a row is either entirely there or
not at all.

Writes are idempotent: a scheduler may run a task twice when a worker dies, and
the second ``put`` of a key writes the same row again. A ``"done"`` row is never
replaced by a ``"failed"`` one; a ``"failed"`` row is replaced by a later
``"done"`` (``--retry-failed``).

Tables

``meta``
    ``schema_version``, the ``flexkin_version`` that created the store, its
    creation time (and entries of other writers, :meth:`Store.set_meta`: e.g.
    ``optimise``, the objective of the study's optimisation as JSON). A store of another schema or another flexkin version is
    refused (:class:`StoreVersionError`): its keys were computed by other code,
    its rows must not be mixed with new ones.
``evaluations``
    ``key, design`` (the design as JSON), ``status`` (``"done"`` or
    ``"failed"``), ``result`` (JSON, for ``"done"``), ``error`` (message and
    traceback, for ``"failed"``), ``seconds`` (evaluation time), ``written``
    (UTC time of the write), ``flexkin_version``.
``plan``
    The designs of the last study run in this directory, in order: ``position,
    key, factors`` (JSON: factor name -> value). Tables and figures are rebuilt
    from ``plan`` and ``evaluations`` alone (``flexkin report DIR``).
``runs``
    One row per run: study name, its TOML source and the source's SHA-256,
    start and end (UTC), backend, workers, flexkin version, status
    (``"running"``, ``"done"``, ``"interrupted"``, ``"failed"``) and the
    summary (``run.json``) as JSON.
``history``
    Optimisation histories: ``run, idx, x, vals`` (JSON), ``feasible``, ``key``.
``derived``
    Results computed from evaluated designs, keyed like the evaluations by a
    content hash of everything that determines them: ``key, kind`` (e.g.
    ``"flexure"``: a flexure sizing of an optimum,
    :func:`flexkin.studies.optimise_run.flexure_key`), ``request`` and ``result``
    (JSON), ``seconds``, ``written``, ``flexkin_version``. A resumed or repeated
    study takes them from here instead of computing them again. (A store of schema 1
    written before this table existed gets it when opened: old readers ignore it.)
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sqlite3
import time
from pathlib import Path as FsPath

from ..errors import InputError, InputTypeError

__all__ = ["SCHEMA_VERSION", "STATUSES", "Store", "StoreVersionError", "source_hash"]

SCHEMA_VERSION = 1
STATUSES = ("done", "failed")
STORE_NAME = "store.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    name TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS evaluations (
    key TEXT PRIMARY KEY,
    design TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('done', 'failed')),
    result TEXT,
    error TEXT,
    seconds REAL NOT NULL,
    written TEXT NOT NULL,
    flexkin_version TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS plan (
    position INTEGER PRIMARY KEY,
    key TEXT NOT NULL,
    factors TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    study TEXT NOT NULL,
    source TEXT NOT NULL,
    source_sha256 TEXT NOT NULL,
    started TEXT NOT NULL,
    ended TEXT,
    backend TEXT NOT NULL,
    n_workers INTEGER,
    flexkin_version TEXT NOT NULL,
    status TEXT NOT NULL,
    summary TEXT
);
CREATE TABLE IF NOT EXISTS derived (
    key TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    request TEXT NOT NULL,
    result TEXT NOT NULL,
    seconds REAL NOT NULL,
    written TEXT NOT NULL,
    flexkin_version TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS history (
    run TEXT NOT NULL,
    idx INTEGER NOT NULL,
    x TEXT NOT NULL,
    vals TEXT NOT NULL,
    feasible INTEGER NOT NULL,
    key TEXT NOT NULL,
    PRIMARY KEY (run, idx)
);
"""


class StoreVersionError(InputError):
    """The store was written by another flexkin version or schema: refused, not mixed."""


def source_hash(text: str) -> str:
    """Hex SHA-256 of a study's TOML source (UTF-8)."""
    return hashlib.sha256(str(text).encode("utf-8")).hexdigest()


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _flexkin_version() -> str:
    from .cli import version
    return version()


def _json(obj, what: str) -> str:
    try:
        return json.dumps(obj, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise InputTypeError(f"`{what}` must be JSON-serialisable with finite numbers, "
                             f"got {obj!r} ({e})") from None


class Store:
    """The SQLite results store of one study directory.

    Parameters
    ----------
    path : str or os.PathLike
        The database file (``DIR/store.sqlite``), or a directory, in which case
        ``store.sqlite`` inside it is used.
    create : bool, default True
        Create the file if it does not exist. With ``False`` a missing store is an
        :class:`~flexkin.errors.InputError` (``flexkin report`` on a directory
        that holds no study).
    durable : bool, default False
        ``synchronous=FULL`` instead of ``NORMAL`` (survives power loss as well as
        a killed process; see the module notes).
    version : str, optional
        The flexkin version writing the store (default: the installed one). A
        store created by another version is refused.

    Raises
    ------
    StoreVersionError
        If the file was created by another schema or flexkin version.
    InputError
        If the file is missing (``create=False``) or is not an SQLite database.

    Notes
    -----
    One writer: open the store for writing in the process that drives the study
    only. Readers in other processes are safe (WAL readers do not block the
    writer).
    """

    def __init__(self, path, *, create: bool = True, durable: bool = False,
                 version: str | None = None):
        if not isinstance(path, (str, os.PathLike)):
            raise InputTypeError(f"`path` must be a str or os.PathLike, got "
                                 f"{type(path).__name__}")
        p = FsPath(path)
        if p.is_dir():
            p = p / STORE_NAME
        self.path = p
        self.version = str(version) if version is not None else _flexkin_version()
        if not create and not p.is_file():
            raise InputError(f"no study store at {str(p)!r} (a study directory holds "
                             f"{STORE_NAME}, written by 'flexkin study')")
        try:
            self._db = sqlite3.connect(str(p), timeout=30.0, isolation_level=None)
        except sqlite3.Error as e:
            raise InputError(f"cannot open the study store {str(p)!r}: {e}") from None
        try:
            self._setup(durable)
        except sqlite3.DatabaseError as e:
            self._db.close()
            raise InputError(f"{str(p)!r} is not a flexkin study store (SQLite: {e})") from None
        except BaseException:
            self._db.close()
            raise

    # --- setup -----------------------------------------------------------------------
    def _setup(self, durable: bool) -> None:
        db = self._db
        mode = db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        if str(mode).lower() != "wal":
            raise sqlite3.DatabaseError(f"journal_mode WAL refused (got {mode!r})")
        db.execute(f"PRAGMA synchronous={'FULL' if durable else 'NORMAL'}")
        db.execute("PRAGMA foreign_keys=ON")
        with self._transaction():
            for stmt in _SCHEMA.split(";"):
                if stmt.strip():
                    db.execute(stmt)
            meta = dict(db.execute("SELECT name, value FROM meta").fetchall())
            if not meta:
                db.executemany("INSERT INTO meta (name, value) VALUES (?, ?)", [
                    ("schema_version", str(SCHEMA_VERSION)),
                    ("flexkin_version", self.version),
                    ("created", _utc_now())])
                meta = {"schema_version": str(SCHEMA_VERSION), "flexkin_version": self.version}
        if meta.get("schema_version") != str(SCHEMA_VERSION):
            raise StoreVersionError(
                f"the study store {str(self.path)!r} has schema version "
                f"{meta.get('schema_version')!r}, this flexkin ({self.version}) reads schema "
                f"{SCHEMA_VERSION} only: use a new --out directory")
        if meta.get("flexkin_version") != self.version:
            raise StoreVersionError(
                f"the study store {str(self.path)!r} was written by flexkin "
                f"{meta.get('flexkin_version')}, this is flexkin {self.version}: its "
                f"evaluations are keyed by the other version's code and are not mixed with "
                f"new ones; use a new --out directory (or flexkin "
                f"{meta.get('flexkin_version')} to continue it)")

    class _Tx:
        def __init__(self, db):
            self.db = db

        def __enter__(self):
            self.db.execute("BEGIN IMMEDIATE")
            return self.db

        def __exit__(self, exc_type, exc, tb):
            if exc_type is None:
                self.db.execute("COMMIT")
            elif self.db.in_transaction:
                self.db.execute("ROLLBACK")
            return False

    def _transaction(self):
        return Store._Tx(self._db)

    def set_meta(self, name: str, value: str) -> None:
        """Set the ``meta`` entry ``name`` (a str) to ``value`` (a str, e.g. JSON); the
        entries this module writes (``schema_version``, ``flexkin_version``,
        ``created``) cannot be set."""
        if name in ("schema_version", "flexkin_version", "created"):
            raise InputError(f"`name` {name!r} is the store's own entry and cannot be set")
        if not isinstance(name, str) or not name or not isinstance(value, str):
            raise InputTypeError(f"`name` and `value` must be str, got {name!r}, "
                                 f"{type(value).__name__}")
        with self._transaction() as db:
            db.execute("INSERT OR REPLACE INTO meta (name, value) VALUES (?, ?)",
                       (name, value))

    @property
    def meta(self) -> dict:
        """The ``meta`` table as a dict (``schema_version``, ``flexkin_version``, ``created``)."""
        return dict(self._db.execute("SELECT name, value FROM meta").fetchall())

    # --- evaluations -----------------------------------------------------------------
    def put(self, key, *, design: str, result: str | None, status: str,
            error: str | None, seconds: float) -> None:
        """Write one evaluation, in its own transaction (committed when this returns).

        Parameters
        ----------
        key : str
            The evaluation's content hash.
        design : str
            The design as JSON (``Design.to_dict``).
        result : str or None
            The result as JSON (``DesignResult.to_json``); required for ``"done"``.
        status : {"done", "failed"}
        error : str or None
            Message and traceback; required for ``"failed"``.
        seconds : float
            The evaluation time, finite and >= 0.

        Notes
        -----
        Idempotent: the same key written twice leaves one row. A ``"done"`` row
        is kept when a ``"failed"`` one is written for the same key.
        """
        if not isinstance(key, str) or not key:
            raise InputError(f"`key` must be a non-empty str, got {key!r}")
        if status not in STATUSES:
            raise InputError(f"`status` must be one of {', '.join(STATUSES)}, got {status!r}")
        if not isinstance(design, str):
            raise InputTypeError(f"`design` must be a JSON str, got {type(design).__name__}")
        if status == "done" and not isinstance(result, str):
            raise InputError(f"`result` must be a JSON str for status 'done', got {result!r}")
        if status == "failed" and not isinstance(error, str):
            raise InputError(f"`error` must be a str for status 'failed', got {error!r}")
        try:
            seconds = float(seconds)
        except (TypeError, ValueError):
            raise InputTypeError(f"`seconds` must be a number, got {seconds!r}") from None
        if not (math.isfinite(seconds) and seconds >= 0.0):
            raise InputError(f"`seconds` must be finite and >= 0, got {seconds!r}")
        with self._transaction() as db:
            db.execute(
                "INSERT INTO evaluations (key, design, status, result, error, seconds, "
                "written, flexkin_version) VALUES (?, ?, ?, ?, ?, ?, ?, ?) "
                "ON CONFLICT(key) DO UPDATE SET design=excluded.design, "
                "status=excluded.status, result=excluded.result, error=excluded.error, "
                "seconds=excluded.seconds, written=excluded.written, "
                "flexkin_version=excluded.flexkin_version "
                "WHERE evaluations.status != 'done' OR excluded.status = 'done'",
                (key, design, status, result if status == "done" else None,
                 error if status == "failed" else None, seconds, _utc_now(), self.version))

    def get(self, key) -> dict | None:
        """The stored evaluation of ``key``: ``{"status", "result", "error", "seconds",
        "design"}``, or None if the key is not stored."""
        row = self._db.execute(
            "SELECT status, result, error, seconds, design FROM evaluations WHERE key = ?",
            (str(key),)).fetchone()
        if row is None:
            return None
        return {"status": row[0], "result": row[1], "error": row[2], "seconds": row[3],
                "design": row[4]}

    def keys(self, status: str | None = None) -> set[str]:
        """The stored keys (all, or those of one ``status``)."""
        if status is None:
            return {r[0] for r in self._db.execute("SELECT key FROM evaluations")}
        if status not in STATUSES:
            raise InputError(f"`status` must be one of {', '.join(STATUSES)}, got {status!r}")
        return {r[0] for r in self._db.execute(
            "SELECT key FROM evaluations WHERE status = ?", (status,))}

    def __len__(self) -> int:
        return int(self._db.execute("SELECT count(*) FROM evaluations").fetchone()[0])

    def __contains__(self, key) -> bool:
        return self._db.execute("SELECT 1 FROM evaluations WHERE key = ?",
                                (str(key),)).fetchone() is not None

    # --- the plan of a study ---------------------------------------------------------
    def set_plan(self, entries) -> None:
        """Replace the plan by ``entries``: ``(key, factors)`` pairs in the study's order
        (``factors``: a JSON-safe dict factor name -> value). One transaction."""
        rows = [(i, str(k), _json(f, "factors")) for i, (k, f) in enumerate(entries)]
        with self._transaction() as db:
            db.execute("DELETE FROM plan")
            db.executemany("INSERT INTO plan (position, key, factors) VALUES (?, ?, ?)", rows)

    def plan(self) -> list[dict]:
        """The plan, in order: ``[{"position", "key", "factors"}, ...]``."""
        return [{"position": r[0], "key": r[1], "factors": json.loads(r[2])}
                for r in self._db.execute(
                    "SELECT position, key, factors FROM plan ORDER BY position")]

    # --- runs ------------------------------------------------------------------------
    def begin_run(self, *, study: str, source: str, backend: str,
                  n_workers: int | None) -> int:
        """Record the start of a run; returns its id."""
        with self._transaction() as db:
            cur = db.execute(
                "INSERT INTO runs (study, source, source_sha256, started, backend, n_workers, "
                "flexkin_version, status) VALUES (?, ?, ?, ?, ?, ?, ?, 'running')",
                (str(study), str(source), source_hash(source), _utc_now(), str(backend),
                 None if n_workers is None else int(n_workers), self.version))
            return int(cur.lastrowid)

    def end_run(self, run_id: int, *, status: str, summary: dict | None = None) -> None:
        """Record the end of run ``run_id`` with its ``status`` and ``summary``."""
        with self._transaction() as db:
            db.execute("UPDATE runs SET ended = ?, status = ?, summary = ? WHERE id = ?",
                       (_utc_now(), str(status),
                        None if summary is None else _json(summary, "summary"), int(run_id)))

    def runs(self) -> list[dict]:
        """All runs, oldest first (``summary`` decoded)."""
        cols = ("id", "study", "source", "source_sha256", "started", "ended", "backend",
                "n_workers", "flexkin_version", "status", "summary")
        out = []
        for r in self._db.execute(f"SELECT {', '.join(cols)} FROM runs ORDER BY id"):
            d = dict(zip(cols, r))
            d["summary"] = json.loads(d["summary"]) if d["summary"] else None
            out.append(d)
        return out

    # --- derived results --------------------------------------------------------------
    def put_derived(self, key: str, *, kind: str, request, result, seconds: float) -> None:
        """Store one derived result (its own transaction; idempotent: a key written again
        is replaced by the same content).

        Parameters
        ----------
        key : str
            Its content hash.
        kind : str
            What it is (e.g. ``"flexure"``).
        request, result : JSON-serialisable
            What was asked (for reading the store) and the answer.
        seconds : float
            The time it took, finite and >= 0.
        """
        if not isinstance(key, str) or not key:
            raise InputError(f"`key` must be a non-empty str, got {key!r}")
        if not isinstance(kind, str) or not kind:
            raise InputError(f"`kind` must be a non-empty str, got {kind!r}")
        try:
            seconds = float(seconds)
        except (TypeError, ValueError):
            raise InputTypeError(f"`seconds` must be a number, got {seconds!r}") from None
        if not (math.isfinite(seconds) and seconds >= 0.0):
            raise InputError(f"`seconds` must be finite and >= 0, got {seconds!r}")
        req = _json(request, "request")
        try:  # the result keeps its key order (e.g. the joints' order)
            res = json.dumps(result, allow_nan=False)
        except (TypeError, ValueError) as e:
            raise InputTypeError(f"`result` must be JSON-serialisable with finite numbers, "
                                 f"got {result!r} ({e})") from None
        with self._transaction() as db:
            db.execute("INSERT OR REPLACE INTO derived (key, kind, request, result, seconds, "
                       "written, flexkin_version) VALUES (?, ?, ?, ?, ?, ?, ?)",
                       (key, kind, req, res, seconds, _utc_now(), self.version))

    def get_derived(self, key: str) -> dict | None:
        """The derived result of ``key``: ``{"kind", "request", "result", "seconds"}``
        (decoded), or None if it is not stored."""
        row = self._db.execute("SELECT kind, request, result, seconds FROM derived "
                               "WHERE key = ?", (str(key),)).fetchone()
        if row is None:
            return None
        return {"kind": row[0], "request": json.loads(row[1]), "result": json.loads(row[2]),
                "seconds": row[3]}

    def derived_keys(self, kind: str | None = None) -> set[str]:
        """The keys of the stored derived results (all, or those of one ``kind``)."""
        if kind is None:
            return {r[0] for r in self._db.execute("SELECT key FROM derived")}
        return {r[0] for r in self._db.execute("SELECT key FROM derived WHERE kind = ?",
                                               (str(kind),))}

    # --- optimisation history --------------------------------------------------------
    def add_history(self, run: str, index: int, x: dict, values: dict, feasible: bool,
                    key: str) -> None:
        """Record evaluation ``index`` of the optimisation ``run``: the point ``x``, the
        objective and constraint ``values``, feasibility and the evaluation's key.
        Idempotent (a replayed index overwrites itself)."""
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise InputError(f"`index` must be an integer >= 0, got {index!r}")
        with self._transaction() as db:
            db.execute("INSERT OR REPLACE INTO history (run, idx, x, vals, feasible, key) "
                       "VALUES (?, ?, ?, ?, ?, ?)",
                       (str(run), index, _json(x, "x"), _json(values, "values"),
                        int(bool(feasible)), str(key)))

    def history(self, run: str) -> list[dict]:
        """The history of optimisation ``run`` in order: ``[{"index", "x", "values",
        "feasible", "key"}, ...]`` (empty if there is none)."""
        return [{"index": r[0], "x": json.loads(r[1]), "values": json.loads(r[2]),
                 "feasible": bool(r[3]), "key": r[4]}
                for r in self._db.execute(
                    "SELECT idx, x, vals, feasible, key FROM history WHERE run = ? "
                    "ORDER BY idx", (str(run),))]

    def history_runs(self) -> list[str]:
        """The names of the optimisation runs that have a history, sorted."""
        return [r[0] for r in self._db.execute("SELECT DISTINCT run FROM history ORDER BY run")]

    # --- checks and closing ----------------------------------------------------------
    def integrity_check(self) -> str:
        """``PRAGMA integrity_check``'s answer (``"ok"`` for a sound file)."""
        return "; ".join(str(r[0]) for r in self._db.execute("PRAGMA integrity_check"))

    def close(self) -> None:
        """Close the connection (idempotent)."""
        db = getattr(self, "_db", None)
        if db is not None:
            db.close()
            self._db = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self):
        return f"Store({str(self.path)!r})"
