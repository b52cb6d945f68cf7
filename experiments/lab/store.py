"""The study database: one SQLite file in WAL mode, every write one transaction.

Tables (docs/lab.md, "Schema"):
  studies       name, config (the study file's JSON, as loaded)
  participants  id, pid (pseudonymous "p-" + 10 hex), token_hash (sha256 of the bearer token),
                study, seed (the plan's seed), created, browser (JSON: user agent, screen, ...)
  recruitment   participant_id, prolific_pid, study_id, session_id: the recruiting site's IDs,
                kept apart from everything else and never exported with the data
  plan          participant_id, idx, spec (JSON: the trial's start state, truth, question)
  trials        id, participant_id, idx, attempt, status (open | complete | incomplete),
                n_frames, n_chunks, started, committed, answer (JSON), confidence, client (JSON:
                frame timing, screen, devicePixelRatio)
  chunks        trial_id, seq, start, n, data: float64 rows of FRAME_COLUMNS, little-endian

A trial's frames arrive in chunks (seq 0, 1, ... with ``start`` = the frames already stored)
and the judgment commits it. Sending the last chunk or the commit again, unchanged, is
accepted and changes nothing (a client whose answer was lost retries). A trial still open when the server starts (its tab closed, the
server killed) becomes incomplete; asking for the next trial again starts a new attempt of
the same plan slot.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import secrets
import sqlite3
import threading
from pathlib import Path

import numpy as np

FRAME_COLUMNS = (["time_ms", "cursor_x", "cursor_y", "button", "held"]
                 + [f"{q}{k}_{c}" for q in ("pos", "vel") for k in range(1, 5) for c in "xy"])
N_COLUMNS = len(FRAME_COLUMNS)  # 21

SCHEMA = """
CREATE TABLE IF NOT EXISTS studies (name TEXT PRIMARY KEY, config TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS participants (
  id INTEGER PRIMARY KEY, pid TEXT UNIQUE NOT NULL, token_hash TEXT UNIQUE NOT NULL,
  study TEXT NOT NULL, seed INTEGER NOT NULL, created TEXT NOT NULL, browser TEXT NOT NULL,
  finished TEXT);
CREATE TABLE IF NOT EXISTS recruitment (
  participant_id INTEGER PRIMARY KEY REFERENCES participants(id),
  prolific_pid TEXT, study_id TEXT, session_id TEXT);
CREATE TABLE IF NOT EXISTS plan (
  participant_id INTEGER NOT NULL REFERENCES participants(id), idx INTEGER NOT NULL,
  spec TEXT NOT NULL, PRIMARY KEY (participant_id, idx));
CREATE TABLE IF NOT EXISTS trials (
  id INTEGER PRIMARY KEY, participant_id INTEGER NOT NULL REFERENCES participants(id),
  idx INTEGER NOT NULL, attempt INTEGER NOT NULL,
  status TEXT NOT NULL CHECK (status IN ('open', 'complete', 'incomplete')),
  n_frames INTEGER NOT NULL DEFAULT 0, n_chunks INTEGER NOT NULL DEFAULT 0,
  started TEXT NOT NULL, committed TEXT, answer TEXT, confidence REAL, client TEXT,
  UNIQUE (participant_id, idx, attempt));
CREATE TABLE IF NOT EXISTS chunks (
  trial_id INTEGER NOT NULL REFERENCES trials(id), seq INTEGER NOT NULL,
  start INTEGER NOT NULL, n INTEGER NOT NULL, data BLOB NOT NULL,
  PRIMARY KEY (trial_id, seq));
"""


class Conflict(Exception):
    """A request that the stored state refuses (wrong order, a closed trial): HTTP 409."""


class NotFound(Exception):
    """No such participant or trial (or not this participant's): HTTP 404."""


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


SYNC_MODES = ("normal", "full")


class Store:
    """The database at ``path`` (created with its schema if missing).

    sync: SQLite's ``synchronous`` setting. "normal" (default): in WAL mode a committed
    transaction survives the process being killed (kill -9) and the file stays consistent
    through a power cut, which may lose the last transactions; "full" also waits for the
    disk at every commit, so it survives a power cut too, at a higher upload latency
    (docs/lab.md, "Load")."""

    def __init__(self, path, sync: str = "normal"):
        if sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {SYNC_MODES}, got {sync!r}")
        self.sync = sync
        self._local = threading.local()
        self._write_lock = threading.Lock()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(SCHEMA)

    def _connect(self) -> sqlite3.Connection:
        """This thread's connection (one per thread, kept open)."""
        db = getattr(self._local, "db", None)
        if db is None:
            db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
            db.execute(f"PRAGMA synchronous={self.sync.upper()}")
            db.execute("PRAGMA foreign_keys=ON")
            db.row_factory = sqlite3.Row
            self._local.db = db
        return db

    @contextlib.contextmanager
    def transaction(self):
        """One write transaction (BEGIN IMMEDIATE ... COMMIT; ROLLBACK on any error).

        The server's threads queue on one lock for it: SQLite's own busy wait sleeps in steps
        of up to 100 ms, which was the tail of the upload latency under 50 bots."""
        with self._write_lock:
            db = self._connect()
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    @contextlib.contextmanager
    def reader(self):
        """A connection for reads (each statement sees the last committed state)."""
        yield self._connect()

    # --- setup ---------------------------------------------------------------------------

    def put_study(self, name: str, config: dict) -> None:
        with self.transaction() as db:
            db.execute("INSERT INTO studies (name, config) VALUES (?, ?) ON CONFLICT(name) "
                       "DO UPDATE SET config = excluded.config", (name, json.dumps(config, sort_keys=True)))

    def close_open_trials(self) -> int:
        """Mark every open trial incomplete (at start-up: their pages are gone); returns how many."""
        with self.transaction() as db:
            return db.execute("UPDATE trials SET status = 'incomplete' WHERE status = 'open'").rowcount

    # --- participants ----------------------------------------------------------------------

    def add_participant(self, study: str, seed: int, plan: list[dict], browser: dict,
                        recruitment: dict) -> tuple[str, str]:
        """A new participant with their plan: returns (token, pid)."""
        token = secrets.token_urlsafe(32)
        with self.transaction() as db:
            for _ in range(10):
                pid = "p-" + secrets.token_hex(5)
                if not db.execute("SELECT 1 FROM participants WHERE pid = ?", (pid,)).fetchone():
                    break
            cur = db.execute("INSERT INTO participants (pid, token_hash, study, seed, created, "
                             "browser) VALUES (?, ?, ?, ?, ?, ?)",
                             (pid, hash_token(token), study, int(seed), _now(),
                              json.dumps(browser, sort_keys=True)))
            part = cur.lastrowid
            db.execute("INSERT INTO recruitment VALUES (?, ?, ?, ?)",
                       (part, recruitment.get("PROLIFIC_PID"), recruitment.get("STUDY_ID"),
                        recruitment.get("SESSION_ID")))
            db.executemany("INSERT INTO plan VALUES (?, ?, ?)",
                           [(part, t["index"], json.dumps(t, sort_keys=True)) for t in plan])
        return token, pid

    def participant(self, token: str) -> sqlite3.Row:
        """The participant of a bearer token (NotFound if none)."""
        with self.reader() as db:
            row = db.execute("SELECT * FROM participants WHERE token_hash = ?",
                             (hash_token(token),)).fetchone()
        if row is None:
            raise NotFound("unknown participant token")
        return row

    def next_trial(self, participant_id: int):
        """The trial to play now: (trial id, spec, position, total) or None when all are done.

        Reuses an open attempt that has no frames yet; an open attempt with frames (a reload
        mid-trial) becomes incomplete and a new attempt of the same slot starts."""
        with self.transaction() as db:
            total = db.execute("SELECT COUNT(*) FROM plan WHERE participant_id = ?",
                               (participant_id,)).fetchone()[0]
            row = db.execute(
                "SELECT p.idx, p.spec FROM plan p WHERE p.participant_id = ? AND NOT EXISTS ("
                "SELECT 1 FROM trials t WHERE t.participant_id = p.participant_id AND "
                "t.idx = p.idx AND t.status = 'complete') ORDER BY p.idx LIMIT 1",
                (participant_id,)).fetchone()
            if row is None:
                db.execute("UPDATE participants SET finished = COALESCE(finished, ?) WHERE id = ?",
                           (_now(), participant_id))
                return None
            idx, spec = row["idx"], json.loads(row["spec"])
            open_ = db.execute("SELECT id, n_frames FROM trials WHERE participant_id = ? AND "
                               "idx = ? AND status = 'open'", (participant_id, idx)).fetchone()
            if open_ is not None and open_["n_frames"] == 0:
                return open_["id"], spec, idx, total
            if open_ is not None:
                db.execute("UPDATE trials SET status = 'incomplete' WHERE id = ?", (open_["id"],))
            attempt = db.execute("SELECT COALESCE(MAX(attempt), -1) + 1 FROM trials WHERE "
                                 "participant_id = ? AND idx = ?", (participant_id, idx)).fetchone()[0]
            cur = db.execute("INSERT INTO trials (participant_id, idx, attempt, status, started) "
                             "VALUES (?, ?, ?, 'open', ?)", (participant_id, idx, attempt, _now()))
            return cur.lastrowid, spec, idx, total

    def _own_trial(self, db, participant_id: int, trial_id: int) -> sqlite3.Row:
        row = db.execute("SELECT t.*, p.spec FROM trials t JOIN plan p ON p.participant_id = "
                         "t.participant_id AND p.idx = t.idx WHERE t.id = ?", (trial_id,)).fetchone()
        if row is None or row["participant_id"] != participant_id:
            raise NotFound(f"no trial {trial_id} for this participant")
        return row

    def trial_spec(self, participant_id: int, trial_id: int) -> dict:
        with self.reader() as db:
            return json.loads(self._own_trial(db, participant_id, trial_id)["spec"])

    def add_chunk(self, participant_id: int, trial_id: int, seq: int, start: int,
                  rows: np.ndarray, max_frames: int) -> int:
        """Append a chunk of frames [n, 21] (checked by the caller); returns the frames stored."""
        with self.transaction() as db:
            t = self._own_trial(db, participant_id, trial_id)
            if t["status"] != "open":
                raise Conflict(f"trial {trial_id} is {t['status']}: no more frames accepted")
            if seq < t["n_chunks"]:  # a re-sent chunk (its answer was lost) is accepted as is
                old = db.execute("SELECT start, data FROM chunks WHERE trial_id = ? AND seq = ?",
                                 (trial_id, seq)).fetchone()
                if old["start"] == start and old["data"] == rows.astype("<f8").tobytes():
                    return t["n_frames"]
            if seq != t["n_chunks"]:
                raise Conflict(f"chunk out of order: expected seq {t['n_chunks']}, got {seq}")
            if start != t["n_frames"]:
                raise Conflict(f"chunk out of order: expected start {t['n_frames']}, got {start}")
            if t["n_frames"] + len(rows) > max_frames:
                raise Conflict(f"too many frames: the trial has at most {max_frames}")
            if t["n_frames"]:
                last = db.execute("SELECT data FROM chunks WHERE trial_id = ? AND seq = ?",
                                  (trial_id, seq - 1)).fetchone()["data"]
                if np.frombuffer(last, "<f8")[-N_COLUMNS] > rows[0, 0]:
                    raise Conflict("chunk out of order: its first time_ms precedes the last stored frame's")
            db.execute("INSERT INTO chunks VALUES (?, ?, ?, ?, ?)",
                       (trial_id, seq, start, len(rows), rows.astype("<f8").tobytes()))
            n = t["n_frames"] + len(rows)
            db.execute("UPDATE trials SET n_frames = ?, n_chunks = ? WHERE id = ?",
                       (n, seq + 1, trial_id))
            return n

    def commit(self, participant_id: int, trial_id: int, n_frames: int, answer: dict,
               confidence: float, client: dict, need_frames: int) -> None:
        """Store the judgment and close the trial (Conflict unless all its frames arrived)."""
        with self.transaction() as db:
            t = self._own_trial(db, participant_id, trial_id)
            if t["status"] == "complete" and t["answer"] == json.dumps(answer, sort_keys=True) \
                    and t["n_frames"] == n_frames:
                return  # the same commit again (its answer was lost)
            if t["status"] != "open":
                raise Conflict(f"trial {trial_id} is {t['status']}: it cannot be committed")
            if n_frames != t["n_frames"] or t["n_frames"] != need_frames:
                raise Conflict(f"trial {trial_id} holds {t['n_frames']} frames; the commit says "
                               f"{n_frames} and the trial needs {need_frames}")
            db.execute("UPDATE trials SET status = 'complete', committed = ?, answer = ?, "
                       "confidence = ?, client = ? WHERE id = ?",
                       (_now(), json.dumps(answer, sort_keys=True), float(confidence),
                        json.dumps(client, sort_keys=True), trial_id))

    # --- reading ---------------------------------------------------------------------------

    def frames(self, trial_id: int) -> np.ndarray:
        """float64 [T, 21] of a trial, chunks in order."""
        with self.reader() as db:
            rows = db.execute("SELECT data FROM chunks WHERE trial_id = ? ORDER BY seq",
                              (trial_id,)).fetchall()
        if not rows:
            return np.zeros((0, N_COLUMNS))
        return np.concatenate([np.frombuffer(r["data"], "<f8").reshape(-1, N_COLUMNS) for r in rows])

    def trials(self, status=None, where=None) -> list[dict]:
        """Every trial (or those of one status; ``where``: one more (SQL, value) condition)
        with its participant's pid, study, plan spec, browser and seed, ordered by trial id.
        No recruitment IDs."""
        q = ("SELECT t.*, p.spec, q.pid, q.study, q.seed, q.browser FROM trials t "
             "JOIN plan p ON p.participant_id = t.participant_id AND p.idx = t.idx "
             "JOIN participants q ON q.id = t.participant_id WHERE 1")
        args = []
        if status is not None:
            q += " AND t.status = ?"
            args.append(status)
        if where is not None:
            q += " AND " + where[0]
            args.append(where[1])
        with self.reader() as db:
            return [dict(r) for r in db.execute(q + " ORDER BY t.id", args).fetchall()]

    def n_complete(self, participant_id: int) -> int:
        """How many of the participant's plan slots hold a committed trial."""
        with self.reader() as db:
            return db.execute("SELECT COUNT(*) FROM trials WHERE participant_id = ? AND "
                              "status = 'complete'", (participant_id,)).fetchone()[0]

    def trial(self, trial_id: int):
        """One trial as a row of ``trials()`` (any status), or None."""
        rows = self.trials(where=("t.id = ?", trial_id))
        return rows[0] if rows else None

    def counts(self) -> dict:
        with self.reader() as db:
            out = {r["status"]: r["n"] for r in db.execute(
                "SELECT status, COUNT(*) AS n FROM trials GROUP BY status")}
            out["participants"] = db.execute("SELECT COUNT(*) FROM participants").fetchone()[0]
            out["frames"] = db.execute("SELECT COALESCE(SUM(n), 0) FROM chunks").fetchone()[0]
        return out

    def recruitment(self) -> list[dict]:
        """pid -> the recruiting site's IDs (researcher-only; kept out of every data export)."""
        with self.reader() as db:
            return [dict(r) for r in db.execute(
                "SELECT q.pid, r.prolific_pid, r.study_id, r.session_id FROM recruitment r "
                "JOIN participants q ON q.id = r.participant_id ORDER BY q.id")]
