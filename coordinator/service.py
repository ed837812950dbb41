"""The coordinator: one Zenoh session (router mode), the store, and the queues.

Zenoh delivers queries and liveliness changes on its own threads; the
callbacks only put them in :attr:`Coordinator.inbox`.  One thread — the one
that calls :meth:`Coordinator.serve` — takes them out one at a time, handles
each against the store, replies and finishes the query.  So the store has one
writer.  A lease, renewal or release is one transaction; result messages
waiting together (up to :data:`GROUP_COMMIT`) are stored in one transaction,
each message in a savepoint of its own, and each is answered only after that
commits: one fsync serves them all, and nothing is acknowledged before it is
durable.  Between messages the same thread ends lapsed leases and advances
sweeps (:meth:`tick`).

What the coordinator promises against faults and hostile peers:

- Time is the wall clock at start plus the monotonic clock since (a jump of the
  system clock moves no deadline).  A lease lapses only when no renewal of it
  can still be waiting: the cutoff is the arrival of the oldest message not yet
  handled, so a long handler never lapses leases whose renewals are queued.
- A lease's deadline is stored and survives a restart unchanged (restarts never
  stack grace); a lease whose worker shows no liveliness token within
  :data:`RECONNECT_GRACE` of a start lapses.
- Leases go only to workers whose liveliness token is alive, and results are
  taken only from them (others are told to retry).
- Any exception while advancing a sweep fails that sweep, with the error, and
  the coordinator and every other sweep carry on.
- An outcome refused for good under its sender's current lease fails that
  attempt with the reason (the job is retried or failed, visibly), so a worker
  can drop it; a result computed by another code version than its sweep's is
  refused so.
"""

from __future__ import annotations

import collections
import ctypes
import gc
import json
import logging
import math
import queue
import threading
import time
import traceback
from collections.abc import Callable
from types import ModuleType
from typing import Any

import zenoh

from coordinator import ga_driver, grid_driver
from coordinator.documents import job_document, status_document, sweep_report
from coordinator.lifecycle import SweepState
from coordinator.store import CoordinatorLock, GridPoints, Store, StoreError
from wcore import codec
from wcore.job import Job
from wcore.sweep import SweepConfig, parse_sweep, parse_sweep_text
from wcore.validate import JobError
from wire import protocol as p
from wire.zconf import ZenohOptions

log = logging.getLogger("wsweep.coordinator")

#: Zenoh clients retry a lost router every 1 to 4 s: after a start, a lease whose worker shows no
#: liveliness token for this long lapses.
RECONNECT_GRACE = 10.0
#: Result messages waiting together are stored in one transaction, up to this many.
GROUP_COMMIT = 32
#: How soon a worker whose liveliness token is not seen yet should ask again for leases.
UNSEEN_RETRY = 0.2
#: Parsed jobs kept for checking results against (:meth:`Coordinator._job_of`): one per sweep, method and
#: scoring of the test; past this many, the coordinator starts afresh (each costs ~50 us to parse again).
MAX_SHAPE_JOBS = 1024


#: Container objects (dicts, lists, ...) made, less those freed, between two young collections of
#: Python's garbage collector in a coordinator process (Python's default: 700): see collect_garbage_rarely.
GC_YOUNG = 20_000


def collect_garbage_rarely() -> None:
    """Run the garbage collector once every :data:`GC_YOUNG` container objects the process keeps, not 700.

    A result message of ``MAX_BATCH`` results is some 1 300 dicts and lists once read, and as
    many again while it is checked and stored, all freed by their reference counts once it is
    answered: nearly all of a coordinator's garbage is of that kind, and none of it needs the
    collector.  At Python's default each such message ran young collections; the message's
    objects they found alive were promoted, and their numbers brought full collections, each
    walking every object of the process: 1.2 % of a coordinator's CPU fed paper-size results
    (``bench/cluster.py``, 8 cores of 1 ms jobs: 820 collections in 12.6 CPU seconds), and a
    sixth of it where the sender's objects share the heap (``bench/service.py cost``).  At
    ``GC_YOUNG`` a message is answered before a collection sees it (none in that run), and a
    cycle (none is made on the way of a message) is still collected, thousands of messages later.
    """
    gc.set_threshold(GC_YOUNG, *gc.get_threshold()[1:])


