"""Worker processes: ``wsweep worker --procs N`` starts N of them on one machine, supervised.

Each process opens its own Zenoh session (processes are started with the
``spawn`` method, so nothing forks after ``zenoh.open``), declares its
liveliness token and runs :class:`worker.loop.Worker`.  The parent only
supervises: it restarts a child that died, and on Ctrl-C or SIGTERM lets every
child finish the job in hand, send its outcomes and hand back what it had not
started.  A second Ctrl-C stops at once (the coordinator re-leases the jobs).
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
from dataclasses import dataclass

import zenoh

from wire.backoff import compute_backoff
from wire.zconf import ZenohOptions
from worker.loop import EXIT_TIME_LIMIT, Stats, Worker

log = logging.getLogger("wsweep.worker")


@dataclass(frozen=True)
class WorkerSettings:
    """What every worker process of a pool is told."""

    zenoh: ZenohOptions
    max_jobs: int | None = None
    idle_exit: float | None = None
    log_level: int = logging.INFO


def run_worker(settings: WorkerSettings, watch_parent: int | None = None) -> Stats:
    """Run one worker in this process until it is stopped, idle or done."""
    logging.basicConfig(level=settings.log_level, format="%(asctime)s %(name)s[%(process)d] %(message)s")
    where = ", ".join(settings.zenoh.connect) or "a router found by scouting"
    log.info("connecting to %s", where)
    with zenoh.open(settings.zenoh.to_config()) as session:
        worker = Worker(session, max_jobs=settings.max_jobs, idle_exit=settings.idle_exit)
        _stop_on_signals(worker)
        if watch_parent is not None:
            threading.Thread(target=_watch_parent, args=(worker, watch_parent), daemon=True).start()
        log.info("worker %s started", worker.id)
        stats = worker.run()
        log.info("worker %s stopped: %d done, %d failed", worker.id, stats.done, stats.failed)
        return stats


def run_pool(settings: WorkerSettings, procs: int, parent: int | None = None) -> int:
    """Run ``procs`` worker processes until they stop; returns an exit status.

    Each worker is a child process, even when there is one: a child that gave up on a job
    past its time limit (:data:`worker.loop.EXIT_TIME_LIMIT`) is replaced at once, one that
    died otherwise after a backoff.  ``parent``: stop (gracefully) when that process is gone.
    """
    ctx = multiprocessing.get_context("spawn")
    stopping = threading.Event()
    children: list[multiprocessing.Process] = []

    def start() -> multiprocessing.Process:
        child = ctx.Process(target=run_worker, args=(settings, os.getpid()), name="wsweep-worker")
        child.start()
        return child

    def forward(signum: int, _frame: object) -> None:
        if stopping.is_set():  # second signal: stop now
            for child in children:
                if child.is_alive():
                    child.kill()
            return
        stopping.set()
        if signum != signal.SIGINT:  # a terminal's Ctrl-C reaches the children by itself
            for child in children:
                if child.is_alive() and child.pid:
                    os.kill(child.pid, signum)

    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    children = [start() for _ in range(procs)]
    restarts = 0
    while any(child.is_alive() for child in children):
        if parent is not None and os.getppid() != parent and not stopping.is_set():
            log.warning("parent process %d gone; stopping", parent)
            forward(signal.SIGTERM, None)
        for k, child in enumerate(children):
            child.join(timeout=0.2)
            if child.exitcode == EXIT_TIME_LIMIT and not stopping.is_set():
                log.warning("worker process %d gave up on a job past its time limit; starting a fresh one",
                            child.pid)
                children[k] = start()
            elif child.exitcode not in (None, 0) and not stopping.is_set() and settings.idle_exit is None:
                restarts += 1
                log.warning("worker process %d exited with %s; starting another", child.pid, child.exitcode)
                time.sleep(compute_backoff(restarts, cap=5.0))
                children[k] = start()
    return 0 if all(child.exitcode == 0 for child in children) else 1


def _stop_on_signals(worker: Worker) -> None:
    def handler(_signum: int, _frame: object) -> None:
        if worker.stopping.is_set():
            os._exit(130)
        log.info("stopping: finishing the job in hand (Ctrl-C again to stop at once)")
        worker.stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _watch_parent(worker: Worker, parent: int) -> None:
    """A pool's child stops (gracefully) when its parent is gone."""
    while not worker.stopping.wait(1.0):
        if os.getppid() != parent:
            log.warning("parent process %d gone; stopping", parent)
            worker.stop()
