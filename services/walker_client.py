"""Clients of the walker service: ``walker submit`` and ``walker jobs``.

Talks to the service's jobs socket (REQ, one request at a time, retried on a
fresh socket when the service does not answer: the service journals before
it answers and a resubmission of the same video and settings returns the
same job, so a retry never makes a second job) and follows its events socket
(SUB ``walker.``). Imports no Dask and no capture code: submitting is cheap.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import zmq

from services import bus, schemas
from services.walker_jobs import JOURNAL_NAME, Journal, state_dir

__all__ = [
    "ClientCurve",
    "NoService",
    "add_jobs_arguments",
    "add_submit_arguments",
    "request",
    "run_jobs",
    "run_submit",
]

#: default endpoints (the same names as services.walker_service, without importing it)
JOBS_NAME = "walker-jobs"
EVENTS_NAME = "walker-events"
#: largest submit request sent at once, bytes of JSON (well under the
#: decoders' limit, and its reply, with the keys and result paths, too)
SUBMIT_BATCH_BYTES = 12_000
#: job ids asked for at once by ``--wait`` (their reply fits 64 KiB)
REFRESH_IDS = 100
#: most progress lines drawn on a terminal
TTY_LINES = 30


class NoService(RuntimeError):
    """The service did not answer."""


@dataclass(frozen=True)
class ClientCurve:
    """CURVE keys of a client of a service started with ``--curve-secret``:
    the service's public key (Z85) and, for a service that admits only listed
    clients (``--curve-clients``), this client's ``(public, secret)`` pair."""

    server_key: bytes
    client_keys: tuple[bytes, bytes] | None = None

    @classmethod
    def from_files(cls, server_cert: str | Path, client_secret: str | Path | None) -> ClientCurve:
        keys = bus.load_key_pair(client_secret) if client_secret else None
        return cls(bus.load_public_key(server_cert), keys)

    def apply(self, sock: zmq.Socket[Any]) -> None:
        bus.apply_curve_client(sock, self.server_key, self.client_keys)


def _jobs_endpoint(explicit: str | None) -> str:
    return explicit or os.environ.get("FINGERMOUSE_WALKER_JOBS") or bus.default_endpoint(JOBS_NAME)


def _events_endpoint(explicit: str | None) -> str:
    return (
        explicit or os.environ.get("FINGERMOUSE_WALKER_EVENTS") or bus.default_endpoint(EVENTS_NAME)
    )


def request(
    ctx: zmq.Context[Any],
    endpoint: str,
    message: schemas.WalkerSubmit | schemas.WalkerJobsQuery,
    timeout_s: float = 10.0,
    try_s: float = 2.0,
    curve: ClientCurve | None = None,
) -> schemas.WalkerReply:
    """Send one request and return the reply, retrying on a new socket every
    ``try_s`` until ``timeout_s`` (a CURVE client with ``curve``; a service
    that refuses this client's keys looks like no service).

    Raises
    ------
    NoService
        No reply in time.
    schemas.SchemaError
        The reply does not decode.
    """
    deadline = time.monotonic() + timeout_s
    payload = [message.type.encode(), message.to_bytes()]
    while True:
        sock: zmq.Socket[Any] = ctx.socket(zmq.REQ)
        sock.linger = 0
        bus.limit_inbound(sock, schemas.MAX_JSON_BYTES)
        if curve is not None:
            curve.apply(sock)
        sock.connect(endpoint)
        try:
            sock.send_multipart(payload)
            wait = max(0.05, min(try_s, deadline - time.monotonic()))
            if sock.poll(int(wait * 1000)):
                parts = sock.recv_multipart()
                if len(parts) != 2 or parts[0] != b"reply":
                    raise schemas.SchemaError(f"unexpected reply with {len(parts)} parts")
                return schemas.decode_walker_reply(parts[1])
        finally:
            sock.close()
        if time.monotonic() >= deadline:
            raise NoService(f"no walker service answered on {endpoint} (start one: walker service)")


