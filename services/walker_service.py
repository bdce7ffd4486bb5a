"""``walker service``: the walker capture as a service on the bus, on Dask.

One process (``docs/walker_service.md``, ``docs/protocol.md`` section 9):

* binds the **jobs socket** (ROUTER; clients use REQ): ``submit`` requests
  are journaled (:mod:`services.walker_jobs`) and only then answered, so an
  answered job is never lost; ``jobs`` requests read the journal;
* hands every journaled job that is not done to **Dask** as one task,
  :func:`services.walker_task.run_capture`, with ``retries`` for
  exceptions; Dask reruns a task whose worker died. With no
  ``--scheduler`` it starts a ``LocalCluster`` of worker processes; with
  ``--scheduler tcp://HOST:8786`` it uses that cluster. Either way the rest
  is the same :class:`distributed.Client` code;
* hears the workers' progress through Dask's structured events
  (``Worker.log_event`` -> ``Client.subscribe_topic``) and the results
  through the futures, and republishes both on the **events socket**
  (XPUB) as ``walker.*`` events, each with a per-job ``seq`` that the
  journal counts.

Nothing is kept in memory per job except the jobs handed to Dask at the
moment (at most ``--max-in-flight``); everything else is in the journal.
"""

from __future__ import annotations

import argparse
import fcntl
import logging
import os
import queue
import re
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zmq

from services import bus, schemas
from services.walker_jobs import (
    JOURNAL_NAME,
    JobRow,
    Journal,
    content_key,
    result_is_complete,
    state_dir,
    unreadable_key,
)

__all__ = ["ServiceConfig", "WalkerService", "add_cli_arguments", "main", "run_cli"]

log = logging.getLogger("walker.service")

#: default endpoint names in the runtime directory (services.bus.runtime_dir)
JOBS_NAME = "walker-jobs"
EVENTS_NAME = "walker-events"
#: jobs-socket topics
TOPIC_REPLY = b"reply"
#: largest request the jobs socket takes, bytes (libzmq drops the peer beyond)
MAX_REQUEST_BYTES = 1 << 20
#: progress messages waiting between Dask's thread and the main loop; more
#: are dropped (and counted), the main loop never falls behind for long
INBOX_SIZE = 10_000
#: the main loop's poll period, s
POLL_S = 0.05


@dataclass
class ServiceConfig:
    """Settings of :class:`WalkerService` (the flags of ``walker service``)."""

    state_dir: Path
    results_dir: Path
    jobs_endpoint: str
    events_endpoint: str
    scheduler: str | None = None
    workers: int = 2
    threads_per_worker: int = 1
    retries: int = 2
    max_in_flight: int = 64
    heartbeat_s: float = 1.0
    wait_subscriber_s: float = 0.0
    verbose: bool = False
    #: CURVE: the service's secret certificate (zmq.auth); with it both sockets
    #: are CURVE servers and may listen on a non-local endpoint
    curve_secret: str | None = None
    #: CURVE: a directory of the public certificates of the clients admitted
    #: (without it, any client that knows the service's public key)
    curve_clients: str | None = None


@dataclass
class _Active:
    """A job handed to Dask."""

    row: JobRow
    future: Any
    run_id: str | None = None
    attempt: int = 0
    stale_runs: set[str] = field(default_factory=set)
    last: tuple[int, int] = (-1, -1)


def _stem(video: str) -> str:
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(video).stem).strip("._") or "video"
    return name[:80]


