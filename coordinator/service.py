"""The coordinator: one Zenoh session (router mode), the store, and the queues.

Zenoh delivers queries and liveliness changes on its own threads; the
callbacks only put them in :attr:`Coordinator.inbox`.  One thread — the one
that calls :meth:`Coordinator.serve` — takes them out one at a time, handles
each against the store, replies and finishes the query.  So the store has one
writer, and each message is handled in one transaction.  Between messages the
same thread ends lapsed leases and advances sweeps (:meth:`tick`).
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

import zenoh

from coordinator import ga_driver, grid_driver
from coordinator.report import sweep_report, sweep_summary
from coordinator.store import Store, StoreError
from wcore import codec
from wcore.config import MAX_CONFIG_TEXT, load_yaml
from wcore.job import Job
from wcore.sweep import SweepConfig, parse_sweep
from wcore.validate import JobError
from wsweep import protocol as p
from wsweep.zconf import ZenohOptions

log = logging.getLogger("wsweep.coordinator")

#: Zenoh clients retry a lost router every 1 to 4 s: leases found at start get this much more time.
RECONNECT_GRACE = 10.0


class Coordinator:
    """Serves the protocol of :mod:`wsweep.protocol` from a store file."""

    def __init__(self, db_path: str, zenoh_options: ZenohOptions, *, lease_seconds: float = 30.0,
                 tick_seconds: float = 0.25, clock: Callable[[], float] = time.time):
        self.db_path = db_path
        self.zenoh_options = zenoh_options
        self.lease_seconds = lease_seconds
        self.tick_seconds = tick_seconds
        self.clock = clock
        self.inbox: queue.Queue = queue.Queue()
        self.workers: set[str] = set()
        self.configs: dict[int, SweepConfig | None] = {}
        self.shape_jobs: dict[tuple[int, str], Job] = {}  # per sweep and method: a job its results fit (_job_of)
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
        }

    def stop(self) -> None:
        self.stopping.set()
        self.inbox.put(None)

    def serve(self) -> None:
        """Open the store and the session, and serve until :meth:`stop`."""
        self.store = Store(self.db_path, create=True)
        try:
            self._resume()
            with zenoh.open(self.zenoh_options.to_config()) as session:
                self.session = session
                entities = [session.declare_queryable(key, self._enqueue_query(key)) for key in self._handlers]
                entities.append(
                    session.liveliness().declare_subscriber(f"{p.KEY_WORKERS}/*", self._on_liveliness, history=True)
                )
                self.wake_publisher = session.declare_publisher(
                    p.KEY_WAKE, congestion_control=zenoh.CongestionControl.BLOCK
                )
                self.ready.set()
                self._loop()
                for entity in entities:
                    entity.undeclare()
                self._drain()
        finally:
            self.store.close()

    # -- the loop -----------------------------------------------------------------

    def _enqueue_query(self, key: str) -> Callable[[zenoh.Query], None]:
        return lambda query: self.inbox.put((key, query))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        self.inbox.put(("liveliness", sample))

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
            if item is not None:
                self._dispatch(*item)

    def _drain(self) -> None:
        """Finish every query still waiting, so no querier hangs on a stopped coordinator."""
        while True:
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return
            if item is not None and item[0] != "liveliness":
                with item[1] as query:
                    query.reply_err(p.encode({"error": "the coordinator is stopping"}))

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
            try:
                message = p.decode(query.payload.to_bytes() if query.payload is not None else None, key)
                reply = self._handlers[key](message)
            except (p.ProtocolError, JobError) as exc:
                self._survive_store_fault(self.store.count, "rejected_messages")
                log.warning("rejected %s: %s", key, exc)
                query.reply_err(p.encode({"error": str(exc)}))
                return
            except Exception as exc:  # a bug or a store fault: tell the client, keep serving
                log.error("error handling %s: %s", key, traceback.format_exc())
                query.reply_err(p.encode({"error": f"coordinator error: {exc}"}))
                return
            query.reply(key, reply if isinstance(reply, bytes) else p.encode(reply))

    def tick(self, now: float) -> None:
        """Periodic work: end leases past their deadline, advance and finish sweeps."""
        lapsed = self.store.lapse(expired_before=now, reason="lease timed out", now=now)
        if lapsed:
            log.info("%d lease(s) timed out; jobs back in the queue", len(lapsed))
            self._wake()
        self._advance_sweeps()

    def _resume(self) -> None:
        """On start: give leases held before a restart a full lease, plus the time their workers
        take to reconnect, to be renewed."""
        now = self.clock()
        with self.store.transaction() as db:
            db.execute("UPDATE jobs SET deadline = ? WHERE state = 'leased'",
                       (now + self.lease_seconds + RECONNECT_GRACE,))

    def _advance_sweeps(self) -> None:
        """Let each running sweep queue what comes next (a grid's next chunk, a GA's next generation)."""
        for sweep in self.store.running_sweeps():
            config = self._config(sweep)
            if config is None:
                continue
            driver = ga_driver if sweep["kind"] == "ga" else grid_driver
            if driver.advance(self.store, sweep, config, self.clock()):
                self._wake()

    def _config(self, sweep: Any) -> SweepConfig | None:
        """A running sweep's parsed config, parsed once; None (logged once) if it no longer validates.

        A store written by an older wsweep may hold a config that today's checks refuse;
        that sweep is left as it is, and the others carry on.
        """
        if sweep["id"] not in self.configs:
            try:
                self.configs[sweep["id"]] = parse_sweep(json.loads(sweep["config"]))
            except (JobError, ValueError) as exc:
                log.error("sweep %d (%s) is not advanced: its stored config no longer validates: %s",
                          sweep["id"], sweep["name"], exc)
                self.configs[sweep["id"]] = None
        return self.configs[sweep["id"]]

    def _wake(self) -> None:
        self.wake_publisher.put(p.encode({}))

    def _liveliness_changed(self, sample: zenoh.Sample) -> None:
        worker = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT:
            self.workers.add(worker)
            return
        self.workers.discard(worker)
        lapsed = self.store.lapse(worker=worker, reason=f"worker {worker} disappeared", now=self.clock())
        if lapsed:
            log.info("worker %s gone: %d job(s) back in the queue", worker, len(lapsed))
            self._wake()

    # -- worker messages ------------------------------------------------------------

    def _on_lease(self, message: dict[str, Any]) -> bytes:
        worker = p.get_str(message, "worker", "lease")
        n = p.get_int(message, "max", "lease", 1, p.MAX_BATCH)
        now = self.clock()
        leases = self.store.lease(worker, n, self.lease_seconds, now)
        retry_after = 0.0
        if not leases:
            ready = self.store.next_ready_time()
            retry_after = 1.0 if ready is None else min(1.0, max(0.0, ready - now))
        # The job specs are stored as JSON text: splice them in rather than parse and re-encode.
        items = ",".join(
            f'{{"lease":"{lease.lease}","job_id":{lease.job_id},"sweep_id":{lease.sweep_id},"job":{lease.spec}}}'
            for lease in leases
        )
        return (
            f'{{"v":{p.VERSION},"leases":[{items}],"lease_seconds":{self.lease_seconds},'
            f'"retry_after":{retry_after}}}'
        ).encode()

    def _on_renew(self, message: dict[str, Any]) -> dict[str, Any]:
        worker = p.get_str(message, "worker", "renew")
        leases = _lease_ids(message, "renew")
        return {"lost": self.store.renew(worker, leases, self.lease_seconds, self.clock())}

    def _on_release(self, message: dict[str, Any]) -> dict[str, Any]:
        worker = p.get_str(message, "worker", "release")
        leases = _lease_ids(message, "release")
        released = self.store.release(worker, leases, self.clock())
        if released:
            self._wake()
        return {"released": released}

    def _on_result(self, message: dict[str, Any]) -> dict[str, Any]:
        worker = p.get_str(message, "worker", "result")
        raws = p.get_list(message, "outcomes", "result")
        checked = [_check_outcome(raw, k, self._job_of) for k, raw in enumerate(raws)]
        acks = iter(self.store.record_outcomes(worker, [o for o, _ in checked if o is not None], self.clock()))
        answers = []
        for raw, (outcome, reason) in zip(raws, checked):
            if outcome is None:
                self.store.count("rejected_outcomes")
                job_id = raw.get("job_id") if isinstance(raw, dict) else None
                answers.append({"job_id": job_id if isinstance(job_id, int) else None, "status": "rejected",
                                "error": reason})
            else:
                answers.append({"job_id": outcome["job_id"], "status": next(acks).value})
        self._advance_sweeps()
        return {"acks": answers}

    def _job_of(self, job_id: int) -> Job | None:
        """A job of the sweep and method of job ``job_id`` (None if there is no such job): what its result must fit.

        The jobs of a sweep differ in rewards, world, training or seed, never in
        their agents' senses, so one parsed job per sweep and action-selection
        method (which sets the result's own tables and whether a state may be a
        compromise) serves every result.
        """
        row = self.store.db.execute(
            "SELECT sweep_id, json_extract(spec, '$.training.method') AS method FROM jobs WHERE id = ?", (job_id,)
        ).fetchone()
        if row is None:
            return None
        key = (row["sweep_id"], row["method"])
        if key not in self.shape_jobs:
            spec = self.store.db.execute("SELECT spec FROM jobs WHERE id = ?", (job_id,)).fetchone()["spec"]
            self.shape_jobs[key] = Job.from_dict(json.loads(spec))
        return self.shape_jobs[key]

    # -- user messages ------------------------------------------------------------

    def _on_submit(self, message: dict[str, Any]) -> dict[str, Any]:
        text = p.get_str(message, "config", "submit", MAX_CONFIG_TEXT)
        source = message.get("source") if isinstance(message.get("source"), str) else "config"
        overrides = p.get_list(message, "overrides", "submit", 1000) if "overrides" in message else []
        if not all(isinstance(o, str) for o in overrides):
            raise p.ProtocolError("submit.overrides: expected a list of KEY=VALUE strings")
        config = parse_sweep_text(text, source, overrides)
        sweep_id = submit_sweep(self.store, config, text, self.clock())
        self._wake()
        log.info("sweep %d (%s): %d jobs", sweep_id, config.name, config.n_jobs)
        return {"sweep_id": sweep_id, "jobs": config.n_jobs}

    def _sweep(self, message: dict[str, Any], what: str) -> Any:
        ref = p.get_sweep_ref(message, what)
        sweep = self.store.sweep(ref if ref is not None else "latest")
        if sweep is None:
            raise JobError("sweep", "no sweeps yet" if ref in (None, "latest") else f"no sweep {ref!r} in the store")
        return sweep

    def _on_status(self, message: dict[str, Any]) -> dict[str, Any]:
        ref = p.get_sweep_ref(message, "status")
        sweeps = [self._sweep(message, "status")] if ref is not None else self.store.sweeps()
        return status_document(self.store, sweeps, sorted(self.workers))

    def _on_results(self, message: dict[str, Any]) -> dict[str, Any]:
        return sweep_report(self.store, self._sweep(message, "results"))

    def _on_job(self, message: dict[str, Any]) -> dict[str, Any]:
        return job_document(self.store, p.get_int(message, "job_id", "job", 1))


def parse_sweep_text(text: str, source: str, overrides: list[str]) -> SweepConfig:
    """Parse and validate a sweep config's YAML text with ``--set`` overrides."""
    from wcore.config import apply_overrides

    data = load_yaml(text, source)
    if data is None:
        raise JobError(source, "is empty: a sweep config is a mapping of keys to values")
    if not isinstance(data, dict):
        raise JobError(source, f"must be a mapping of keys to values, got a {type(data).__name__}")
    stem = source.rsplit("/", 1)[-1].removesuffix(".yaml").removesuffix(".yml")
    return parse_sweep(apply_overrides(data, overrides), default_name=stem or "sweep")