def _batches(specs: Sequence[schemas.WalkerJobSpec]) -> Iterable[list[schemas.WalkerJobSpec]]:
    batch: list[schemas.WalkerJobSpec] = []
    size = 0
    for spec in specs:
        n = len(spec.model_dump_json()) + 1
        if batch and (size + n > SUBMIT_BATCH_BYTES or len(batch) >= schemas.WALKER_MAX_JOBS):
            yield batch
            batch, size = [], 0
        batch.append(spec)
        size += n
    if batch:
        yield batch


def submit(
    ctx: zmq.Context[Any],
    endpoint: str,
    specs: Sequence[schemas.WalkerJobSpec],
    timeout_s: float = 10.0,
    curve: ClientCurve | None = None,
) -> list[schemas.WalkerJobInfo]:
    """Submit jobs (in batches that fit the protocol's limits); one
    :class:`WalkerJobInfo` per spec, in order."""
    infos: list[schemas.WalkerJobInfo] = []
    for batch in _batches(specs):
        reply = request(ctx, endpoint, schemas.WalkerSubmit(jobs=batch), timeout_s, curve=curve)
        if not reply.ok:
            raise NoService(f"the service refused the jobs: {reply.error}")
        infos.extend(reply.jobs)
    return infos


# --------------------------------------------------------------------- waiting


@dataclass
class _JobView:
    """What ``--wait`` shows of one job."""

    info: schemas.WalkerJobInfo
    state: str
    stage: str = ""
    frames_done: int = 0
    frames_total: int = 0
    fraction: float = 0.0
    eta_s: float | None = None
    attempt: int = 0
    last_seq: int = 0
    error: str = ""
    cached: bool = False

    @property
    def ended(self) -> bool:
        return self.state in ("done", "failed")


def _bar(fraction: float, width: int = 24) -> str:
    n = int(round(fraction * width))
    return "[" + "#" * n + "." * (width - n) + "]"


def _fmt_eta(eta: float | None) -> str:
    if eta is None:
        return "ETA  ?"
    eta = max(0.0, eta)
    return f"ETA {int(eta) // 60:d}:{int(eta) % 60:02d}"


def _line(view: _JobView) -> str:
    name = Path(view.info.video).name[:28]
    if view.state == "done":
        tail = "done (stored result)" if view.cached else "done"
        return f"{view.info.job_id}  {_bar(1.0)} 100%  {tail:<34}  {name}"
    if view.state == "failed":
        return f"{view.info.job_id}  {'failed':<31}  {view.error[:60]}  {name}"
    if view.state == "accepted" and not view.stage:
        return f"{view.info.job_id}  {_bar(0.0)}   0%  {'queued':<34}  {name}"
    frames = f"{view.frames_done}/{view.frames_total} fr" if view.frames_total else ""
    retry = f" try {view.attempt}" if view.attempt > 1 else ""
    stage = f"{view.stage}{retry} {frames}"
    return (
        f"{view.info.job_id}  {_bar(view.fraction)} {int(view.fraction * 100):3d}%  "
        f"{stage:<24} {_fmt_eta(view.eta_s):>9}  {name}"
    )


class _Display:
    """Per-job progress lines: redrawn in place on a terminal, else one line
    per change of a job's state or stage."""

    def __init__(self, out: TextIO, views: list[_JobView]) -> None:
        self.out, self.views = out, views
        self.tty = out.isatty()
        self.drawn = 0
        self._printed: dict[str, tuple[str, str]] = {}
        self._last_draw = 0.0

    def update(self, force: bool = False) -> None:
        if self.tty:
            now = time.monotonic()
            if not force and now - self._last_draw < 0.1:
                return
            self._last_draw = now
            if self.drawn:
                self.out.write(f"\x1b[{self.drawn}F")
            lines = [_line(v) for v in self.views]
            if len(lines) > TTY_LINES:
                # a long queue: the jobs that have not ended, and a count of the rest
                shown = [_line(v) for v in self.views if not v.ended][: TTY_LINES - 1]
                done = sum(v.state == "done" for v in self.views)
                failed = sum(v.state == "failed" for v in self.views)
                hidden = len(self.views) - done - failed - len(shown)
                lines = [*shown, f"... {done} done, {failed} failed, {hidden} more waiting"]
            for text in lines:
                self.out.write("\x1b[2K" + text + "\n")
            self.out.write("\x1b[J")  # clear what a longer drawing left below
            self.drawn = len(lines)
            self.out.flush()
            return
        for v in self.views:
            mark = (v.state, v.stage if not v.ended else "")
            if self._printed.get(v.info.job_id) != mark:
                self._printed[v.info.job_id] = mark
                self.out.write(_line(v) + "\n")
        self.out.flush()


