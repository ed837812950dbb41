"""``wsweep run``: the embedded default — coordinator, local workers and store in one command.

It is the distributed service on one machine, not a shortcut around it: the
coordinator listens on a free loopback port, the worker processes connect to it
over Zenoh, and the sweep is submitted and followed over Zenoh as
``wsweep submit --wait`` would.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing
import os
import socket
import sys
import threading

from coordinator.service import Coordinator
from wcore.validate import JobError
from wire.zconf import ZenohOptions
from worker.pool import WorkerSettings, run_worker
from wsweep.args import add_overrides, add_verbosity
from wsweep.client import RemoteService, ServiceError, connect
from wsweep.cmd_results import print_results
from wsweep.sweeps import read_config, submit, wait


def add_parser(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "run",
        help="run a sweep on this machine: coordinator, workers and store in one command",
        description="Run a sweep config on this machine: a coordinator on a free loopback port, N local worker "
        "processes and the store, all over Zenoh as in the distributed case. Shows progress, then the ranked "
        "tables. The store keeps everything; query it later with 'wsweep results latest --db FILE'.",
        epilog="example: wsweep run configs/paper-systematic.yaml --workers 2 --db sweeps.db",
    )
    parser.add_argument("config", metavar="CONFIG", help="the sweep config file (YAML)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local worker processes (default: one per core)")
    parser.add_argument("--db", default="sweeps.db", metavar="FILE", help="the store file (default sweeps.db)")
    parser.add_argument("--top", type=int, default=10, help="rows per table (default 10)")
    add_overrides(parser)
    add_verbosity(parser)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.workers < 1:
        raise JobError("--workers", f"must be >= 1, got {args.workers}")
    text, config = read_config(args.config, args.overrides)
    level = logging.DEBUG if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(asctime)s %(name)s[%(process)d] %(message)s")
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    coordinator = Coordinator(args.db, ZenohOptions(mode="router", listen=[endpoint], multicast_scouting=False))
    serving = threading.Thread(target=coordinator.serve, name="coordinator", daemon=True)
    serving.start()
    if not coordinator.ready.wait(30):
        raise JobError("--db", f"the coordinator did not start on {args.db!r}")
    settings = WorkerSettings(
        zenoh=ZenohOptions(mode="client", connect=[endpoint], multicast_scouting=False, wait_for_router=True),
        log_level=level,
    )
    ctx = multiprocessing.get_context("spawn")
    workers = [ctx.Process(target=run_worker, args=(settings, os.getpid()), name="wsweep-worker")
               for _ in range(args.workers)]
    for process in workers:
        process.start()
    try:
        with connect(ZenohOptions(mode="client", connect=[endpoint], multicast_scouting=False)) as session:
            remote = RemoteService(session)
            sweep_id = submit(remote, args.config, text, args.overrides)
            print(f"sweep {sweep_id} '{config.name}': {config.n_jobs} jobs on {args.workers} local workers, "
                  f"store {args.db}", flush=True)
            wait(remote, sweep_id, check=lambda: _check_workers(workers))
            print_results(remote.results(sweep_id), "F", args.top)
    except KeyboardInterrupt:
        print(f"\ninterrupted: the store {args.db} keeps the sweep; carry it on with "
              f"'wsweep coordinator --db {args.db}' and 'wsweep worker'", file=sys.stderr)
        raise
    finally:
        for process in workers:
            if process.is_alive():
                process.terminate()  # SIGTERM: the worker hands back what it holds and exits
        for process in workers:
            process.join(15)
        coordinator.stop()
        serving.join(15)
    return 0


def _check_workers(workers: list[multiprocessing.Process]) -> None:
    if not any(process.is_alive() for process in workers):
        codes = ", ".join(str(process.exitcode) for process in workers)
        raise ServiceError(f"every local worker process exited (exit codes {codes}); run with -v to see why")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