class WalkerService:
    """The walker service; :meth:`run` until SIGINT/SIGTERM or :meth:`stop`."""

    def __init__(self, config: ServiceConfig) -> None:
        self.config = config
        self._stop = False
        self._inbox: queue.Queue[dict[str, Any]] = queue.Queue(INBOX_SIZE)
        self._done: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._active: dict[str, _Active] = {}
        self.dropped_progress = 0
        self._t0 = time.monotonic()
        self._scheduler_address = ""

    def stop(self, *_: object) -> None:
        """Ask the loop to end (signal-handler safe)."""
        self._stop = True

    # ------------------------------------------------------------------ run

    def run(self) -> int:
        cfg = self.config
        lock = open(cfg.state_dir / "service.lock", "w")  # noqa: SIM115 - held for the run
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            print(f"walker service: another walker service uses {cfg.state_dir}", file=sys.stderr)
            return 2
        ctx: zmq.Context[Any] = zmq.Context()
        self.journal = Journal(cfg.state_dir / JOURNAL_NAME)
        try:
            jobs, events = self._open_sockets(ctx)
            print(
                f"walker service: jobs on {jobs}, events on {events}, "
                f"journal {cfg.state_dir / JOURNAL_NAME}",
                file=sys.stderr,
                flush=True,
            )
            self._wait_subscriber()
            self._start_dask()
            print(
                f"walker service: ready, scheduler {self._scheduler_address}",
                file=sys.stderr,
                flush=True,
            )
            return self._loop()
        except (bus.BusError, zmq.ZMQError) as exc:
            print(f"walker service: error: {exc}", file=sys.stderr)
            return 2
        finally:
            self._shutdown(ctx)
            lock.close()

    def _open_sockets(self, ctx: zmq.Context[Any]) -> tuple[str, str]:
        """Bind the jobs ROUTER and the events XPUB (CURVE servers when the
        config has a secret); their bound endpoints."""
        cfg = self.config
        curve = (
            bus.load_curve_server(cfg.curve_secret, cfg.curve_clients) if cfg.curve_secret else None
        )
        if curve is not None and curve.clients_dir is not None:
            from zmq.auth.thread import ThreadAuthenticator

            # one authenticator per context admits the listed clients on both sockets
            self._auth = ThreadAuthenticator(ctx)
            self._auth.start()
            self._auth.configure_curve(domain="*", location=str(curve.clients_dir))
        self.router = ctx.socket(zmq.ROUTER)
        self.router.linger = 0
        bus.limit_inbound(self.router, MAX_REQUEST_BYTES)
        # the bus's one way to bind: local only unless CURVE, ipc files 0600,
        # never over a live socket or a file that is not one
        jobs = bus._bind(self.router, cfg.jobs_endpoint, curve)
        self.pub, events = bus.make_event_publisher(ctx, cfg.events_endpoint, curve)
        return jobs, events

    def _wait_subscriber(self) -> None:
        deadline = time.monotonic() + self.config.wait_subscriber_s
        while time.monotonic() < deadline and not self._stop:
            if self.pub.poll(50) and bus.drain_subscriptions(self.pub):
                break

    def _start_dask(self) -> None:
        from distributed import Client, LocalCluster

        from services.walker_task import PROGRESS_TOPIC, WalkerWorkerSetup

        cfg = self.config
        if not cfg.verbose:
            # Dask logs every start and stop at INFO; a service says what matters itself
            logging.getLogger("distributed").setLevel(logging.WARNING)
        self.cluster = None
        if cfg.scheduler:
            address = cfg.scheduler
        else:
            self.cluster = LocalCluster(  # type: ignore[no-untyped-call]
                n_workers=cfg.workers,
                threads_per_worker=cfg.threads_per_worker,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
                local_directory=str(cfg.state_dir / "dask"),
            )
            address = self.cluster.scheduler_address
        # one code path: a client of a scheduler, ours or theirs
        self.client = Client(address, set_as_default=False)  # type: ignore[no-untyped-call]
        self._scheduler_address = str(address)
        self.client.register_plugin(WalkerWorkerSetup(), name=WalkerWorkerSetup.name)
        self.client.subscribe_topic(PROGRESS_TOPIC, self._on_worker_event)  # type: ignore[no-untyped-call]

    def _shutdown(self, ctx: zmq.Context[Any]) -> None:
        try:
            self._publish(self._status("ended"))
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass
        client = getattr(self, "client", None)
        if client is not None:
            try:
                client.close(timeout=5)
            except Exception:  # noqa: BLE001
                log.debug("closing the Dask client failed", exc_info=True)
        cluster = getattr(self, "cluster", None)
        if cluster is not None:
            try:
                cluster.close(timeout=10)
            except Exception:  # noqa: BLE001
                log.debug("closing the local cluster failed", exc_info=True)
        self.journal.close()
        auth = getattr(self, "_auth", None)
        if auth is not None:
            auth.stop()
        ctx.destroy(linger=0)

    def _loop(self) -> int:
        next_beat = 0.0
        while not self._stop:
            if self.router.poll(int(POLL_S * 1000)):
                self._requests()
            self._worker_events()
            self._finished()
            self._fill()
            now = time.monotonic()
            if now >= next_beat:
                bus.drain_subscriptions(self.pub)  # the XPUB's queue of them stays short
                self._publish(self._status("running"))
                next_beat = now + self.config.heartbeat_s
        return 0

    # ------------------------------------------------------------ publishing

    def _publish(self, event: schemas.WalkerEvent) -> None:
        self.pub.send_multipart([event.type.encode(), event.to_bytes()], flags=zmq.NOBLOCK)

    def _status(self, state: str) -> schemas.WalkerStatus:
        counts = self.journal.counts()
        workers = 0
        client = getattr(self, "client", None)
        if client is not None:
            try:
                workers = len(client.scheduler_info().get("workers", {}))
            except Exception:  # noqa: BLE001 - the count is informative only
                workers = 0
        return schemas.WalkerStatus(
            state=state,  # type: ignore[arg-type]
            time=time.time(),
            uptime_s=time.monotonic() - self._t0,
            interval_s=self.config.heartbeat_s,
            scheduler=self._scheduler_address,
            workers=workers,
            accepted=counts["accepted"],
            running=counts["running"],
            done=counts["done"],
            failed=counts["failed"],
            in_flight=len(self._active),
        )

    # --------------------------------------------------------------- requests

    def _requests(self) -> None:
        for _ in range(100):
            try:
                parts = self.router.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return
            if len(parts) < 3 or parts[1] != b"":
                continue  # not a REQ envelope: nobody to answer
            envelope, body = parts[:2], parts[2:]
            try:
                if len(body) != 2:
                    raise schemas.SchemaError(f"request has {len(body)} parts, expected 2")
                request = schemas.decode_walker_request(body[0], body[1])
                reply = self._handle(request)
            except schemas.SchemaError as exc:
                reply = schemas.WalkerReply(ok=False, error=str(exc)[:3000])
            self.router.send_multipart([*envelope, TOPIC_REPLY, self._fit(reply)])

    def _fit(self, reply: schemas.WalkerReply) -> bytes:
        """The reply's JSON, jobs dropped from the front until it fits the
        decoders' size limit."""
        limit = schemas.MAX_JSON_BYTES
        data = reply.to_bytes()
        jobs = list(reply.jobs)
        while len(data) > limit and jobs:
            jobs = jobs[max(1, len(jobs) // 8) :]
            data = reply.model_copy(update={"jobs": jobs}).to_bytes()
        return data

    def _handle(
        self, request: schemas.WalkerSubmit | schemas.WalkerJobsQuery
    ) -> schemas.WalkerReply:
        if isinstance(request, schemas.WalkerJobsQuery):
            if request.ids is not None:
                rows = self.journal.get_many(request.ids)
            else:
                rows = self.journal.recent(request.limit)
            infos = [r.info() for r in rows]
        else:
            infos = [self._accept(spec) for spec in request.jobs]
        return schemas.WalkerReply(jobs=infos, counts=self.journal.counts())  # type: ignore[arg-type]

    def _out_dir(self, spec: schemas.WalkerJobSpec, key: str) -> str:
        root = Path(spec.out).expanduser().resolve() if spec.out else self.config.results_dir
        stem = _stem(spec.video)
        for name in (stem, f"{stem}-{key[:10]}", f"{stem}-{key}"):
            candidate = str(root / name)
            taken = self.journal.out_taken(candidate)
            if taken == key or (taken is None and not os.path.lexists(candidate)):
                return candidate
        raise schemas.SchemaError(f"no free result directory for {spec.video} under {root}")

    def _accept(self, spec: schemas.WalkerJobSpec) -> schemas.WalkerJobInfo:
        video = str(Path(spec.video).expanduser().resolve())
        spec = spec.model_copy(update={"video": video})
        try:
            key = content_key(video, spec.settings)
        except OSError as exc:
            key = unreadable_key(video, spec.settings)
            error = f"cannot read {video}: {exc.strerror or exc}"
            row = self.journal.insert(
                key=key,
                video=video,
                out=self._out_dir(spec, key),
                settings=spec.settings,
                state="failed",
                code="unreadable",
                error=error,
                events=2,
            )
            self._publish(self._accepted(row, 1))
            self._publish(
                schemas.WalkerFailed(
                    job_id=row.job_id, seq=2, time=time.time(), code="unreadable", error=error
                )
            )
            return row.info()
        existing = self.journal.reusable(key)
        if existing is not None:
            return existing.info(existing=True)
        row = self.journal.insert(
            key=key, video=video, out=self._out_dir(spec, key), settings=spec.settings, events=1
        )
        self._publish(self._accepted(row, 1))
        return row.info()

    @staticmethod
    def _accepted(row: JobRow, seq: int) -> schemas.WalkerAccepted:
        return schemas.WalkerAccepted(
            job_id=row.job_id, seq=seq, time=time.time(), video=row.video, out=row.out, key=row.key
        )

    # ---------------------------------------------------------------- Dask

    def _fill(self) -> None:
        """Hand journaled jobs to Dask, oldest first, up to ``max_in_flight``."""
        room = self.config.max_in_flight - len(self._active)
        if room <= 0:
            return
        from services.walker_task import run_capture

        for row in self.journal.pending(room, exclude=self._active):
            if result_is_complete(row.out, row.key):
                # an earlier run renamed its result into place, then the
                # service died before it could mark the job done
                self._mark_done(row, {"status": "done", "out": row.out, "reused": True}, 0)
                continue
            future = self.client.submit(
                run_capture,
                row.job_id,
                row.key,
                row.video,
                row.out,
                row.settings.model_dump(),
                key=f"walker-capture-{row.job_id}",
                pure=False,
                retries=self.config.retries,
            )
            self._active[row.job_id] = _Active(row=row, future=future, attempt=row.attempts)
            job_id = row.job_id
            future.add_done_callback(lambda _f, j=job_id: self._done.put(j))  # type: ignore[no-untyped-call]

    def _on_worker_event(self, event: Any) -> None:
        """Dask's thread: a worker's message, ``(timestamp, msg)``."""
        msg = event[1] if isinstance(event, tuple) and len(event) == 2 else event
        if not isinstance(msg, dict):
            return
        try:
            self._inbox.put_nowait(msg)
        except queue.Full:
            self.dropped_progress += 1

    def _worker_events(self) -> None:
        for _ in range(1000):
            try:
                msg = self._inbox.get_nowait()
            except queue.Empty:
                return
            try:
                self._worker_event(msg)
            except (KeyError, TypeError, ValueError) as exc:
                log.warning("bad worker message %r: %s", msg, exc)

    def _worker_event(self, msg: dict[str, Any]) -> None:
        active = self._active.get(str(msg.get("job_id")))
        if active is None:
            return  # a job already finished (or not ours any more)
        run_id = str(msg["run_id"])
        if run_id in active.stale_runs:
            return
        if msg.get("kind") == "started":
            if active.run_id is not None:
                active.stale_runs.add(active.run_id)
            active.run_id, active.last = run_id, (-1, -1)
            active.attempt += 1
            seq = self.journal.next_seq(
                active.row.job_id, durable=False, state="running", attempts_plus=1
            )
            self._publish(
                schemas.WalkerStarted(
                    job_id=active.row.job_id,
                    seq=seq,
                    time=time.time(),
                    attempt=active.attempt,
                    worker=str(msg["worker"])[:200] or "?",
                    host=str(msg["host"])[:200] or "?",
                    pid=int(msg["pid"]),
                )
            )
            return
        if run_id != active.run_id:
            return
        position = (int(msg["stage_index"]), int(msg["frames_done"]))
        if position < active.last:
            return  # late: never publish progress going backwards
        active.last = position
        fraction = float(msg["fraction"])
        elapsed = float(msg["elapsed_s"])
        eta = elapsed * (1.0 - fraction) / fraction if fraction > 0.0 else None
        seq = self.journal.next_seq(active.row.job_id, durable=False)
        self._publish(
            schemas.WalkerProgress(
                job_id=active.row.job_id,
                seq=seq,
                time=time.time(),
                attempt=max(active.attempt, 1),
                stage=str(msg["stage"])[:64],
                stage_index=position[0],
                stages=int(msg["stages"]),
                frames_done=position[1],
                frames_total=int(msg["frames_total"]),
                fraction=min(max(fraction, 0.0), 1.0),
                elapsed_s=max(elapsed, 0.0),
                eta_s=eta,
            )
        )

    def _finished(self) -> None:
        while True:
            try:
                job_id = self._done.get_nowait()
            except queue.Empty:
                return
            # progress the worker sent before it returned goes out first
            self._worker_events()
            active = self._active.pop(job_id, None)
            if active is None:
                continue
            future = active.future
            if future.status == "finished":
                outcome = future.result()
                started = outcome.get("started")
                if isinstance(started, dict) and started.get("run_id") != active.run_id:
                    self._active[job_id] = active  # a start we had not heard of
                    self._worker_event(started)
                    self._active.pop(job_id)
                if outcome.get("status") == "done":
                    self._mark_done(active.row, outcome, active.attempt)
                else:
                    self._mark_failed(
                        active.row,
                        str(outcome.get("code", "internal")),
                        str(outcome.get("error", "?")),
                        active.attempt,
                    )
            elif future.status == "error":
                exc = future.exception()
                name = type(exc).__name__
                code = "worker" if name == "KilledWorker" else "internal"
                text = (
                    f"Dask gave up on the job: workers died while running it ({exc})"
                    if code == "worker"
                    else f"{name}: {exc} (after {self.config.retries} retries)"
                )
                self._mark_failed(active.row, code, text, active.attempt)
            # cancelled (scheduler lost, shutting down): it stays pending in
            # the journal and is handed to Dask again by _fill
            future.release()

    def _mark_done(self, row: JobRow, outcome: dict[str, Any], attempts: int) -> None:
        meta = Path(row.out) / "meta.json"
        names = ("frames", "fps", "period_frames", "phase")
        summary: dict[str, Any] = {k: outcome[k] for k in names if k in outcome}
        if len(summary) < 4:
            from services.walker_task import result_summary

            summary = result_summary(Path(row.out))
        seconds = outcome.get("seconds")
        seq = self.journal.next_seq(
            row.job_id, state="done", result={**summary, "seconds": seconds}
        )
        self._publish(
            schemas.WalkerResult(
                job_id=row.job_id,
                seq=seq,
                time=time.time(),
                out=row.out,
                meta=str(meta),
                cached=bool(outcome.get("reused", False)),
                attempts=attempts,
                seconds=seconds,
                **summary,
            )
        )

    def _mark_failed(self, row: JobRow, code: str, error: str, attempts: int) -> None:
        if code not in ("unreadable", "capture", "worker", "internal"):
            code = "internal"
        error = error[:3900]
        seq = self.journal.next_seq(row.job_id, state="failed", code=code, error=error)
        self._publish(
            schemas.WalkerFailed(
                job_id=row.job_id,
                seq=seq,
                time=time.time(),
                code=code,  # type: ignore[arg-type]
                error=error,
                attempts=attempts,
            )
        )


# ---------------------------------------------------------------------- CLI


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``walker service``."""
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=os.environ.get("FINGERMOUSE_WALKER_SCHEDULER") or None,
        help="Dask scheduler of an existing cluster (tcp://HOST:8786); default: start a "
        "local cluster",
    )
    parser.add_argument(
        "--workers", type=int, default=2, help="worker processes of the local cluster (default 2)"
    )
    parser.add_argument(
        "--state-dir",
        type=Path,
        default=None,
        help="journal and default results (default $XDG_STATE_HOME/fingermouse/walker)",
    )
    parser.add_argument(
        "--results", type=Path, default=None, help="default result directory (STATE/results)"
    )
    parser.add_argument("--jobs", metavar="ENDPOINT", default=None, help="jobs socket endpoint")
    parser.add_argument("--events", metavar="ENDPOINT", default=None, help="events endpoint")
    parser.add_argument(
        "--retries", type=int, default=2, help="Dask retries of a task that raised (default 2)"
    )
    parser.add_argument(
        "--max-in-flight", type=int, default=64, help="jobs handed to Dask at once (default 64)"
    )
    parser.add_argument("--heartbeat", type=float, default=1.0, help="walker.status period, s")
    parser.add_argument(
        "--wait-subscriber",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds for a first subscriber before starting",
    )
    parser.add_argument(
        "--curve-secret",
        metavar="SERVER.key_secret",
        default=None,
        help="CURVE: the service's secret certificate (zmq.auth); required to listen on a "
        "non-local endpoint",
    )
    parser.add_argument(
        "--curve-clients",
        metavar="DIR",
        default=None,
        help="CURVE: directory of the public certificates of the clients admitted",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log more")


def config_from_args(args: argparse.Namespace) -> ServiceConfig:
    state = state_dir(args.state_dir)
    results = (args.results or state / "results").expanduser().resolve()
    results.mkdir(parents=True, exist_ok=True)
    return ServiceConfig(
        state_dir=state,
        results_dir=results,
        jobs_endpoint=args.jobs or bus.default_endpoint(JOBS_NAME),
        events_endpoint=args.events or bus.default_endpoint(EVENTS_NAME),
        scheduler=args.scheduler,
        workers=max(1, args.workers),
        retries=max(0, args.retries),
        max_in_flight=max(1, args.max_in_flight),
        heartbeat_s=max(0.05, args.heartbeat),
        wait_subscriber_s=max(0.0, args.wait_subscriber),
        verbose=bool(args.verbose),
        curve_secret=args.curve_secret,
        curve_clients=args.curve_clients,
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``walker service`` until SIGINT or SIGTERM; the exit status."""
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    try:
        config = config_from_args(args)
    except (bus.BusError, OSError) as exc:
        print(f"walker service: error: {exc}", file=sys.stderr)
        return 2
    service = WalkerService(config)
    signal.signal(signal.SIGTERM, service.stop)
    signal.signal(signal.SIGINT, service.stop)
    return service.run()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="walker service", description=__doc__.splitlines()[0])
    add_cli_arguments(parser)
    return run_cli(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