def _apply_event(view: _JobView, event: schemas.WalkerEvent) -> None:
    seq = getattr(event, "seq", 0)
    if seq <= view.last_seq or view.ended:
        return
    view.last_seq = seq
    if isinstance(event, schemas.WalkerStarted):
        view.state, view.attempt, view.stage = "running", event.attempt, "started"
        view.fraction, view.eta_s = 0.0, None
    elif isinstance(event, schemas.WalkerProgress):
        view.state, view.attempt, view.stage = "running", event.attempt, event.stage
        view.frames_done, view.frames_total = event.frames_done, event.frames_total
        view.fraction, view.eta_s = event.fraction, event.eta_s
    elif isinstance(event, schemas.WalkerResult):
        view.state, view.cached = "done", event.cached
    elif isinstance(event, schemas.WalkerFailed):
        view.state, view.error = "failed", event.error


def _apply_info(view: _JobView, info: schemas.WalkerJobInfo) -> None:
    view.info = info
    view.attempt = max(view.attempt, info.attempts)
    if info.state in ("done", "failed") or not view.ended:
        if info.state in ("done", "failed") or view.state == "accepted":
            view.state = info.state
    if info.state == "failed":
        view.error = info.error or ""
    if info.state == "done":
        view.cached = view.cached or info.cached or info.existing


def wait(
    ctx: zmq.Context[Any],
    sub: zmq.Socket[Any],
    jobs_endpoint: str,
    infos: Sequence[schemas.WalkerJobInfo],
    out: TextIO,
    timeout_s: float | None = None,
    refresh_s: float = 2.0,
    curve: ClientCurve | None = None,
) -> list[_JobView]:
    """Follow the jobs until each has ended; returns their final views."""
    views: list[_JobView] = []
    by_id: dict[str, _JobView] = {}
    for info in infos:
        if info.job_id in by_id:
            continue
        view = _JobView(info=info, state=info.state, error=info.error or "", attempt=info.attempts)
        view.cached = info.existing and info.state == "done"
        views.append(view)
        by_id[info.job_id] = view
    display = _Display(out, views)
    display.update(force=True)
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    next_refresh = time.monotonic() + refresh_s
    rotation = 0
    while not all(v.ended for v in views):
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError("timed out waiting for the jobs")
        if sub.poll(200):
            for parts in bus.drain(sub, 256):
                if len(parts) != 2:
                    continue
                try:
                    event = schemas.decode_walker_event(parts[0].bytes, parts[1].bytes)
                except schemas.SchemaError:
                    continue
                target = by_id.get(getattr(event, "job_id", ""))
                if target is not None:
                    _apply_event(target, event)
        if time.monotonic() >= next_refresh:
            # the journal is the truth: events missed (a restart of the
            # service, a full queue) are made up for here
            next_refresh = time.monotonic() + refresh_s
            pending = [v.info.job_id for v in views if not v.ended]
            # a window of REFRESH_IDS ids, turning: every reply fits the size limit
            start = rotation % len(pending) if pending else 0
            window = (pending[start:] + pending[:start])[:REFRESH_IDS]
            rotation += REFRESH_IDS
            try:
                query = schemas.WalkerJobsQuery(ids=window)
                reply = request(ctx, jobs_endpoint, query, 1.5, 1.5, curve=curve)
            except NoService:
                reply = None
            if reply is not None:
                for info in reply.jobs:
                    if info.job_id in by_id:
                        _apply_info(by_id[info.job_id], info)
        display.update()
    display.update(force=True)
    return views


