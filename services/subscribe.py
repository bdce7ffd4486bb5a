"""``fingermouse subscribe ENDPOINT``: print the events of a running ``fingermouse serve``.

One JSON object per line and per event (``docs/protocol.md``); the ``type``
field says which topic it came from. ``--topic`` may be repeated (default:
every topic except ``status``).
"""

from __future__ import annotations

import argparse
import sys

from services.schemas import EVENT_TOPICS

#: topics printed when none is asked for: everything but the heartbeat
DEFAULT_PRINTED = tuple(t for t in EVENT_TOPICS if t != "status")


def add_cli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("endpoint", metavar="ENDPOINT", help="events endpoint of the worker")
    parser.add_argument(
        "--topic",
        action="append",
        choices=EVENT_TOPICS,
        help=f"topic to print, repeatable (default: {', '.join(DEFAULT_PRINTED)})",
    )
    parser.add_argument("--count", type=int, default=None, metavar="N", help="stop after N events")
    parser.add_argument(
        "--until-end", action="store_true", help="stop when the worker reports the end of stream"
    )
    parser.add_argument(
        "--timeout", type=float, default=None, metavar="S", help="stop after S s without an event"
    )
    parser.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="re-open the connection after S s without any message (default %(default)s)",
    )
    parser.add_argument(
        "--server-key", metavar="CERT", help="the server's CURVE public certificate (zmq.auth)"
    )
    parser.add_argument(
        "--client-secret",
        metavar="CERT",
        help="this client's CURVE secret certificate (for servers with --curve-clients)",
    )


def run_cli(args: argparse.Namespace) -> int:
    import zmq

    from services.bus import BusError
    from services.client import Subscriber

    topics = args.topic or list(DEFAULT_PRINTED)
    n = 0
    try:
        with Subscriber(
            args.endpoint,
            topics=topics,
            idle_timeout=args.timeout,
            until_end=args.until_end,
            heartbeat_timeout=getattr(args, "heartbeat_timeout", 3.0),
            server_key=args.server_key,
            client_secret=args.client_secret,
        ) as sub:
            for event in sub:
                sys.stdout.write(event.model_dump_json() + "\n")
                sys.stdout.flush()
                n += 1
                if args.count is not None and n >= args.count:
                    break
    except (BusError, zmq.ZMQError) as exc:
        print(f"fingermouse subscribe: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. piped into head
        return 0
    return 0