def submit_sweep(store: Store, config: SweepConfig, source: str, now: float) -> int:
    """Store a validated sweep and its first jobs; returns its id."""
    driver = ga_driver if config.kind == "ga" else grid_driver
    return driver.start(store, config, source, now)


def status_document(store: Store, sweeps: list[Any], workers: list[str]) -> dict[str, Any]:
    """What ``wsweep status`` shows: sweeps with counts and failed jobs, workers, counters."""
    out = []
    for sweep in sweeps:
        summary = sweep_summary(store, sweep)
        summary["failed_jobs"] = [
            {"job_id": f["id"], "params": json.loads(f["params"]), "attempts": f["attempts"], "error": f["error"]}
            for f in store.failed_jobs(sweep["id"])
        ]
        out.append(summary)
    return {"sweeps": out, "workers": workers, "counters": store.counters()}


def job_document(store: Store, job_id: int) -> dict[str, Any]:
    row = store.job_detail(job_id)
    if row is None:
        raise JobError("job_id", f"no job {job_id} in the store")
    return {
        "job_id": row["id"],
        "sweep_id": row["sweep_id"],
        "params": json.loads(row["params"]),
        "state": row["state"],
        "error": row["error"],
        "job": json.loads(row["spec"]),
        "result": codec.from_wire(json.loads(row["body"])).to_dict() if row["body"] is not None else None,
    }


