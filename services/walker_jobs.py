"""The walker service's durable job journal (SQLite), content keys and paths.

A job is *accepted* only once its row is committed to the journal (WAL mode,
``synchronous=FULL``: the commit has reached the disk); so are its end
(done or failed). Progress only counts events, without fsync. Everything the
service knows about a job lives in its row: state, the final result
directory, attempts, the per-job event counter, the error of a failed job and
the summary of a done one. The service keeps nothing per job in memory beyond
the jobs handed to Dask at the moment, so a restart loses nothing: every row
``accepted`` or ``running`` is handed to Dask again.

Where it lives (:func:`state_dir`): ``--state-dir``, else
``$FINGERMOUSE_WALKER_STATE``, else ``$XDG_STATE_HOME/fingermouse/walker``,
else ``~/.local/state/fingermouse/walker``; the journal is
``<state dir>/jobs.sqlite3`` and results go by default to
``<state dir>/results/``.

The content key of a job is the SHA-256 of the video's bytes, its capture
settings (canonical JSON) and the package version: the same video with the
same settings is the same job, whose stored result is returned again.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import secrets
import sqlite3
import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from services.schemas import CaptureSettings, WalkerJobInfo

__all__ = [
    "JOURNAL_NAME",
    "RESULT_MARKER",
    "Journal",
    "JobRow",
    "content_key",
    "new_job_id",
    "result_is_complete",
    "state_dir",
]

#: file name of the journal inside the state directory
JOURNAL_NAME = "jobs.sqlite3"
#: written last into a result directory, before it is renamed into place:
#: the job id and content key it belongs to
RESULT_MARKER = "walker_job.json"
#: version of the journal's tables (a ``meta`` row)
JOURNAL_VERSION = 1
#: failure codes after which the same key is run again on a new submission
#: (the others are properties of the video and its settings)
RETRYABLE_CODES = frozenset({"worker", "internal"})

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
    job_id    TEXT PRIMARY KEY,
    key       TEXT NOT NULL,
    video     TEXT NOT NULL,
    out       TEXT NOT NULL,
    settings  TEXT NOT NULL,
    state     TEXT NOT NULL CHECK (state IN ('accepted', 'running', 'done', 'failed')),
    created   REAL NOT NULL,
    updated   REAL NOT NULL,
    attempts  INTEGER NOT NULL DEFAULT 0,
    event_seq INTEGER NOT NULL DEFAULT 0,
    cached    INTEGER NOT NULL DEFAULT 0,
    code      TEXT,
    error     TEXT,
    result    TEXT
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, created);
CREATE INDEX IF NOT EXISTS jobs_key ON jobs (key, created);
CREATE INDEX IF NOT EXISTS jobs_out ON jobs (out);
CREATE INDEX IF NOT EXISTS jobs_created ON jobs (created);
"""


def state_dir(explicit: str | Path | None = None) -> Path:
    """The service's state directory (created, mode 0700); see the module docstring."""
    if explicit is not None:
        path = Path(explicit)
    elif os.environ.get("FINGERMOUSE_WALKER_STATE"):
        path = Path(os.environ["FINGERMOUSE_WALKER_STATE"])
    else:
        base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
        path = Path(base) / "fingermouse" / "walker"
    path = path.expanduser().resolve()
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    return path


def new_job_id() -> str:
    """16 random lowercase hex digits."""
    return secrets.token_hex(8)


@functools.cache
def _package_version() -> str:
    try:
        return metadata.version("fingermouse")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a checkout
        return "0"


def settings_json(settings: CaptureSettings) -> str:
    """Canonical JSON of the settings (sorted keys, no spaces)."""
    return json.dumps(settings.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))


