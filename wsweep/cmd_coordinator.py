"""``wsweep coordinator``: the coordinator with its store, listening for workers and users."""

from __future__ import annotations

import argparse
import logging
import signal

from coordinator.service import Coordinator
from wire.zconf import add_zenoh_arguments, options_from_args
from wsweep.args import add_parent, add_verbosity, log_level, watch_parent

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "coordinator",
        help="run the coordinator: the store, the job queues and a Zenoh router",
        description="Run the coordinator: a Zenoh session in router mode (no separate router needed), "
        "the SQLite store and the job queues. Stop with Ctrl-C; start again on the same store to carry on.",
        epilog="example: wsweep coordinator --listen tcp/0.0.0.0:7447 --db sweeps.db",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--db", default="sweeps.db", metavar="FILE", help="the store file (created if missing)")
    parser.add_argument("--lease-seconds", type=float, default=30.0,
                        help="a lease not renewed for this long ends, and its job is queued again (default 30)")
    add_parent(parser)
    add_zenoh_arguments(parser)
    add_verbosity(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=log_level(args), format="%(asctime)s %(name)s %(message)s")
    options = options_from_args(args).with_defaults("router", [DEFAULT_LISTEN])
    coordinator = Coordinator(args.db, options, lease_seconds=args.lease_seconds)
    signal.signal(signal.SIGTERM, lambda *_: coordinator.stop())
    if args.parent is not None:
        watch_parent(args.parent, coordinator.stop)
    listen = ", ".join(options.listen)
    print(f"wsweep coordinator: store {args.db}, listening on {listen}", flush=True)
    for endpoint in options.listen:
        scheme, _, address = endpoint.partition("/")
        address = address.replace("0.0.0.0", "THIS-HOST").replace("[::]", "THIS-HOST")
        print(f"connect workers with:  wsweep worker --connect {scheme}/{address}", flush=True)
    try:
        coordinator.serve()
    except KeyboardInterrupt:
        coordinator.stop()
    return 0