def _lease_ids(message: dict[str, Any], what: str) -> list[str]:
    return [p.get_str({"lease": lease}, "lease", f"{what}.leases[]") for lease in p.get_list(message, "leases", what)]


def _check_outcome(raw: Any, k: int, job_of: Callable[[int], Job | None]) -> tuple[dict[str, Any] | None, str]:
    """``(outcome, "")`` for a well-formed outcome ``{lease, job_id, result|error}``, else ``(None, reason)``.

    A result must be a well-formed :class:`Result` in its compact form (finite
    numbers throughout) whose tables fit the stored job it claims to be for.
    """
    what = f"result.outcomes[{k}]"
    try:
        if not isinstance(raw, dict):
            raise p.ProtocolError(f"{what}: expected an object")
        outcome = {"lease": p.get_str(raw, "lease", what), "job_id": p.get_int(raw, "job_id", what, 1)}
        if ("result" in raw) == ("error" in raw):
            raise p.ProtocolError(f"{what}: needs exactly one of 'result' and 'error'")
        if "error" in raw:
            outcome["error"] = p.get_str(raw, "error", what, p.MAX_ERROR_TEXT)
        else:
            # No such job: the store rejects it below as an unknown lease.
            codec.check_wire(raw["result"], job_of(outcome["job_id"]))
            outcome["result"] = raw["result"]
        return outcome, ""
    except (p.ProtocolError, JobError) as exc:
        reason = str(exc) if isinstance(exc, p.ProtocolError) else f"{what}.{exc}"
        log.warning("rejected outcome: %s", reason)
        return None, reason

