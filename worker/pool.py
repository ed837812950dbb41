"""Worker processes: ``wsweep worker --procs N`` starts N of them on one machine, supervised.

Each process opens its own Zenoh session (processes are started with the
``spawn`` method, so nothing forks after ``zenoh.open``), declares its
liveliness token and runs :class:`worker.loop.Worker`.  Its :class:`Pool` only
supervises: it restarts a child that died, and on Ctrl-C or SIGTERM lets every
child finish the job in hand, send its outcomes and hand back what it had not
started.  A second Ctrl-C stops at once (the coordinator re-leases the jobs).
``wsweep worker`` supervises from a process of its own (:func:`run_pool`);
``wsweep run`` from a thread of its own process (:class:`wsweep.cluster.LocalCluster`).
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import threading
import time
from dataclasses import dataclass

import zenoh

from wire.backoff import compute_backoff
from wire.zconf import ZenohOptions
from worker.loop import BATCH_SECONDS, EXIT_TIME_LIMIT, Stats, Worker

log = logging.getLogger("wsweep.worker")


@dataclass(frozen=True)
class WorkerSettings:
    """What every worker process of a pool is told."""

    zenoh: ZenohOptions
    max_jobs: int | None = None
    idle_exit: float | None = None
    batch_seconds: float = BATCH_SECONDS
    log_level: int = logging.INFO


def run_worker(settings: WorkerSettings, watch_parent: int | None = None) -> Stats:
    """Run one worker in this process until it is stopped, idle or done."""
    logging.basicConfig(level=settings.log_level, format="%(asctime)s %(name)s[%(process)d] %(message)s")
    where = ", ".join(settings.zenoh.connect) or "a router found by scouting"
    log.info("connecting to %s", where)
    # numba and the kernel load while Zenoh connects (it lets go of the GIL while it waits); the
    # Worker's own import of wcore.train waits for this one
    threading.Thread(target=importlib.import_module, args=("wcore.train",), name="load-kernel", daemon=True).start()
    with zenoh.open(settings.zenoh.to_config()) as session:
        worker = Worker(session, max_jobs=settings.max_jobs, idle_exit=settings.idle_exit,
                        batch_seconds=settings.batch_seconds)
        _stop_on_signals(worker)
        if watch_parent is not None:
            threading.Thread(target=_watch_parent, args=(worker, watch_parent), daemon=True).start()
        log.info("worker %s started", worker.id)
        stats = worker.run()
        log.info("worker %s stopped: %d done, %d failed", worker.id, stats.done, stats.failed)
        return stats


def _child(settings: WorkerSettings, parent: int, own_session: bool) -> None:
    """A pool's worker process. ``own_session``: first leave the parent's session, so that a terminal's
    Ctrl-C goes to the parent alone (which stops its children in order). It ends without the
    interpreter's teardown (numba's takes 0.1-0.2 s): its session is closed and its log flushed."""
    if own_session:
        os.setsid()
    run_worker(settings, parent)
    logging.shutdown()
    os._exit(0)


class Pool:
    """``procs`` worker processes, each a child process even when there is one: :meth:`supervise`
    replaces a child that gave up on a job past its time limit (:data:`worker.loop.EXIT_TIME_LIMIT`)
    at once, one that died otherwise after a backoff.

    ``own_sessions``: the children leave this process's session (see :func:`_child`).
    """

    def __init__(self, settings: WorkerSettings, procs: int, own_sessions: bool = False):
        self.settings = settings
        self.procs = procs
        self.own_sessions = own_sessions
        self.stopping = threading.Event()
        self.ended = threading.Event()  # supervise() returned: every child has exited for good
        self.children: list[multiprocessing.Process] = []
        self._restarts = 0  # children replaced after dying otherwise than past a time limit
        self._ctx = multiprocessing.get_context("spawn")

    def start(self) -> None:
        self.children = [self._start() for _ in range(self.procs)]

    def _start(self) -> multiprocessing.Process:
        child = self._ctx.Process(target=_child, args=(self.settings, os.getpid(), self.own_sessions),
                                  name="wsweep-worker")
        child.start()
        return child

    def supervise(self, parent: int | None = None) -> int:
        """Keep the children going until every one has exited; returns an exit status.

        ``parent``: stop (gracefully) when that process is gone.
        """
        while True:
            # Taken first: a child that exits after this is still waited for, and replaced next time.
            alive = [child.sentinel for child in self.children if child.exitcode is None]
            if not self._replace_exited() and not alive:
                break
            multiprocessing.connection.wait(alive, timeout=1.0)  # until a child exits, or a second passes
            if parent is not None and os.getppid() != parent and not self.stopping.is_set():
                log.warning("parent process %d gone; stopping", parent)
                self.stop(signal.SIGTERM)
        self.ended.set()
        return 0 if all(child.exitcode == 0 for child in self.children) else 1

    def _replace_exited(self) -> bool:
        """Start a fresh process for each child to be replaced; returns whether any was."""
        replaced = False
        for k, child in enumerate(self.children):
            if child.exitcode in (None, 0) or self.stopping.is_set():
                continue
            if child.exitcode == EXIT_TIME_LIMIT:
                log.warning("worker process %d gave up on a job past its time limit; starting a fresh one", child.pid)
            elif self.settings.idle_exit is None:
                self._restarts += 1
                log.warning("worker process %d exited with %s; starting another", child.pid, child.exitcode)
                time.sleep(compute_backoff(self._restarts, cap=5.0))
            else:
                continue
            self.children[k] = self._start()
            replaced = True
        return replaced

    def stop(self, forward: int | None = signal.SIGTERM) -> None:
        """Let every child finish the job in hand and hand back the rest: send it ``forward`` (None: it
        got the signal itself, as a terminal's Ctrl-C); a second stop kills the children."""
        if self.stopping.is_set():
            self.kill()
            return
        self.stopping.set()
        if forward is not None:
            for child in self.children:
                if child.exitcode is None and child.pid:
                    os.kill(child.pid, forward)

    def kill(self) -> None:
        for child in self.children:
            if child.exitcode is None:
                child.kill()


def run_pool(settings: WorkerSettings, procs: int, parent: int | None = None) -> int:
    """Run ``procs`` worker processes until they stop; returns an exit status.

    ``parent``: stop (gracefully) when that process is gone.
    """
    pool = Pool(settings, procs)

    def forward(signum: int, _frame: object) -> None:
        pool.stop(None if signum == signal.SIGINT else signum)  # a terminal's Ctrl-C reaches the children by itself

    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    pool.start()
    return pool.supervise(parent)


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
