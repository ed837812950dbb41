"""One worker: lease jobs, run them, send the outcomes until acknowledged.

A worker holds no state the service depends on.  Its jobs are leases in the
coordinator's store; its outcomes are kept in memory only until the
coordinator acknowledges them (after storing them), and re-sent until then.
If the worker dies, its liveliness token vanishes and its leases go back to
the queue.

:meth:`Worker.step` is one small step of the loop (send what is pending,
renew leases, lease more, run one job); :meth:`Worker.run` calls it until the
worker is told to stop, reaches ``max_jobs``, or has been idle ``idle_exit``
seconds.  Time is injectable for tests.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from wcore.job import Job, Result
from wsweep import protocol as p

log = logging.getLogger("wsweep.worker")

#: A batch of leases should hold about this many seconds of work (fewer round trips for tiny jobs,
#: no hoarding of long ones at the end of a sweep).
BATCH_SECONDS = 0.1
#: How long a query to the coordinator may take before it counts as unanswered.
QUERY_TIMEOUT = 10.0


def new_worker_id() -> str:
    return f"{socket.gethostname()[:40]}-{os.getpid()}-{uuid.uuid4().hex[:6]}"


@dataclass
class Held:
    """A leased job in hand."""

    lease: str
    job_id: int
    spec: Any


@dataclass
class Stats:
    done: int = 0
    failed: int = 0
    job_seconds: float = 0.0
    acks: dict[str, int] = field(default_factory=dict)


class Worker:
    """The loop of one worker process over an open Zenoh session."""

    def __init__(self, session: zenoh.Session, *, worker_id: str | None = None,
                 run_job: Callable[[Job], Result] | None = None, max_jobs: int | None = None,
                 idle_exit: float | None = None, clock: Callable[[], float] = time.monotonic):
        if run_job is None:
            from wcore.train import run_job
        self.session = session
        self.id = worker_id or new_worker_id()
        self.run_job = run_job
        self.max_jobs = max_jobs
        self.idle_exit = idle_exit
        self.clock = clock
        self.held: list[Held] = []  # leased, not started
        self.running: Held | None = None
        self.pending: list[dict[str, Any]] = []  # outcomes not yet acknowledged
        self.lease_seconds = 30.0
        self.stats = Stats()
        self.stopping = threading.Event()
        self.wake = threading.Event()
        self._lock = threading.Lock()  # guards self.held against the renewal thread
        self._idle_since = clock()
        self._next_poll = 0.0
        self._send_backoff = 0.0
        self._next_send = 0.0
        self._reported_unreachable = False

    # -- the loop -----------------------------------------------------------------

    def run(self) -> Stats:
        """Serve until stopped; on stop, finish sending outcomes and hand back unstarted leases."""
        token = self.session.liveliness().declare_token(p.worker_key(self.id))
        wake = self.session.declare_subscriber(p.KEY_WAKE, lambda _sample: self.wake.set())
        renewer = threading.Thread(target=self._renew_loop, name="lease-renewal", daemon=True)
        renewer.start()
        try:
            while self.step():
                pass
            self._shutdown()
        finally:
            self.stopping.set()
            wake.undeclare()
            token.undeclare()
        return self.stats

    def stop(self) -> None:
        self.stopping.set()
        self.wake.set()

    def step(self) -> bool:
        """One step.  Returns False when the worker should stop."""
        now = self.clock()
        if self.pending and now >= self._next_send:
            self._send_outcomes()
        if self.stopping.is_set():
            return False
        if self.max_jobs is not None and self.stats.done + self.stats.failed >= self.max_jobs:
            return False
        if not self.held and now >= self._next_poll:
            self._lease()
        if self.held:
            with self._lock:
                self.running = self.held.pop(0)
            self._execute(self.running)
            with self._lock:
                self.running = None
            self._idle_since = self.clock()
            if not self.held or len(self.pending) >= p.MAX_BATCH:
                self._next_send = 0.0
            return True
        if self.idle_exit is not None and now - self._idle_since >= self.idle_exit and not self.pending:
            return False
        wait = max(0.0, min(self._next_poll, self._next_send if self.pending else float("inf")) - now)
        self.wake.wait(min(wait, 1.0))
        if self.wake.is_set():
            self.wake.clear()
            self._next_poll = 0.0
        return True

    # -- the protocol ---------------------------------------------------------------

    def _query(self, key: str, message: dict[str, Any]) -> dict[str, Any] | None:
        """One request to the coordinator: its reply, or None if none came (coordinator away)."""
        replies = self.session.get(
            key, payload=p.encode(message), congestion_control=zenoh.CongestionControl.BLOCK,
            timeout=QUERY_TIMEOUT,
        )
        for reply in replies:
            if reply.ok is not None:
                self._reported_unreachable = False
                return json.loads(reply.ok.payload.to_bytes())
            log.error("coordinator refused %s: %s", key, reply.err.payload.to_string())
            return {}
        if not self._reported_unreachable:
            log.warning("no coordinator answers on %s; retrying", key)
            self._reported_unreachable = True
        return None

    def _lease(self) -> None:
        average = self.stats.job_seconds / max(1, self.stats.done + self.stats.failed)
        want = 1 if average == 0 else max(1, min(p.MAX_BATCH, int(BATCH_SECONDS / average)))
        if self.max_jobs is not None:
            want = max(1, min(want, self.max_jobs - self.stats.done - self.stats.failed))
        reply = self._query(p.KEY_LEASE, {"worker": self.id, "max": want})
        if not reply:
            self._next_poll = self.clock() + 1.0
            return
        self.lease_seconds = float(reply.get("lease_seconds", self.lease_seconds))
        with self._lock:
            self.held = [Held(item["lease"], item["job_id"], item["job"]) for item in reply["leases"]]
        if not self.held:
            self._next_poll = self.clock() + float(reply.get("retry_after", 1.0))

    def _execute(self, held: Held) -> None:
        started = time.perf_counter()
        try:
            result = self.run_job(Job.from_dict(held.spec))
            outcome = {"lease": held.lease, "job_id": held.job_id, "result": result.to_dict()}
            self.stats.done += 1
        except Exception:
            error = traceback.format_exc()[-p.MAX_ERROR_TEXT:]
            log.warning("job %d failed: %s", held.job_id, error.strip().splitlines()[-1])
            outcome = {"lease": held.lease, "job_id": held.job_id, "error": error}
            self.stats.failed += 1
        self.stats.job_seconds += time.perf_counter() - started
        self.pending.append(outcome)

    def _send_outcomes(self) -> None:
        batch = self.pending[: p.MAX_BATCH]
        reply = self._query(p.KEY_RESULT, {"worker": self.id, "outcomes": batch})
        if reply is None or "acks" not in reply:
            self._send_backoff = min(5.0, max(0.2, self._send_backoff * 2))
            self._next_send = self.clock() + self._send_backoff
            return
        self._send_backoff = 0.0
        for ack in reply["acks"]:
            self.stats.acks[ack["status"]] = self.stats.acks.get(ack["status"], 0) + 1
        del self.pending[: len(batch)]

    def _renew_loop(self) -> None:
        """Renew the leases in hand every third of a lease, also while a long job runs."""
        while not self.stopping.wait(self.lease_seconds / 3):
            with self._lock:
                leases = [h.lease for h in self.held] + ([self.running.lease] if self.running else [])
            if not leases:
                continue
            reply = self._query(p.KEY_RENEW, {"worker": self.id, "leases": leases[: p.MAX_BATCH]})
            lost = set(reply.get("lost", [])) if reply else set()
            if lost:
                log.warning("%d lease(s) lost to the coordinator; dropping them", len(lost))
                with self._lock:
                    self.held = [h for h in self.held if h.lease not in lost]

    def _shutdown(self, patience: float = 10.0) -> None:
        """Hand back unstarted leases; send pending outcomes for up to ``patience`` seconds."""
        with self._lock:
            unstarted, self.held = [h.lease for h in self.held], []
        if unstarted:
            self._query(p.KEY_RELEASE, {"worker": self.id, "leases": unstarted})
        give_up = self.clock() + patience
        while self.pending and self.clock() < give_up:
            self._send_outcomes()
            if self.pending:
                time.sleep(min(self._send_backoff, max(0.0, give_up - self.clock())))
        if self.pending:
            log.warning("%d outcome(s) not acknowledged; their jobs will be re-leased", len(self.pending))