def summary_table(views: Sequence[_JobView]) -> str:
    """The table printed at the end of ``walker submit --wait``."""
    rows = [("job", "state", "tries", "video", "result / error")]
    for v in views:
        detail = v.info.out if v.state == "done" else v.error
        if v.state == "done" and v.cached:
            detail += "  (stored result)"
        rows.append((v.info.job_id, v.state, str(v.attempt), Path(v.info.video).name, detail))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = []
    for r in rows:
        lines.append(
            "  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4]
        )
    done = sum(v.state == "done" for v in views)
    failed = sum(v.state == "failed" for v in views)
    lines.append(f"{len(views)} jobs: {done} done, {failed} failed")
    return "\n".join(lines)


# ------------------------------------------------------------------------- CLI


def _add_endpoint_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--jobs", metavar="ENDPOINT", default=None, help="service jobs socket")
    parser.add_argument("--events", metavar="ENDPOINT", default=None, help="service events socket")
    parser.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the service to answer (default 10)",
    )
    parser.add_argument(
        "--server-key", metavar="CERT", help="the service's CURVE public certificate (zmq.auth)"
    )
    parser.add_argument(
        "--client-secret",
        metavar="CERT",
        help="this client's CURVE secret certificate (for a service with --curve-clients)",
    )


def _curve(args: argparse.Namespace) -> ClientCurve | None:
    """The CURVE keys the flags name (None without --server-key); BusError
    for an unreadable certificate."""
    if args.server_key:
        return ClientCurve.from_files(args.server_key, args.client_secret)
    if args.client_secret:
        raise bus.BusError("--client-secret needs --server-key (the service's public key)")
    return None


def add_submit_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walker submit``."""
    parser.add_argument("videos", metavar="VIDEO", nargs="+", type=Path, help="walking videos")
    parser.add_argument(
        "--out", metavar="DIR", type=Path, default=None, help="put the results under DIR"
    )
    parser.add_argument("--wait", action="store_true", help="follow the jobs until they end")
    parser.add_argument("--wait-timeout", type=float, default=None, help="give up after S s")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default: the file's)")
    parser.add_argument("--model", default="auto", help="walking prior (default auto)")
    parser.add_argument("--direction", type=int, choices=(1, -1), default=None)
    parser.add_argument("--max-height", type=int, default=360, help="working height (360)")
    parser.add_argument("--max-frames", type=int, default=None, help="use only the first frames")
    parser.add_argument("--no-resynth", action="store_true", help="no resynth.mp4")
    parser.add_argument("--no-overlay", action="store_true", help="no overlay.mp4")
    parser.add_argument("--json", action="store_true", help="print the jobs as JSON lines")
    _add_endpoint_arguments(parser)


def _settings(args: argparse.Namespace) -> schemas.CaptureSettings:
    return schemas.CaptureSettings(
        fps=args.fps,
        model=args.model,
        max_height=args.max_height,
        max_frames=args.max_frames,
        direction=args.direction,
        resynth=not args.no_resynth,
        overlay=not args.no_overlay,
    )


def run_submit(args: argparse.Namespace) -> int:
    """``walker submit``: 0 when every job was accepted (and, with
    ``--wait``, ended done), 1 if any failed, 2 for bad arguments or no
    service."""
    try:
        settings = _settings(args)
        out = str(args.out.expanduser().resolve()) if args.out else None
        specs = [
            schemas.WalkerJobSpec(video=str(v.expanduser().resolve()), out=out, settings=settings)
            for v in args.videos
        ]
        curve = _curve(args)
    except (ValueError, bus.BusError) as exc:
        print(f"walker submit: error: {exc}", file=sys.stderr)
        return 2
    ctx: zmq.Context[Any] = zmq.Context()
    jobs_ep = _jobs_endpoint(args.jobs)
    sub = None
    try:
        if args.wait:
            # subscribe before submitting, so that no event of the jobs is missed
            sub = bus.make_event_subscriber(
                ctx,
                _events_endpoint(args.events),
                ["walker."],
                server_public_key=curve.server_key if curve else None,
                client_keys=curve.client_keys if curve else None,
            )
            time.sleep(0.2)
        try:
            infos = submit(ctx, jobs_ep, specs, args.timeout, curve=curve)
        except (NoService, schemas.SchemaError) as exc:
            print(f"walker submit: error: {exc}", file=sys.stderr)
            return 2
        if args.json:
            for info in infos:
                print(info.model_dump_json())
        elif not args.wait:
            for info in infos:
                note = " (existing job)" if info.existing else ""
                print(f"{info.job_id}  {info.state:<8}  {info.video} -> {info.out}{note}")
        if not args.wait:
            return 1 if any(i.state == "failed" for i in infos) else 0
        assert sub is not None
        try:
            views = wait(ctx, sub, jobs_ep, infos, sys.stdout, args.wait_timeout, curve=curve)
        except TimeoutError as exc:
            print(f"walker submit: {exc}", file=sys.stderr)
            return 1
        print(summary_table(views))
        return 1 if any(v.state == "failed" for v in views) else 0
    finally:
        if sub is not None:
            sub.close()
        ctx.destroy(linger=0)


def add_jobs_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walker jobs``."""
    parser.add_argument("ids", metavar="JOB", nargs="*", help="only these jobs")
    parser.add_argument("--limit", type=int, default=100, help="most recent jobs shown (100)")
    parser.add_argument("--json", action="store_true", help="one JSON object per job")
    parser.add_argument(
        "--state-dir",
        type=Path,
        default=None,
        help="read this journal when the service does not answer",
    )
    _add_endpoint_arguments(parser)
    parser.set_defaults(timeout=3.0)


