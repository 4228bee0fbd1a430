"""The study database: one SQLite file (stdlib sqlite3), written as the session goes.

Durability (PsychoPy's users lost data written only at exit; PVP's monitor dropped
its last chunk): every answer, takeover segment, questionnaire item, consent,
pause, note and checkpoint is committed the moment it is recorded. Control steps
arrive at 10-50 Hz and are buffered, then committed in small batches.

The flush guarantee (the one statement of it; README.md and BENCHMARKS.md refer here): **a
step is committed within 1 s of being recorded.** How: a batch is written when a step
arrives and the oldest buffered step is ``flush_interval_s`` (``STEP_FLUSH_INTERVAL_S`` =
0.5 s) old, and a background flusher thread, which wakes every ``flush_interval_s / 4``
(0.125 s), does the same when steps stop arriving (a paused block, a long prompt). So the
oldest step waits at most 0.5 + 0.125 = 0.625 s for its commit to start, plus the commit
itself (one fsync) and any write in progress under the lock; the margin to 1 s is for those.
Measured: at most 0.65 s behind at every rate (benchmarks/perf/bench_storage.py); the SIGKILL test
(tests/app/test_crash.py) asserts the 1 s end to end.

Threading: one connection, opened with ``check_same_thread=False`` and guarded by
one re-entrant lock, shared by the caller's threads and the flusher. A second
connection for the flusher would contend for the same write lock anyway; one
lock keeps the order of writes obvious (pending steps are flushed before an
answer is committed, so the file's order matches the session's).

Journal: WAL (readers such as the operator's screens never block the writer) with
``synchronous=FULL``: each commit is fsynced, so a committed answer survives even
a power cut, not only a crash of the app. At our commit rate (a few per second)
the fsyncs cost little (see BENCHMARKS.md, benchmarks/perf/bench_storage.py).

All SQL is parameterised; table and column names are never built from input.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import sqlite3
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from agsa.errors import UserError
from app.core import lease
from app.core.cli_args import check_creatable, shorten
from app.core.migrations import MIGRATIONS, SCHEMA_VERSION
from app.core.questionnaires import Answer

log = logging.getLogger("app.core.storage")

DEFAULT_DB = Path("data") / "agsa_study.sqlite"
"""Default database path, relative to the working directory (``--db PATH`` overrides it)."""
STEP_FLUSH_INTERVAL_S = 0.5
"""Buffered steps are committed once the oldest is this old (the guarantee: the module docstring)."""
DEFAULT_ID_PATTERN = r"^P[0-9]{3,6}$"
"""Participant ID pattern when no protocol pattern is given (the protocol schema's default)."""

_STEP_COLS = (
    "block_id", "env_step", "episode", "map_seed", "t_mono", "controller", "agent_steer", "agent_throttle",
    "exec_steer", "exec_throttle", "gate_tendency", "gate_q0", "gate_q1", "cost", "reward", "success",
    "route_completion", "done", "latency_ms", "input_age_ms", "speedup", "pos_x", "pos_y", "heading", "speed",
)
_INSERT_STEP = f"INSERT OR REPLACE INTO steps ({', '.join(_STEP_COLS)}) VALUES ({', '.join('?' * len(_STEP_COLS))})"  # noqa: S608 - constant column list


@contextlib.contextmanager
def transaction(conn: sqlite3.Connection, begin: str = "BEGIN") -> Iterator[None]:
    """One explicit transaction on an autocommit connection: committed if the block ends, else rolled back.

    The exception may come from a signal handler (SIGTERM and Ctrl-C raise in the main thread between two
    bytecodes), so it can arrive just before BEGIN ran or just after COMMIT returned; then no transaction is open
    and a ROLLBACK would raise "no transaction is active" over the real exception (CI failure of stop 37).
    """
    try:
        conn.execute(begin)
        yield
        conn.execute("COMMIT")
    except BaseException:
        if conn.in_transaction:
            conn.execute("ROLLBACK")
        raise


def utc_now() -> str:
    """ISO-8601 UTC time with milliseconds, the format of every *_utc column."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _get(obj: Any, name: str, default: Any = None) -> Any:
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _pair(action: Any) -> tuple[float | None, float | None]:
    if action is None:
        return None, None
    vals = [float(x) for x in list(action)[:2]]
    return (vals + [None, None])[0], (vals + [None, None])[1]  # type: ignore[return-value]


def _opt_float(x: Any) -> float | None:
    return None if x is None else float(x)


def _finite(x: Any) -> float | None:
    """A float, or None for a missing or NaN value (the env reported no pose)."""
    if x is None:
        return None
    v = float(x)
    return None if v != v else v


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


class StudyStore:
    """The one owner of the study database's connection: every write is made on it, under its lock.

    Not all the SQL is here. The schema and its migrations are in app/core/migrations.py; the
    read-only queries of export, report, replay and the screens pass their own SELECTs to
    ``query``/``query_one``; a withdrawal (app/core/withdrawal.py) runs its UPDATEs and DELETEs
    on ``conn`` in one transaction under ``lock``, after flushing the buffered steps. Writes of a
    session as it runs (participants, sessions, blocks, steps, answers, ...) are this class's methods.
    """

    def __init__(self, path: str | Path = DEFAULT_DB, flush_interval_s: float = STEP_FLUSH_INTERVAL_S,
                 synchronous: str = "FULL", readonly: bool = False) -> None:
        """Open (creating it if needed) the study database; ``readonly`` opens an existing one read-only.

        Read-only (``report``) never writes to the file: no journal-mode change, no migration,
        and a file that is not a study database is refused. ``check_study_file`` makes the same
        check for commands that write to an existing database (``export``) before they open it.
        """
        if synchronous not in ("FULL", "NORMAL"):
            raise ValueError(f"synchronous must be FULL or NORMAL, got {synchronous!r}")
        self.path = Path(path)
        self.readonly = readonly
        self.flush_interval_s = float(flush_interval_s)
        self._lock = threading.RLock()
        self.uid: str | None = None
        """This database's id (``store_identity``): files whose rows carry it are this database's to delete."""
        if readonly:
            self._conn = self._open_readonly(self.path)
            self.uid = self._read_uid(self._conn)
        else:
            self.check_writable(self.path)
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UserError(f"cannot create the folder of the study database {self.path}: {exc.strerror}"
                                ) from None
            try:
                self._conn = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=10.0)
                self._conn.row_factory = sqlite3.Row
                self._conn.execute("PRAGMA journal_mode=WAL")
                self._conn.execute(f"PRAGMA synchronous={synchronous}")  # one of two constants, checked above
                self._conn.execute("PRAGMA foreign_keys=ON")
                self._migrate()
                self.uid = self._adopt_identity()
            except sqlite3.DatabaseError as exc:
                raise UserError(f"cannot open the study database {self.path}: {exc}") from None
        self._steps: list[tuple[Any, ...]] = []
        self._oldest: float | None = None
        self.last_commit_mono: float = time.monotonic()
        self.max_commit_lag_s: float = 0.0
        """Largest age of a step at the moment it was committed (for the benchmark)."""
        self.own_sessions: set[int] = set()
        self.owner = lease.new_owner(self)
        """This store's lease owner id (app.core.lease): one live process owns a session."""
        self._leases: set[int] = set()
        self._next_beat = time.monotonic() + lease.HEARTBEAT_S
        self._closed = False
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="study-store-flusher", daemon=True)
        self._flusher.start()

    # -- lifecycle ----------------------------------------------------------------
    _STUDY_TABLES = ("participants", "sessions", "blocks", "steps")

    @classmethod
    def _open_readonly(cls, path: Path) -> sqlite3.Connection:
        if not path.is_file():
            raise UserError(f"no study database at {path} (pass --db PATH)")
        try:
            conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, check_same_thread=False,
                                   isolation_level=None, timeout=10.0)
            conn.row_factory = sqlite3.Row
            version = int(conn.execute("PRAGMA user_version").fetchone()[0])
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as exc:
            raise UserError(f"{path} is not a study database ({exc}); nothing was changed") from None
        missing = [t for t in cls._STUDY_TABLES if t not in tables]
        if version < 1 or missing:
            conn.close()
            raise UserError(f"{path} is not a study database (schema version {version}"
                            + (f", no {', '.join(missing)} table" if missing else "") + "); nothing was changed")
        if version > SCHEMA_VERSION:
            conn.close()
            raise UserError(f"{path} has schema version {version}, newer than this app's {SCHEMA_VERSION}; "
                            "update the app")
        return conn

    @classmethod
    def check_study_file(cls, path: str | Path) -> None:
        """Refuse (UserError, nothing written) a path that is not an existing study database."""
        cls._open_readonly(Path(path)).close()

    @classmethod
    def check_writable(cls, path: str | Path) -> None:
        """Refuse (UserError, nothing created or changed) a path this store may not write to.

        Only a new path, an empty file (0 bytes, or an SQLite file with no tables) or a study
        database may be opened for writing: the migrations would otherwise add the study's tables
        to someone's unrelated SQLite file (issue 25). The folder must be one we can create a file
        in (tried with a temporary file, which is gone at once: ``os.access`` says yes to root
        under ``/proc``). Called by the constructor, and by commands before they create anything
        else (``simulate`` writes ``run.json`` only after its database passed this).
        """
        path = Path(path)
        where = shorten(str(path), 200)
        if path.is_dir():
            raise UserError(f"--db {where} is a folder, not a database file")
        if path.exists():
            if not path.is_file():
                raise UserError(f"--db {where} is not a regular file")
            if path.stat().st_size == 0:
                return
            try:
                conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
                try:
                    version = int(conn.execute("PRAGMA user_version").fetchone()[0])
                    tables = sorted(r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'"))
                finally:
                    conn.close()
            except sqlite3.DatabaseError as exc:
                raise UserError(f"cannot open the study database {where}: {exc}; it is not a study database, "
                                "nothing was changed") from None
            missing = [t for t in cls._STUDY_TABLES if t not in tables]
            if tables and (version < 1 or missing):
                shown = ", ".join(shorten(t, 40) for t in tables[:3]) + (", ..." if len(tables) > 3 else "")
                raise UserError(f"{where} is not a study database (it holds the tables {shown}); nothing was "
                                "changed: pass a new file or a study database as --db")
            return
        check_creatable(path, "--db")

    def _migrate(self) -> None:
        version = int(self._conn.execute("PRAGMA user_version").fetchone()[0])
        if version > SCHEMA_VERSION:
            raise UserError(
                f"{self.path} has schema version {version}, newer than this app's {SCHEMA_VERSION}; update the app"
            )
        for v in range(version, SCHEMA_VERSION):
            log.info("upgrading %s to schema version %d", self.path, v + 1)
            # One script = one transaction together with the version bump.
            self._conn.executescript(f"BEGIN;\n{MIGRATIONS[v]}\nPRAGMA user_version = {v + 1};\nCOMMIT;")

    # -- which files are this database's ------------------------------------------------
    @staticmethod
    def _read_uid(conn: sqlite3.Connection) -> str | None:
        try:
            row = conn.execute("SELECT uid FROM store_identity LIMIT 1").fetchone()
        except sqlite3.OperationalError:  # a database from before the table existed (read-only: not migrated)
            return None
        return None if row is None else str(row[0])

    def _adopt_identity(self) -> str:
        """This database's id, and where it lives; a copy opened at a new path becomes a database of its own.

        Issue 25: withdrawing a participant in a *copy* of the study database deleted the original's
        checkpoints. A database opened at a path other than its recorded ``home`` is a copy if the file
        at ``home`` is still there with the same id (then it takes a new id, and the files the original
        wrote stay the original's), and was moved otherwise (it keeps its id and records the new home).
        Rows from before ownership was recorded belong to the first database that opens them.
        """
        import uuid

        here = str(self.path.resolve())
        row = self._conn.execute("SELECT uid, home FROM store_identity LIMIT 1").fetchone()
        if row is None:
            uid = uuid.uuid4().hex
            with transaction(self._conn):
                self._conn.execute("INSERT INTO store_identity (uid, home, created_utc) VALUES (?, ?, ?)",
                                   (uid, here, utc_now()))
                self._conn.execute("UPDATE checkpoints SET owner_uid = ? WHERE owner_uid IS NULL", (uid,))
                self._conn.execute("UPDATE files SET owner_uid = ? WHERE owner_uid IS NULL", (uid,))
            return uid
        uid, home = str(row[0]), str(row[1])
        if home == here or _same_file(home, here):
            return uid
        if self._uid_at(Path(home)) == uid:
            new = uuid.uuid4().hex
            self._conn.execute("UPDATE store_identity SET uid = ?, home = ?, copied_from = ?", (new, here, home))
            log.info("%s is a copy of %s: the files the original wrote stay the original's", self.path, home)
            return new
        self._conn.execute("UPDATE store_identity SET home = ?", (here,))
        return uid

    @classmethod
    def _uid_at(cls, path: Path) -> str | None:
        """The id of the study database at ``path`` (None if there is none), read without writing to it."""
        if not path.is_file():
            return None
        try:
            conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
            try:
                return cls._read_uid(conn)
            finally:
                conn.close()
        except sqlite3.Error:
            return None

    @property
    def folder(self) -> Path:
        """The database's folder: run files under it are stored relative to it."""
        return self.path.resolve().parent

    def file_ref(self, path: str | Path) -> str:
        """How a run file's path is stored: relative to the database's folder when it lies under it (a
        copied or moved study folder then names its own files), absolute otherwise."""
        p = Path(path).resolve()
        try:
            return p.relative_to(self.folder).as_posix()
        except ValueError:
            return str(p)

    def file_path(self, ref: str) -> Path:
        """The path a stored file reference names (``file_ref``'s inverse)."""
        p = Path(ref)
        return p if p.is_absolute() else self.folder / p

    def _resolved(self, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Checkpoint rows with ``path`` as a usable path and ``path_ref`` as stored."""
        for r in rows:
            r["path_ref"] = r["path"]
            r["path"] = str(self.file_path(r["path"]))
        return rows

    @property
    def schema_version(self) -> int:
        with self._lock:
            return int(self._conn.execute("PRAGMA user_version").fetchone()[0])

    def close(self) -> None:
        """Flush pending steps and close. Safe to call twice."""
        if self._closed:
            return
        self._stop.set()
        self._flusher.join(timeout=5.0)
        with self._lock:
            self._flush_locked()
            if self._leases:  # a cleanly closed process leaves its sessions resumable at once
                self._conn.execute("UPDATE sessions SET owner = NULL, heartbeat_unix = NULL WHERE owner = ?",
                                   (self.owner,))
            self._conn.close()
            self._closed = True
        lease.forget_owner(self.owner)

    def __enter__(self) -> StudyStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def lock(self) -> threading.RLock:
        """The store's lock, for app.core modules that run their own transaction (e.g. app.core.withdrawal)."""
        return self._lock  # type: ignore[return-value]

    @property
    def conn(self) -> sqlite3.Connection:
        """The connection (autocommit mode); use only with ``lock`` held and explicit BEGIN/COMMIT."""
        return self._conn

    def integrity_check(self) -> str:
        with self._lock:
            return str(self._conn.execute("PRAGMA integrity_check").fetchone()[0])

    # -- low-level helpers -------------------------------------------------------
    def _write(self, sql: str, params: Sequence[Any] = ()) -> int:
        """Execute one statement and commit it now (after any buffered steps)."""
        with self._lock:
            self._flush_locked()
            cur = self._conn.execute(sql, params)
            return int(cur.lastrowid or 0)

    def query(self, sql: str, params: Sequence[Any] | dict[str, Any] = ()) -> list[dict[str, Any]]:
        """Rows of a read-only, parameterised query as dicts (for export and report)."""
        with self._lock:
            self._flush_locked()
            return [dict(r) for r in self._conn.execute(sql, params).fetchall()]

    def query_one(self, sql: str, params: Sequence[Any] | dict[str, Any] = ()) -> dict[str, Any] | None:
        rows = self.query(sql, params)
        return rows[0] if rows else None

    # -- participants ---------------------------------------------------------------
    @staticmethod
    def check_participant_id(participant_id: str, pattern: str = DEFAULT_ID_PATTERN) -> str:
        """The protocol's pattern, and always a BIDS label (letters and digits): IDs become folder names."""
        if not isinstance(participant_id, str) or not re.fullmatch(pattern, participant_id):
            raise UserError(
                f"participant ID {shorten(str(participant_id))!r} does not match {pattern}: use a pseudonymous code,"
                " never a name"
            )
        if not re.fullmatch(r"[A-Za-z0-9]{1,64}", participant_id):
            raise UserError(f"participant ID {shorten(participant_id)!r} must be letters and digits only (a BIDS label)")
        return participant_id

    def add_participant(
        self, participant_id: str, number: int, protocol_name: str, condition_order: Sequence[str],
        pattern: str = DEFAULT_ID_PATTERN,
    ) -> None:
        self.check_participant_id(participant_id, pattern)
        if self.query_one("SELECT 1 FROM withdrawals WHERE participant_id = ?", (participant_id,)):
            raise UserError(f"participant {participant_id} withdrew; their ID cannot be reused")
        try:
            self._write(
                "INSERT INTO participants (participant_id, number, protocol_name, condition_order, created_utc)"
                " VALUES (?, ?, ?, ?, ?)",
                (participant_id, int(number), protocol_name, json.dumps(list(condition_order)), utc_now()),
            )
        except sqlite3.IntegrityError:
            if self.participant(participant_id):
                raise UserError(f"participant {participant_id} already exists") from None
            raise UserError(f"participant number {number} is already taken") from None

    def participant(self, participant_id: str) -> dict[str, Any] | None:
        row = self.query_one("SELECT * FROM participants WHERE participant_id = ?", (participant_id,))
        if row:
            row["condition_order"] = json.loads(row["condition_order"])
        return row

    def participants(self) -> list[dict[str, Any]]:
        rows = self.query("SELECT * FROM participants ORDER BY number")
        for r in rows:
            r["condition_order"] = json.loads(r["condition_order"])
        return rows

    def next_participant_number(self) -> int:
        """One above the highest number ever used (withdrawn numbers are not reused: orders stay balanced)."""
        row = self.query_one("SELECT MAX(n) AS n FROM (SELECT MAX(number) AS n FROM participants"
                             " UNION ALL SELECT MAX(number) FROM withdrawals)")
        return int((row or {}).get("n") or 0) + 1

    # -- sessions --------------------------------------------------------------------
    def start_session(
        self, participant_id: str, protocol_name: str, protocol_version: str, protocol_sha256: str,
        protocol_text: str, app_version: str, operator: str = "",
    ) -> int:
        if not self.participant(participant_id):
            raise UserError(f"unknown participant {participant_id}")
        row = self.query_one("SELECT COALESCE(MAX(session_number), 0) AS n FROM sessions WHERE participant_id = ?",
                             (participant_id,))
        number = int(row["n"]) + 1 if row else 1
        now = utc_now()
        sid = self._write(
            "INSERT INTO sessions (participant_id, session_number, protocol_name, protocol_version, protocol_sha256,"
            " protocol_text, app_version, operator, started_utc, anchor_mono, pid, owner, owner_host, owner_pid,"
            " owner_since_utc, heartbeat_unix) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (participant_id, number, protocol_name, protocol_version, protocol_sha256, protocol_text, app_version,
             operator, now, time.monotonic(), os.getpid(), self.owner, lease.HOST, os.getpid(), now, time.time()),
        )
        self.own_sessions.add(sid)
        self._leases.add(sid)
        return sid

    def claim_session(self, session_id: int) -> None:
        """Take the session's lease (resuming it); refused while another live process holds it."""
        with self._lock:
            self._flush_locked()
            with transaction(self._conn, "BEGIN IMMEDIATE"):  # read and take the lease in one write transaction
                row = self._conn.execute("SELECT * FROM sessions WHERE session_id = ?", (session_id,)).fetchone()
                if row is None:
                    raise UserError(f"no session {session_id} in {self.path}")
                row = dict(row)
                if row["owner"] not in (None, self.owner) and lease.owner_alive(row):
                    raise UserError(f"session {session_id} of {row['participant_id']} is in use by "
                                    f"{lease.describe(row)}; close it there first")
                self._conn.execute(
                    "UPDATE sessions SET pid = ?, status = 'running', owner = ?, owner_host = ?, owner_pid = ?,"
                    " owner_since_utc = ?, heartbeat_unix = ? WHERE session_id = ?",
                    (os.getpid(), self.owner, lease.HOST, os.getpid(), utc_now(), time.time(), session_id))
        self.own_sessions.add(session_id)
        self._leases.add(session_id)

    def release_session(self, session_id: int) -> None:
        """Give up this store's lease of a session (ended, or left interrupted for resuming)."""
        if session_id in self._leases:
            self._write("UPDATE sessions SET owner = NULL, heartbeat_unix = NULL WHERE session_id = ? AND owner = ?",
                        (session_id, self.owner))
            self._leases.discard(session_id)

    def session_in_use(self, row: dict[str, Any]) -> str | None:
        """'pid .. on host .. since ..' when another live process holds the session, else None."""
        if row.get("owner") in (None, self.owner) or not lease.owner_alive(row):
            return None
        return lease.describe(row)

    def _heartbeat_locked(self) -> None:
        if not self._leases:
            return
        cur = self._conn.execute("UPDATE sessions SET heartbeat_unix = ? WHERE owner = ?", (time.time(), self.owner))
        if cur.rowcount < len(self._leases):
            held = {r[0] for r in self._conn.execute("SELECT session_id FROM sessions WHERE owner = ?", (self.owner,))}
            for sid in sorted(self._leases - held):
                log.error("session %d was taken over by another process; this process no longer owns it", sid)
            self._leases &= held

    def set_session_state(self, session_id: int, state: str, status: str | None = None) -> None:
        """Record the state machine's state (and optionally the status; 'interrupted' makes it resumable here)."""
        if status == "interrupted":
            self.own_sessions.discard(session_id)  # left by this process: list it for resuming
            self.release_session(session_id)
        if status is None:
            self._write("UPDATE sessions SET state = ? WHERE session_id = ?", (state, session_id))
        else:
            self._write("UPDATE sessions SET state = ?, status = ? WHERE session_id = ?", (state, status, session_id))

    def end_session(self, session_id: int, status: str = "completed") -> None:
        self._write("UPDATE sessions SET status = ?, ended_utc = ? WHERE session_id = ?",
                    (status, utc_now(), session_id))
        self.own_sessions.discard(session_id)
        self.release_session(session_id)

    def session(self, session_id: int) -> dict[str, Any] | None:
        return self.query_one("SELECT * FROM sessions WHERE session_id = ?", (session_id,))

    def sessions(self, participant_id: str | None = None) -> list[dict[str, Any]]:
        if participant_id is None:
            return self.query("SELECT * FROM sessions ORDER BY session_id")
        return self.query("SELECT * FROM sessions WHERE participant_id = ? ORDER BY session_id", (participant_id,))

    def interrupted_sessions(self) -> list[dict[str, Any]]:
        """Sessions left running or paused by a process that is gone (crash, kill, power cut).

        Each row's ``in_use_by`` names another live process that still holds the session (it cannot
        be resumed until that one closes it), or is None.
        """
        rows = self.query("SELECT * FROM sessions WHERE status IN ('running', 'paused', 'interrupted')"
                          " ORDER BY session_id")
        rows = [r for r in rows if r["session_id"] not in self.own_sessions]
        for r in rows:
            r["in_use_by"] = self.session_in_use(r)
        return rows

    # -- consent --------------------------------------------------------------------
    def record_consent(self, session_id: int, text_version: str, text_sha256: str, agreed: bool,
                       choices: dict[str, bool] | None = None) -> int:
        return self._write(
            "INSERT INTO consent (session_id, text_version, text_sha256, agreed, choices, given_utc)"
            " VALUES (?, ?, ?, ?, ?, ?)",
            (session_id, text_version, text_sha256, int(bool(agreed)), json.dumps(choices or {}), utc_now()),
        )

    def consents(self, session_id: int) -> list[dict[str, Any]]:
        rows = self.query("SELECT * FROM consent WHERE session_id = ? ORDER BY consent_id", (session_id,))
        for r in rows:
            r["choices"] = json.loads(r["choices"])
        return rows

    # -- blocks ----------------------------------------------------------------------
    def start_block(
        self, session_id: int, block_index: int, kind: str, condition: str, env_steps_budget: int,
        attempt: int = 1, resumed_from_block: int | None = None, resumed_from_checkpoint: int | None = None,
        start_env_step: int = 0,
    ) -> int:
        return self._write(
            "INSERT INTO blocks (session_id, block_index, kind, condition, attempt, resumed_from_block,"
            " resumed_from_checkpoint, start_env_step, env_steps_budget, started_utc, anchor_utc, anchor_mono)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (session_id, block_index, kind, condition, attempt, resumed_from_block, resumed_from_checkpoint,
             start_env_step, int(env_steps_budget), utc_now(), time.time(), time.monotonic()),
        )

    def end_block(self, block_id: int, status: str = "completed", env_steps_done: int | None = None) -> None:
        self._write("UPDATE blocks SET status = ?, env_steps_done = ?, ended_utc = ? WHERE block_id = ?",
                    (status, env_steps_done, utc_now(), block_id))

    def block(self, block_id: int) -> dict[str, Any] | None:
        return self.query_one("SELECT * FROM blocks WHERE block_id = ?", (block_id,))

    def blocks(self, session_id: int) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM blocks WHERE session_id = ? ORDER BY block_id", (session_id,))

    # -- steps (buffered) ---------------------------------------------------------------
    def add_step(self, block_id: int, rec: Any, t_mono: float | None = None) -> None:
        """Buffer one control step (a StepRecord or a dict with its fields); committed within a second.

        ``latency_ms``, ``input_age_ms`` and ``speedup`` (the participant's input under injected
        latency, ``AppliedInput.as_record()``) are optional; missing ones are stored as NULL.
        So is the pose: ``pos_x``/``pos_y`` (or a StepRecord's ``x``/``y``), ``heading``, ``speed``.
        """
        now = time.monotonic()
        agent = _pair(_get(rec, "agent_action"))
        executed = _pair(_get(rec, "executed_action"))
        row = (
            block_id, int(_get(rec, "env_step")), int(_get(rec, "episode", 0)), _get(rec, "map_seed"),
            now if t_mono is None else float(t_mono), str(_get(rec, "controller", "agent")),
            agent[0], agent[1], executed[0], executed[1],
            _opt_float(_get(rec, "gate_tendency")), _opt_float(_get(rec, "gate_q0")),
            _opt_float(_get(rec, "gate_q1")),
            float(_get(rec, "cost", 0.0)), float(_get(rec, "reward", 0.0)), int(bool(_get(rec, "success", False))),
            _opt_float(_get(rec, "route_completion")), int(bool(_get(rec, "done", False))),
            # Remote-operation effects (AppliedInput.as_record()); absent = none injected -> NULL.
            _opt_float(_get(rec, "latency_ms")), _opt_float(_get(rec, "input_age_ms")),
            _opt_float(_get(rec, "speedup")),
            # The ego pose after the step (replay); NaN or absent -> NULL.
            _finite(_get(rec, "pos_x", _get(rec, "x"))), _finite(_get(rec, "pos_y", _get(rec, "y"))),
            _finite(_get(rec, "heading")), _finite(_get(rec, "speed")),
        )
        with self._lock:
            self._steps.append(row)
            if self._oldest is None:
                self._oldest = now
            elif now - self._oldest >= self.flush_interval_s:
                self._flush_locked()

    def flush(self) -> None:
        """Commit buffered steps now (block end, pause, close)."""
        with self._lock:
            self._flush_locked()

    def flush_locked(self) -> None:
        """Flush with the lock already held (for app.core modules in their own transaction)."""
        self._flush_locked()

    def _flush_locked(self) -> None:
        if not self._steps:
            return
        # The buffer is emptied only once its rows are committed: a flush that fails (a full disk, a locked file,
        # a SIGTERM landing mid-write) keeps them for the next one. A step's row is keyed by (block, env step) and
        # written with INSERT OR REPLACE, so rows that did commit just before the exception are rewritten unchanged.
        rows, oldest = self._steps, self._oldest
        with transaction(self._conn):
            self._conn.executemany(_INSERT_STEP, rows)
        self._steps = []
        self._oldest = None
        self.last_commit_mono = time.monotonic()
        if oldest is not None:
            self.max_commit_lag_s = max(self.max_commit_lag_s, self.last_commit_mono - oldest)

    def _flush_loop(self) -> None:
        # Wakes a few times per interval; flushes only when the oldest buffered step is due.
        while not self._stop.wait(self.flush_interval_s / 4):
            with self._lock:
                if self._closed:
                    return
                if self._oldest is not None and time.monotonic() - self._oldest >= self.flush_interval_s:
                    try:
                        self._flush_locked()
                    except sqlite3.Error:
                        log.exception("background flush of steps failed; will retry")
                if time.monotonic() >= self._next_beat:
                    self._next_beat = time.monotonic() + lease.HEARTBEAT_S
                    try:
                        self._heartbeat_locked()
                    except sqlite3.Error:
                        log.exception("session heartbeat failed; will retry")

    def steps(self, block_id: int) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM steps WHERE block_id = ? ORDER BY env_step", (block_id,))

    def iter_steps(self, block_id: int, chunk: int = 5_000) -> Iterator[dict[str, Any]]:
        """A block's steps in env_step order, read ``chunk`` rows at a time (export of long blocks:
        memory stays flat). Keyset pages, so no cursor stays open across the flusher's commits."""
        last = -1
        while True:
            rows = self.query("SELECT * FROM steps WHERE block_id = ? AND env_step > ? ORDER BY env_step LIMIT ?",
                              (block_id, last, int(chunk)))
            yield from rows
            if len(rows) < chunk:
                return
            last = int(rows[-1]["env_step"])

    # -- takeovers and episodes (committed at once) ----------------------------------------
    def add_takeover_request(self, block_id: int, requested_step: int, tendency: float | None,
                             t_mono: float | None = None) -> int:
        return self._write(
            "INSERT INTO takeovers (block_id, requested_step, tendency, alert_t_mono) VALUES (?, ?, ?, ?)",
            (block_id, int(requested_step), _opt_float(tendency), time.monotonic() if t_mono is None else t_mono),
        )

    def finish_takeover(
        self, takeover_id: int, segment_index: int, start_step: int, end_step: int, evaluation: int | None,
        evaluation_rt_s: float | None, preference: float | None, preference_rt_s: float | None,
        evaluation_truth: int | None = None, truth_reasons: str | None = None,
    ) -> None:
        self._write(
            "UPDATE takeovers SET segment_index = ?, start_step = ?, end_step = ?, evaluation = ?,"
            " evaluation_rt_s = ?, preference = ?, preference_rt_s = ?, finished_t_mono = ?, status = 'finished',"
            " evaluation_truth = ?, truth_reasons = ? WHERE takeover_id = ?",
            (segment_index, start_step, end_step, evaluation, _opt_float(evaluation_rt_s), _opt_float(preference),
             _opt_float(preference_rt_s), time.monotonic(), evaluation_truth, truth_reasons, takeover_id),
        )

    def withdraw_takeover(self, takeover_id: int) -> None:
        """The episode ended before the participant took over (slowed alert): no segment will follow."""
        self._write("UPDATE takeovers SET status = 'withdrawn', finished_t_mono = ? WHERE takeover_id = ?",
                    (time.monotonic(), takeover_id))

    def takeovers(self, block_id: int) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM takeovers WHERE block_id = ? ORDER BY takeover_id", (block_id,))

    def add_episode(self, block_id: int, ep: Any) -> None:
        """Commit one finished episode (an EpisodeEnded event or a dict)."""
        ret = next((v for v in (_get(ep, k) for k in ("return_", "ret", "episode_return", "return")) if v is not None),
                   0.0)
        self._write(
            "INSERT OR REPLACE INTO episodes (block_id, episode, map_seed, return_, cost, success, route_completion,"
            " length, ended_in_takeover, end_env_step, t_mono) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (block_id, int(_get(ep, "episode")), _get(ep, "map_seed"), float(ret), float(_get(ep, "cost", 0.0)),
             int(bool(_get(ep, "success", False))), _opt_float(_get(ep, "route_completion")),
             int(_get(ep, "length", 0)), int(bool(_get(ep, "ended_in_takeover", False))), _get(ep, "env_step"),
             time.monotonic()),
        )

    def episodes(self, block_id: int) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM episodes WHERE block_id = ? ORDER BY episode", (block_id,))

    # -- questionnaires ------------------------------------------------------------------
    def add_answers(self, session_id: int, block_id: int | None, condition: str | None,
                    answers: Iterable[Answer]) -> list[int]:
        """Commit a questionnaire page's answers together (one transaction)."""
        ids: list[int] = []
        now = utc_now()
        with self._lock:
            self._flush_locked()
            with transaction(self._conn):
                for a in answers:
                    cur = self._conn.execute(
                        "INSERT INTO answers (session_id, block_id, condition, instrument_id, instrument_version,"
                        " item_id, item_text, value, presented_position, anchor_low, anchor_high, response_time_s,"
                        " answered_utc) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        (session_id, block_id, condition, a.instrument_id, a.instrument_version, a.item_id,
                         a.item_text, int(a.value), a.presented_position, a.anchor_low, a.anchor_high,
                         a.response_time_s, now),
                    )
                    ids.append(int(cur.lastrowid or 0))
        return ids

    def answers(self, session_id: int | None = None) -> list[dict[str, Any]]:
        if session_id is None:
            return self.query("SELECT * FROM answers ORDER BY answer_id")
        return self.query("SELECT * FROM answers WHERE session_id = ? ORDER BY answer_id", (session_id,))

    # -- pauses, devices, notes, files -------------------------------------------------------
    def start_pause(self, session_id: int, block_id: int | None, reason: str = "") -> int:
        return self._write(
            "INSERT INTO pauses (session_id, block_id, reason, started_utc, started_mono) VALUES (?, ?, ?, ?, ?)",
            (session_id, block_id, reason, utc_now(), time.monotonic()),
        )

    def end_pause(self, pause_id: int) -> None:
        self._write("UPDATE pauses SET ended_mono = ? WHERE pause_id = ?", (time.monotonic(), pause_id))

    def pauses(self, session_id: int) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM pauses WHERE session_id = ? ORDER BY pause_id", (session_id,))

    def add_device_event(self, session_id: int, device: str, kind: str, detail: dict[str, Any] | None = None,
                         t_mono: float | None = None) -> None:
        self._write(
            "INSERT INTO device_events (session_id, t_mono, t_utc, device, kind, detail) VALUES (?, ?, ?, ?, ?, ?)",
            (session_id, time.monotonic() if t_mono is None else t_mono, utc_now(), device, kind,
             json.dumps(detail or {})),
        )

    def add_note(self, text: str, session_id: int | None = None, participant_id: str | None = None,
                 author: str = "", kind: str = "note") -> int:
        return self._write(
            "INSERT INTO notes (participant_id, session_id, t_utc, author, kind, text) VALUES (?, ?, ?, ?, ?, ?)",
            (participant_id, session_id, utc_now(), author, kind, str(text)),
        )

    def notes(self, session_id: int | None = None, participant_id: str | None = None) -> list[dict[str, Any]]:
        return self.query(
            "SELECT * FROM notes WHERE (? IS NULL OR session_id = ?) AND (? IS NULL OR participant_id = ?)"
            " ORDER BY note_id", (session_id, session_id, participant_id, participant_id),
        )

    def register_file(self, participant_id: str, path: str | Path, kind: str = "") -> None:
        """Record a file holding this participant's data, so withdrawal can remove it."""
        self._write("INSERT INTO files (participant_id, path, kind, owner_uid) VALUES (?, ?, ?, ?)",
                    (participant_id, self.file_ref(path), kind, self.uid))

    # -- training ----------------------------------------------------------------------
    def add_training_progress(self, block_id: int, env_step: int, stats: dict[str, Any]) -> None:
        self._write("INSERT INTO training_progress (block_id, env_step, t_mono, stats) VALUES (?, ?, ?, ?)",
                    (block_id, int(env_step), time.monotonic(), json.dumps(stats, default=float)))

    def add_checkpoint(self, block_id: int, env_step: int, path: str | Path, trained_on_sessions: Iterable[int],
                       sha256: str | None = None) -> int:
        with self._lock:
            self._flush_locked()
            with transaction(self._conn):
                cur = self._conn.execute(
                    "INSERT INTO checkpoints (block_id, env_step, path, sha256, created_utc, owner_uid)"
                    " VALUES (?, ?, ?, ?, ?, ?)",
                    (block_id, int(env_step), self.file_ref(path), sha256, utc_now(), self.uid),
                )
                cid = int(cur.lastrowid or 0)
                self._conn.executemany("INSERT OR IGNORE INTO checkpoint_sessions VALUES (?, ?)",
                                       [(cid, s) for s in set(trained_on_sessions)])
        return cid

    def last_checkpoint(self, block_ids: Iterable[int]) -> dict[str, Any] | None:
        """The newest checkpoint over a chain of block attempts."""
        ids = list(block_ids)
        if not ids:
            return None
        marks = ", ".join("?" * len(ids))
        rows = self.query(
            f"SELECT * FROM checkpoints WHERE block_id IN ({marks}) ORDER BY env_step DESC, checkpoint_id DESC LIMIT 1",  # noqa: S608 - placeholders only
            ids,
        )
        return self._resolved(rows)[0] if rows else None

    def prunable_checkpoints(self, session_id: int, block_index: int, keep: int) -> list[dict[str, Any]]:
        """The checkpoints of one block's chain of attempts that pruning may delete, oldest first.

        All but the newest ``keep`` (newest as ``last_checkpoint`` orders them, so the one a resume
        would load is never among them), and of those only the ones no evaluation and no resumed
        attempt references.
        """
        rows = self.query(
            "SELECT c.*, (EXISTS (SELECT 1 FROM evaluations e WHERE e.checkpoint_id = c.checkpoint_id)"
            " OR EXISTS (SELECT 1 FROM blocks r WHERE r.resumed_from_checkpoint = c.checkpoint_id)) AS referenced"
            " FROM checkpoints c JOIN blocks b ON b.block_id = c.block_id"
            " WHERE b.session_id = ? AND b.block_index = ? ORDER BY c.env_step DESC, c.checkpoint_id DESC",
            (session_id, block_index),
        )
        return self._resolved([{k: v for k, v in r.items() if k != "referenced"}
                               for r in reversed(rows[max(keep, 1):]) if not r["referenced"]])

    def delete_checkpoint(self, checkpoint_id: int) -> bool:
        """Delete a checkpoint's row (its ``checkpoint_sessions`` go with it) unless something references it."""
        with self._lock:
            self._flush_locked()
            cur = self._conn.execute(
                "DELETE FROM checkpoints WHERE checkpoint_id = ?"
                " AND NOT EXISTS (SELECT 1 FROM evaluations WHERE evaluations.checkpoint_id = ?)"
                " AND NOT EXISTS (SELECT 1 FROM blocks WHERE blocks.resumed_from_checkpoint = ?)",
                (checkpoint_id, checkpoint_id, checkpoint_id),
            )
            return cur.rowcount == 1

    def checkpoints(self, block_id: int) -> list[dict[str, Any]]:
        return self._resolved(self.query("SELECT * FROM checkpoints WHERE block_id = ? ORDER BY checkpoint_id",
                                         (block_id,)))

    def add_evaluation(self, block_id: int, summary: dict[str, Any], split: str = "test",
                       checkpoint_id: int | None = None) -> int:
        return self._write(
            "INSERT INTO evaluations (block_id, checkpoint_id, split, episodes, return_mean, return_std, cost_mean,"
            " cost_std, success_rate, route_completion_mean, details, created_utc)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (block_id, checkpoint_id, split, int(summary.get("episodes", 0)), summary.get("return_mean"),
             summary.get("return_std"), summary.get("cost_mean"), summary.get("cost_std"),
             summary.get("success_rate"), summary.get("route_completion_mean"),
             json.dumps(summary, default=float), utc_now()),
        )

    # -- exports and withdrawal -----------------------------------------------------------
    def record_export(self, out_path: str | Path, scope: str, participant_ids: Iterable[str], app_version: str,
                      status: str = "complete") -> int:
        """Record an export and the participants it holds (``status`` 'partial' while it is being written)."""
        with self._lock:
            self._flush_locked()
            with transaction(self._conn):
                cur = self._conn.execute(
                    "INSERT INTO exports (created_utc, out_path, scope, app_version, status) VALUES (?, ?, ?, ?, ?)",
                    (utc_now(), str(out_path), scope, app_version, status),
                )
                eid = int(cur.lastrowid or 0)
                self._conn.executemany("INSERT OR IGNORE INTO export_participants VALUES (?, ?)",
                                       [(eid, p) for p in participant_ids])
        return eid

    def finish_export(self, export_id: int, out_path: str | Path | None, status: str = "complete") -> None:
        """A partial export was renamed into place (``out_path``), or cleaned away (status 'cleaned')."""
        if out_path is None:
            self._write("UPDATE exports SET status = ? WHERE export_id = ?", (status, export_id))
        else:
            self._write("UPDATE exports SET status = ?, out_path = ? WHERE export_id = ?",
                        (status, str(out_path), export_id))

    def forget_export(self, export_id: int) -> None:
        """An export that failed and was removed before it held anything anyone saw."""
        with self._lock:
            self._flush_locked()
            with transaction(self._conn):
                self._conn.execute("DELETE FROM export_participants WHERE export_id = ?", (export_id,))
                self._conn.execute("DELETE FROM exports WHERE export_id = ?", (export_id,))

    def exports(self) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM exports ORDER BY export_id")

    def tombstone(self, participant_id: str) -> dict[str, Any] | None:
        row = self.query_one("SELECT * FROM withdrawals WHERE participant_id = ?", (participant_id,))
        if row:
            row["exports"] = json.loads(row["exports"])
            row["files_deleted"] = json.loads(row["files_deleted"])
            row["partial_exports"] = json.loads(row.get("partial_exports") or "[]")
            row["files_kept"] = json.loads(row.get("files_kept") or "[]")
        return row

    def tombstones(self) -> list[dict[str, Any]]:
        rows = self.query("SELECT * FROM withdrawals ORDER BY withdrawn_utc")
        for r in rows:
            r["exports"] = json.loads(r["exports"])
            r["files_deleted"] = json.loads(r["files_deleted"])
            r["partial_exports"] = json.loads(r.get("partial_exports") or "[]")
            r["files_kept"] = json.loads(r.get("files_kept") or "[]")
        return rows