#: A coordinator process's C allocator (glibc's ``mallopt``): blocks up to MMAP_THRESHOLD bytes come
#: from its heap, not from mappings of their own, and up to TRIM_THRESHOLD bytes freed at the heap's
#: top are kept for the next message rather than given back (see keep_freed_memory).
MMAP_THRESHOLD = 8 * 1024 * 1024
TRIM_THRESHOLD = 32 * 1024 * 1024
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h


def keep_freed_memory() -> bool:
    """Keep the memory a result message frees for the next one; True if the C library took it.

    A message of ``MAX_BATCH`` paper-size results is a 1.5 MB payload, then its results' tables
    decompressed (256 x 11-21 KB) and checked in chunks of 192 KB: several megabytes, all freed
    once it is answered.  At glibc's defaults a block over 128 KB (rising to the largest freed)
    is a fresh mapping, and more than twice that freed at the heap's top is handed back to the
    kernel, so each message faulted its pages in anew: two minor page faults a result stored
    (``bench/cluster.py``, 8 cores of 1 ms jobs: 79 000 in 6 s), their zeroed pages ~3 us of the
    coordinator's loop a result.  With these settings there are none once the heap has grown to
    a message's size (50 to 1 100 in the same 6 s), and at most TRIM_THRESHOLD bytes more stay
    resident after a burst of messages.  Elsewhere than glibc, the allocator keeps its own ways.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))


def steady_clock() -> Callable[[], float]:
    """Seconds since the epoch that never jump: the wall clock at start plus the monotonic clock since."""
    wall, mono = time.time(), time.monotonic()
    return lambda: wall + (time.monotonic() - mono)


class Coordinator:
    """Serves the protocol of :mod:`wire.protocol` from a store file."""

    def __init__(self, db_path: str, zenoh_options: ZenohOptions, *, lease_seconds: float = 30.0,
                 tick_seconds: float = 0.25, clock: Callable[[], float] | None = None):
        self.db_path = db_path
        self.zenoh_options = zenoh_options
        self.lease_seconds = lease_seconds
        self.tick_seconds = tick_seconds
        self.clock = clock or steady_clock()
        self.inbox: queue.Queue = queue.Queue()  # (key, query or sample, arrival time)
        self.workers: set[str] = set()
        self.stored: dict[str, collections.deque[tuple[float, int]]] = {}  # worker -> (when, results stored)
        self.configs: dict[int, SweepConfig] = {}
        self.shape_jobs: dict[tuple[int, str], tuple[Job, str | None]] = {}  # see _job_of
        self.queued = 0  # jobs waiting, as last counted, less those leased since: see _on_lease
        self.asked: dict[str, int] = {}  # worker -> the jobs its last lease request asked for
        self.asked_total = 0  # their sum: the queue's depth (_depth)
        self.lock: CoordinatorLock | None = None
        self._grace_until: float | None = None  # until then, leases of workers not seen yet are kept
        self._deadlines_from = -math.inf  # no lease held ends before this: see tick
        self._running: set[int] = set()  # the sweeps running at the last advance: see _announce_ended
        self.stopping = threading.Event()
        self.ready = threading.Event()
        self.store: Store | None = None
        self._handlers = {
            p.KEY_LEASE: self._on_lease,
            p.KEY_RENEW: self._on_renew,
            p.KEY_RESULT: self._on_result,
            p.KEY_RELEASE: self._on_release,
            p.KEY_SUBMIT: self._on_submit,
            p.KEY_STATUS: self._on_status,
            p.KEY_RESULTS: self._on_results,
            p.KEY_JOB: self._on_job,
            p.KEY_MANAGE: self._on_manage,
            p.KEY_EXTEND: self._on_extend,
        }

    def stop(self) -> None:
        self.stopping.set()
        self.inbox.put(None)

    def serve(self, on_ready: Callable[[], None] | None = None) -> None:
        """Take the store's lock, open the store and the session, and serve until :meth:`stop`;
        ``on_ready`` is called once the session listens and the queryables are declared."""
        config = self.zenoh_options.to_config()  # a config Zenoh refuses is refused before the store is made
        self.store = Store(self.db_path, create=True)  # refuses a store it cannot use, saying why
        try:
            listen = ", ".join(self.zenoh_options.listen) or "no endpoint"
            self.lock = CoordinatorLock(self.db_path, f"coordinator listening on {listen}")
        except BaseException:
            self.store.close()
            raise
        try:
            self._grace_until = self.clock() + RECONNECT_GRACE
            with zenoh.open(config) as session:
                self.session = session
                entities = [session.declare_queryable(key, self._enqueue_query(key)) for key in self._handlers]
                entities.append(
                    session.liveliness().declare_subscriber(f"{p.KEY_WORKERS}/*", self._on_liveliness, history=True)
                )
                self.wake_publisher = session.declare_publisher(
                    p.KEY_WAKE, congestion_control=zenoh.CongestionControl.BLOCK
                )
                self.ready.set()
                if on_ready is not None:
                    on_ready()
                self._loop()
                for entity in entities:
                    entity.undeclare()
                self._drain()
        finally:
            self.store.close()
            self.lock.release()

    # -- the loop -----------------------------------------------------------------

    def _enqueue_query(self, key: str) -> Callable[[zenoh.Query], None]:
        return lambda query: self.inbox.put((key, query, self.clock()))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("liveliness", sample, self.clock()))

    def _oldest_waiting(self) -> float | None:
        """When the oldest message still in the inbox arrived."""
        with self.inbox.mutex:
            return next((item[2] for item in self.inbox.queue if item is not None), None)

    def _loop(self) -> None:
        next_tick = 0.0
        while not self.stopping.is_set():
            now = self.clock()
            if now >= next_tick:
                self._survive_store_fault(self.tick, now)
                next_tick = now + self.tick_seconds
            try:
                item = self.inbox.get(timeout=max(0.0, next_tick - self.clock()))
            except queue.Empty:
                continue
            if item is not None and item[0] == p.KEY_RESULT:
                self._dispatch_results([item, *self._take_waiting(p.KEY_RESULT, GROUP_COMMIT - 1)])
            elif item is not None:
                self._dispatch(item[0], item[1])

    def _take_waiting(self, key: str, limit: int) -> list[tuple[str, Any, float]]:
        """The messages on ``key`` waiting next in the inbox, in order, up to ``limit``."""
        taken = []
        with self.inbox.mutex:
            waiting = self.inbox.queue
            while waiting and len(taken) < limit and waiting[0] is not None and waiting[0][0] == key:
                taken.append(waiting.popleft())
        return taken

    def _drain(self) -> None:
        """Finish every query still waiting, so no querier hangs on a stopped coordinator."""
        while True:
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return
            if item is not None and item[0] != "liveliness":
                with item[1] as query:
                    query.reply_err(p.encode_error("the coordinator is stopping", retry=True))

    def _survive_store_fault(self, work: Callable[..., None], *args: Any) -> None:
        """Work outside a request: a store locked past its busy timeout (or another store fault)
        is logged rather than ending the coordinator.  The tick's work is tried again at the next
        tick; a vanished worker's leases, if they could not be ended now, end at their deadline."""
        try:
            work(*args)
        except StoreError as exc:
            log.warning("store unavailable, will retry: %s", exc)

    def _dispatch(self, key: str, item: Any) -> None:
        if key == "liveliness":
            self._survive_store_fault(self._liveliness_changed, item)
            return
        with item as query:  # the context manager finishes the query, whatever happens
            self._send(query, key, self.handle(key, _payload(query)))

    def _dispatch_results(self, items: list[tuple[str, Any, float]]) -> None:
        """Result messages that wait together are stored in one transaction — one commit, one
        fsync for all — and each is answered once that commits; then sweeps advance."""
        answers = self.handle_results([_payload(query) for _, query, _ in items])
        for (_, query, _), answer in zip(items, answers, strict=True):
            with query:
                self._send(query, p.KEY_RESULT, answer)
        self._survive_store_fault(self.advance_sweeps)

    def handle_results(self, payloads: list[bytes | None]) -> list[tuple[bool, bytes]]:
        """The answers to result messages, stored in one transaction (see :meth:`handle`)."""
        try:
            with self.store.transaction():
                return [self.handle(p.KEY_RESULT, raw) for raw in payloads]
        except StoreError as exc:
            log.info("deferred %d result message(s): %s", len(payloads), exc)
            return [(False, p.encode_error(str(exc), retry=True))] * len(payloads)

    @staticmethod
    def _send(query: zenoh.Query, key: str, answer: tuple[bool, bytes]) -> None:
        ok, payload = answer
        if ok:
            query.reply(key, payload)
        else:
            query.reply_err(payload)

    def handle(self, key: str, raw: bytes | None) -> tuple[bool, bytes]:
        """(True, the reply) or (False, the error reply) to one request on ``key``; never raises."""
        try:
            request = p.REQUESTS[key].decode(raw, key)
            reply = self._handlers[key](request)
            return True, reply.encode() if isinstance(reply, p.Message) else p.encode(reply)
        except (p.ProtocolError, JobError) as exc:
            self._survive_store_fault(self.store.count, "rejected_messages")
            log.warning("rejected %s: %.500s", key, exc)
            return False, p.encode_error(str(exc))
        except (p.NotNowError, StoreError) as exc:  # not now: the sender tries again
            log.info("deferred %s: %s", key, exc)
            return False, p.encode_error(str(exc), retry=True)
        except Exception as exc:  # a bug: tell the client, keep serving
            log.error("error handling %s: %s", key, traceback.format_exc())
            return False, p.encode_error(f"coordinator error: {exc}", retry=True)

    def tick(self, now: float) -> None:
        """Periodic work: end leases past their deadline, advance and finish sweeps."""
        oldest = self._oldest_waiting()
        cutoff = now if oldest is None else min(now, oldest)  # a renewal that came in time is applied first
        lapsed = []
        # While the coordinator serves its store, only leasing and renewing set deadlines, each to
        # now + lease_seconds, and each lowers the bound to that (a renewal may bring a deadline
        # stored before a start nearer: a shorter --lease-seconds, a wall clock set back). So the
        # leased jobs, all of a large cluster's, are read for lapsed ones only once the earliest
        # can have passed: every ~20 s, not at each tick.
        if cutoff > self._deadlines_from:
            lapsed = self.store.lapse(expired_before=cutoff, reason="lease timed out", now=now)
            self._deadlines_from = self.store.earliest_deadline()
        if self._grace_until is not None and now >= self._grace_until:
            lapsed += self._lapse_unseen(now)
            self._grace_until = None
        if lapsed:
            log.info("%d lease(s) ended; jobs back in the queue", len(lapsed))
            self._wake()
        else:
            self._count_queue()  # jobs paused, cancelled or failed back into the queue since the last count
        self.advance_sweeps()

    def _lapse_unseen(self, now: float) -> list[int]:
        """After a start's grace: the leases of workers whose liveliness token never showed."""
        lapsed = []
        for worker in set(self.store.leases_held()) - self.workers:
            lapsed += self.store.lapse(worker=worker, reason=f"worker {worker} did not come back within "
                                       f"{RECONNECT_GRACE:g} s of the coordinator's start", now=now)
        return lapsed

    def advance_sweeps(self) -> None:
        """Let each running sweep queue what comes next (a GA's next generation, a study's next
        batch; a grid's later points are stored as they are leased) or finish.

        A sweep whose config or driver raises is failed with the error; the others carry on.
        """
        running = self.store.running_sweeps()
        for sweep in running:
            try:
                queued = driver(sweep["kind"]).advance(self.store, sweep, self._config(sweep["id"]), self.clock())
                if queued:
                    self._wake(queued)
            except StoreError:
                raise  # the store, not the sweep: tried again at the next tick
            except Exception:
                error = traceback.format_exc()[-p.MAX_ERROR_TEXT:]
                log.error("sweep %d (%s) failed: %s", sweep["id"], sweep["name"], error)
                cancelled = self.store.fail_sweep(sweep["id"], error, self.clock())
                log.error("sweep %d: %d queued job(s) cancelled; the other sweeps carry on", sweep["id"], cancelled)
        self._announce_ended(running)

    def _announce_ended(self, running: list[Any]) -> None:
        """Put on each sweep's ended key once it is seen no longer running (finished, failed, or
        cancelled since the last advance), so that whoever follows it asks its status at once
        rather than at its next poll.  A hint, dropped if the link is congested (a user's session
        that reads nothing must not hold up the coordinator): the follower polls regardless."""
        if not running and not self._running:
            return
        was = self._running | {sweep["id"] for sweep in running}
        self._running = set(self.store.running_sweep_ids())
        for sweep_id in sorted(was - self._running):
            self.session.put(p.ended_key(sweep_id), p.WAKE, congestion_control=zenoh.CongestionControl.DROP)

    def _config(self, sweep_id: int) -> SweepConfig:
        """A running sweep's parsed config, parsed once (a config that no longer validates raises)."""
        if sweep_id not in self.configs:
            self.configs[sweep_id] = parse_sweep(json.loads(self.store.sweep(sweep_id)["config"]))
        return self.configs[sweep_id]

    def _wake(self, queued: int | None = None) -> None:
        """Jobs were queued (``queued`` of them, if known): count the queue — or add them to the
        count, a deep queue taking milliseconds to count — and tell idle workers to ask now."""
        if queued is None:
            self._count_queue()
        else:
            self.queued += queued
        self.wake_publisher.put(p.WAKE)

    def _count_queue(self) -> None:
        """Count the queue: the queued jobs, up to the depth every fair share looks at, and the jobs
        of the running grids' points not stored yet (each lease stores those it takes)."""
        grids = [(sweep, self._valid_config(sweep["id"])) for sweep in self.store.running_sweeps()
                 if sweep["kind"] == "grid"]
        self.queued = self.store.queued_jobs(limit=self._depth()) + sum(
            grid_driver.unstored(sweep, config) for sweep, config in grids if config is not None)

    def _grid(self, sweep_id: int) -> GridPoints | None:
        """A running sweep's points as a lease stores them (:meth:`Store.lease`): a grid's, else None."""
        config = self._valid_config(sweep_id)
        return grid_driver.points(config) if config is not None and config.kind == "grid" else None

    def _valid_config(self, sweep_id: int) -> SweepConfig | None:
        """:meth:`_config`, or None for a config that no longer validates (:meth:`advance_sweeps`
        fails its sweep, saying why)."""
        try:
            return self._config(sweep_id)
        except Exception:
            return None

    def _depth(self) -> int:
        return grid_driver.queue_depth(self.asked_total)

    def _note_asked(self, worker: str, jobs: int) -> None:
        """Remember how many jobs a live worker last asked for (``jobs`` 0: it is gone)."""
        self.asked_total += jobs - self.asked.pop(worker, 0)
        if jobs:
            self.asked[worker] = jobs

    def _liveliness_changed(self, sample: zenoh.Sample) -> None:
        worker = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT:
            self.workers.add(worker)
            return
        self.workers.discard(worker)
        self._note_asked(worker, 0)
        self.stored.pop(worker, None)
        lapsed = self.store.lapse(worker=worker, reason=f"worker {worker} disappeared", now=self.clock())
        if lapsed:
            log.info("worker %s gone: %d job(s) back in the queue", worker, len(lapsed))
            self._wake()

    # -- worker messages ------------------------------------------------------------

    def _on_lease(self, request: p.LeaseRequest) -> p.LeaseReply:
        if request.worker not in self.workers:  # no token (yet): nothing to lease, ask again soon
            return p.LeaseReply((), self.lease_seconds, UNSEEN_RETRY)
        now = self.clock()
        # A fair share of the queue (queued / workers, rounded up): a worker may ask for seconds of
        # work at a time (few messages for long jobs), but as the queue runs short each lease
        # shrinks, down to one job, so the last jobs spread over the workers rather than wait in
        # one worker's hand.
        self._note_asked(request.worker, request.max)
        share = max(1, min(request.max, -(-self.queued // len(self.workers))))
        leases = self.store.lease(request.worker, share, self.lease_seconds, now, self._grid)
        self.queued -= len(leases)
        if leases:
            self._deadline_set(now)
        retry_after = 0.0
        if not leases:
            ready = self.store.next_ready_time()
            retry_after = 1.0 if ready is None else min(1.0, max(0.0, ready - now))
        grants = tuple(p.Grant(lease.lease, lease.job_id, lease.sweep_id, lease.spec) for lease in leases)
        return p.LeaseReply(grants, self.lease_seconds, retry_after)

    def _on_renew(self, request: p.RenewRequest) -> p.RenewReply:
        now = self.clock()
        lost = self.store.renew(request.worker, list(request.leases), self.lease_seconds, now)
        if len(lost) < len(request.leases):
            self._deadline_set(now)
        return p.RenewReply(tuple(lost))

    def _deadline_set(self, now: float) -> None:
        """Leases were granted or renewed at ``now``: none of them ends before now + lease_seconds."""
        self._deadlines_from = min(self._deadlines_from, now + self.lease_seconds)

    def _on_release(self, request: p.ReleaseRequest) -> p.ReleaseReply:
        released = self.store.release(request.worker, list(request.leases), self.clock())
        if released:
            self._wake()
        return p.ReleaseReply(released)

    def _on_result(self, request: p.ResultRequest) -> p.ResultReply:
        if request.worker not in self.workers:
            raise p.NotNowError(f"result: worker {request.worker!r:.80} has no liveliness token (yet); send again")
        parsed = [_parse_outcome(raw, k) for k, raw in enumerate(request.outcomes)]
        refused = self._check_results({k: o for k, (o, reason) in enumerate(parsed)
                                       if not reason and o.result is not None})
        checked = [(o, refused.get(k, reason)) for k, (o, reason) in enumerate(parsed)]
        acks = iter(self.store.record_outcomes(request.worker, [o for o, reason in checked if not reason],
                                               self.clock()))
        # A refused outcome that names its lease fails that attempt with the reason, if the lease is the
        # sender's current one: the job is retried (or failed) visibly, and the worker may drop it.
        self.store.fail_refused(request.worker, [(o.lease, o.job_id, f"result refused: {reason}")
                                                 for o, reason in checked if reason and o is not None], self.clock())
        answers = []
        for outcome, reason in checked:
            if reason:
                self.store.count("rejected_outcomes")
                answers.append(p.AckItem(outcome.job_id if outcome is not None else None, p.Ack.REJECTED, reason))
            else:
                answers.append(p.AckItem(outcome.job_id, next(acks)))
        self._note_stored(request.worker, sum(a.status is p.Ack.STORED for a in answers))
        return p.ResultReply(tuple(answers))

    def _note_stored(self, worker: str, n: int) -> None:
        """Remember a worker's results of the last minute (for its rate in ``status``)."""
        if not n:
            return
        now = self.clock()
        stored = self.stored.setdefault(worker, collections.deque())
        stored.append((now, n))
        while stored and stored[0][0] < now - 60:
            stored.popleft()

    def _check_results(self, results: dict[int, p.Outcome]) -> dict[int, str]:
        """Why results of a message (by their place in it) are refused; the others are fit to store.

        A result must be a well-formed :class:`~wcore.job.Result` in its compact
        form (finite numbers throughout) whose tables and scores fit the stored job
        it claims to be for, computed by the code version its sweep was submitted
        under (:func:`wcore.codec.check_results`: all of a message's results at once).
        An outcome for no such job is left unread to the store, which rejects it as
        an unknown lease (its tables, whatever size they claim, are never inflated).
        """
        keys = self.store.jobs_check_keys([o.job_id for o in results.values()])
        results = {k: o for k, o in results.items() if o.job_id in keys}
        jobs = [self._job_of(o.job_id, keys[o.job_id]) for o in results.values()]
        errors = codec.check_results([(o.result, job) for o, (job, _) in zip(results.values(), jobs, strict=True)])
        refused = {}
        for (k, outcome), (_, version), error in zip(results.items(), jobs, errors, strict=True):
            if error is None and version is not None and outcome.result["code_version"] != version:
                error = JobError("result.code_version", f"computed by wsweep {outcome.result['code_version']!r:.40}"
                                 f", but its sweep runs wsweep {version}: a mixed cluster is refused")
            if error is not None:
                refused[k] = f"result.outcomes[{k}].{error}"
                log.warning("rejected outcome: %.500s", refused[k])
        return refused

    def _job_of(self, job_id: int, key: tuple[int, str]) -> tuple[Job, str | None]:
        """A job like job ``job_id`` in all a result must fit — its sweep's agents, its method and
        the parameters scoring its test (``key``, :meth:`Store.jobs_check_keys`) — and the sweep's
        code version.

        The jobs of a sweep differ in rewards, world, training or seed, never in
        their agents' senses, so one parsed job per sweep, method (which sets the
        result's own tables and whether a state may be a compromise) and scoring
        serves every result.
        """
        if key not in self.shape_jobs:
            if len(self.shape_jobs) >= MAX_SHAPE_JOBS:  # a grid over a thousand fitness weights, say
                self.shape_jobs.clear()
            self.shape_jobs[key] = (Job.from_dict(self.store.job_spec(job_id)), self.store.sweep_code_version(key[0]))
        return self.shape_jobs[key]

    # -- user messages ------------------------------------------------------------

    def _on_submit(self, request: p.SubmitRequest) -> p.SubmitReply:
        config = parse_sweep_text(request.config, request.source, list(request.overrides))
        sweep_id = submit_sweep(self.store, config, request.config, self.clock())
        self.configs[sweep_id] = config  # parsed once: the stored copy need not be parsed again
        self._wake()
        log.info("sweep %d (%s): %d jobs", sweep_id, config.name, config.n_jobs)
        return p.SubmitReply(sweep_id, config.n_jobs)

    def _sweep(self, ref: int | str | None) -> Any:
        sweep = self.store.sweep(ref if ref is not None else "latest")
        if sweep is None:
            raise JobError("sweep", "no sweeps yet" if ref in (None, "latest") else f"no sweep {ref!r} in the store")
        return sweep

    def _on_status(self, request: p.StatusRequest) -> dict[str, Any]:
        sweeps = [self._sweep(request.sweep)] if request.sweep is not None else self.store.sweeps()
        now = self.clock()
        recent = {worker: sum(n for t, n in stored if t > now - 60) for worker, stored in self.stored.items()}
        return status_document(self.store, sweeps, sorted(self.workers), recent)

    def _on_results(self, request: p.ResultsRequest) -> dict[str, Any]:
        return sweep_report(self.store, self._sweep(request.sweep))

    def _on_manage(self, request: p.ManageRequest) -> p.ManageReply:
        """Cancel, pause, resume, retry or delete a sweep: one transaction of the store each."""
        sweep = self._sweep(request.sweep)
        if request.action == "retry" and sweep["kind"] != "grid":
            raise JobError("sweep", f"sweep {sweep['id']} is a {sweep['kind']} sweep: retry is for grids (its "
                           "generations were bred from the jobs as they ended, failures included)")
        if request.action == "delete":
            jobs = self.store.delete_sweep(sweep["id"])
            # SQLite may give its id to the next sweep: nothing remembered of this one may apply.
            self.configs.pop(sweep["id"], None)
            self.shape_jobs = {key: value for key, value in self.shape_jobs.items() if key[0] != sweep["id"]}
            log.info("sweep %d: deleted (%d jobs)", sweep["id"], jobs)
            return p.ManageReply(sweep["id"], "deleted", jobs)
        transition = {"cancel": self.store.cancel_sweep, "pause": self.store.pause_sweep,
                      "resume": self.store.resume_sweep, "retry": self.store.retry_sweep}[request.action]
        jobs = transition(sweep["id"], self.clock())
        if request.action in ("resume", "retry"):
            self._wake()
        state = self.store.sweep(sweep["id"])["state"]
        log.info("sweep %d: %s (%d jobs): now %s", sweep["id"], request.action, jobs, state)
        return p.ManageReply(sweep["id"], state, jobs)

    def _on_extend(self, request: p.ExtendRequest) -> p.ExtendReply:
        """Grow a grid (more replicates, values appended to its axes; the jobs it has are kept) or a GA
        (more generations, bred on from its last one)."""
        sweep = self._sweep(request.sweep)
        if sweep["state"] not in (SweepState.RUNNING, SweepState.DONE):
            raise JobError("sweep", f"sweep {sweep['id']} is {sweep['state']}: only a running or done sweep extends")
        data = json.loads(sweep["config"])
        if sweep["kind"] == "ga":
            if request.generations is None or request.replicates is not None or request.axes:
                raise JobError("--generations", f"sweep {sweep['id']} is a GA: it extends by more generations only")
            if request.generations <= data["ga"]["generations"]:
                raise JobError("--generations", f"must be more than the GA's {data['ga']['generations']}, "
                               f"got {request.generations}")
            data["ga"]["generations"] = request.generations
            config = parse_sweep(data)
            added = ga_driver.extend(self.store, sweep, config, self.clock())
            self.configs[sweep["id"]] = config
            self._wake()
            return p.ExtendReply(sweep["id"], added, 0)
        if sweep["kind"] != "grid" or request.generations is not None:
            raise JobError("sweep", f"sweep {sweep['id']} is a {sweep['kind']} sweep: it extends by replicates "
                           "and axis values only if a grid, by generations if a GA")
        if request.replicates is not None:
            if request.replicates < data.get("replicates", 1):
                raise JobError("--replicates", f"must be at least the sweep's {data.get('replicates', 1)}, "
                               f"got {request.replicates}")
            data["replicates"] = request.replicates
        for path, values in request.axes.items():
            old = data["grid"].get(path)
            if old is None:
                raise JobError(f"grid.{path}",
                               f"is not an axis of sweep {sweep['id']} (axes: {', '.join(data['grid'])})")
            again = [v for v in values if v in old]
            if again:
                raise JobError(f"grid.{path}", f"already holds {again!r:.80}: extend appends new values")
            data["grid"][path] = [*old, *values]
        config = parse_sweep(data)
        added, kept = grid_driver.extend(self.store, sweep, config, self.clock())
        self.configs[sweep["id"]] = config
        self._wake()
        return p.ExtendReply(sweep["id"], added, kept)

    def _on_job(self, request: p.JobRequest) -> dict[str, Any]:
        return job_document(self.store, request.job_id)


def submit_sweep(store: Store, config: SweepConfig, source: str, now: float) -> int:
    """Store a validated sweep and its first jobs; returns its id."""
    return driver(config.kind).start(store, config, source, now)


def driver(kind: str) -> ModuleType:
    """The module that runs sweeps of a kind (``start`` and ``advance``)."""
    if kind == "optuna":
        from coordinator import optuna_driver  # imports Optuna: only once a study runs

        return optuna_driver
    return ga_driver if kind == "ga" else grid_driver


def _payload(query: zenoh.Query) -> bytes | None:
    return query.payload.to_bytes() if query.payload is not None else None


def _parse_outcome(raw: Any, k: int) -> tuple[p.Outcome | None, str]:
    """``(outcome, "")`` for a well-formed outcome; ``(outcome or None, reason)`` for a malformed one
    (the outcome when it names a lease and a job, to record the refusal under that lease)."""
    try:
        return p.Outcome.parse(raw, f"result.outcomes[{k}]"), ""
    except p.ProtocolError as exc:
        log.warning("rejected outcome: %.500s", exc)
        return _named_outcome(raw), str(exc)


def _named_outcome(raw: Any) -> p.Outcome | None:
    """A malformed outcome's lease and job, if it names them well enough to record its refusal."""
    if isinstance(raw, dict) and isinstance(raw.get("lease"), str) and 0 < len(raw["lease"]) <= p.MAX_ID:
        job_id = raw.get("job_id")
        if isinstance(job_id, int) and not isinstance(job_id, bool) and job_id >= 1:
            return p.Outcome(raw["lease"], job_id)
    return None