def _from_journal(args: argparse.Namespace) -> tuple[list[schemas.WalkerJobInfo], dict[str, int]]:
    path = state_dir(args.state_dir) / JOURNAL_NAME
    if not path.exists():
        raise NoService(f"no walker service answered, and there is no journal at {path}")
    with Journal(path, readonly=True) as journal:
        rows = journal.get_many(args.ids) if args.ids else journal.recent(args.limit)
        return [r.info() for r in rows], journal.counts()


def run_jobs(args: argparse.Namespace) -> int:
    """``walker jobs``: the jobs and their states (from the service, or from
    the journal when the service is not running)."""
    limit = min(max(1, args.limit), schemas.WALKER_MAX_JOBS)
    try:
        curve = _curve(args)
    except bus.BusError as exc:
        print(f"walker jobs: error: {exc}", file=sys.stderr)
        return 2
    ctx: zmq.Context[Any] = zmq.Context()
    try:
        query = schemas.WalkerJobsQuery(ids=args.ids or None, limit=limit)
        try:
            endpoint = _jobs_endpoint(args.jobs)
            reply = request(ctx, endpoint, query, args.timeout, args.timeout, curve=curve)
            infos, counts = reply.jobs, {str(s): n for s, n in reply.counts.items()}
        except NoService:
            try:
                infos, counts = _from_journal(args)
            except NoService as exc:
                print(f"walker jobs: error: {exc}", file=sys.stderr)
                return 2
            print("walker jobs: the service is not running; read from its journal", file=sys.stderr)
    except (ValueError, schemas.SchemaError) as exc:
        print(f"walker jobs: error: {exc}", file=sys.stderr)
        return 2
    finally:
        ctx.destroy(linger=0)
    if args.json:
        for info in infos:
            print(info.model_dump_json())
        return 0
    print(f"{'job':<16}  {'state':<8}  {'tries':>5}  {'video':<28}  result / error")
    for i in infos:
        detail = i.out if i.state != "failed" else f"{i.code}: {i.error}"
        print(
            f"{i.job_id:<16}  {i.state:<8}  {i.attempts:>5}  "
            f"{Path(i.video).name[:28]:<28}  {detail}"
        )
    print(", ".join(f"{n} {s}" for s, n in counts.items()))
    return 0