def content_key(video: str | Path, settings: CaptureSettings, chunk: int = 1 << 20) -> str:
    """SHA-256 (hex) of the package version, the settings and the video's bytes.

    Raises
    ------
    OSError
        The video cannot be read (missing, a directory, no permission).
    """
    h = hashlib.sha256()
    h.update(b"fingermouse walker capture\0")
    h.update(_package_version().encode() + b"\0")
    h.update(settings_json(settings).encode() + b"\0")
    with open(video, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def unreadable_key(video: str, settings: CaptureSettings) -> str:
    """A key for a video that cannot be read (path, settings and time: such a
    job is never the stored result of another)."""
    text = f"unreadable\0{video}\0{settings_json(settings)}\0{time.time_ns()}"
    return hashlib.sha256(text.encode()).hexdigest()


def result_is_complete(out: str | Path, key: str) -> bool:
    """True when ``out`` is a finished result directory of the job ``key``:
    its marker names the key and its ``meta.json`` parses."""
    path = Path(out)
    try:
        marker = json.loads((path / RESULT_MARKER).read_text(encoding="utf-8"))
        if not isinstance(marker, dict) or marker.get("key") != key:
            return False
        meta = json.loads((path / "meta.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict)


@dataclass(frozen=True)
class JobRow:
    """One row of the journal."""

    job_id: str
    key: str
    video: str
    out: str
    settings: CaptureSettings
    state: str
    created: float
    updated: float
    attempts: int
    event_seq: int
    cached: bool
    code: str | None
    error: str | None
    result: dict[str, Any] | None

    def info(self, existing: bool = False) -> WalkerJobInfo:
        """The row as the wire's :class:`WalkerJobInfo`."""
        return WalkerJobInfo(
            job_id=self.job_id,
            state=self.state,  # type: ignore[arg-type]
            video=self.video,
            out=self.out,
            key=self.key,
            created=self.created,
            updated=self.updated,
            attempts=self.attempts,
            cached=self.cached,
            code=self.code,  # type: ignore[arg-type]
            error=self.error,
            existing=existing,
        )


_COLUMNS = (
    "job_id, key, video, out, settings, state, created, updated, attempts, event_seq, "
    "cached, code, error, result"
)


def _row(r: Sequence[Any]) -> JobRow:
    return JobRow(
        job_id=r[0],
        key=r[1],
        video=r[2],
        out=r[3],
        settings=CaptureSettings.model_validate_json(r[4]),
        state=r[5],
        created=float(r[6]),
        updated=float(r[7]),
        attempts=int(r[8]),
        event_seq=int(r[9]),
        cached=bool(r[10]),
        code=r[11],
        error=r[12],
        result=json.loads(r[13]) if r[13] else None,
    )


class Journal:
    """The SQLite journal of walker jobs (one writer: the service).

    Every method that changes a row commits before it returns.
    """

    def __init__(self, path: str | Path, readonly: bool = False) -> None:
        self.path = Path(path)
        if readonly:
            uri = f"file:{self.path}?mode=ro"
            self._db = sqlite3.connect(uri, uri=True, timeout=10.0, isolation_level=None)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(str(self.path), timeout=10.0, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            # executescript commits on its own: run it outside a transaction
            self._db.executescript(_SCHEMA)
            self._db.execute(
                "INSERT OR IGNORE INTO meta (name, value) VALUES ('version', ?)",
                (str(JOURNAL_VERSION),),
            )
            version = self._db.execute("SELECT value FROM meta WHERE name = 'version'").fetchone()
            if version is None or int(version[0]) != JOURNAL_VERSION:
                raise RuntimeError(
                    f"{self.path}: journal version {version and version[0]} is not "
                    f"{JOURNAL_VERSION}"
                )

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield self._db
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    # ------------------------------------------------------------------ reads

    def get(self, job_id: str) -> JobRow | None:
        r = self._db.execute(f"SELECT {_COLUMNS} FROM jobs WHERE job_id = ?", (job_id,)).fetchone()
        return _row(r) if r else None

    def get_many(self, ids: Iterable[str]) -> list[JobRow]:
        out = []
        for job_id in ids:
            row = self.get(job_id)
            if row is not None:
                out.append(row)
        return out

    def recent(self, limit: int = 100) -> list[JobRow]:
        """The ``limit`` most recently created jobs, oldest first."""
        rows = self._db.execute(
            f"SELECT {_COLUMNS} FROM jobs ORDER BY created DESC, rowid DESC LIMIT ?", (limit,)
        ).fetchall()
        return [_row(r) for r in reversed(rows)]

    def pending(self, limit: int, exclude: Iterable[str] = ()) -> list[JobRow]:
        """Up to ``limit`` jobs ``accepted`` or ``running``, oldest first, not in ``exclude``."""
        skip = set(exclude)
        out: list[JobRow] = []
        cur = self._db.execute(
            f"SELECT {_COLUMNS} FROM jobs WHERE state IN ('accepted', 'running') "
            "ORDER BY created, rowid"
        )
        for r in cur:
            if r[0] in skip:
                continue
            out.append(_row(r))
            if len(out) >= limit:
                break
        cur.close()
        return out

    def counts(self) -> dict[str, int]:
        """Number of jobs per state (every state present)."""
        counts = dict.fromkeys(("accepted", "running", "done", "failed"), 0)
        for state, n in self._db.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state"):
            counts[state] = int(n)
        return counts

    def reusable(self, key: str) -> JobRow | None:
        """The job whose answer a new submission of ``key`` gets: the newest
        job of that key that is pending, done (with its result still
        complete on disk) or failed for a reason of the video itself."""
        rows = self._db.execute(
            f"SELECT {_COLUMNS} FROM jobs WHERE key = ? ORDER BY created DESC, rowid DESC",
            (key,),
        ).fetchall()
        for r in rows:
            row = _row(r)
            if row.state in ("accepted", "running"):
                return row
            if row.state == "done" and result_is_complete(row.out, key):
                return row
            if row.state == "failed" and row.code not in RETRYABLE_CODES:
                return row
        return None

    def out_taken(self, out: str) -> str | None:
        """The key of a job whose result directory is ``out``, if any."""
        r = self._db.execute("SELECT key FROM jobs WHERE out = ? LIMIT 1", (out,)).fetchone()
        return str(r[0]) if r else None

    # ----------------------------------------------------------------- writes

    def insert(
        self,
        *,
        key: str,
        video: str,
        out: str,
        settings: CaptureSettings,
        state: str = "accepted",
        cached: bool = False,
        code: str | None = None,
        error: str | None = None,
        result: dict[str, Any] | None = None,
        events: int = 1,
    ) -> JobRow:
        """Journal a new job (committed, durable) with ``events`` events
        already counted; returns its row."""
        job_id = new_job_id()
        now = time.time()
        with self._tx() as db:
            db.execute(
                f"INSERT INTO jobs ({_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, 0, ?, ?, ?, ?, ?)",
                (
                    job_id,
                    key,
                    video,
                    out,
                    settings_json(settings),
                    state,
                    now,
                    now,
                    events,
                    int(cached),
                    code,
                    error,
                    json.dumps(result) if result is not None else None,
                ),
            )
        row = self.get(job_id)
        assert row is not None
        return row

    def next_seq(self, job_id: str, durable: bool = True, **changes: Any) -> int:
        """Count one more event of the job (and apply ``changes`` to its row
        in the same commit); returns the event's ``seq``.

        ``durable=False`` (progress): the commit survives the process being
        killed, like every commit, but is not fsynced (``synchronous=NORMAL``,
        0.07 ms instead of 6 ms here); a power cut may lose the last few,
        which only makes a few progress ``seq`` numbers come again.
        """
        sets = ["event_seq = event_seq + 1", "updated = ?"]
        values: list[Any] = [time.time()]
        for name, value in changes.items():
            if name == "attempts_plus":
                sets.append("attempts = attempts + ?")
            elif name in ("state", "code", "error", "cached"):
                sets.append(f"{name} = ?")
            elif name == "result":
                sets.append("result = ?")
                value = json.dumps(value) if value is not None else None
            else:
                raise ValueError(f"unknown column {name}")
            values.append(value)
        if not durable:
            self._db.execute("PRAGMA synchronous=NORMAL")
        try:
            with self._tx() as db:
                r = db.execute(
                    f"UPDATE jobs SET {', '.join(sets)} WHERE job_id = ? RETURNING event_seq",
                    (*values, job_id),
                ).fetchone()
        finally:
            if not durable:
                self._db.execute("PRAGMA synchronous=FULL")
        if r is None:
            raise KeyError(job_id)
        return int(r[0])
